//! The one cost model (docs/model.md §3-5). Every solver, the JSON output and
//! every test compute a route's terms here: [`visit`] is one step of Eq. 1
//! and Eq. 2 (arrival, wait, lateness, node cost, feasibility), and
//! [`evaluate_route`] folds those steps over a whole route and adds the
//! delivery E(p). Solvers that grow routes step by step call [`visit`] on a
//! [`Cursor`]; the reported figures always come from [`evaluate_route`].

use serde::{Deserialize, Serialize};

use crate::graph::DeliveryPath;
use crate::model::{Node, Problem};
use crate::state::PlanState;

/// Slack for comparing bounds and budgets, so a route that meets a bound
/// exactly is not refused for rounding (values are minutes and metres).
pub const EPS: f64 = 1e-9;

/// The terms of a route or a plan, as in the plan JSON.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct CostTerms {
    /// Collection flight energy k * distance.
    pub travel: f64,
    /// Weighted waiting, alpha * sum w_i.
    pub wait: f64,
    /// Weighted lateness, beta * sum l_i.
    pub late: f64,
    /// gamma * sum e_i.
    pub transfer: f64,
    /// E(p): delivery flight energy.
    pub delivery: f64,
    /// The sum of the other five.
    pub total: f64,
}

impl CostTerms {
    /// Add another route's terms.
    pub fn add(&mut self, other: &CostTerms) {
        self.travel += other.travel;
        self.wait += other.wait;
        self.late += other.late;
        self.transfer += other.transfer;
        self.delivery += other.delivery;
        self.total = self.sum();
    }

    fn sum(&self) -> f64 {
        self.travel + self.wait + self.late + self.transfer + self.delivery
    }
}

/// A UAV part-way along a route.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cursor {
    pub node: Node,
    /// Absolute time it can leave `node`, minutes.
    pub time: f64,
    /// Flight energy spent so far in this plan.
    pub energy: f64,
    /// Bytes on board.
    pub bytes: u64,
}

impl Cursor {
    /// Where UAV `u` starts in `state`.
    pub fn start(problem: &Problem, state: &PlanState, u: usize) -> Self {
        let origin = state.origin(problem, u);
        Cursor {
            node: origin.node,
            time: state.now + origin.delay,
            energy: origin.leg_m * problem.uavs[u].energy_per_m,
            bytes: state.uavs[u].carried_bytes,
        }
    }
}

/// One visit of a sink: Eq. 1 at the arrival time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Visit {
    pub sink: usize,
    pub arrival: f64,
    pub wait: f64,
    pub late: f64,
    /// Time it leaves: arrival + wait + service.
    pub depart: f64,
    /// Flight energy of the leg, k * d.
    pub flight: f64,
    /// F_i = alpha w + beta l + gamma e.
    pub node_cost: f64,
}

impl Visit {
    /// The Eq. 2 selection cost of this step: flight plus node cost.
    pub fn step_cost(&self) -> f64 {
        self.flight + self.node_cost
    }

    /// The cursor after the visit.
    pub fn advance(&self, cur: &Cursor, bytes: u64) -> Cursor {
        Cursor {
            node: Node::Sink(self.sink),
            time: self.depart,
            energy: cur.energy + self.flight,
            bytes: cur.bytes + bytes,
        }
    }
}

/// Why a visit or a route breaks a hard constraint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Violation {
    /// The sink is already taken in the state.
    Taken { sink: usize },
    /// P does not connect the two nodes.
    Unreachable { sink: usize },
    /// w_i > W_i.
    Wait { sink: usize, wait: f64, max: f64 },
    /// l_i > L_i.
    Late { sink: usize, late: f64, max: f64 },
    /// The flight, plus the way to the nearest base (or the actual delivery),
    /// needs more than the battery has left.
    Battery { need: f64, left: f64 },
    /// More bytes than the UAV can carry.
    Memory { need: u64, capacity: u64 },
}

/// Visit `sink` from `cur` with UAV `u`: arrival, Eq. 1 terms, and the hard
/// constraints (bounds, battery with the way home reserved, memory).
pub fn visit(problem: &Problem, state: &PlanState, u: usize, cur: &Cursor, sink: usize) -> Result<Visit, Violation> {
    let v = evaluate_visit(problem, state, u, cur, sink);
    check_visit(problem, state, u, cur, &v).map(|()| v)
}

