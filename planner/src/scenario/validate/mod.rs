//! From a [`RawScenario`] to a [`Problem`], or every rule it breaks.
//!
//! Validation collects all issues rather than stopping at the first, so a
//! user fixes a file in one pass; each issue carries the path of the field
//! (for the locator to turn into a line and column) and the rule in words.
//! [`build`] goes in this order: weights and bounds, the nodes
//! ([`nodes`]), unique ids, the UAVs, the links of P ([`links`]), then,
//! once all of those hold, base capacities and reachability over P.

use std::collections::HashMap;
use std::fmt;

mod links;
mod nodes;

use super::geo::GeoFrame;
use super::raw::RawScenario;
use super::Export;
use crate::graph::Metric;
use crate::model::{Base, Node, Pos, Problem, Sink, Uav, Weights};

/// One step of a field path: a table key or an array index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Seg {
    Key(String),
    Index(usize),
}

/// Where in the file a problem is, as a path of keys and indices.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct FieldPath(pub Vec<Seg>);

impl FieldPath {
    fn key(k: &str) -> Self {
        FieldPath(vec![Seg::Key(k.to_owned())])
    }

    fn item(kind: &str, i: usize) -> Self {
        FieldPath(vec![Seg::Key(kind.to_owned()), Seg::Index(i)])
    }

    fn field(&self, k: &str) -> Self {
        let mut p = self.clone();
        p.0.push(Seg::Key(k.to_owned()));
        p
    }

