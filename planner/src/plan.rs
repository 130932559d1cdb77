//! A solved round: routes, unvisited sinks and the cost terms, always
//! computed by [`crate::cost::evaluate_route`] from the routes themselves,
//! so a solver cannot report a cost its routes do not have.

use crate::cost::{evaluate_route, CostTerms, RouteEval};
use crate::graph::DeliveryPath;
use crate::model::{Node, Problem};
use crate::state::PlanState;

/// One UAV's plan for the round.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    pub uav: usize,
    /// Where the plan starts (the origin node of the state).
    pub start: Node,
    /// Sinks collected, in order.
    pub collect: Vec<usize>,
    /// The delivery flight (None: the UAV stays at its base).
    pub delivery: Option<DeliveryPath>,
    /// Terms, arrivals and violations, from the cost model.
    pub eval: RouteEval,
}

impl Route {
    /// The base the route ends at.
    pub fn end_base(&self) -> Option<usize> {
        match self.eval.end {
            Node::Base(b) => Some(b),
            Node::Sink(_) => None,
        }
    }
}

/// A solver's answer for one round.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundPlan {
    /// One route per UAV, in UAV order.
    pub routes: Vec<Route>,
    /// Sinks that were open in the state and that no route collects.
    pub unvisited: Vec<usize>,
    /// The part of `unvisited` that a solver collected and then gave up
    /// because the UAV could not reach a base afterwards (delivery paths
    /// of other UAVs, capacities, battery). Empty for exact plans.
    pub undeliverable: Vec<usize>,
    pub cost: CostTerms,
}

impl RoundPlan {
    /// Evaluate routes given as (collect, delivery), one per UAV in order.
    pub fn evaluate(problem: &Problem, state: &PlanState, parts: Vec<(Vec<usize>, Option<DeliveryPath>)>) -> Self {
        let mut visited = vec![false; problem.sinks.len()];
        let mut cost = CostTerms::default();
        let routes: Vec<Route> = parts
            .into_iter()
            .enumerate()
            .map(|(u, (collect, delivery))| {
                for &s in &collect {
                    visited[s] = true;
                }
                let eval = evaluate_route(problem, state, u, &collect, delivery.as_ref());
                cost.add(&eval.terms);
                Route { uav: u, start: state.origin(problem, u).node, collect, delivery, eval }
            })
            .collect();
        let unvisited = (0..problem.sinks.len()).filter(|&s| !visited[s] && !state.sinks[s].taken).collect();
        RoundPlan { routes, unvisited, undeliverable: Vec::new(), cost }
    }

    /// How solutions compare (docs/model.md §5): fewer unvisited, then lower Z.
    pub fn key(&self) -> (usize, f64) {
        (self.unvisited.len(), self.cost.total)
    }

    /// Whether every route meets every hard constraint.
    pub fn is_feasible(&self) -> bool {
        self.routes.iter().all(|r| r.eval.violations.is_empty())
    }

    /// The base each UAV ends at (None where a route does not end at a
    /// base, which no solver's plan from a round start does).
    pub fn end_bases(&self) -> Vec<Option<usize>> {
        self.routes.iter().map(Route::end_base).collect()
    }
}
