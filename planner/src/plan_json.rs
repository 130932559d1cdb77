//! The plan JSON of docs/scenario.md: the other half of the contract with
//! users' scripts (scenario files go in, this comes out), read and written
//! with serde. Built from [`RoundPlan`]s only; no figure is computed here.
//! Human-readable tables and maps are the `datamule-report` crate's.

use serde::{Deserialize, Serialize};

use crate::cost::CostTerms;
use crate::model::Problem;
use crate::plan::{RoundPlan, Route};
use crate::rounds::Period;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanJson {
    pub scenario: String,
    pub solver: String,
    pub rounds: Vec<RoundJson>,
    pub elapsed_us: u64,
    /// Added to the contract: where persistent rounds became periodic.
    pub period: Option<PeriodJson>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PeriodJson {
    pub start_round: usize,
    pub length: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundJson {
    pub round: usize,
    pub routes: Vec<RouteJson>,
    pub unvisited: Vec<String>,
    /// Added to the contract: unvisited sinks that were collected and then
    /// given up because no base could be reached afterwards.
    pub undeliverable: Vec<String>,
    pub cost: CostTerms,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RouteJson {
    pub uav: String,
    pub start: String,
    pub collect: Vec<String>,
    pub arrivals: Vec<f64>,
    pub deliver_via: Vec<String>,
    pub end: String,
    pub cost: CostTerms,
}

impl PlanJson {
    pub fn new(problem: &Problem, solver: &str, plans: &[RoundPlan], period: Option<Period>, elapsed_us: u64) -> Self {
        PlanJson {
            scenario: problem.name.clone(),
            solver: solver.to_owned(),
            rounds: plans
                .iter()
                .enumerate()
                .map(|(round, plan)| RoundJson {
                    round,
                    routes: plan.routes.iter().map(|r| route_json(problem, r)).collect(),
                    unvisited: plan.unvisited.iter().map(|&s| problem.sinks[s].id.clone()).collect(),
                    undeliverable: plan.undeliverable.iter().map(|&s| problem.sinks[s].id.clone()).collect(),
                    cost: plan.cost,
                })
                .collect(),
            elapsed_us,
            period: period.map(|p| PeriodJson { start_round: p.start, length: p.length }),
        }
    }
}

fn route_json(problem: &Problem, r: &Route) -> RouteJson {
    let sink_ids = |v: &[usize]| v.iter().map(|&s| problem.sinks[s].id.clone()).collect();
    RouteJson {
        uav: problem.uavs[r.uav].id.clone(),
        start: problem.node_id(r.start).to_owned(),
        collect: sink_ids(&r.collect),
        arrivals: r.eval.arrivals.clone(),
        deliver_via: r.delivery.as_ref().map_or_else(Vec::new, |d| sink_ids(&d.via)),
        end: problem.node_id(r.eval.end).to_owned(),
        cost: r.eval.terms,
    }
}
