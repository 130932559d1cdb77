//! The UAV agent's state machine, pure: it flies the node path of its
//! assignment over P in scenario time, exactly (a tick's time left after
//! reaching a node is carried into the next leg), waits for data no longer
//! than the plan allows, spends the transfer time at each collection,
//! keeps its battery and memory, and keeps the books of what it flew
//! against what was planned.
//!
//! It takes messages and times and returns what to do, send and save; it
//! reads no clock, no file and no `/proc`, and holds no port. The process
//! ([`crate::process`]) and its ports ([`crate::link`]) do that:
//! [`Agent::advance`] says when a collection or a delivery is due, the
//! loop does it and reports back ([`Agent::took`], [`Agent::collected`],
//! [`Agent::acked`], [`Agent::delivered`]); [`Agent::telemetry`] is the
//! message to send, [`Agent::to_save`] the state to save,
//! [`Agent::take_arrivals`] the arrivals to record. What it carries is
//! generic ([`OnBoard`]): the process holds shared-memory samples, the
//! tests plain bytes.

use std::collections::VecDeque;

use datamule_abi::allocator_to_uav::{Assignment, StopAction};
use datamule_abi::uav_to_allocator::{
    Telemetry, UavPhase, VIOLATION_BATTERY, VIOLATION_LATENESS, VIOLATION_MEMORY, VIOLATION_WAITING,
};
use datamule_abi::{Header, Reading, NO_NODE};
use datamule_planner::model::{Node, Pos, Problem};
use datamule_wire::files::uav::{CarriedReading, UavSaved};
use datamule_wire::nodes::node_to_wire;
use datamule_wire::resident::Resident;

mod assign;

/// Slack on bound checks, scenario minutes (the planner's own tolerance).
const EPS: f64 = 1e-6;

/// A payload on board, as the agent sees it: its bytes, and whether it is
/// a sink's staged sample (its bytes in the sink's segment) rather than a
/// copy in the UAV's own memory.
pub trait OnBoard: std::ops::Deref<Target = [u8]> {
    fn staged(&self) -> bool;
}

/// Plain bytes: a copy of the UAV's own.
impl OnBoard for Vec<u8> {
    fn staged(&self) -> bool {
        false
    }
}

/// A reading on board: its metadata (as the sink sealed it) and its
/// payload.
#[derive(Debug)]
pub struct Carried<B> {
    pub reading: Reading,
    pub payload: B,
}

/// An arrival at a stop (not a pass) the agent made: how far from the
/// planned time, and when in scenario time (the process records it with
/// how far its clock was ahead, [`datamule_wire::files::uav::Arrival`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrived {
    /// Arrival minus the planned arrival, scenario minutes.
    pub deviation: f64,
    /// The arrival's scenario time.
    pub at: f64,
}

/// A stop of the path being flown (an assignment's [`Stop`], checked).
///
/// [`Stop`]: datamule_abi::allocator_to_uav::Stop
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    pub node: Node,
    pub action: StopAction,
    pub leg_m: f64,
    pub arrive: f64,
    pub ready_at: f64,
    pub service: f64,
    pub max_wait: Option<f64>,
    pub latest: Option<f64>,
    /// From an assignment (false: the UAV's own way home).
    pub planned: bool,
    /// Its index in the assignment's path (None: a node the UAV added, the
    /// rest of a leg or its own way home).
    pub index: Option<u32>,
}

impl Waypoint {
    /// A node to fly to with nothing to do there but `action` (a pass or a
    /// landing), `leg_m` from the previous one, reached at `arrive`.
    fn hop(node: Node, action: StopAction, leg_m: f64, arrive: f64, planned: bool) -> Self {
        Waypoint {
            node,
            action,
            leg_m,
            arrive,
            ready_at: 0.0,
            service: 0.0,
            max_wait: None,
            latest: None,
            planned,
            index: None,
        }
    }
}

/// What the flight model needs from the outside world now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Need {
    /// Collect this sink's readings (then [`Agent::collected`]).
    Collect(usize),
    /// Deliver everything carried at this base (then [`Agent::delivered`]).
    Deliver(usize),
}

