//! The paper's experiments (§4), one module each, as pure functions from a
//! network to data: a CSV table, figures (SVG text) and a printed summary.
//! The binary writes the files (and PNG copies) and draws the progress bar.
//!
//! Every experiment uses the `cooperative` solver, as the paper does, and
//! the network given (default: the built-in paper-random network; `paths`
//! also runs the shipped Cape Town network). Nothing is tuned to match the
//! paper's figures: its coordinates are not published.

mod parameters;
mod paths;
mod persistent;
mod speeds;
mod thresholds;

use std::fmt::Write;

use thiserror::Error;

use datamule_planner::model::Problem;
use datamule_planner::plan::RoundPlan;
use datamule_planner::scenario::raw::{RawBounds, RawScenario, RawUav};
use datamule_planner::scenario::{Format, Scenario, ScenarioLoadError};
use datamule_planner::solver::{Cooperative, SolveError, Solver};
use datamule_planner::state::PlanState;

pub use persistent::period_line;

/// The shipped Cape Town network (scenarios/cape-town.toml).
pub const CAPE_TOWN_SCENARIO: &str = include_str!("../../../scenarios/cape-town.toml");

/// Why an experiment could not run.
#[derive(Debug, Error)]
pub enum ExperimentError {
    #[error("unknown experiment `{0}` (see `datamule experiment list`)")]
    Unknown(String),
    #[error("the experiment's variant of the network is invalid: {0}")]
    Scenario(#[from] ScenarioLoadError),
    #[error(transparent)]
    Solve(#[from] SolveError),
    #[error("{0}")]
    Network(String),
}

/// A CSV table.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Csv {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Csv {
    pub fn new(header: &[&str]) -> Self {
        Csv { header: header.iter().map(|h| (*h).to_owned()).collect(), rows: Vec::new() }
    }

    pub fn push(&mut self, row: Vec<String>) {
        debug_assert_eq!(row.len(), self.header.len());
        self.rows.push(row);
    }

    /// RFC 4180 text: fields with a comma, quote or newline are quoted.
    pub fn to_text(&self) -> String {
        let field = |f: &str| {
            if f.contains([',', '"', '\n']) {
                format!("\"{}\"", f.replace('"', "\"\""))
            } else {
                f.to_owned()
            }
        };
        let mut out = String::new();
        for row in std::iter::once(&self.header).chain(&self.rows) {
            let _ = writeln!(out, "{}", row.iter().map(|f| field(f)).collect::<Vec<_>>().join(","));
        }
        out
    }
}

/// What an experiment produces.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Output {
    pub csv: Csv,
    /// (file stem, SVG document).
    pub figures: Vec<(String, String)>,
    /// The short table printed on the console.
    pub table: String,
}

/// Progress of a sweep: (done, total).
pub type Progress<'a> = &'a mut dyn FnMut(usize, usize);

/// The experiments, in the paper's order.
pub const EXPERIMENTS: [(&str, &str); 6] = [
    ("paths", "delivery tables and route maps, random and Cape Town networks, three speed distributions (§4.1)"),
    ("speed-distribution", "cost per UAV and average over 20 persistent rounds, three speed distributions (§4.2)"),
    ("parameters", "cost per UAV over 20 rounds while speed, alpha, beta or gamma grows each round (§4.3)"),
    ("late-threshold", "unvisited sinks against the late bound L, data ready at once (§4.4.1)"),
    ("waiting-threshold", "unvisited sinks against the maturity threshold T with no waiting (§4.4.2)"),
    ("persistent", "consecutive rounds with and without a waiting bound, and their period (§4.5)"),
];

/// Run experiment `name` on `network` (the random network's stand-in).
pub fn run(name: &str, network: &Scenario, progress: Progress<'_>) -> Result<Output, ExperimentError> {
    match name {
        "paths" => paths::run(network, progress),
        "speed-distribution" => speeds::run(network, progress),
        "parameters" => parameters::run(network, progress),
        "late-threshold" => thresholds::late(network, progress),
        "waiting-threshold" => thresholds::waiting(network, progress),
        "persistent" => persistent::run(network, progress),
        other => Err(ExperimentError::Unknown(other.to_owned())),
    }
}

