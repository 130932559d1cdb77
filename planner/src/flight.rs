//! From a planned route to what a UAV flies: the node path over P (the
//! collections, every node flown over between them and on the delivery
//! path, the landing), each node with its planned arrival, computed by the
//! cost model's own rules so the times are the plan's. The live allocator
//! sends it to the UAVs; the exports (QGroundControl missions, GeoJSON)
//! draw it.

use crate::model::{Node, Problem};
use crate::plan::Route;
use crate::state::{Location, PlanState};

/// What a UAV does at a node of its path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Fly over (an intermediate node of a leg over P).
    Pass,
    /// Wait for the data to mature, collect, and spend the transfer time.
    Collect,
    /// Land and deliver: the end of the route.
    Land,
}

/// One node of a flown path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    pub node: Node,
    pub action: Action,
    /// Length of the hop that ends here, metres.
    pub leg_m: f64,
    /// Planned arrival, minutes (the state's clock).
    pub arrive: f64,
}

/// The path of `route` from `state` (empty for a UAV that stays). None if
/// P does not connect two consecutive nodes (a plan never asks that).
pub fn flown_path(p: &Problem, state: &PlanState, route: &Route) -> Option<Vec<Waypoint>> {
    let u = route.uav;
    let uav = &p.uavs[u];
    let origin = state.origin(p, u);
    let mut out = Vec::new();
    let mut t = state.now + origin.delay;
    let mut from = origin.node;
    let pass = |node: Node, leg_m: f64, arrive: f64| Waypoint { node, action: Action::Pass, leg_m, arrive };
    // In flight: the rest of the leg is the first hop. A UAV flying to a
    // base lands there (and delivers what it carries) even if it has
    // nothing more to do.
    if let Location::Flying { to, remaining_m, .. } = state.uavs[u].at {
        let first_collects_it = route.collect.first().is_some_and(|&s| Node::Sink(s) == to);
        let goes_on = !route.collect.is_empty() || route.delivery.is_some();
        if goes_on && !first_collects_it {
            out.push(pass(to, remaining_m, t));
        } else if !goes_on && matches!(to, Node::Base(_)) {
            out.push(Waypoint { action: Action::Land, ..pass(to, remaining_m, t) });
        }
    }
    // Pass over `via` from `from`, at the UAV's speed; the length of the
    // last hop, from the last node passed to `to`.
    let hops = |out: &mut Vec<Waypoint>, from: Node, via: &[Node], to: Node, t: &mut f64| -> f64 {
        let mut prev = from;
        for &n in via {
            let d = (p.pos(n) - p.pos(prev)).norm();
            *t += d / uav.speed;
            out.push(pass(n, d, *t));
            prev = n;
        }
        (p.pos(to) - p.pos(prev)).norm()
    };
    for (k, &s) in route.collect.iter().enumerate() {
        let mut leg_m = 0.0;
        if !(k == 0 && from == Node::Sink(s)) {
            let via = p.metric.path(from, Node::Sink(s))?;
            leg_m = hops(&mut out, from, &via, Node::Sink(s), &mut t);
            t += leg_m / uav.speed;
        } else if let Location::Flying { remaining_m, .. } = state.uavs[u].at {
            leg_m = remaining_m;
        }
        // The plan's own arrival (the same sum, in the cost model's order).
        let arrive = route.eval.arrivals.get(k).copied().unwrap_or(t);
        out.push(Waypoint { node: Node::Sink(s), action: Action::Collect, leg_m, arrive });
        t = arrive.max(state.sinks[s].ready_at) + p.sinks[s].service;
        from = Node::Sink(s);
    }
    if let Some(d) = &route.delivery {
        let via: Vec<Node> = d.via.iter().map(|&v| Node::Sink(v)).collect();
        let base = Node::Base(d.base);
        let m = hops(&mut out, from, &via, base, &mut t);
        t += m / uav.speed;
        out.push(Waypoint { action: Action::Land, ..pass(base, m, t) });
    }
    Some(out)
}
