//! From a planned route to what a UAV flies: the node path over P (the
//! collections, every node flown over between them and on the delivery
//! path, the landing), each node with its planned arrival, computed by the
//! cost model's own rules so the times are the plan's.

use datamule_planner::model::{Node, Problem};
use datamule_planner::plan::Route;
use datamule_planner::{Location, PlanState};
use datamule_wire::abi::allocator_to_uav::{Stop, StopAction};
use datamule_wire::nodes::node_to_wire;

/// The path of `route` from `state` (empty for a UAV that stays). None if
/// P does not connect two consecutive nodes (a plan never asks that).
pub fn route_path(p: &Problem, state: &PlanState, route: &Route) -> Option<Vec<Stop>> {
    let u = route.uav;
    let uav = &p.uavs[u];
    let origin = state.origin(p, u);
    let mut out = Vec::new();
    let mut t = state.now + origin.delay;
    let mut from = origin.node;
    // In flight: the rest of the leg is the first hop. A UAV flying to a
    // base lands there (and delivers what it carries) even if it has
    // nothing more to do.
    if let Location::Flying { to, remaining_m, .. } = state.uavs[u].at {
        let first_collects_it = route.collect.first().is_some_and(|&s| Node::Sink(s) == to);
        let goes_on = !route.collect.is_empty() || route.delivery.is_some();
        if goes_on && !first_collects_it {
            out.push(pass(p, to, remaining_m, t));
        } else if !goes_on && matches!(to, Node::Base(_)) {
            out.push(Stop { action: StopAction::Land as u32, ..pass(p, to, remaining_m, t) });
        }
    }
    // Pass over `via` from `from`, at the UAV's speed; the length of the
    // last hop, from the last node passed to `to`.
    let hops = |out: &mut Vec<Stop>, from: Node, via: &[Node], to: Node, t: &mut f64| -> f64 {
        let mut prev = from;
        for &n in via {
            let d = (p.pos(n) - p.pos(prev)).norm();
            *t += d / uav.speed;
            out.push(pass(p, n, d, *t));
            prev = n;
        }
        (p.pos(to) - p.pos(prev)).norm()
    };
    for (k, &s) in route.collect.iter().enumerate() {
        let sink = &p.sinks[s];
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
        let ready_at = state.sinks[s].ready_at;
        out.push(Stop {
            node: node_to_wire(p, Node::Sink(s)),
            action: StopAction::Collect as u32,
            leg_m,
            arrive,
            ready_at,
            service: sink.service,
            max_wait: sink.max_wait.unwrap_or(-1.0),
            latest: sink.max_late.map_or(-1.0, |l| ready_at + l),
        });
        t = arrive.max(ready_at) + sink.service;
        from = Node::Sink(s);
    }
    if let Some(d) = &route.delivery {
        let via: Vec<Node> = d.via.iter().map(|&v| Node::Sink(v)).collect();
        let base = Node::Base(d.base);
        let m = hops(&mut out, from, &via, base, &mut t);
        t += m / uav.speed;
        out.push(Stop { action: StopAction::Land as u32, ..pass(p, base, m, t) });
    }
    Some(out)
}

fn pass(p: &Problem, n: Node, leg_m: f64, arrive: f64) -> Stop {
    Stop { node: node_to_wire(p, n), action: StopAction::Pass as u32, leg_m, arrive, ..Stop::default() }
}
