//! Persistent visitation (docs/model.md §7): round n+1 starts with every UAV at
//! the base where it ended round n, revisit times relative to the round
//! start. A round's plan depends only on where the UAVs start (solvers are
//! deterministic), so the paths are periodic from the first start that
//! repeats; the period is reported once a repeated start's routes are
//! confirmed equal to the earlier ones.

use std::collections::HashMap;

use crate::model::Problem;
use crate::plan::RoundPlan;
use crate::solver::{SolveError, Solver};
use crate::state::PlanState;

/// Paths repeat every `length` rounds from round `start` on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Period {
    pub start: usize,
    pub length: usize,
}

/// Consecutive rounds and their period, if one was seen.
#[derive(Debug, Clone)]
pub struct Rounds {
    /// Start base of each UAV for each round.
    pub starts: Vec<Vec<usize>>,
    pub plans: Vec<RoundPlan>,
    pub period: Option<Period>,
}

/// Plan `n` consecutive rounds from the scenario's start bases.
pub fn run_rounds(problem: &Problem, solver: &dyn Solver, n: usize) -> Result<Rounds, SolveError> {
    let mut bases: Vec<usize> = problem.uavs.iter().map(|u| u.base).collect();
    let mut seen: HashMap<Vec<usize>, usize> = HashMap::new();
    let mut out = Rounds { starts: Vec::new(), plans: Vec::new(), period: None };
    for round in 0..n {
        let state = PlanState::round_start_at(problem, &bases);
        let plan = solver.solve(problem, &state)?;
        if out.period.is_none() {
            if let Some(&first) = seen.get(&bases) {
                if same_paths(&out.plans[first], &plan) {
                    out.period = Some(Period { start: first, length: round - first });
                }
            }
            seen.insert(bases.clone(), round);
        }
        let next: Vec<usize> = plan.end_bases().iter().zip(&bases).map(|(end, &start)| end.unwrap_or(start)).collect();
        out.starts.push(std::mem::replace(&mut bases, next));
        out.plans.push(plan);
    }
    Ok(out)
}

/// Same collection and delivery paths for every UAV.
pub fn same_paths(a: &RoundPlan, b: &RoundPlan) -> bool {
    a.routes.len() == b.routes.len()
        && a.routes
            .iter()
            .zip(&b.routes)
            .all(|(x, y)| x.start == y.start && x.collect == y.collect && x.delivery == y.delivery)
}
