//! Local search from the cooperative plan: a better solver than the paper's
//! greedy on the same objective (docs/model.md §8).
//!
//! Moves, tried in a fixed order and taken at the first improvement:
//! - relocate one sink to any position of any route (an idle UAV's too);
//! - reverse a segment of a route (2-opt);
//! - insert an unvisited sink anywhere (fewer unvisited comes first).
//!
//! Every candidate is delivered by the same step as the cooperative solver
//! ([`super::delivery`]) and scored by the one cost model; a candidate is
//! kept only when it is feasible and better by (unvisited, Z). The search
//! stops at a local optimum or after `max_evaluations` plans, so its time
//! is bounded; it is deterministic.

use super::delivery::deliver;
use super::{check_state, Cooperative, SolveError, Solver};
use crate::cost::EPS;
use crate::model::Problem;
use crate::plan::RoundPlan;
use crate::state::PlanState;

/// Cooperative plan, then first-improvement local search.
#[derive(Debug, Clone, Copy)]
pub struct Local {
    /// Upper bound on plans evaluated (each a delivery and a scoring).
    pub max_evaluations: usize,
}

impl Default for Local {
    fn default() -> Self {
        Local { max_evaluations: 200_000 }
    }
}

fn better(a: (usize, f64), b: (usize, f64)) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1 - 1e-6 * (1.0 + b.1.abs()) - EPS)
}

impl Local {
    fn score(problem: &Problem, state: &PlanState, routes: &[Vec<usize>]) -> Option<RoundPlan> {
        let mut r = routes.to_vec();
        let (deliveries, given_up) = deliver(problem, state, &mut r);
        if !given_up.is_empty() {
            return None;
        }
        let plan = RoundPlan::evaluate(problem, state, r.into_iter().zip(deliveries).collect());
        plan.is_feasible().then_some(plan)
    }
}

impl Solver for Local {
    fn name(&self) -> &'static str {
        "local"
    }

    fn solve(&self, problem: &Problem, state: &PlanState) -> Result<RoundPlan, SolveError> {
        check_state(problem, state)?;
        let start = Cooperative.solve(problem, state)?;
        let mut best = start.clone();
        let mut routes: Vec<Vec<usize>> = best.routes.iter().map(|r| r.collect.clone()).collect();
        if Self::score(problem, state, &routes).is_none() {
            return Ok(start);
        }
        let mut evaluations = 0usize;
        let mut improved = true;
        while improved && evaluations < self.max_evaluations {
            improved = false;
            let n = routes.len();
            // Insert unvisited sinks.
            'insert: for &s in &best.unvisited.clone() {
                for u in 0..n {
                    for pos in 0..=routes[u].len() {
                        let mut cand = routes.clone();
                        cand[u].insert(pos, s);
                        evaluations += 1;
                        if let Some(p) = Self::score(problem, state, &cand) {
                            if better(p.key(), best.key()) {
                                (routes, best, improved) = (cand, p, true);
                                break 'insert;
                            }
                        }
                    }
                }
            }
            if improved {
                continue;
            }
            // Relocate one sink.
            'relocate: for from in 0..n {
                for i in 0..routes[from].len() {
                    for to in 0..n {
                        let len = routes[to].len() - usize::from(from == to);
                        for pos in 0..=len {
                            if from == to && pos == i {
                                continue;
                            }
                            let mut cand = routes.clone();
                            let s = cand[from].remove(i);
                            cand[to].insert(pos, s);
                            evaluations += 1;
                            if let Some(p) = Self::score(problem, state, &cand) {
                                if better(p.key(), best.key()) {
                                    (routes, best, improved) = (cand, p, true);
                                    break 'relocate;
                                }
                            }
                            if evaluations >= self.max_evaluations {
                                break 'relocate;
                            }
                        }
                    }
                }
            }
            if improved {
                continue;
            }
            // 2-opt within a route.
            'two_opt: for u in 0..n {
                let len = routes[u].len();
                for i in 0..len {
                    for j in i + 1..len {
                        let mut cand = routes.clone();
                        cand[u][i..=j].reverse();
                        evaluations += 1;
                        if let Some(p) = Self::score(problem, state, &cand) {
                            if better(p.key(), best.key()) {
                                (routes, best, improved) = (cand, p, true);
                                break 'two_opt;
                            }
                        }
                    }
                }
            }
        }
        Ok(best)
    }
}
