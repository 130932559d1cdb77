//! Planning while the plan is flown: what the allocator holds, whatever
//! the solver. It plans from scratch, repairs the routes being flown after
//! an event, and improves them under a budget when idle; the allocator
//! never asks which solver it has.

use std::fmt::Debug;
use std::time::Duration;

use super::{Cooperative, Search, SearchCache, SolveError, Solver};
use crate::model::Problem;
use crate::plan::RoundPlan;
use crate::state::PlanState;

/// How much searching follows a repair or makes an improvement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Effort {
    /// None: the repair alone (a clock event's, whose routes are sent at
    /// once and refined at the next step).
    RepairOnly,
    /// An event's: `[runtime] replan_iterations`.
    Event,
    /// Idle, in the background: `[runtime] improve_iterations`.
    Background,
}

/// A plan repaired after an event, and the same improved by the event's
/// effort (the repair again when there was none).
#[derive(Debug, Clone, PartialEq)]
pub struct Repaired {
    pub repaired: RoundPlan,
    pub improved: RoundPlan,
}

/// What the allocator plans with.
pub trait Replanner: Debug {
    /// Whether it works from the routes being flown ([`Replanner::repair`],
    /// [`Replanner::improve`]); one that does not plans every event anew.
    fn repairs(&self) -> bool;

    /// Whether an event's re-plan is the repair alone: then only what
    /// changes a route is an event worth re-planning for.
    fn repairs_only(&self) -> bool;

    /// Whether it improves a plan when idle.
    fn improves(&self) -> bool;

    /// A plan from scratch (nothing flown yet, or a planner that does not
    /// repair).
    fn plan(&mut self, problem: &Problem, state: &PlanState) -> Result<RoundPlan, SolveError>;

    /// The routes being flown (`flown[u]`: UAV `u`'s collections still to
    /// make, in order) repaired for `state` and improved by `effort`.
    fn repair(
        &mut self,
        problem: &Problem,
        flown: &[Vec<usize>],
        state: &PlanState,
        effort: Effort,
    ) -> Result<Repaired, SolveError>;

    /// The plan being flown (priced) improved by `effort`; None from a
    /// planner that does not improve.
    fn improve(
        &mut self,
        problem: &Problem,
        flown: &RoundPlan,
        state: &PlanState,
        effort: Effort,
    ) -> Option<Result<RoundPlan, SolveError>>;
}

/// The paper's greedy re-solved from scratch on every event.
impl Replanner for Cooperative {
    fn repairs(&self) -> bool {
        false
    }
    fn repairs_only(&self) -> bool {
        false
    }
    fn improves(&self) -> bool {
        false
    }
    fn plan(&mut self, problem: &Problem, state: &PlanState) -> Result<RoundPlan, SolveError> {
        self.solve(problem, state)
    }
    fn repair(
        &mut self,
        problem: &Problem,
        _: &[Vec<usize>],
        state: &PlanState,
        _: Effort,
    ) -> Result<Repaired, SolveError> {
        let plan = self.solve(problem, state)?;
        Ok(Repaired { repaired: plan.clone(), improved: plan })
    }
    fn improve(
        &mut self,
        _: &Problem,
        _: &RoundPlan,
        _: &PlanState,
        _: Effort,
    ) -> Option<Result<RoundPlan, SolveError>> {
        None
    }
}

/// `search` warm-started from the plan being flown: an event repairs it
/// and searches a few iterations; idle time improves it further. What the
/// search derives from the problem alone is built once, at the first plan.
#[derive(Debug)]
pub struct LiveSearch {
    event: Search,
    background: Search,
    cache: Option<SearchCache>,
}

impl LiveSearch {
    /// `event_iterations` after each event's repair, `background_iterations`
    /// per idle improvement, each within `budget` (None: iterations alone);
    /// seeded, so a run's decisions repeat.
    pub fn new(event_iterations: u64, background_iterations: u64, budget: Option<Duration>) -> Self {
        let search = |iterations| Search { budget, iterations: Some(iterations), seed: 1, local_search: false };
        LiveSearch { event: search(event_iterations), background: search(background_iterations), cache: None }
    }

    fn search(&self, effort: Effort) -> Search {
        match effort {
            Effort::RepairOnly => Search { iterations: Some(0), ..self.event },
            Effort::Event => self.event,
            Effort::Background => self.background,
        }
    }

    fn cache(&mut self, problem: &Problem) -> &SearchCache {
        self.cache.get_or_insert_with(|| SearchCache::new(problem))
    }
}

impl Replanner for LiveSearch {
    fn repairs(&self) -> bool {
        true
    }
    fn repairs_only(&self) -> bool {
        self.event.iterations == Some(0)
    }
    fn improves(&self) -> bool {
        self.background.iterations != Some(0)
    }
    fn plan(&mut self, problem: &Problem, state: &PlanState) -> Result<RoundPlan, SolveError> {
        // Built now, not at the first event (24 ms at 1,000 x 50).
        self.cache(problem);
        self.event.solve(problem, state)
    }
    fn repair(
        &mut self,
        problem: &Problem,
        flown: &[Vec<usize>],
        state: &PlanState,
        effort: Effort,
    ) -> Result<Repaired, SolveError> {
        let search = self.search(effort);
        let (repaired, improved) =
            search.repair_routes_and_improve_cached(self.cache(problem), problem, flown, state)?;
        Ok(Repaired { repaired, improved })
    }
    fn improve(
        &mut self,
        problem: &Problem,
        flown: &RoundPlan,
        state: &PlanState,
        effort: Effort,
    ) -> Option<Result<RoundPlan, SolveError>> {
        let search = self.search(effort);
        Some(search.repair_and_improve_cached(self.cache(problem), problem, flown, state).map(|(_, better)| better))
    }
}
