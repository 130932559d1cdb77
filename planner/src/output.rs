//! The plan JSON of SCENARIO.md (a contract with users' scripts) and the
//! human table of the paper's §4.1. Both are built from [`RoundPlan`]s
//! only; no figure is computed here.

use std::fmt::Write;

use serde::{Deserialize, Serialize};

use crate::cost::CostTerms;
use crate::model::{Node, Problem};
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

/// The collection path as the paper writes it: `[B1, 27, 6]`.
pub fn collection_path(problem: &Problem, r: &Route) -> String {
    let ids: Vec<&str> =
        std::iter::once(r.start).chain(r.collect.iter().map(|&s| Node::Sink(s))).map(|n| problem.node_id(n)).collect();
    format!("[{}]", ids.join(", "))
}

/// The returning path as the paper's tables write it: `[6, 27, B2]`, from
/// the last sink collected over the delivery path to the base.
pub fn returning_path(problem: &Problem, r: &Route) -> String {
    let last = r.collect.last().map_or(r.start, |&s| Node::Sink(s));
    let mut ids = vec![problem.node_id(last)];
    if let Some(d) = &r.delivery {
        ids.extend(d.via.iter().map(|&s| problem.sinks[s].id.as_str()));
        ids.push(problem.bases[d.base].id.as_str());
    }
    format!("[{}]", ids.join(", "))
}

fn terms(c: &CostTerms) -> String {
    format!(
        "travel {:.1}  wait {:.2}  late {:.2}  transfer {:.1}  delivery {:.1}  total {:.2}",
        c.travel, c.wait, c.late, c.transfer, c.delivery, c.total
    )
}

/// The paper's table for one round, the cost terms and the unvisited sinks.
pub fn human_round(problem: &Problem, round: usize, plan: &RoundPlan) -> String {
    let mut out = String::new();
    let rows: Vec<[String; 6]> = plan
        .routes
        .iter()
        .map(|r| {
            [
                problem.uavs[r.uav].id.clone(),
                format!("{}", problem.uavs[r.uav].speed),
                problem.node_id(r.start).to_owned(),
                collection_path(problem, r),
                returning_path(problem, r),
                format!("{:.2}", r.eval.terms.total),
            ]
        })
        .collect();
    let head = ["UAV", "speed", "source", "collection path", "returning path", "cost"];
    let mut width: Vec<usize> = head.iter().map(|h| h.len()).collect();
    for row in &rows {
        for (w, cell) in width.iter_mut().zip(row) {
            *w = (*w).max(cell.chars().count());
        }
    }
    let _ = writeln!(out, "round {round}");
    let line = |cells: Vec<&str>| {
        let mut l = String::new();
        for (i, (c, w)) in cells.iter().zip(&width).enumerate() {
            if i + 1 == cells.len() {
                let _ = write!(l, "{c:>w$}");
            } else {
                let _ = write!(l, "{c:<w$}  ");
            }
        }
        l
    };
    let _ = writeln!(out, "  {}", line(head.to_vec()));
    for row in &rows {
        let _ = writeln!(out, "  {}", line(row.iter().map(String::as_str).collect()));
    }
    let _ = writeln!(out, "  cost: {}", terms(&plan.cost));
    let unvisited: Vec<&str> = plan.unvisited.iter().map(|&s| problem.sinks[s].id.as_str()).collect();
    if unvisited.is_empty() {
        let _ = writeln!(out, "  unvisited: none");
    } else {
        let _ = writeln!(out, "  unvisited ({}): {}", unvisited.len(), unvisited.join(", "));
        if !plan.undeliverable.is_empty() {
            let given: Vec<&str> = plan.undeliverable.iter().map(|&s| problem.sinks[s].id.as_str()).collect();
            let _ = writeln!(
                out,
                "  of which given up after collection ({}): {}: no base reachable afterwards (other UAVs' delivery paths, capacity or battery)",
                given.len(),
                given.join(", ")
            );
        }
    }
    out
}