/// Where the UAV is at the current stop.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct AtStop {
    /// Arrival time at the node.
    arrived: f64,
    /// Collection (or delivery) start, once done.
    served_at: Option<f64>,
}

/// One UAV in flight.
#[derive(Debug)]
pub struct Agent<'a, B> {
    u: usize,
    p: &'a Problem,
    pos: Pos,
    at: Option<Node>,
    /// The leg flown: from, to.
    leg: Option<(Node, Node)>,
    /// Scenario time up to which the flight model has run.
    t: f64,
    waypoints: VecDeque<Waypoint>,
    stop: Option<AtStop>,
    /// After a collection the UAV stays until then, whatever it is assigned.
    hold_until: f64,
    /// Planned length of the leg being flown.
    leg_planned_m: f64,
    epoch: u64,
    round: u32,
    /// Stops in the path of `epoch`.
    path_len: u32,
    /// Flown on time so far under `epoch`: every arrival the planned one
    /// (telemetry's `path_index` says so, and the allocator then plans from
    /// the plan's own timeline).
    on_time: bool,
    /// When the assignment of `epoch` arrived (wall ns).
    epoch_recv_ns: u64,
    done: u32,
    last_collected: i32,
    energy_used: f64,
    carried: Vec<Carried<B>>,
    phase: UavPhase,
    /// The books kept across incarnations (what is on board is built
    /// from `carried` when saved, [`Agent::to_save`]).
    saved: UavSaved,
    /// This incarnation's violations, for telemetry.
    violations: [u32; 4],
    /// Every node reached, in order, when set (tests and debugging).
    trace: Option<Vec<Node>>,
    /// Arrivals not yet taken by the process ([`Agent::take_arrivals`]).
    arrivals: Vec<Arrived>,
    /// Assignments read while a hand-over was being answered, with the
    /// scenario and wall time they were read: taken in order once it ends
    /// ([`Agent::take_heard`]).
    heard: VecDeque<(Box<Assignment>, f64, u64)>,
}

impl<'a, B: OnBoard> Agent<'a, B> {
    /// UAV `u` of `p` standing at `at` at scenario time `t`, with the
    /// books its predecessor saved (what that one carried is not on
    /// board: it was lost with it).
    pub fn new(u: usize, p: &'a Problem, at: Node, t: f64, saved: UavSaved) -> Self {
        Agent {
            u,
            p,
            pos: p.pos(at),
            at: Some(at),
            leg: None,
            t,
            waypoints: VecDeque::new(),
            stop: None,
            hold_until: f64::NEG_INFINITY,
            leg_planned_m: 0.0,
            epoch: 0,
            round: 0,
            path_len: 0,
            on_time: false,
            epoch_recv_ns: 0,
            done: 0,
            last_collected: -1,
            energy_used: saved.energy_used,
            carried: Vec::new(),
            phase: if matches!(at, Node::Base(_)) { UavPhase::Idle } else { UavPhase::Waiting },
            saved: UavSaved { carried: Vec::new(), ..saved },
            violations: [0; 4],
            trace: None,
            arrivals: Vec::new(),
            heard: VecDeque::new(),
        }
    }

    /// Which UAV it is.
    pub fn uav(&self) -> usize {
        self.u
    }

    /// The epoch of the assignment it flies (0: none yet).
    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// The node it stands at (None in flight).
    pub fn at(&self) -> Option<Node> {
        self.at
    }

    /// What it carries, in the order collected.
    pub fn carried(&self) -> &[Carried<B>] {
        &self.carried
    }

    /// Messages it refused so far (kept across incarnations).
    pub fn refusals(&self) -> u64 {
        self.saved.dropped_messages
    }

    /// Count `n` refused messages (malformed, or not its own).
    pub fn refused(&mut self, n: u64) {
        self.saved.dropped_messages += n;
    }

    /// Payload bytes it may still take on board (its memory left).
    pub fn room(&self) -> u64 {
        self.p.uavs[self.u].memory.map_or(u64::MAX, |m| m.saturating_sub(self.carried_bytes()))
    }

