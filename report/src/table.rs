//! The paper's delivery table (§4.1) for one round: per UAV its speed,
//! source, collection path and returning path, then the cost terms and
//! the unvisited sinks. Built from a [`RoundPlan`] only; no figure is
//! computed here.

use std::fmt::Write;

use datamule_planner::cost::CostTerms;
use datamule_planner::model::{Node, Problem};
use datamule_planner::plan::{RoundPlan, Route};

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
