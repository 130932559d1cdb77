//! A round as GeoJSON (RFC 7946): a FeatureCollection with every base and
//! sink as a Point and each UAV's flight as LineStrings, collection and
//! delivery apart, along the flown path over P (intermediates included).
//! Coordinates are `[longitude, latitude]`; properties carry the model's
//! numbers so a GIS can style and filter them:
//! - base: `kind` "base", `id`, `name`, `capacity`;
//! - sink: `kind` "sink", `id`, `name`, `revisit`, `service`, `max_wait`,
//!   `max_late` (null: unbounded), and with a plan `visited` (a UAV
//!   collects it), `unvisited` (the plan leaves it out: no UAV can reach
//!   it within its bounds) and `uav` (who collects it, or null);
//! - route: `kind` "collection" or "delivery", `uav`, `sinks` (collected,
//!   in order), `energy` (that part's flight energy), `cost` (that part's
//!   share of Z: the collection's C(p) = travel + wait + late + transfer,
//!   the delivery's E(p)), and for the delivery `base` (where it lands).
//!   The `cost` of every route feature sums to the plan's total Z.
//!
//! And simplestyle 1.1.0 (read by geojson.io, GitHub and Mapbox; a QGIS
//! layer takes it as a data-defined colour): a route's `stroke`,
//! `stroke-width`, `stroke-opacity` in its UAV's colour
//! ([`crate::palette`]), a sink's `marker-color` in its collector's
//! colour (grey when nobody collects it), a base's dark grey, and `style`
//! (`color`, `weight`, `opacity`) for viewers that draw GeoJSON with
//! Leaflet's path options.
//!
//! The collection also keeps `unvisited` (ids) at its top level, as
//! before; a GIS shows only feature properties.

use std::collections::{HashMap, HashSet};

use datamule_planner::flight::Action;
use datamule_planner::model::{Node, Problem};
use datamule_planner::scenario::GeoFrame;
use datamule_planner::RoundPlan;
use geojson::{Feature, FeatureCollection, Geometry, JsonObject, Position};
use serde_json::{json, Value};

use super::{geo_of, Flight};
use crate::palette;

fn position(problem: &Problem, frame: &GeoFrame, n: Node) -> Position {
    let g = geo_of(problem, frame, n);
    Position::from([g[1], g[0]])
}

fn feature(geometry: Geometry, properties: Value) -> Feature {
    let Value::Object(properties) = properties else { unreachable!("properties are built as objects") };
    Feature { geometry: Some(geometry), properties: Some(properties), ..Feature::default() }
}

/// The network alone: a Point per base and per sink (`visited` and `uav`
/// left out: no plan).
pub fn network(problem: &Problem, frame: &GeoFrame) -> FeatureCollection {
    with_name(problem, nodes(problem, frame, None))
}