/// The Eq. 1 terms of a visit, without checking constraints.
pub fn evaluate_visit(problem: &Problem, state: &PlanState, u: usize, cur: &Cursor, sink: usize) -> Visit {
    let uav = &problem.uavs[u];
    let s = &problem.sinks[sink];
    let w = &problem.weights;
    let d = problem.dist(cur.node, Node::Sink(sink));
    let arrival = cur.time + d / uav.speed;
    let ready = state.sinks[sink].ready_at;
    let wait = (ready - arrival).max(0.0);
    let late = (arrival - ready).max(0.0);
    Visit {
        sink,
        arrival,
        wait,
        late,
        depart: arrival + wait + s.service,
        flight: uav.energy_per_m * d,
        node_cost: w.alpha * wait + w.beta * late + w.gamma * s.energy,
    }
}

fn check_visit(problem: &Problem, state: &PlanState, u: usize, cur: &Cursor, v: &Visit) -> Result<(), Violation> {
    let sink = v.sink;
    let s = &problem.sinks[sink];
    let uav = &problem.uavs[u];
    if state.sinks[sink].taken {
        return Err(Violation::Taken { sink });
    }
    if !v.flight.is_finite() {
        return Err(Violation::Unreachable { sink });
    }
    if let Some(max) = s.max_wait {
        if v.wait > max + EPS {
            return Err(Violation::Wait { sink, wait: v.wait, max });
        }
    }
    if let Some(max) = s.max_late {
        if v.late > max + EPS {
            return Err(Violation::Late { sink, late: v.late, max });
        }
    }
    if let Some(left) = state.uavs[u].battery_left {
        let need = cur.energy + v.flight + uav.energy_per_m * problem.metric.nearest_base_dist(sink);
        if need > left + EPS {
            return Err(Violation::Battery { need, left });
        }
    }
    if let Some(capacity) = uav.memory {
        let need = cur.bytes + state.sinks[sink].bytes;
        if need > capacity {
            return Err(Violation::Memory { need, capacity });
        }
    }
    Ok(())
}

/// A whole route evaluated: its terms, arrival times and any broken
/// constraint (empty for a feasible route).
#[derive(Debug, Clone, PartialEq)]
pub struct RouteEval {
    pub terms: CostTerms,
    pub arrivals: Vec<f64>,
    pub violations: Vec<Violation>,
    /// Where the route ends: the delivery base, or the origin.
    pub end: Node,
}

/// Evaluate UAV `u`'s route from `state`: collect `collect` in order, then
/// fly `delivery` (None: no delivery flight, the UAV ends where it is).
pub fn evaluate_route(
    problem: &Problem,
    state: &PlanState,
    u: usize,
    collect: &[usize],
    delivery: Option<&DeliveryPath>,
) -> RouteEval {
    let uav = &problem.uavs[u];
    let w = &problem.weights;
    let mut cur = Cursor::start(problem, state, u);
    let mut terms = CostTerms { travel: cur.energy, ..CostTerms::default() };
    let mut arrivals = Vec::with_capacity(collect.len());
    let mut violations = Vec::new();
    for &sink in collect {
        let v = evaluate_visit(problem, state, u, &cur, sink);
        if let Err(e) = check_visit(problem, state, u, &cur, &v) {
            violations.push(e);
        }
        terms.travel += v.flight;
        terms.wait += w.alpha * v.wait;
        terms.late += w.beta * v.late;
        terms.transfer += w.gamma * problem.sinks[sink].energy;
        arrivals.push(v.arrival);
        cur = v.advance(&cur, state.sinks[sink].bytes);
    }
    let mut end = cur.node;
    if let Some(path) = delivery {
        terms.delivery = uav.energy_per_m * path.length;
        end = Node::Base(path.base);
    }
    if let Some(left) = state.uavs[u].battery_left {
        let need = cur.energy + terms.delivery;
        if need > left + EPS {
            violations.push(Violation::Battery { need, left });
        }
    }
    terms.total = terms.sum();
    RouteEval { terms, arrivals, violations, end }
}
