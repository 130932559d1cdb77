//! From a [`RawScenario`] to a [`Problem`], or every rule it breaks.
//!
//! Validation collects all issues rather than stopping at the first, so a
//! user fixes a file in one pass; each issue carries the path of the field
//! (for the locator to turn into a line and column) and the rule in words.

use std::collections::HashMap;
use std::fmt;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::geo;
use super::raw::{RawBaseSink, RawScenario};
use crate::graph::{Metric, MAX_SPARSE_SINKS};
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

/// Validate and build. On failure, every issue found.
pub fn build(raw: &RawScenario) -> Result<Problem, Vec<Issue>> {
    let mut c = Checker { issues: Vec::new() };
    let name = raw.name.clone().unwrap_or_else(|| "unnamed".to_owned());
    let cost = raw.cost.clone().unwrap_or_default();
    let cp = FieldPath::key("cost");
    let weights = Weights {
        alpha: c.opt(cp.field("alpha"), "alpha", cost.alpha, 0.0).unwrap_or(0.5),
        beta: c.opt(cp.field("beta"), "beta", cost.beta, 0.0).unwrap_or(0.5),
        gamma: c.opt(cp.field("gamma"), "gamma", cost.gamma, 0.0).unwrap_or(1.0),
    };
    let bounds = raw.bounds.clone().unwrap_or_default();
    let bp = FieldPath::key("bounds");
    let max_wait = c.opt(bp.field("max_wait"), "max_wait", bounds.max_wait, 0.0);
    let max_late = c.opt(bp.field("max_late"), "max_late", bounds.max_late, 0.0);

    let (bases_placed, mut sinks, capacities) = match &raw.generate {
        Some(_) if !raw.base.is_empty() || !raw.sink.is_empty() => {
            c.fail(
                FieldPath::key("generate"),
                "[generate] cannot be combined with explicit [[base]] or [[sink]] entries",
            );
            return Err(c.issues);
        }
        Some(_) => generate(&mut c, raw, max_wait, max_late),
        None => explicit(&mut c, raw, max_wait, max_late),
    };
    let bases_placed = match bases_placed {
        Some(b) => b,
        None => return Err(c.issues),
    };

    // Ids: unique across bases, sinks and UAVs.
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
    for b in &bases_placed {
        check_id(&mut c, &b.id, "base", &b.path);
    }
    for (s, path) in &sinks {
        check_id(&mut c, &s.id, "sink", path);
    }
    for (i, u) in raw.uav.iter().enumerate() {
        check_id(&mut c, &u.id, "UAV", &FieldPath::item("uav", i));
    }
    let base_of: HashMap<&str, usize> = bases_placed.iter().enumerate().map(|(i, b)| (b.id.as_str(), i)).collect();
    let sink_of: HashMap<&str, usize> = sinks.iter().enumerate().map(|(i, (s, _))| (s.id.as_str(), i)).collect();

    // UAVs.
    if raw.uav.is_empty() {
        c.fail(FieldPath::key("uav"), "the scenario has no UAVs: add at least one [[uav]]");
    }
    let mut uavs = Vec::new();
    for (i, u) in raw.uav.iter().enumerate() {
        let p = FieldPath::item("uav", i);
        let base = match base_of.get(u.base.as_str()) {
            Some(&b) => b,
            None => {
                let what = if sink_of.contains_key(u.base.as_str()) {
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

    // Links.
    let links_raw = raw.links.clone().unwrap_or_default();
    let lp = FieldPath::key("links");
    let complete = match links_raw.sink_sink.as_deref() {
        None | Some("complete") => true,
        Some("none") => false,
        Some(other) => {
            c.fail(lp.field("sink_sink"), format!("sink_sink must be \"complete\" or \"none\", got \"{other}\""));
            true
        }
    };
    if !complete && sinks.len() > MAX_SPARSE_SINKS {
        c.fail(
            lp.field("sink_sink"),
            format!("a sparse sink-sink graph is limited to {MAX_SPARSE_SINKS} sinks (its distance closure is a matrix), got {}", sinks.len()),
        );
    }
    let base_pos: Vec<Pos> = bases_placed.iter().map(|b| b.pos).collect();
    let sink_pos: Vec<Pos> = sinks.iter().map(|(s, _)| s.pos).collect();
    let mut links: Vec<(Node, Node)> = Vec::new();
    let bsp = lp.field("base_sink");
    match &links_raw.base_sink {
        None => links.extend(all_base_links(base_pos.len(), sink_pos.len())),
        Some(RawBaseSink::Word(w)) if w == "complete" => links.extend(all_base_links(base_pos.len(), sink_pos.len())),
        Some(RawBaseSink::Word(w)) if w == "none" => {}
        Some(RawBaseSink::Word(w)) => c.fail(
            bsp,
            format!("base_sink must be \"complete\", \"none\", {{ nearest = k }} or {{ radius = m }}, got \"{w}\""),
        ),
        Some(RawBaseSink::Rule(r)) => match (r.nearest, r.radius) {
            (Some(k), None) if k >= 1 => {
                for (b, bp) in base_pos.iter().enumerate() {
                    let mut order: Vec<usize> = (0..sink_pos.len()).collect();
                    order.sort_by(|&x, &y| {
                        (sink_pos[x] - bp).norm().total_cmp(&(sink_pos[y] - bp).norm()).then(x.cmp(&y))
                    });
                    links.extend(order.into_iter().take(k as usize).map(|s| (Node::Base(b), Node::Sink(s))));
                }
            }
            (Some(k), None) => c.fail(bsp.field("nearest"), format!("nearest must be at least 1, got {k}")),
            (None, Some(m)) => {
                if c.number(bsp.field("radius"), "radius", m, 0.0, true) {
                    for (b, bp) in base_pos.iter().enumerate() {
                        for (s, sp) in sink_pos.iter().enumerate() {
                            if (sp - bp).norm() <= m {
                                links.push((Node::Base(b), Node::Sink(s)));
                            }
                        }
                    }
                }
            }
            _ => c.fail(bsp, "base_sink must give exactly one of `nearest` or `radius`"),
        },
    }
    for (i, pair) in links_raw.extra.iter().enumerate() {
        let p = lp.field("extra").index(i);
        if pair.len() != 2 {
            c.fail(p, format!("a link names exactly two ids, got {}", pair.len()));
            continue;
        }
        let node = |id: &str| -> Option<Node> {
            base_of.get(id).map(|&b| Node::Base(b)).or_else(|| sink_of.get(id).map(|&s| Node::Sink(s)))
        };
        match (node(&pair[0]), node(&pair[1])) {
            (Some(Node::Base(_)), Some(Node::Base(_))) => c.fail(
                p,
                format!(
                    "link [\"{}\", \"{}\"] joins two bases: P links a base to a sink or two sinks",
                    pair[0], pair[1]
                ),
            ),
            (Some(a), Some(b)) if a == b => {
                c.fail(p, format!("link [\"{}\", \"{}\"] joins a node to itself", pair[0], pair[1]))
            }
            (Some(a), Some(b)) => links.push((a, b)),
            (a, _) => {
                let bad = if a.is_none() { &pair[0] } else { &pair[1] };
                let why = if raw.uav.iter().any(|u| &u.id == bad) {
                    "is a UAV, not a base or sink"
                } else {
                    "is not a known base or sink id"
                };
                c.fail(p, format!("link names \"{bad}\", which {why}"));
            }
        }
    }
    if !c.issues.is_empty() {
        return Err(c.issues);
    }

    let metric = Metric::build(&base_pos, &sink_pos, complete, &links);
    let mut bases: Vec<Base> = Vec::new();
    for (b, placed) in bases_placed.into_iter().enumerate() {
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
    for u in &uavs {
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
    let comp = metric.components();
    let nb = bases.len();
    for (s, (sink, path)) in sinks.iter().enumerate() {
        let reachable = uavs.iter().any(|u| comp[u.base] == comp[nb + s]);
        if !reachable {
            c.fail(
                path.clone(),
                format!("sink \"{}\" cannot be reached over P from any UAV's base (check [links])", sink.id),
            );
        }
    }
    if !c.issues.is_empty() {
        return Err(c.issues);
    }
    let sinks: Vec<Sink> = sinks.drain(..).map(|(s, _)| s).collect();
    Ok(Problem::assemble(name, weights, bases, sinks, uavs, metric))
}

fn all_base_links(nb: usize, ns: usize) -> impl Iterator<Item = (Node, Node)> {
    (0..nb).flat_map(move |b| (0..ns).map(move |s| (Node::Base(b), Node::Sink(s))))
}

type Nodes = (Option<Vec<Placed>>, Vec<(Sink, FieldPath)>, Vec<Option<i64>>);

fn explicit(c: &mut Checker, raw: &RawScenario, max_wait: Option<f64>, max_late: Option<f64>) -> Nodes {
    // Positions: all `pos` or all `geo`, never mixed.
    let mut geo_pts: Vec<[f64; 3]> = Vec::new();
    let mut kinds: Vec<(bool, FieldPath)> = Vec::new();
    let mut raw_pos: Vec<Pos> = Vec::new();
    let entries = raw
        .base
        .iter()
        .enumerate()
        .map(|(i, b)| (FieldPath::item("base", i), &b.id, &b.pos, &b.geo))
        .chain(raw.sink.iter().enumerate().map(|(i, s)| (FieldPath::item("sink", i), &s.id, &s.pos, &s.geo)));
    for (path, id, pos, geo) in entries {
        let (is_geo, v) = match (pos, geo) {
            (Some(p), None) => (false, p),
            (None, Some(g)) => (true, g),
            (Some(_), Some(_)) => {
                c.fail(path.clone(), format!("\"{id}\" gives both `pos` and `geo`: give one"));
                (false, pos.as_ref().unwrap())
            }
            (None, None) => {
                c.fail(
                    path.clone(),
                    format!("\"{id}\" has no position: give `pos = [x, y, z]` (metres) or `geo = [lat, lon, alt]`"),
                );
                kinds.push((false, path));
                raw_pos.push(Pos::origin());
                geo_pts.push([0.0; 3]);
                continue;
            }
        };
        let field = path.field(if is_geo { "geo" } else { "pos" });
        let mut xyz = [0.0; 3];
        if v.len() < 2 || v.len() > 3 {
            c.fail(field.clone(), format!("\"{id}\": a position has 2 or 3 numbers, got {}", v.len()));
        } else {
            for (k, &x) in v.iter().enumerate() {
                if !x.is_finite() {
                    c.fail(field.index(k), format!("\"{id}\": position must be finite numbers, got {x}"));
                }
                xyz[k] = x;
            }
            if is_geo && (!(-90.0..=90.0).contains(&xyz[0]) || !(-180.0..=180.0).contains(&xyz[1])) {
                c.fail(
                    field.clone(),
                    format!(
                        "\"{id}\": geo is [lat, lon, alt] with lat in [-90, 90] and lon in [-180, 180], got [{}, {}]",
                        xyz[0], xyz[1]
                    ),
                );
            }
        }
        if let Some((first_geo, first)) = kinds.first() {
            if *first_geo != is_geo {
                c.fail(
                    field.clone(),
                    format!(
                        "\"{id}\" uses `{}` but {first} uses `{}`: one scenario uses one kind of position",
                        if is_geo { "geo" } else { "pos" },
                        if *first_geo { "geo" } else { "pos" }
                    ),
                );
            }
        }
        kinds.push((is_geo, path));
        raw_pos.push(Pos::new(xyz[0], xyz[1], xyz[2]));
        geo_pts.push(xyz);
    }
    let all_geo = kinds.first().is_some_and(|k| k.0) && c.issues.is_empty();
    let positions = if all_geo { geo::project(&geo_pts) } else { raw_pos };

    let nb = raw.base.len();
    let bases = raw
        .base
        .iter()
        .enumerate()
        .map(|(i, b)| Placed {
            id: b.id.clone(),
            name: b.name.clone(),
            pos: positions[i],
            path: FieldPath::item("base", i),
        })
        .collect();
    let capacities = raw.base.iter().map(|b| b.capacity).collect();
    let sinks = raw
        .sink
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let p = FieldPath::item("sink", i);
            let what = |f: &str| format!("sink \"{}\": {f}", s.id);
            let sink = Sink {
                id: s.id.clone(),
                name: s.name.clone(),
                pos: positions[nb + i],
                revisit: c.opt(p.field("revisit"), &what("revisit"), s.revisit, 0.0).unwrap_or(0.0),
                energy: c.opt(p.field("energy"), &what("energy"), s.energy, 0.0).unwrap_or(0.0),
                service: c.opt(p.field("service"), &what("service"), s.service, 0.0).unwrap_or(0.0),
                max_wait: c.opt(p.field("max_wait"), &what("max_wait"), s.max_wait, 0.0).or(max_wait),
                max_late: c.opt(p.field("max_late"), &what("max_late"), s.max_late, 0.0).or(max_late),
                bytes: s.bytes.unwrap_or(0),
            };
            (sink, p)
        })
        .collect();
    (Some(bases), sinks, capacities)
}

fn generate(c: &mut Checker, raw: &RawScenario, max_wait: Option<f64>, max_late: Option<f64>) -> Nodes {
    let g = raw.generate.as_ref().expect("caller checked");
    let gp = FieldPath::key("generate");
    let before = c.issues.len();
    if g.sinks < 1 {
        c.fail(gp.field("sinks"), format!("sinks must be at least 1, got {}", g.sinks));
    }
    if g.bases < 1 {
        c.fail(gp.field("bases"), format!("bases must be at least 1, got {}", g.bases));
    }
    let range = |c: &mut Checker, key: &str, v: &Option<Vec<f64>>, default: [f64; 2]| -> [f64; 2] {
        let Some(v) = v else { return default };
        if v.len() != 2 {
            c.fail(gp.field(key), format!("{key} is a range [low, high], got {} numbers", v.len()));
            return default;
        }
        for (k, &x) in v.iter().enumerate() {
            c.number(gp.field(key).index(k), key, x, 0.0, false);
        }
        if v[0] > v[1] {
            c.fail(gp.field(key), format!("{key} range must have low <= high, got [{}, {}]", v[0], v[1]));
        }
        [v[0], v[1]]
    };
    let energy = range(c, "energy", &g.energy, [1.0, 20.0]);
    let revisit = range(c, "revisit", &g.revisit, [0.0, 5.0]);
    if g.area.len() != 2 {
        c.fail(gp.field("area"), format!("area is [width, height] in metres, got {} numbers", g.area.len()));
    } else {
        for (k, &x) in g.area.iter().enumerate() {
            c.number(gp.field("area").index(k), "area", x, 0.0, true);
        }
    }
    if c.issues.len() > before {
        return (None, Vec::new(), Vec::new());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(g.seed);
    let (w, h) = (g.area[0], g.area[1]);
    let place = |rng: &mut ChaCha8Rng| Pos::new(rng.random_range(0.0..=w), rng.random_range(0.0..=h), 0.0);
    let bases: Vec<Placed> = (1..=g.bases)
        .map(|i| Placed { id: format!("B{i}"), name: None, pos: place(&mut rng), path: gp.clone() })
        .collect();
    let sinks = (1..=g.sinks)
        .map(|i| {
            let pos = place(&mut rng);
            let e = rng.random_range(energy[0]..=energy[1]);
            let r = rng.random_range(revisit[0]..=revisit[1]);
            let sink = Sink {
                id: i.to_string(),
                name: None,
                pos,
                revisit: r,
                energy: e,
                service: 0.0,
                max_wait,
                max_late,
                bytes: 0,
            };
            (sink, gp.clone())
        })
        .collect();
    let capacities = vec![None; bases.len()];
    (Some(bases), sinks, capacities)
}
