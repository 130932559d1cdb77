//! Scenario files (docs/scenario.md): TOML or JSON by extension, explicit or
//! generated networks, validated as a whole before anything is planned.
//!
//! A malformed scenario is refused whole with every broken rule, each naming
//! the file, the line and column where the format gives them, the field and
//! the rule. TOML keeps positions for every field (looked up in a
//! span-preserving parse once validation has found a problem); JSON gives
//! line and column for syntax and type errors, and the field path otherwise.
//! This module reads no files itself except in [`Scenario::load`].

pub mod geo;
mod locate;
pub mod raw;
mod validate;

use std::fmt;
use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::model::Problem;
pub use geo::GeoFrame;
pub use raw::RawScenario;
pub use validate::{FieldPath, Seg};

/// The embedded default: the paper's random network (scenarios/paper-random.toml).
pub const DEFAULT_SCENARIO: &str = include_str!("../../../scenarios/paper-random.toml");
/// The label errors and outputs use for the embedded default.
pub const DEFAULT_LABEL: &str = "<built-in paper-random>";

/// A file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Toml,
    Json,
}

impl Format {
    /// The format a file name says (`.toml` or `.json`, any case).
    pub fn of(path: &Path) -> Option<Format> {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("toml") => Some(Format::Toml),
            Some(e) if e.eq_ignore_ascii_case("json") => Some(Format::Json),
            _ => None,
        }
    }
}

/// A loaded, validated scenario.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub problem: Problem,
    /// The file as written (the runtime reads its `[runtime]` table).
    pub raw: RawScenario,
    /// Where it came from, for messages.
    pub source: String,
    /// The east-north-up frame of a geographic scenario (positions written
    /// as `geo`): its positions map back to latitude and longitude.
    pub geo: Option<GeoFrame>,
    /// The `[export]` settings.
    pub export: Export,
    /// The TOML text it was read from (None for JSON, whose parser keeps no
    /// positions): to locate a problem found later, in `[runtime]`.
    toml: Option<std::sync::Arc<str>>,
}

/// The `[export]` table: settings of missions and maps written for other tools.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Export {
    /// Flight altitude, metres above the home position (default 30).
    pub altitude_m: f64,
}

impl Default for Export {
    fn default() -> Self {
        Export { altitude_m: 30.0 }
    }
}

/// One broken rule, located.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioIssue {
    pub line: Option<usize>,
    pub column: Option<usize>,
    pub field: FieldPath,
    pub rule: String,
}

/// Why a scenario was refused.
#[derive(Debug, Error)]
pub enum ScenarioLoadError {
    #[error("{path}: cannot read the scenario: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}: unknown scenario format: the file name must end in .toml or .json")]
    UnknownFormat { path: PathBuf },
    #[error("{file}:{}: {message}", location(*line, *column))]
    Parse { file: String, line: Option<usize>, column: Option<usize>, message: String },
    #[error("{}", invalid(file, issues))]
    Invalid { file: String, issues: Vec<ScenarioIssue> },
}

fn location(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!("{l}:{c}"),
        (Some(l), None) => format!("{l}"),
        _ => "?".to_owned(),
    }
}

fn invalid(file: &str, issues: &[ScenarioIssue]) -> String {
    let mut out = format!(
        "{file}: scenario refused, {} problem{} found (nothing was loaded):",
        issues.len(),
        if issues.len() == 1 { "" } else { "s" }
    );
    for i in issues {
        out.push_str("\n  ");
        out.push_str(file);
        if let Some(l) = i.line {
            out.push_str(&format!(":{l}"));
            if let Some(c) = i.column {
                out.push_str(&format!(":{c}"));
            }
        }
        out.push_str(&format!(": {}", i.describe()));
    }
    out
}

impl ScenarioIssue {
    /// The field and the rule, without the location.
    pub fn describe(&self) -> String {
        format!("field `{}`: {}", self.field, self.rule)
    }
}

impl fmt::Display for ScenarioIssue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(l) = self.line {
            write!(f, "line {l}")?;
            if let Some(c) = self.column {
                write!(f, ", column {c}")?;
            }
            write!(f, ": ")?;
        }
        write!(f, "{}", self.describe())
    }
}