/// The speed distributions of §4.1-4.2, for four UAVs.
pub const SPEED_CASES: [(&str, [f64; 4]); 3] = [
    ("equal", [500.0, 500.0, 500.0, 500.0]),
    ("decreasing", [800.0, 700.0, 600.0, 500.0]),
    ("increasing", [500.0, 600.0, 700.0, 800.0]),
];

/// Validate a modified copy of a network.
pub(crate) fn build(raw: RawScenario, label: &str) -> Result<Problem, ExperimentError> {
    Ok(Scenario::from_raw(raw, "", label, Format::Json)?.problem)
}

/// `n` UAVs `Drone1..` at bases `B1..` (the network's first bases) with
/// the given speeds.
pub(crate) fn with_uavs(raw: &RawScenario, speeds: &[f64]) -> Result<RawScenario, ExperimentError> {
    let mut r = raw.clone();
    let bases = base_ids(raw);
    if bases.len() < speeds.len() {
        return Err(ExperimentError::Network(format!(
            "the experiment puts {} UAVs on the first bases, but the network has {} bases",
            speeds.len(),
            bases.len()
        )));
    }
    r.uav = speeds
        .iter()
        .enumerate()
        .map(|(i, &speed)| RawUav { id: format!("Drone{}", i + 1), base: bases[i].clone(), speed, ..RawUav::default() })
        .collect();
    Ok(r)
}

fn base_ids(raw: &RawScenario) -> Vec<String> {
    match &raw.generate {
        Some(g) => (1..=g.bases).map(|i| format!("B{i}")).collect(),
        None => raw.base.iter().map(|b| b.id.clone()).collect(),
    }
}

/// Every sink's revisit time set to `r`.
pub(crate) fn with_revisit(raw: &RawScenario, r: f64) -> RawScenario {
    let mut out = raw.clone();
    if let Some(g) = &mut out.generate {
        g.revisit = Some(vec![r, r]);
    }
    for s in &mut out.sink {
        s.revisit = Some(r);
    }
    out
}

/// The scenario's bounds replaced.
pub(crate) fn with_bounds(raw: &RawScenario, max_wait: Option<f64>, max_late: Option<f64>) -> RawScenario {
    let mut out = raw.clone();
    out.bounds = Some(RawBounds { max_wait, max_late });
    for s in &mut out.sink {
        s.max_wait = None;
        s.max_late = None;
    }
    out
}

/// Plan consecutive rounds where round k's problem is `problem_at(k)`,
/// each starting where the previous ended.
pub(crate) fn persistent_rounds(
    rounds: usize,
    mut problem_at: impl FnMut(usize) -> Result<Problem, ExperimentError>,
    progress: Progress<'_>,
) -> Result<Vec<(Problem, RoundPlan)>, ExperimentError> {
    let mut out: Vec<(Problem, RoundPlan)> = Vec::new();
    let mut bases: Option<Vec<usize>> = None;
    for k in 0..rounds {
        let p = problem_at(k)?;
        let start = bases.take().unwrap_or_else(|| p.uavs.iter().map(|u| u.base).collect());
        let state = PlanState::round_start_at(&p, &start);
        let plan = Cooperative.solve(&p, &state)?;
        bases = Some(plan.end_bases().iter().zip(&start).map(|(e, &s)| e.unwrap_or(s)).collect());
        out.push((p, plan));
        progress(k + 1, rounds);
    }
    Ok(out)
}

/// Per-UAV cost curves plus their average, over rounds.
pub(crate) fn cost_series(runs: &[(Problem, RoundPlan)]) -> Vec<crate::plot::Series> {
    let Some((p0, _)) = runs.first() else { return Vec::new() };
    let mut series: Vec<crate::plot::Series> = p0
        .uavs
        .iter()
        .enumerate()
        .map(|(u, uav)| crate::plot::Series {
            name: uav.id.clone(),
            points: runs
                .iter()
                .enumerate()
                .map(|(k, (_, plan))| ((k + 1) as f64, plan.routes[u].eval.terms.total))
                .collect(),
            emphasis: false,
        })
        .collect();
    series.push(crate::plot::Series {
        name: "average".into(),
        points: runs
            .iter()
            .enumerate()
            .map(|(k, (_, plan))| ((k + 1) as f64, plan.cost.total / plan.routes.len().max(1) as f64))
            .collect(),
        emphasis: true,
    });
    series
}

/// Format a number for CSV and tables.
pub(crate) fn num(v: f64) -> String {
    format!("{v:.3}")
}
