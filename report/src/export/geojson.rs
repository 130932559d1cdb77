//! A round as GeoJSON (RFC 7946): a FeatureCollection with every base and
//! sink as a Point and each UAV's flight as LineStrings, collection and
//! delivery apart, along the flown path over P (intermediates included).
//! Coordinates are `[longitude, latitude]`; properties carry the model's
//! numbers so a GIS can style and filter them:
//! - base: `kind` "base", `id`, `name`, `capacity`;
//! - sink: `kind` "sink", `id`, `name`, `revisit`, `service`, `max_wait`,
//!   `max_late` (null: unbounded), `visited`, `uav` (who collects it, or null);
//! - route: `kind` "collection" or "delivery", `uav`, `sinks` (collected,
//!   in order), `base` (delivery only), `energy`, `cost` (the route's Z).

use std::collections::HashMap;

use datamule_planner::flight::Action;
use datamule_planner::model::{Node, Problem};
use datamule_planner::scenario::GeoFrame;
use datamule_planner::RoundPlan;
use geojson::{Feature, FeatureCollection, Geometry, JsonObject, Position};
use serde_json::{json, Value};

use super::{geo_of, Flight};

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
    let collector: HashMap<usize, &str> =
        plan.routes.iter().flat_map(|r| r.collect.iter().map(move |&s| (s, problem.uavs[r.uav].id.as_str()))).collect();
    let mut features = nodes(problem, frame, Some(&collector));
    for f in flights {
        let route = &plan.routes[f.uav];
        let uav = &problem.uavs[f.uav].id;
        // The collection runs from the start to the last collection; the
        // delivery from there (or from the start) to the landing.
        let split = f.path.iter().rposition(|w| w.action == Action::Collect).map_or(0, |k| k + 1);
        let mut line = vec![position(problem, frame, f.start)];
        line.extend(f.path[..split].iter().map(|w| position(problem, frame, w.node)));
        let sinks: Vec<&str> = route.collect.iter().map(|&s| problem.sinks[s].id.as_str()).collect();
        if line.len() >= 2 {
            features.push(feature(
                Geometry::new_line_string(line.clone()),
                json!({ "kind": "collection", "uav": uav, "sinks": sinks, "energy": route.eval.terms.travel,
                        "cost": route.eval.terms.total }),
            ));
        }
        let mut delivery = vec![line.last().cloned().expect("the line starts at the start")];
        delivery.extend(f.path[split..].iter().map(|w| position(problem, frame, w.node)));
        if delivery.len() >= 2 {
            features.push(feature(
                Geometry::new_line_string(delivery),
                json!({ "kind": "delivery", "uav": uav, "sinks": sinks, "base": route.end_base().map(|b| &problem.bases[b].id),
                        "energy": route.eval.terms.delivery, "cost": route.eval.terms.total }),
            ));
        }
    }
    let mut fc = with_name(problem, features);
    if let Some(m) = fc.foreign_members.as_mut() {
        m.insert("unvisited".into(), json!(plan.unvisited.iter().map(|&s| &problem.sinks[s].id).collect::<Vec<_>>()));
    }
    fc
}

/// Bases and sinks as Points; with a plan, who collects each sink.
fn nodes(problem: &Problem, frame: &GeoFrame, collector: Option<&HashMap<usize, &str>>) -> Vec<Feature> {
    let mut features = Vec::new();
    for (b, base) in problem.bases.iter().enumerate() {
        features.push(feature(
            Geometry::new_point(position(problem, frame, Node::Base(b))),
            json!({ "kind": "base", "id": base.id, "name": base.name, "capacity": base.capacity }),
        ));
    }
    for (s, sink) in problem.sinks.iter().enumerate() {
        let mut props = json!({
            "kind": "sink", "id": sink.id, "name": sink.name, "revisit": sink.revisit,
            "service": sink.service, "max_wait": sink.max_wait, "max_late": sink.max_late,
        });
        if let Some(c) = collector {
            props["visited"] = json!(c.contains_key(&s));
            props["uav"] = json!(c.get(&s));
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
