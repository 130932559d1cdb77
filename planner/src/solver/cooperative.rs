//! The paper's cooperative heuristic (Algorithm 1 as docs/model.md §6 reads it).
//!
//! Each step, every UAV that has a feasible choice picks its cheapest open
//! sink by Eq. 2; a sink wanted by several goes to the cheapest of them and
//! the others pick again, in the same step, among the sinks not yet taken.
//! That is the greedy matching that repeatedly fixes the globally cheapest
//! (UAV, sink) pair, which is how it is computed: a heap of each UAV's
//! current best, re-queried when its pick is taken. Then all chosen moves
//! happen at once. Ties break by lower sink id, then lower UAV index.
//! Delivery ([`super::delivery`]) repeats the same steps over bases.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::delivery::deliver;
use super::pool::SinkPool;
use super::{check_state, SolveError, Solver};
use crate::cost::{Cursor, Visit};
use crate::graph::OrdF64;
use crate::model::Problem;
use crate::plan::RoundPlan;
use crate::state::PlanState;

/// The paper's parallel nearest-neighbour heuristic.
#[derive(Debug, Clone, Copy, Default)]
pub struct Cooperative;

impl Solver for Cooperative {
    fn name(&self) -> &'static str {
        "cooperative"
    }

    fn solve(&self, problem: &Problem, state: &PlanState) -> Result<RoundPlan, SolveError> {
        check_state(problem, state)?;
        let n = problem.uavs.len();
        let mut cursors: Vec<Cursor> = (0..n).map(|u| Cursor::start(problem, state, u)).collect();
        let mut routes: Vec<Vec<usize>> = vec![Vec::new(); n];
        let mut pool = SinkPool::new(problem, state);
        let mut active = vec![true; n];
        let mut pick: Vec<Option<Visit>> = vec![None; n];
        while !pool.is_empty() {
            let mut heap = BinaryHeap::new();
            let offer = |u: usize, pool: &SinkPool, heap: &mut BinaryHeap<_>| -> Option<Visit> {
                let best = pool.best(problem, state, u, &cursors[u]);
                if let Some(v) = &best {
                    heap.push(Reverse((OrdF64(v.step_cost()), problem.sink_rank(v.sink), u)));
                }
                best
            };
            for u in 0..n {
                if !active[u] {
                    continue;
                }
                pick[u] = offer(u, &pool, &mut heap);
                active[u] = pick[u].is_some();
            }
            if heap.is_empty() {
                break;
            }
            let mut moves = Vec::new();
            while let Some(Reverse((_, _, u))) = heap.pop() {
                let v = pick[u].expect("a UAV in the heap has a pick");
                if pool.is_live(v.sink) {
                    pool.take(v.sink);
                    moves.push((u, v));
                } else {
                    // Its pick went to a cheaper UAV: pick again this step.
                    pick[u] = offer(u, &pool, &mut heap);
                    active[u] = pick[u].is_some();
                }
            }
            for (u, v) in moves {
                cursors[u] = v.advance(&cursors[u], state.sinks[v.sink].bytes);
                routes[u].push(v.sink);
            }
        }
        let (deliveries, given_up) = deliver(problem, state, &mut routes);
        let mut plan = RoundPlan::evaluate(problem, state, routes.into_iter().zip(deliveries).collect());
        plan.undeliverable = given_up;
        Ok(plan)
    }
}