impl Scenario {
    /// Load a scenario file; the format follows the extension.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioLoadError> {
        let format = Format::of(path).ok_or_else(|| ScenarioLoadError::UnknownFormat { path: path.to_owned() })?;
        let text = std::fs::read_to_string(path)
            .map_err(|source| ScenarioLoadError::Read { path: path.to_owned(), source })?;
        Self::parse(&text, &path.display().to_string(), format)
    }

    /// Line and column (1-based) where the file spells out the field at
    /// `keys` (`["runtime", "watchdog_ms"]`), or the deepest part of it that
    /// it spells out; None for JSON.
    pub fn locate(&self, keys: &[&str]) -> Option<(usize, usize)> {
        let path = validate::FieldPath(keys.iter().map(|k| validate::Seg::Key((*k).to_owned())).collect());
        locate::TomlLocator::new(self.toml.as_deref()?)?.find(&path)
    }

    /// The embedded default scenario.
    pub fn default_scenario() -> Scenario {
        Self::parse(DEFAULT_SCENARIO, DEFAULT_LABEL, Format::Toml).expect("the embedded default scenario is valid")
    }

    /// Parse and validate text; `label` names it in errors.
    pub fn parse(text: &str, label: &str, format: Format) -> Result<Scenario, ScenarioLoadError> {
        let raw: RawScenario = match format {
            Format::Toml => toml::from_str(text).map_err(|e| {
                let (line, column) = e.span().map(|s| locate::line_col(text, s.start)).unzip();
                ScenarioLoadError::Parse {
                    file: label.to_owned(),
                    line,
                    column,
                    message: e.message().trim().to_owned(),
                }
            })?,
            Format::Json => serde_json::from_str(text).map_err(|e| ScenarioLoadError::Parse {
                file: label.to_owned(),
                line: Some(e.line()),
                column: Some(e.column()),
                message: e.to_string(),
            })?,
        };
        Self::from_raw(raw, text, label, format)
    }

    /// Validate an already parsed scenario (`text` is used only to locate
    /// problems; pass "" when there is no file).
    pub fn from_raw(raw: RawScenario, text: &str, label: &str, format: Format) -> Result<Scenario, ScenarioLoadError> {
        match validate::build(&raw) {
            Ok(validate::Built { problem, geo, export }) => {
                let toml = (format == Format::Toml && !text.is_empty()).then(|| text.into());
                Ok(Scenario { problem, raw, source: label.to_owned(), geo, export, toml })
            }
            Err(issues) => {
                let locator = match format {
                    Format::Toml => locate::TomlLocator::new(text),
                    Format::Json => None,
                };
                let issues = issues
                    .into_iter()
                    .map(|i| {
                        let (line, column) = locator.as_ref().and_then(|l| l.find(&i.path)).unzip();
                        ScenarioIssue { line, column, field: i.path, rule: i.rule }
                    })
                    .collect();
                Err(ScenarioLoadError::Invalid { file: label.to_owned(), issues })
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Three sinks on a line, two bases, two UAVs: small enough to reason
    /// about by hand.
    pub(crate) const SMALL: &str = r#"
name = "small"
[cost]
alpha = 0.5
beta = 0.5
gamma = 1.0
[links]
sink_sink = "complete"
base_sink = "complete"
[[base]]
id = "B1"
pos = [0.0, 0.0, 0.0]
[[base]]
id = "B2"
pos = [1000.0, 0.0, 0.0]
[[sink]]
id = "1"
pos = [250.0, 0.0, 0.0]
revisit = 1.0
energy = 2.0
[[sink]]
id = "2"
pos = [500.0, 0.0, 0.0]
revisit = 0.0
energy = 3.0
[[sink]]
id = "3"
pos = [750.0, 0.0, 0.0]
revisit = 2.0
energy = 1.0
[[uav]]
id = "U1"
base = "B1"
speed = 500.0
[[uav]]
id = "U2"
base = "B2"
speed = 250.0
"#;

    #[test]
    fn the_default_scenario_is_the_paper_network() {
        let s = Scenario::default_scenario();
        assert_eq!(s.problem.sinks.len(), 30);
        assert_eq!(s.problem.bases.len(), 5);
        assert_eq!(s.problem.uavs.len(), 4);
        assert!(s.problem.uavs.iter().all(|u| u.speed == 500.0));
    }

    #[test]
    fn small_parses_in_both_formats_to_the_same_problem() {
        let t = Scenario::parse(SMALL, "small.toml", Format::Toml).unwrap();
        let json = serde_json::to_string(&t.raw).unwrap();
        let j = Scenario::parse(&json, "small.json", Format::Json).unwrap();
        assert_eq!(t.problem.sinks, j.problem.sinks);
        assert_eq!(t.problem.bases, j.problem.bases);
        assert_eq!(t.problem.uavs, j.problem.uavs);
    }
}