    /// Payload bytes on board: what its memory limit counts.
    pub fn carried_bytes(&self) -> u64 {
        self.carried.iter().map(|c| c.payload.len() as u64).sum()
    }

    /// Of those, the bytes of staged readings (held as their samples).
    pub fn carried_staged_bytes(&self) -> u64 {
        self.carried.iter().filter(|c| c.payload.staged()).map(|c| c.payload.len() as u64).sum()
    }

    /// The rest: copies in the UAV's own memory (what its payload pool
    /// counts).
    pub fn own_carried_bytes(&self) -> u64 {
        self.carried_bytes() - self.carried_staged_bytes()
    }

    fn violate(&mut self, kind: usize) {
        self.violations[kind] = self.violations[kind].saturating_add(1);
        self.saved.conformance.violations[kind] += 1;
    }

    /// When the UAV is committed to stay where it is (in its transfer
    /// time), or negative.
    pub fn busy_until(&self) -> f64 {
        let until = match self.stop.and_then(|s| s.served_at) {
            Some(start) => (start + self.waypoints.front().map_or(0.0, |w| w.service)).max(self.hold_until),
            None if self.hold_until > self.t => self.hold_until,
            None => -1.0,
        };
        match self.planned_departure() {
            Some(leave) if leave > self.t => until.max(leave),
            _ => until,
        }
    }

    /// Standing, with its next planned leg elsewhere: when the plan has it
    /// leave (derived from the leg, so a newer plan replaces it).
    fn planned_departure(&self) -> Option<f64> {
        let w = self.waypoints.front().filter(|w| w.planned)?;
        (self.at.is_some() && self.at != Some(w.node)).then(|| w.arrive - w.leg_m / self.p.uavs[self.u].speed)
    }

    /// The telemetry message of now, under `header`.
    pub fn telemetry(&self, header: Header) -> Telemetry {
        let (from, to, remaining) = match (self.at, self.leg) {
            (None, Some((a, b))) => {
                (node_to_wire(self.p, a), node_to_wire(self.p, b), (self.p.pos(b) - self.pos).norm())
            }
            _ => (NO_NODE, NO_NODE, 0.0),
        };
        Telemetry {
            header,
            uav: self.u as u32,
            phase: self.phase as u32,
            pos: [self.pos.x, self.pos.y, self.pos.z],
            at: self.at.map_or(NO_NODE, |n| node_to_wire(self.p, n)),
            leg_from: from,
            leg_to: to,
            path_index: self.path_index(),
            leg_remaining_m: remaining,
            energy_used: self.energy_used,
            carried_readings: self.carried.len() as u32,
            stop_index: self.stop_index().map_or(-1, |i| i as i32),
            carried_bytes: self.carried_bytes(),
            carried_staged_bytes: self.carried_staged_bytes(),
            epoch: self.epoch,
            done: self.done,
            last_collected: self.last_collected,
            epoch_recv_ns: self.epoch_recv_ns,
            at_time: self.t,
            busy_until: self.busy_until(),
            violations: self.violations,
        }
    }

    /// Where it is on its path: the index of the stop it is at or flies to
    /// (the path's length once all are done); None with no plan, or on a
    /// hop of its own.
    pub fn stop_index(&self) -> Option<u32> {
        let index = match self.waypoints.front() {
            Some(w) => w.index,
            None => Some(self.path_len),
        };
        index.filter(|_| self.epoch > 0)
    }

    /// Where it is on its path, if on time ([`Agent::stop_index`]); -1
    /// otherwise.
    pub fn path_index(&self) -> i32 {
        match self.stop_index() {
            Some(i) if self.on_time => i as i32,
            _ => -1,
        }
    }

    /// Keep a sample of its process's memory (with what it carries now)
    /// in the peak it keeps.
    pub fn note_memory(&mut self, sample: Resident) {
        let carried = self.carried_bytes();
        self.saved.memory.note(sample, carried);
    }