    fn index(&self, i: usize) -> Self {
        let mut p = self.clone();
        p.0.push(Seg::Index(i));
        p
    }
}

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, seg) in self.0.iter().enumerate() {
            match seg {
                Seg::Key(k) if i == 0 => write!(f, "{k}")?,
                Seg::Key(k) => write!(f, ".{k}")?,
                Seg::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

/// A broken rule, before it is located in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct Issue {
    pub path: FieldPath,
    pub rule: String,
}

#[derive(Debug, Default)]
struct Checker {
    issues: Vec<Issue>,
}

impl Checker {
    fn fail(&mut self, path: FieldPath, rule: impl Into<String>) {
        self.issues.push(Issue { path, rule: rule.into() });
    }

    /// A finite number, at least `min` (strictly above it when `strict`).
    fn number(&mut self, path: FieldPath, what: &str, v: f64, min: f64, strict: bool) -> bool {
        if !v.is_finite() {
            self.fail(path, format!("{what} must be a finite number, got {v}"));
            return false;
        }
        if v < min || (strict && v == min) {
            let rel = if strict { "greater than" } else { "at least" };
            self.fail(path, format!("{what} must be {rel} {min}, got {v}"));
            return false;
        }
        true
    }

    fn opt(&mut self, path: FieldPath, what: &str, v: Option<f64>, min: f64) -> Option<f64> {
        let v = v?;
        self.number(path, what, v, min, false).then_some(v)
    }
}

/// A node before the graph exists: id, position, where it was written.
struct Placed {
    id: String,
    name: Option<String>,
    pos: Pos,
    path: FieldPath,
}

/// What a valid scenario builds: the problem, and what exports need.
#[derive(Debug)]
pub struct Built {
    pub problem: Problem,
    /// The frame of a geographic scenario's positions.
    pub geo: Option<GeoFrame>,
    pub export: Export,
}

/// Validate and build. On failure, every issue found.
pub fn build(raw: &RawScenario) -> Result<Built, Vec<Issue>> {
    let mut c = Checker::default();
    let name = raw.name.clone().unwrap_or_else(|| "unnamed".to_owned());
    let weights = weights(&mut c, raw);
    let bounds = raw.bounds.clone().unwrap_or_default();
    let bp = FieldPath::key("bounds");
    let max_wait = c.opt(bp.field("max_wait"), "max_wait", bounds.max_wait, 0.0);
    let max_late = c.opt(bp.field("max_late"), "max_late", bounds.max_late, 0.0);
    let export = export(&mut c, raw);
    let Some(nodes::Nodes { bases, sinks, capacities, geo }) = nodes::place(&mut c, raw, max_wait, max_late) else {
        return Err(c.issues);
    };
    unique_ids(&mut c, raw, &bases, &sinks);
    let ids = Ids::new(&bases, &sinks);
    let uavs = uavs(&mut c, raw, &ids);
    let base_pos: Vec<Pos> = bases.iter().map(|b| b.pos).collect();
    let sink_pos: Vec<Pos> = sinks.iter().map(|(s, _)| s.pos).collect();
    let (complete, links) = links::links(&mut c, raw, &base_pos, &sink_pos, &ids);
    if !c.issues.is_empty() {
        return Err(c.issues);
    }
    let metric = Metric::build(&base_pos, &sink_pos, complete, &links);
    let bases = with_capacities(&mut c, bases, &capacities, &metric, &uavs);
    reachable(&mut c, &metric, &uavs, &sinks, bases.len());
    if !c.issues.is_empty() {
        return Err(c.issues);
    }
    let sinks: Vec<Sink> = sinks.into_iter().map(|(s, _)| s).collect();
    Ok(Built { problem: Problem::assemble(name, weights, bases, sinks, uavs, metric), geo, export })
}

/// The `[export]` table, defaults filled in.
fn export(c: &mut Checker, raw: &RawScenario) -> Export {
    let mut out = Export::default();
    if let Some(a) = raw.export.as_ref().and_then(|e| e.altitude_m) {
        if c.number(FieldPath::key("export").field("altitude_m"), "altitude_m", a, 0.0, true) {
            out.altitude_m = a;
        }
    }
    out
}

/// The Eq. 1 weights, with their defaults.
fn weights(c: &mut Checker, raw: &RawScenario) -> Weights {
    let cost = raw.cost.clone().unwrap_or_default();
    let cp = FieldPath::key("cost");
    Weights {
        alpha: c.opt(cp.field("alpha"), "alpha", cost.alpha, 0.0).unwrap_or(0.5),
        beta: c.opt(cp.field("beta"), "beta", cost.beta, 0.0).unwrap_or(0.5),
        gamma: c.opt(cp.field("gamma"), "gamma", cost.gamma, 0.0).unwrap_or(1.0),
    }
}

/// Ids are unique across bases, sinks and UAVs, and not empty.
fn unique_ids(c: &mut Checker, raw: &RawScenario, bases: &[Placed], sinks: &[(Sink, FieldPath)]) {
    let mut seen: HashMap<String, (&'static str, FieldPath)> = HashMap::new();
    let mut check_id = |c: &mut Checker, id: &str, kind: &'static str, path: &FieldPath| {
        if id.is_empty() {
            c.fail(path.field("id"), format!("{kind} id must not be empty"));
            return;
        }
        match seen.get(id) {
            Some((k, first)) if *k == kind => {
                c.fail(path.field("id"), format!("duplicate {kind} id \"{id}\" (first at {first})"))
            }
            Some((k, first)) => c.fail(
                path.field("id"),
                format!("id \"{id}\" is used by a {k} ({first}) and a {kind}: ids must be unique across bases, sinks and UAVs"),
            ),
            None => {
                seen.insert(id.to_owned(), (kind, path.clone()));
            }
        }
    };
    for b in bases {
        check_id(c, &b.id, "base", &b.path);
    }
    for (s, path) in sinks {
        check_id(c, &s.id, "sink", path);
    }
    for (i, u) in raw.uav.iter().enumerate() {
        check_id(c, &u.id, "UAV", &FieldPath::item("uav", i));
    }
}

/// Base and sink ids to their indices.
struct Ids<'a> {
    base: HashMap<&'a str, usize>,
    sink: HashMap<&'a str, usize>,
}