/// The network and `plan`'s flights as a FeatureCollection.
pub fn collection(problem: &Problem, plan: &RoundPlan, flights: &[Flight], frame: &GeoFrame) -> FeatureCollection {
    let visits = Visits {
        collector: plan.routes.iter().flat_map(|r| r.collect.iter().map(move |&s| (s, r.uav))).collect(),
        unvisited: plan.unvisited.iter().copied().collect(),
    };
    let mut features = nodes(problem, frame, Some(&visits));
    for f in flights {
        let route = &plan.routes[f.uav];
        let uav = &problem.uavs[f.uav].id;
        let terms = &route.eval.terms;
        let colour = palette::uav(f.uav).hex();
        // The collection runs from the start to the last collection; the
        // delivery from there (or from the start) to the landing.
        let split = f.path.iter().rposition(|w| w.action == Action::Collect).map_or(0, |k| k + 1);
        let mut line = vec![position(problem, frame, f.start)];
        line.extend(f.path[..split].iter().map(|w| position(problem, frame, w.node)));
        let sinks: Vec<&str> = route.collect.iter().map(|&s| problem.sinks[s].id.as_str()).collect();
        // C(p): everything but the delivery, so the two parts sum to Z.
        let collection_cost = terms.travel + terms.wait + terms.late + terms.transfer;
        let mut delivery = vec![line.last().cloned().expect("the line starts at the start")];
        delivery.extend(f.path[split..].iter().map(|w| position(problem, frame, w.node)));
        let delivers = delivery.len() >= 2 || route.delivery.is_some();
        if line.len() >= 2 || collection_cost != 0.0 {
            features.push(feature(
                line_string(line),
                json!({ "kind": "collection", "uav": uav, "sinks": sinks, "energy": terms.travel,
                        "cost": collection_cost,
                        "stroke": colour, "stroke-width": 3, "stroke-opacity": 1.0,
                        "style": { "color": colour, "weight": 3, "opacity": 1.0 } }),
            ));
        }
        if delivers || terms.delivery != 0.0 {
            features.push(feature(
                line_string(delivery),
                json!({ "kind": "delivery", "uav": uav, "sinks": sinks, "base": route.end_base().map(|b| &problem.bases[b].id),
                        "energy": terms.delivery, "cost": terms.delivery,
                        "stroke": colour, "stroke-width": 2, "stroke-opacity": 0.6,
                        "style": { "color": colour, "weight": 2, "opacity": 0.6 } }),
            ));
        }
    }
    let mut fc = with_name(problem, features);
    if let Some(m) = fc.foreign_members.as_mut() {
        m.insert("unvisited".into(), json!(plan.unvisited.iter().map(|&s| &problem.sinks[s].id).collect::<Vec<_>>()));
    }
    fc
}

/// A LineString of `points`; a single point twice (RFC 7946 wants two
/// positions), so a part with a cost is never left out.
fn line_string(mut points: Vec<Position>) -> Geometry {
    if points.len() == 1 {
        points.push(points[0].clone());
    }
    Geometry::new_line_string(points)
}

/// Bases and sinks as Points; with a plan, who collects each sink.
/// Who collects each sink in a plan, and which sinks it leaves unvisited.
struct Visits {
    collector: HashMap<usize, usize>,
    unvisited: HashSet<usize>,
}

fn nodes(problem: &Problem, frame: &GeoFrame, visits: Option<&Visits>) -> Vec<Feature> {
    let mut features = Vec::new();
    for (b, base) in problem.bases.iter().enumerate() {
        features.push(feature(
            Geometry::new_point(position(problem, frame, Node::Base(b))),
            json!({ "kind": "base", "id": base.id, "name": base.name, "capacity": base.capacity,
                    "marker-color": palette::BASE.hex(), "marker-size": "medium", "marker-symbol": "airfield" }),
        ));
    }
    for (s, sink) in problem.sinks.iter().enumerate() {
        let mut props = json!({
            "kind": "sink", "id": sink.id, "name": sink.name, "revisit": sink.revisit,
            "service": sink.service, "max_wait": sink.max_wait, "max_late": sink.max_late,
            "marker-color": palette::SINK_IDLE.hex(), "marker-size": "small",
        });
        if let Some(v) = visits {
            let by = v.collector.get(&s).copied();
            props["visited"] = json!(by.is_some());
            props["unvisited"] = json!(v.unvisited.contains(&s));
            props["uav"] = json!(by.map(|u| &problem.uavs[u].id));
            if let Some(u) = by {
                props["marker-color"] = json!(palette::uav(u).hex());
            }
        }
        features.push(feature(Geometry::new_point(position(problem, frame, Node::Sink(s))), props));
    }
    features
}

fn with_name(problem: &Problem, features: Vec<Feature>) -> FeatureCollection {
    let mut fc = FeatureCollection::new(features);
    let mut members = JsonObject::new();
    members.insert("name".into(), json!(problem.name));
    fc.foreign_members = Some(members);
    fc
}