    /// The state to save: what is on board and the books, built once for
    /// the file (not kept in `saved`, nor the in-memory deviations
    /// copied). A restarted agent resumes from it.
    pub fn to_save(&mut self) -> UavSaved {
        self.saved.at = self.at.map_or(self.saved.at, |n| node_to_wire(self.p, n));
        self.saved.energy_used = self.energy_used;
        let s = &self.saved;
        UavSaved {
            carried: self
                .carried
                .iter()
                .map(|c| CarriedReading { sink: c.reading.sink, seq: c.reading.seq, bytes: c.payload.len() as u64 })
                .collect(),
            conformance: s.conformance.on_disk(),
            ..*s
        }
    }

    /// The arrivals made since the last call, in order.
    pub fn take_arrivals(&mut self) -> Vec<Arrived> {
        std::mem::take(&mut self.arrivals)
    }

    /// A collection's answer: `got` taken on board, `refused` of its
    /// messages refused (malformed, or not the sink's).
    pub fn took(&mut self, got: Vec<Carried<B>>, refused: u64) {
        self.refused(refused);
        self.carried.extend(got);
    }

    /// The ledger acknowledged the first `n` readings on board, `accepted`
    /// new and `duplicates` it had: they leave the UAV (returned, so their
    /// buffers can be reused).
    pub fn acked(&mut self, n: usize, accepted: u64, duplicates: u64) -> Vec<Carried<B>> {
        self.saved.delivered += accepted;
        self.saved.duplicates += duplicates;
        self.carried.drain(..n.min(self.carried.len())).collect()
    }

    /// Energy for the path up to the next collection and from it to the
    /// nearest base: what the planner reserves before each collection.
    fn battery_ok(&self) -> bool {
        let Some(battery) = self.p.uavs[self.u].battery else { return true };
        let mut m = 0.0;
        for w in &self.waypoints {
            m += w.leg_m;
            match (w.action, w.node) {
                (StopAction::Collect, Node::Sink(s)) => {
                    m += self.p.metric.nearest_base_dist(s);
                    break;
                }
                (StopAction::Land, _) => break,
                _ => {}
            }
        }
        self.energy_used + self.p.uavs[self.u].energy_per_m * m <= battery * (1.0 + 1e-9) + EPS
    }

    /// Battery short: drop the collections left and fly to the route's
    /// next landing base, or the nearest, over P.
    fn divert_home(&mut self) {
        let here = self.at.unwrap_or(Node::Base(self.p.uavs[self.u].base));
        let land = self.waypoints.iter().find(|w| w.action == StopAction::Land).map(|w| w.node);
        let base = match land {
            Some(Node::Base(b)) => b,
            _ => (0..self.p.bases.len())
                .min_by(|&a, &b| {
                    self.p.metric.dist(here, Node::Base(a)).total_cmp(&self.p.metric.dist(here, Node::Base(b)))
                })
                .unwrap_or(self.p.uavs[self.u].base),
        };
        let mut w = VecDeque::new();
        let mut from = here;
        let mut t = self.t;
        let via = self.p.metric.path(here, Node::Base(base)).unwrap_or_default();
        for node in via.into_iter().chain(std::iter::once(Node::Base(base))) {
            let leg_m = (self.p.pos(node) - self.p.pos(from)).norm();
            t += leg_m / self.p.uavs[self.u].speed;
            let action = if node == Node::Base(base) { StopAction::Land } else { StopAction::Pass };
            w.push_back(Waypoint::hop(node, action, leg_m, t, false));
            from = node;
        }
        self.waypoints = w;
        self.on_time = false;
    }

    fn arrive_at(&mut self, w: &Waypoint, t: f64) {
        self.at = Some(w.node);
        self.leg = None;
        self.pos = self.p.pos(w.node);
        self.t = t;
        self.stop = Some(AtStop { arrived: t, served_at: None });
        if let Some(trace) = &mut self.trace {
            trace.push(w.node);
        }
        // The leg as planned by the assignment it was started for (a new
        // assignment in flight does not change the leg being flown).
        let k = self.p.uavs[self.u].energy_per_m;
        self.saved.conformance.energy_planned += k * std::mem::take(&mut self.leg_planned_m);
        // On time: the planned arrival, to rounding.
        let as_planned = w.planned && (t - w.arrive).abs() <= EPS;
        if self.on_time && !as_planned {
            tracing::debug!(node = ?w.node, index = ?w.index, planned = w.planned, late_by = t - w.arrive, "off plan");
        }
        self.on_time &= as_planned;
        if w.action != StopAction::Pass {
            let d = t - w.arrive;
            self.saved.conformance.arrival_deviation.push(d);
            self.arrivals.push(Arrived { deviation: d, at: t });
        }
    }

