//! Solvers behind one small trait. Each file is one algorithm; all of them
//! build routes and leave the figures to [`crate::plan::RoundPlan::evaluate`].

mod cooperative;
mod delivery;
mod exact;
mod local;
mod pool;
mod replan;
mod search;

use std::str::FromStr;

use thiserror::Error;

use crate::model::Problem;
use crate::plan::RoundPlan;
use crate::state::PlanState;

pub use cooperative::Cooperative;
pub use exact::{Exact, EXACT_MAX_SINKS, EXACT_MAX_UAVS};
pub use local::Local;
pub use replan::{Effort, LiveSearch, Repaired, Replanner};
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

/// Every solver by its one name: on the command line, in `[runtime]
/// solver`, in the plan JSON and the summary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SolverName {
    Cooperative,
    Exact,
    Local,
    Search,
}

impl SolverName {
    pub const ALL: [SolverName; 4] =
        [SolverName::Cooperative, SolverName::Exact, SolverName::Local, SolverName::Search];

    pub fn as_str(self) -> &'static str {
        match self {
            SolverName::Cooperative => "cooperative",
            SolverName::Exact => "exact",
            SolverName::Local => "local",
            SolverName::Search => "search",
        }
    }

    /// The solver itself, with its defaults (`search`: one second).
    pub fn solver(self) -> Box<dyn Solver + Send + Sync> {
        match self {
            SolverName::Cooperative => Box::new(Cooperative),
            SolverName::Exact => Box::new(Exact),
            SolverName::Local => Box::new(Local::default()),
            SolverName::Search => Box::new(Search::default()),
        }
    }

    /// The planner the allocator holds for this solver, searching
    /// `event_iterations` after an event's repair and
    /// `background_iterations` when idle, each within `budget`. None for
    /// the solvers that cannot plan a live run: `exact` (8 sinks at most)
    /// and `local` (seconds a plan above 100 sinks).
    pub fn replanner(
        self,
        event_iterations: u64,
        background_iterations: u64,
        budget: Option<std::time::Duration>,
    ) -> Option<Box<dyn Replanner>> {
        match self {
            SolverName::Cooperative => Some(Box::new(Cooperative)),
            SolverName::Search => Some(Box::new(LiveSearch::new(event_iterations, background_iterations, budget))),
            SolverName::Exact | SolverName::Local => None,
        }
    }

    /// Whether the allocator can plan a live run with it (it has a
    /// [`SolverName::replanner`]).
    pub fn replans(self) -> bool {
        matches!(self, SolverName::Cooperative | SolverName::Search)
    }
}

impl std::fmt::Display for SolverName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for SolverName {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        SolverName::ALL
            .into_iter()
            .find(|n| n.as_str() == s)
            .ok_or_else(|| format!("unknown solver `{s}` (expected cooperative, local, search or exact)"))
    }
}

/// The plan of given collection orders, one per UAV, delivered as the
/// cooperative solver delivers (docs/model.md §6 step 4: cheapest first, within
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
