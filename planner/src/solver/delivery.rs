//! Delivery, step 4 of docs/model.md §6: the same cheapest-first steps over
//! base stations. Each UAV that collected something (or stands away from a
//! base) picks the base of least E(p) that still has capacity, along the
//! shortest path over P whose intermediate sinks are not intermediates of
//! another UAV's delivery path (docs/model.md §4 rule 2; a UAV may start its
//! delivery at a sink another flies over); conflicts go to the cheapest.
//!
//! Two choices here are the product's, not the paper's, and both exist so
//! that a plan is always complete and feasible:
//! - A UAV that has not delivered yet keeps a place at the base it stands on,
//!   so it can always fly home: no one is left with every base full.
//! - A UAV that can reach no base (battery, capacity or blocked paths) gives
//!   up its last collected sink, which becomes unvisited, and tries again
//!   from the sink before.

use std::collections::HashSet;

use crate::cost::{Cursor, EPS};
use crate::graph::DeliveryPath;
use crate::model::{Node, Problem};
use crate::state::PlanState;

/// Choose every UAV's delivery. `routes` may be shortened (see above);
/// the sinks given up that way are returned with the deliveries.
pub(crate) fn deliver(
    problem: &Problem,
    state: &PlanState,
    routes: &mut [Vec<usize>],
) -> (Vec<Option<DeliveryPath>>, Vec<usize>) {
    let n = routes.len();
    let origins: Vec<Node> = (0..n).map(|u| state.origin(problem, u).node).collect();
    let mut free: Vec<isize> = problem.bases.iter().map(|b| b.capacity as isize).collect();
    let mut reserved = vec![0isize; problem.bases.len()];
    let mut pending: Vec<usize> = Vec::new();
    for u in 0..n {
        match origins[u] {
            Node::Base(b) if routes[u].is_empty() => free[b] -= 1,
            Node::Base(b) => {
                reserved[b] += 1;
                pending.push(u);
            }
            Node::Sink(_) => pending.push(u),
        }
    }
    let mut out: Vec<Option<DeliveryPath>> = vec![None; n];
    let mut blocked = vec![false; problem.sinks.len()];
    // Per UAV: its delivery paths from its last node and the energy left
    // for them; recomputed only when blocking or a dropped sink changes them.
    let mut cache: Vec<Option<(Vec<Option<DeliveryPath>>, f64)>> = vec![None; n];
    let mut given_up = Vec::new();
    while !pending.is_empty() {
        let mut best: Option<(f64, usize, usize, DeliveryPath)> = None;
        let mut stuck = None;
        for &u in &pending {
            let last = routes[u].last().map_or(origins[u], |&s| Node::Sink(s));
            let (paths, budget) = cache[u].get_or_insert_with(|| {
                (problem.metric.delivery_paths(last, &blocked), battery_budget(problem, state, u, &routes[u]))
            });
            let budget = *budget;
            let k = problem.uavs[u].energy_per_m;
            let mut any = false;
            for p in paths.iter().flatten() {
                let own = usize::from(origins[u] == Node::Base(p.base)) as isize;
                if free[p.base] - reserved[p.base] + own <= 0 || k * p.length > budget + EPS {
                    continue;
                }
                any = true;
                let c = k * p.length;
                let better = best.as_ref().is_none_or(|(bc, bu, bb, _)| {
                    c < *bc || (c == *bc && (problem.base_rank(p.base), u) < (problem.base_rank(*bb), *bu))
                });
                if better {
                    best = Some((c, u, p.base, p.clone()));
                }
            }
            if !any && stuck.is_none() {
                stuck = Some(u);
            }
        }
        if let Some(u) = stuck {
            cache[u] = None;
            let dropped = routes[u].pop();
            given_up.extend(dropped);
            if dropped.is_none() {
                // Nowhere to go even from where it stands: only possible
                // from a sink in a live state. End at the nearest base.
                out[u] = nearest_any(problem, origins[u]);
                pending.retain(|&x| x != u);
            } else if routes[u].is_empty() {
                if let Node::Base(b) = origins[u] {
                    reserved[b] -= 1;
                    free[b] -= 1;
                    pending.retain(|&x| x != u);
                }
            }
            continue;
        }
        let Some((_, u, b, path)) = best else { break };
        free[b] -= 1;
        if let Node::Base(home) = origins[u] {
            reserved[home] -= 1;
        }
        let newly: HashSet<usize> = path.via.iter().copied().collect();
        for &s in &newly {
            blocked[s] = true;
        }
        // Paths that touch a newly blocked sink are no longer valid.
        for c in cache.iter_mut() {
            let stale =
                c.as_ref().is_some_and(|(ps, _)| ps.iter().flatten().any(|p| p.via.iter().any(|s| newly.contains(s))));
            if stale {
                *c = None;
            }
        }
        out[u] = Some(path);
        pending.retain(|&x| x != u);
    }
    given_up.sort_unstable();
    (out, given_up)
}

/// Energy left for the delivery flight after collecting `route`.
fn battery_budget(problem: &Problem, state: &PlanState, u: usize, route: &[usize]) -> f64 {
    let Some(left) = state.uavs[u].battery_left else {
        return f64::INFINITY;
    };
    let mut cur = Cursor::start(problem, state, u);
    for &s in route {
        let v = crate::cost::evaluate_visit(problem, state, u, &cur, s);
        cur = v.advance(&cur, state.sinks[s].bytes);
    }
    left - cur.energy
}

fn nearest_any(problem: &Problem, from: Node) -> Option<DeliveryPath> {
    let none = vec![false; problem.sinks.len()];
    problem.metric.delivery_paths(from, &none).into_iter().flatten().min_by(|a, b| a.length.total_cmp(&b.length))
}
