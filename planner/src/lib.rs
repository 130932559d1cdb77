//! The datamule planner: the data muling model of Tuyishimire et al.
//! (docs/model.md), scenario files, the one cost model, the paper's cooperative
//! heuristic, local search, an exact solver for small instances,
//! persistent rounds, planning from a live state, and the plan JSON.
//!
//! It is a pure library: no I/O except [`scenario::Scenario::load`], no
//! clock (solvers' wall time is measured by callers), no global RNG
//! (generated networks take their seed from the scenario). That keeps it
//! testable, benchmarkable and usable inside the live allocator, which
//! plans from a [`state::PlanState`] rather than a round start. It has no
//! presentation (tables, maps, plots and the paper's experiments are the
//! `datamule-report` crate's), no processes and no IPC.
#![forbid(unsafe_code)]

pub mod cost;
pub mod flight;
pub mod graph;
pub mod model;
pub mod node;
pub mod plan;
pub mod plan_json;
pub mod rounds;
pub mod scenario;
pub mod solver;
pub mod state;

pub use model::{Node, Problem};
pub use plan::{RoundPlan, Route};
pub use scenario::{Scenario, ScenarioLoadError};
pub use solver::{
    plan_of, Cooperative, Effort, Exact, LiveSearch, Local, Repaired, Replanner, Search, SearchCache, Session,
    SolveError, Solver, SolverName,
};
pub use state::{Location, PlanState, SinkState, UavState};
