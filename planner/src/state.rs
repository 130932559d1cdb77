//! The state a plan starts from (issue: "plan from a state").
//!
//! A scenario's round start is one such state ([`PlanState::round_start`]);
//! the live allocator builds others from telemetry: each UAV at a base, at a
//! sink or in flight along a leg, the current time, the battery left and the
//! bytes carried; each sink's maturity time and whether it is already taken.
//! A UAV in flight is committed to its leg: it plans from the leg's end, which
//! it reaches after the remaining distance (moves stay on P).

use crate::model::{Node, Problem};

/// Where a UAV is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Location {
    Base(usize),
    Sink(usize),
    /// Flying along a link of P towards `to`, `remaining_m` metres away.
    Flying {
        from: Node,
        to: Node,
        remaining_m: f64,
    },
    /// Standing at a node and committed to it (a collection's transfer
    /// time) until an absolute time: it plans from there, leaving then.
    Busy {
        at: Node,
        until: f64,
    },
}

/// A UAV's live state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UavState {
    pub at: Location,
    /// Flight energy left in the battery (None: no battery limit).
    pub battery_left: Option<f64>,
    /// Bytes already on board.
    pub carried_bytes: u64,
}

/// A sink's live state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SinkState {
    /// Absolute time (same clock as [`PlanState::now`]) its data is mature.
    pub ready_at: f64,
    /// Already collected or held by a UAV: not to be planned.
    pub taken: bool,
    /// Bytes a visit hands over now.
    pub bytes: u64,
}

/// Everything a solver needs beyond the [`Problem`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlanState {
    /// Current time, minutes.
    pub now: f64,
    pub uavs: Vec<UavState>,
    pub sinks: Vec<SinkState>,
}

/// Where a UAV's plan starts: a node, reached after some time and energy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Origin {
    pub node: Node,
    /// Minutes until it is at `node`.
    pub delay: f64,
    /// Metres still to fly to reach `node`.
    pub leg_m: f64,
}

impl PlanState {
    /// The start of a round: time 0, UAVs at their scenario bases, full
    /// batteries, nothing carried, sinks ready at r_i.
    pub fn round_start(problem: &Problem) -> Self {
        let bases: Vec<usize> = problem.uavs.iter().map(|u| u.base).collect();
        Self::round_start_at(problem, &bases)
    }

    /// A round start with each UAV at the given base (persistent rounds).
    pub fn round_start_at(problem: &Problem, bases: &[usize]) -> Self {
        PlanState {
            now: 0.0,
            uavs: problem
                .uavs
                .iter()
                .zip(bases)
                .map(|(u, &b)| UavState { at: Location::Base(b), battery_left: u.battery, carried_bytes: 0 })
                .collect(),
            sinks: problem
                .sinks
                .iter()
                .map(|s| SinkState { ready_at: s.revisit, taken: false, bytes: s.bytes })
                .collect(),
        }
    }

    /// Where UAV `u`'s plan starts.
    pub fn origin(&self, problem: &Problem, u: usize) -> Origin {
        match self.uavs[u].at {
            Location::Base(b) => Origin { node: Node::Base(b), delay: 0.0, leg_m: 0.0 },
            Location::Sink(s) => Origin { node: Node::Sink(s), delay: 0.0, leg_m: 0.0 },
            Location::Flying { to, remaining_m, .. } => {
                Origin { node: to, delay: remaining_m / problem.uavs[u].speed, leg_m: remaining_m }
            }
            Location::Busy { at, until } => Origin { node: at, delay: (until - self.now).max(0.0), leg_m: 0.0 },
        }
    }
}
