//! Where the bases and sinks are, and their numbers: explicit lists (all
//! `pos` or all `geo`, never mixed) or a seeded `[generate]` table.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{Checker, FieldPath, Placed};
use crate::model::{Pos, Sink};
use crate::scenario::geo::{self, GeoFrame};
use crate::scenario::raw::RawScenario;

/// The nodes of a scenario before the graph exists.
pub(super) struct Nodes {
    pub bases: Vec<Placed>,
    pub sinks: Vec<(Sink, FieldPath)>,
    /// Each base's `capacity` as written (None: its degree in P).
    pub capacities: Vec<Option<i64>>,
    /// The east-north-up frame geographic positions were projected to.
    pub geo: Option<GeoFrame>,
}

/// Place the scenario's nodes; None when they cannot be placed at all
/// (then the issues say why).
pub(super) fn place(c: &mut Checker, raw: &RawScenario, max_wait: Option<f64>, max_late: Option<f64>) -> Option<Nodes> {
    match &raw.generate {
        Some(_) if !raw.base.is_empty() || !raw.sink.is_empty() => {
            c.fail(
                FieldPath::key("generate"),
                "[generate] cannot be combined with explicit [[base]] or [[sink]] entries",
            );
            None
        }
        Some(_) => generate(c, raw, max_wait, max_late),
        None => Some(explicit(c, raw, max_wait, max_late)),
    }
}

/// Every base's and sink's position (bases first): all `pos` or all
/// `geo`, never mixed; geographic ones projected once all are valid, with
/// the frame they were projected to.
fn positions(c: &mut Checker, raw: &RawScenario) -> (Option<GeoFrame>, Vec<Pos>) {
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
            if is_geo && !geo::on_earth(xyz[0], xyz[1]) {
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
    if all_geo {
        let (frame, pos) = geo::project(&geo_pts);
        (Some(frame), pos)
    } else {
        (None, raw_pos)
    }
}

fn explicit(c: &mut Checker, raw: &RawScenario, max_wait: Option<f64>, max_late: Option<f64>) -> Nodes {
    let (geo, positions) = positions(c, raw);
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
    Nodes { bases, sinks, capacities, geo }
}

fn generate(c: &mut Checker, raw: &RawScenario, max_wait: Option<f64>, max_late: Option<f64>) -> Option<Nodes> {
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
        return None;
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
    Some(Nodes { bases, sinks, capacities, geo: None })
}