impl<'a> Ids<'a> {
    fn new(bases: &'a [Placed], sinks: &'a [(Sink, FieldPath)]) -> Self {
        Ids {
            base: bases.iter().enumerate().map(|(i, b)| (b.id.as_str(), i)).collect(),
            sink: sinks.iter().enumerate().map(|(i, (s, _))| (s.id.as_str(), i)).collect(),
        }
    }

    /// The node an id names.
    fn node(&self, id: &str) -> Option<Node> {
        self.base.get(id).map(|&b| Node::Base(b)).or_else(|| self.sink.get(id).map(|&s| Node::Sink(s)))
    }
}

/// The UAVs, each at a known base with a positive speed.
fn uavs(c: &mut Checker, raw: &RawScenario, ids: &Ids<'_>) -> Vec<Uav> {
    if raw.uav.is_empty() {
        c.fail(FieldPath::key("uav"), "the scenario has no UAVs: add at least one [[uav]]");
    }
    let mut uavs = Vec::new();
    for (i, u) in raw.uav.iter().enumerate() {
        let p = FieldPath::item("uav", i);
        let base = match ids.base.get(u.base.as_str()) {
            Some(&b) => b,
            None => {
                let what = if ids.sink.contains_key(u.base.as_str()) {
                    "is a sink, not a base"
                } else {
                    "is not a known base id"
                };
                c.fail(p.field("base"), format!("UAV \"{}\": base \"{}\" {what}", u.id, u.base));
                0
            }
        };
        let speed_ok = c.number(p.field("speed"), &format!("UAV \"{}\": speed", u.id), u.speed, 0.0, true);
        let k = c.opt(p.field("energy_per_m"), &format!("UAV \"{}\": energy_per_m", u.id), u.energy_per_m, 0.0);
        let battery = c.opt(p.field("battery"), &format!("UAV \"{}\": battery", u.id), u.battery, 0.0);
        uavs.push(Uav {
            id: u.id.clone(),
            base,
            speed: if speed_ok { u.speed } else { 1.0 },
            energy_per_m: k.unwrap_or(1.0),
            battery,
            memory: u.memory,
        });
    }
    uavs
}

/// The bases with their capacities (as written, or their degree in P),
/// each at least the number of UAVs that start there.
fn with_capacities(
    c: &mut Checker,
    placed: Vec<Placed>,
    capacities: &[Option<i64>],
    metric: &Metric,
    uavs: &[Uav],
) -> Vec<Base> {
    let mut bases: Vec<Base> = Vec::new();
    for (b, placed) in placed.into_iter().enumerate() {
        let capacity = match capacities[b] {
            Some(cap) if cap < 0 => {
                c.fail(
                    placed.path.field("capacity"),
                    format!("base \"{}\": capacity must be at least 0, got {cap}", placed.id),
                );
                0
            }
            Some(cap) => cap as usize,
            None => metric.degree(Node::Base(b)),
        };
        bases.push(Base { id: placed.id, name: placed.name, pos: placed.pos, capacity });
    }
    let mut starts = vec![0usize; bases.len()];
    for u in uavs {
        starts[u.base] += 1;
    }
    for (b, base) in bases.iter().enumerate() {
        if starts[b] > base.capacity {
            let origin = capacities[b].map_or(" (its degree in P; set `capacity` to change it)", |_| "");
            c.fail(
                FieldPath::item("base", b).field("capacity"),
                format!(
                    "base \"{}\" is the start of {} UAVs but its capacity is {}{origin}",
                    base.id, starts[b], base.capacity
                ),
            );
        }
    }
    bases
}

/// Every sink can be reached over P from some UAV's base.
fn reachable(c: &mut Checker, metric: &Metric, uavs: &[Uav], sinks: &[(Sink, FieldPath)], nb: usize) {
    let comp = metric.components();
    for (s, (sink, path)) in sinks.iter().enumerate() {
        let reachable = uavs.iter().any(|u| comp[u.base] == comp[nb + s]);
        if !reachable {
            c.fail(
                path.clone(),
                format!("sink \"{}\" cannot be reached over P from any UAV's base (check [links])", sink.id),
            );
        }
    }
}
