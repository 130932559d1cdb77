//! The UAV agent's state machine, without IPC: where it is, what it flies
//! to next, what it carries, its battery use; fed with assignments and
//! time, it says which waypoint it reached and builds its telemetry. The
//! process loop ([`crate::process`]) does the talking.

use std::time::Instant;

use datamule_planner::model::{Node, Pos, Problem};
use datamule_wire::abi::allocator_to_uav::Assignment;
use datamule_wire::abi::uav_to_allocator::{Telemetry, UavPhase};
use datamule_wire::abi::{Header, Reading, NO_NODE};
use datamule_wire::clock::{wall_ns, SimClock, Stamper};
use datamule_wire::nodes::node_to_wire;
use datamule_wire::rundir::{write_json, RunDir};
use serde::{Deserialize, Serialize};

/// What a UAV leaves in the run directory.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UavSaved {
    /// Last node it stood at (wire encoding).
    pub at: i32,
    pub energy_used: f64,
    /// Readings on board when it stopped (written on SIGTERM).
    pub carried: Vec<(u32, u64)>,
    pub delivered: u64,
    pub duplicates: u64,
    /// Assignments refused (a past epoch, unknown sinks or bases, non-finite
    /// times); those addressed to another UAV are simply not ours.
    #[serde(default)]
    pub dropped_messages: u64,
}

/// A stop of the route being flown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Waypoint {
    Collect { sink: usize, ready_at: f64 },
    Pass(Node),
    Land(usize),
}

/// One UAV in flight.
#[derive(Debug)]
pub struct Agent<'a> {
    pub u: usize,
    pub p: &'a Problem,
    pub clock: SimClock,
    pub per_proc: usize,
    pub dir: RunDir,
    pub pos: Pos,
    pub at: Option<Node>,
    pub leg: Option<(Node, Node)>,
    pub waypoints: Vec<Waypoint>,
    pub epoch: u64,
    /// When the assignment of `epoch` arrived (wall ns).
    pub epoch_recv_ns: u64,
    pub done: u32,
    pub last_collected: i32,
    pub energy_used: f64,
    pub carried: Vec<Reading>,
    pub phase: UavPhase,
    pub stamp: Stamper,
    pub saved: UavSaved,
    pub last_tick: Instant,
    pub last_telemetry: Instant,
}

impl Agent<'_> {
    pub fn header(&mut self) -> Header {
        self.stamp.stamp()
    }

    pub fn carried_bytes(&self) -> u64 {
        self.carried.iter().map(|r| r.bytes as u64).sum()
    }

    /// The telemetry message of now (stamped: call it only to send it).
    pub fn telemetry(&mut self) -> Telemetry {
        let (from, to, remaining) = match (self.at, self.leg) {
            (None, Some((a, b))) => {
                (node_to_wire(self.p, a), node_to_wire(self.p, b), (self.p.pos(b) - self.pos).norm())
            }
            _ => (NO_NODE, NO_NODE, 0.0),
        };
        self.last_telemetry = Instant::now();
        Telemetry {
            header: self.header(),
            uav: self.u as u32,
            phase: self.phase as u32,
            pos: [self.pos.x, self.pos.y, self.pos.z],
            at: self.at.map_or(NO_NODE, |n| node_to_wire(self.p, n)),
            leg_from: from,
            leg_to: to,
            _pad: 0,
            leg_remaining_m: remaining,
            energy_used: self.energy_used,
            carried_readings: self.carried.len() as u32,
            _pad2: 0,
            carried_bytes: self.carried_bytes(),
            epoch: self.epoch,
            done: self.done,
            last_collected: self.last_collected,
            epoch_recv_ns: self.epoch_recv_ns,
        }
    }

    pub fn save(&mut self) {
        self.saved.at = self.at.map_or(self.saved.at, |n| node_to_wire(self.p, n));
        self.saved.energy_used = self.energy_used;
        self.saved.carried = self.carried.iter().map(|r| (r.sink, r.seq)).collect();
        if let Err(e) = write_json(&self.dir.uav_state(self.u), &self.saved) {
            tracing::warn!("cannot save state: {e}");
        }
    }

    /// Take a newer assignment.
    pub fn assign(&mut self, a: &Assignment) {
        if a.uav as usize != self.u {
            return;
        }
        let n = (a.n_collect as usize).min(a.collect.len());
        let malformed = a.collect[..n].iter().any(|&s| s as usize >= self.p.sinks.len())
            || a.ready_at[..n].iter().any(|t| !t.is_finite())
            || (a.base >= 0 && a.base as usize >= self.p.bases.len());
        if a.epoch < self.epoch || malformed {
            self.saved.dropped_messages += 1;
            return;
        }
        if a.epoch == self.epoch {
            // A re-send of the assignment being flown.
            return;
        }
        self.epoch = a.epoch;
        self.epoch_recv_ns = wall_ns();
        self.done = 0;
        let mut w = Vec::new();
        if let (None, Some((_, to))) = (self.at, self.leg) {
            // Finish the leg first: the plan starts at its end.
            let first_is_it = n > 0 && Node::Sink(a.collect[0] as usize) == to;
            if !first_is_it {
                w.push(Waypoint::Pass(to));
            }
        }
        for k in 0..n {
            w.push(Waypoint::Collect { sink: a.collect[k] as usize, ready_at: a.ready_at[k] });
        }
        let nv = (a.n_via as usize).min(a.via.len());
        for &s in &a.via[..nv] {
            if (s as usize) < self.p.sinks.len() {
                w.push(Waypoint::Pass(Node::Sink(s as usize)));
            }
        }
        if a.base >= 0 && (a.base as usize) < self.p.bases.len() {
            w.push(Waypoint::Land(a.base as usize));
        }
        self.waypoints = w;
    }

    pub fn target(&self) -> Option<Node> {
        self.waypoints.first().map(|w| match *w {
            Waypoint::Collect { sink, .. } => Node::Sink(sink),
            Waypoint::Pass(n) => n,
            Waypoint::Land(b) => Node::Base(b),
        })
    }

    /// Advance the kinematics by one tick; returns a reached waypoint.
    pub fn fly(&mut self) -> Option<Waypoint> {
        let dt_min = self.clock.scale * self.last_tick.elapsed().as_secs_f64();
        self.last_tick = Instant::now();
        let target = self.target()?;
        if self.at == Some(target) {
            return Some(self.waypoints[0]);
        }
        let goal = self.p.pos(target);
        let from = self.at.or(self.leg.map(|l| l.0));
        if self.leg.is_none_or(|l| l.1 != target) {
            self.leg = Some((from.unwrap_or(target), target));
        }
        self.at = None;
        self.phase = UavPhase::Flying;
        let step = self.p.uavs[self.u].speed * dt_min;
        let left = (goal - self.pos).norm();
        let moved = step.min(left);
        if left > 0.0 {
            self.pos += (goal - self.pos) * (moved / left);
        }
        self.energy_used += self.p.uavs[self.u].energy_per_m * moved;
        if moved >= left {
            self.pos = goal;
            self.at = Some(target);
            self.leg = None;
            return Some(self.waypoints[0]);
        }
        None
    }
}