    fn flown(&mut self, metres: f64) {
        let e = self.p.uavs[self.u].energy_per_m * metres;
        self.energy_used += e;
        self.saved.conformance.energy_flown += e;
        *self.saved.conformance.realised.entry(self.round).or_default() += e;
    }

    /// Run the flight model up to scenario time `now`; returns what is due
    /// (a collection or a delivery at the current node), or None when the
    /// model has reached `now` (flying, waiting, or idle).
    pub fn advance(&mut self, now: f64) -> Option<Need> {
        loop {
            if self.t < self.hold_until {
                if self.hold_until > now {
                    self.t = self.t.max(now);
                    return None;
                }
                self.t = self.hold_until;
            }
            let Some(w) = self.waypoints.front().copied() else {
                self.t = self.t.max(now);
                if let Some(Node::Base(base)) = self.at {
                    // Standing at a base with readings on board and no
                    // plan (a delivery failed, then a plan without it came):
                    // it delivers them here rather than keep them forever.
                    if !self.carried.is_empty() {
                        self.phase = UavPhase::Delivering;
                        return Some(Need::Deliver(base));
                    }
                    self.phase = UavPhase::Idle;
                }
                return None;
            };
            if self.at != Some(w.node) {
                // Standing, it leaves when the plan says (a plan made from
                // a later time, say, it stands over a base until then).
                if let Some(leave) = self.planned_departure().filter(|&l| l > self.t + EPS) {
                    if leave > now {
                        self.t = self.t.max(now);
                        return None;
                    }
                    self.t = leave;
                }
                // (The way home it chose itself is not checked again: it
                // is the best it can do.)
                if self.at.is_some() && w.planned && !self.battery_ok() {
                    self.violate(VIOLATION_BATTERY);
                    self.divert_home();
                    continue;
                }
                if self.at.is_some() {
                    // Leaving a node: the leg's planned length (nothing for
                    // a way home the UAV chose itself).
                    self.leg_planned_m = if w.planned { w.leg_m } else { 0.0 };
                }
                let from = self.at.or(self.leg.map(|l| l.0)).unwrap_or(w.node);
                if self.leg.is_none_or(|l| l.1 != w.node) {
                    self.leg = Some((from, w.node));
                }
                self.at = None;
                self.stop = None;
                self.phase = UavPhase::Flying;
                let goal = self.p.pos(w.node);
                let left = (goal - self.pos).norm();
                let speed = self.p.uavs[self.u].speed;
                let reach = self.t + left / speed;
                if reach <= now {
                    self.flown(left);
                    self.arrive_at(&w, reach);
                    continue;
                }
                let moved = speed * (now - self.t);
                if left > 0.0 {
                    self.pos += (goal - self.pos) * (moved / left);
                }
                self.flown(moved);
                self.t = now;
                return None;
            }
            let at = *self.stop.get_or_insert(AtStop { arrived: self.t, served_at: None });
            match w.action {
                // Over a base with readings on board (a plan made while it
                // was flying there): it lands, delivers, and goes on.
                StopAction::Pass if matches!(w.node, Node::Base(_)) && !self.carried.is_empty() => {
                    let Node::Base(base) = w.node else { unreachable!("matched a base") };
                    self.phase = UavPhase::Delivering;
                    return Some(Need::Deliver(base));
                }
                StopAction::Pass => {
                    self.waypoints.pop_front();
                    self.stop = None;
                }
                StopAction::Collect => {
                    let Node::Sink(sink) = w.node else { unreachable!("checked: collections are at sinks") };
                    if let Some(start) = at.served_at {
                        let leave = start + w.service;
                        if leave > now {
                            self.phase = UavPhase::Waiting;
                            self.t = now;
                            return None;
                        }
                        self.t = leave;
                        self.waypoints.pop_front();
                        self.stop = None;
                        self.done += 1;
                        continue;
                    }
                    let mut start = at.arrived.max(w.ready_at);
                    if let Some(max) = w.max_wait {
                        start = start.min(at.arrived + max);
                    }
                    let start = start.max(self.t);
                    if start > now {
                        self.phase = UavPhase::Waiting;
                        self.t = now;
                        return None;
                    }
                    self.t = start;
                    return Some(Need::Collect(sink));
                }
                StopAction::Land => {
                    let Node::Base(base) = w.node else { unreachable!("checked: landings are at bases") };
                    self.phase = UavPhase::Delivering;
                    return Some(Need::Deliver(base));
                }
            }
        }
    }

