//! Solvers behind one small trait. Each file is one algorithm; all of them
//! build routes and leave the figures to [`crate::plan::RoundPlan::evaluate`].

mod cooperative;
mod delivery;
mod exact;
mod local;
mod pool;
mod search;

use std::str::FromStr;

use thiserror::Error;

use crate::model::Problem;
use crate::plan::RoundPlan;
use crate::state::PlanState;

pub use cooperative::Cooperative;
pub use exact::{Exact, EXACT_MAX_SINKS, EXACT_MAX_UAVS};
pub use local::Local;
pub use search::{Search, SearchCache, Session};

/// A round planner.
pub trait Solver {
    /// The name used on the command line and in the plan JSON.
    fn name(&self) -> &'static str;
    /// Plan one round from `state`.
    fn solve(&self, problem: &Problem, state: &PlanState) -> Result<RoundPlan, SolveError>;
}

/// Why a solver could not produce a plan.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SolveError {
    #[error("the exact solver handles at most {max_sinks} open sinks and {max_uavs} UAVs; this state has {sinks} sinks and {uavs} UAVs (use the cooperative solver)")]
    TooLarge { sinks: usize, uavs: usize, max_sinks: usize, max_uavs: usize },
    #[error("the state has {got} UAVs and {got_sinks} sinks but the problem has {want} UAVs and {want_sinks} sinks")]
    StateMismatch { got: usize, want: usize, got_sinks: usize, want_sinks: usize },
}

/// The solvers the CLI offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolverKind {
    Cooperative,
    Exact,
    Local,
    Search,
}

impl SolverKind {
    /// The solver itself.
    pub fn solver(self) -> Box<dyn Solver + Send + Sync> {
        match self {
            SolverKind::Cooperative => Box::new(Cooperative),
            SolverKind::Exact => Box::new(Exact),
            SolverKind::Local => Box::new(Local::default()),
            SolverKind::Search => Box::new(Search::default()),
        }
    }
}

impl FromStr for SolverKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "cooperative" => Ok(SolverKind::Cooperative),
            "exact" => Ok(SolverKind::Exact),
            "local" => Ok(SolverKind::Local),
            "search" => Ok(SolverKind::Search),
            other => Err(format!("unknown solver `{other}` (expected cooperative, local, search or exact)")),
        }
    }
}

/// The plan of given collection orders, one per UAV, delivered as the
/// cooperative solver delivers (MODEL.md §6 step 4: cheapest first, within
/// capacities, no shared intermediates) and evaluated by the cost model:
/// for plans made elsewhere. A sink after which its UAV can reach no base
/// is given up (`undeliverable`).
pub fn plan_of(problem: &Problem, state: &PlanState, mut collect: Vec<Vec<usize>>) -> Result<RoundPlan, SolveError> {
    check_state(problem, state)?;
    collect.resize(problem.uavs.len(), Vec::new());
    let (deliveries, given_up) = delivery::deliver(problem, state, &mut collect);
    let mut plan = RoundPlan::evaluate(problem, state, collect.into_iter().zip(deliveries).collect());
    plan.undeliverable = given_up;
    Ok(plan)
}

pub(crate) fn check_state(problem: &Problem, state: &PlanState) -> Result<(), SolveError> {
    if state.uavs.len() != problem.uavs.len() || state.sinks.len() != problem.sinks.len() {
        return Err(SolveError::StateMismatch {
            got: state.uavs.len(),
            want: problem.uavs.len(),
            got_sinks: state.sinks.len(),
            want_sinks: problem.sinks.len(),
        });
    }
    Ok(())
}
