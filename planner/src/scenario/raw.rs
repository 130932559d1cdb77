//! The scenario file as written (docs/scenario.md), before validation. One set of
//! serde types reads both TOML and JSON. Unknown fields are refused: a typo
//! such as `sped` must not silently fall back to a default.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    pub name: Option<String>,
    pub cost: Option<RawCost>,
    pub bounds: Option<RawBounds>,
    pub links: Option<RawLinks>,
    #[serde(default)]
    pub base: Vec<RawBase>,
    #[serde(default)]
    pub sink: Vec<RawSink>,
    #[serde(default)]
    pub uav: Vec<RawUav>,
    pub generate: Option<RawGenerate>,
    /// The runtime's own table (its fields are the runtime's to define).
    pub runtime: Option<serde_json::Value>,
    /// Settings of the exports (QGroundControl missions, GeoJSON).
    pub export: Option<RawExport>,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawExport {
    /// Flight altitude of exported missions, metres above home.
    pub altitude_m: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawCost {
    pub alpha: Option<f64>,
    pub beta: Option<f64>,
    pub gamma: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawBounds {
    pub max_wait: Option<f64>,
    pub max_late: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawLinks {
    pub sink_sink: Option<Spelled<SinkSinkLinks>>,
    pub base_sink: Option<RawBaseSink>,
    #[serde(default)]
    pub extra: Vec<Vec<String>>,
}

/// A word the schema knows, or any other string, kept as written: serde
/// alone would stop the whole parse at the first unknown word, without the
/// field's path, where validation reports every broken rule with its field.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize, Serialize)]
#[serde(untagged)]
pub enum Spelled<T> {
    Known(T),
    Other(String),
}

impl<T> From<T> for Spelled<T> {
    fn from(v: T) -> Self {
        Spelled::Known(v)
    }
}

/// `sink_sink`: every pair of sinks linked, or none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum SinkSinkLinks {
    Complete,
    None,
}

/// `base_sink` as a word: every base linked to every sink, or none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum BaseSinkWord {
    Complete,
    None,
}

/// `"complete"`, `"none"`, `{ nearest = k }` or `{ radius = m }`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(untagged)]
pub enum RawBaseSink {
    Word(Spelled<BaseSinkWord>),
    Rule(RawBaseSinkRule),
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawBaseSinkRule {
    pub nearest: Option<i64>,
    pub radius: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawBase {
    pub id: String,
    pub name: Option<String>,
    pub pos: Option<Vec<f64>>,
    pub geo: Option<Vec<f64>>,
    pub capacity: Option<i64>,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawSink {
    pub id: String,
    pub name: Option<String>,
    pub pos: Option<Vec<f64>>,
    pub geo: Option<Vec<f64>>,
    pub revisit: Option<f64>,
    pub energy: Option<f64>,
    pub service: Option<f64>,
    pub max_wait: Option<f64>,
    pub max_late: Option<f64>,
    pub bytes: Option<u64>,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawUav {
    pub id: String,
    pub base: String,
    pub speed: f64,
    pub energy_per_m: Option<f64>,
    pub battery: Option<f64>,
    pub memory: Option<u64>,
}

#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawGenerate {
    pub seed: u64,
    pub sinks: i64,
    pub bases: i64,
    pub area: Vec<f64>,
    pub energy: Option<Vec<f64>>,
    pub revisit: Option<Vec<f64>>,
}