    /// Scenario time of the flight model's next event after [`Agent::advance`]
    /// returned None: the end of a hold or a transfer, a planned departure,
    /// the reach of the next node, the start of a collection; None when it
    /// stands idle with nothing to do. The process loop wakes then rather
    /// than at its next tick, so a stop is reached on the clock, not up to
    /// a tick behind it. It mirrors `advance`: never later than the event
    /// (the test flies by these times alone and checks each).
    pub fn next_event(&self) -> Option<f64> {
        if self.t < self.hold_until {
            return Some(self.hold_until);
        }
        let w = self.waypoints.front()?;
        if self.at != Some(w.node) {
            if let Some(leave) = self.planned_departure().filter(|&l| l > self.t + EPS) {
                return Some(leave);
            }
            let left = (self.p.pos(w.node) - self.pos).norm();
            return Some(self.t + left / self.p.uavs[self.u].speed);
        }
        let at = self.stop.unwrap_or(AtStop { arrived: self.t, served_at: None });
        match (w.action, at.served_at) {
            (StopAction::Collect, Some(start)) => Some(start + w.service),
            (StopAction::Collect, None) => {
                let mut start = at.arrived.max(w.ready_at);
                if let Some(max) = w.max_wait {
                    start = start.min(at.arrived + max);
                }
                Some(start.max(self.t))
            }
            _ => Some(self.t),
        }
    }

    /// The collection [`Need::Collect`] asked for: done (`ok`) at the
    /// model's time, or to be tried again from `now`.
    pub fn collected(&mut self, ok: bool, now: f64) {
        let (Some(w), Some(at)) = (self.waypoints.front().copied(), self.stop.as_mut()) else { return };
        if !ok {
            self.t = self.t.max(now);
            self.on_time = false;
            return;
        }
        at.served_at = Some(self.t);
        let Node::Sink(sink) = w.node else { return };
        let arrived = at.arrived;
        let s = &self.p.sinks[sink];
        let wait = self.t - arrived;
        let late = (arrived - w.ready_at).max(0.0);
        if w.max_wait.is_some_and(|m| w.ready_at - arrived > m + EPS) {
            self.violate(VIOLATION_WAITING);
        }
        if w.latest.is_some_and(|l| arrived > l + EPS) {
            self.violate(VIOLATION_LATENESS);
        }
        if self.p.uavs[self.u].memory.is_some_and(|m| self.carried_bytes() >= m) {
            self.violate(VIOLATION_MEMORY);
        }
        let weights = &self.p.weights;
        let cost = weights.alpha * wait + weights.beta * late + weights.gamma * s.energy;
        *self.saved.conformance.realised.entry(self.round).or_default() += cost;
        self.last_collected = sink as i32;
        self.phase = UavPhase::Waiting;
    }

    /// The delivery [`Need::Deliver`] asked for: all acknowledged (`ok`),
    /// or to be tried again from `now`.
    pub fn delivered(&mut self, ok: bool, now: f64) {
        if !ok {
            self.t = self.t.max(now);
            self.on_time = false;
            return;
        }
        self.waypoints.pop_front();
        self.stop = None;
        self.energy_used = 0.0;
        self.phase = UavPhase::Idle;
    }
}

#[cfg(test)]
mod tests;
