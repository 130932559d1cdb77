//! The UAV agent's flight model, without IPC: it flies the node path of its
//! assignment over P in scenario time, exactly (a tick's time left after
//! reaching a node is carried into the next leg), waits for data no longer
//! than the plan allows, spends the transfer time at each collection,
//! keeps its battery and memory, and keeps the books of what it flew
//! against what was planned. The process loop ([`crate::process`]) does
//! the talking: [`Agent::advance`] says when a collection or a delivery is
//! due, and the loop reports back how it went.

use std::collections::{BTreeMap, VecDeque};
use std::time::Instant;

use datamule_planner::model::{Node, Pos, Problem};
use datamule_wire::abi::allocator_to_uav::{Assignment, Stop, StopAction};
use datamule_wire::abi::uav_to_allocator::{
    Telemetry, UavPhase, VIOLATION_BATTERY, VIOLATION_LATENESS, VIOLATION_MEMORY, VIOLATION_WAITING,
};
use datamule_wire::abi::{Header, Reading, NO_NODE};
use datamule_wire::clock::{epoch_possible, mono_ns, SimClock, Stamper};
use datamule_wire::nodes::{node_from_wire, node_to_wire};
use datamule_wire::rundir::{write_json, RunDir};
use serde::{Deserialize, Serialize};

/// Slack on bound checks, scenario minutes (the planner's own tolerance).
const EPS: f64 = 1e-6;

/// Flown against planned, kept across restarts (in [`UavSaved`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Conformance {
    /// Flight energy of the legs flown, as planned (each leg's planned
    /// length times the UAV's rate) and as flown.
    pub energy_planned: f64,
    pub energy_flown: f64,
    /// Flown minus planned arrival at each collection and landing this
    /// incarnation, scenario minutes (in memory; every one is also appended
    /// to `RUN_DIR/state/uav-U-arrivals.txt`, which the summary reads, so
    /// the saved state does not grow with the run).
    #[serde(skip)]
    pub arrival_deviation: Vec<f64>,
    /// Bounds not kept: waiting, lateness, battery, memory.
    pub violations: [u64; 4],
    /// Realised cost (Eq. 1 terms of what was flown: flight energy, alpha
    /// times waiting, beta times lateness, gamma times e_i) per round.
    pub realised: BTreeMap<u32, f64>,
}

/// A reading on board: its metadata (as the sink sealed it) and its
/// payload, copied out of the sink's message into the UAV's own memory.
#[derive(Debug, Clone, PartialEq)]
pub struct Carried {
    pub reading: Reading,
    pub payload: Box<[u8]>,
}

/// What a UAV leaves in the run directory.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UavSaved {
    /// Last node it stood at (wire encoding).
    pub at: i32,
    pub energy_used: f64,
    /// Readings on board when it stopped (written on SIGTERM): sink, seq,
    /// payload bytes.
    pub carried: Vec<(u32, u64, u64)>,
    pub delivered: u64,
    pub duplicates: u64,
    /// Assignments refused (a past epoch, unknown nodes, non-finite times,
    /// a path that does not follow P); those addressed to another UAV are
    /// simply not ours.
    #[serde(default)]
    pub dropped_messages: u64,
    #[serde(default)]
    pub conformance: Conformance,
}

/// A stop of the path being flown (an assignment's [`Stop`], checked).
///
/// [`Stop`]: datamule_wire::abi::allocator_to_uav::Stop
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
pub struct Agent<'a> {
    pub u: usize,
    pub p: &'a Problem,
    pub clock: SimClock,
    pub per_proc: usize,
    pub dir: RunDir,
    pub pos: Pos,
    pub at: Option<Node>,
    /// The leg flown: from, to.
    pub leg: Option<(Node, Node)>,
    /// Scenario time up to which the flight model has run.
    pub t: f64,
    pub waypoints: VecDeque<Waypoint>,
    stop: Option<AtStop>,
    /// After a collection the UAV stays until then, whatever it is assigned.
    hold_until: f64,
    /// Planned length of the leg being flown.
    leg_planned_m: f64,
    pub epoch: u64,
    pub round: u32,
    /// Stops in the path of `epoch`.
    path_len: u32,
    /// Flown on time so far under `epoch`: every arrival the planned one
    /// (telemetry's `path_index` says so, and the allocator then plans from
    /// the plan's own timeline).
    pub on_time: bool,
    /// When the assignment of `epoch` arrived (wall ns).
    pub epoch_recv_ns: u64,
    pub done: u32,
    pub last_collected: i32,
    pub energy_used: f64,
    pub carried: Vec<Carried>,
    pub phase: UavPhase,
    pub stamp: Stamper,
    pub saved: UavSaved,
    /// This incarnation's violations, for telemetry.
    pub violations: [u32; 4],
    /// Every node reached, in order, when set (tests and debugging).
    pub trace: Option<Vec<Node>>,
    /// Where arrival deviations are appended.
    arrivals: Option<std::fs::File>,
    /// Assignments read while a hand-over was being answered, with the
    /// scenario and wall time they were read: taken in order once it ends
    /// ([`Agent::take_heard`]).
    heard: VecDeque<(Box<Assignment>, f64, u64)>,
    pub last_telemetry: Instant,
}

impl<'a> Agent<'a> {
    /// A UAV standing at `at` at scenario time `t`.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        u: usize,
        p: &'a Problem,
        clock: SimClock,
        per_proc: usize,
        dir: RunDir,
        at: Node,
        stamp: Stamper,
        saved: UavSaved,
    ) -> Self {
        Agent {
            u,
            p,
            clock,
            per_proc,
            dir,
            pos: p.pos(at),
            at: Some(at),
            leg: None,
            t: clock.now(),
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
            stamp,
            saved: UavSaved { carried: Vec::new(), ..saved },
            violations: [0; 4],
            trace: None,
            arrivals: None,
            heard: VecDeque::new(),
            last_telemetry: Instant::now(),
        }
    }

    pub fn header(&mut self) -> Header {
        self.stamp.stamp()
    }

    /// Payload bytes on board: what its memory limit counts.
    pub fn carried_bytes(&self) -> u64 {
        self.carried.iter().map(|c| c.payload.len() as u64).sum()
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
            path_index: self.path_index(),
            leg_remaining_m: remaining,
            energy_used: self.energy_used,
            carried_readings: self.carried.len() as u32,
            _pad2: 0,
            carried_bytes: self.carried_bytes(),
            epoch: self.epoch,
            done: self.done,
            last_collected: self.last_collected,
            epoch_recv_ns: self.epoch_recv_ns,
            at_time: self.t,
            busy_until: self.busy_until(),
            violations: self.violations,
        }
    }

    /// Where it is on its path, if on time: the index of the stop it is at
    /// or flies to (the path's length once all are done); -1 otherwise.
    pub fn path_index(&self) -> i32 {
        let index = match self.waypoints.front() {
            Some(w) => w.index,
            None => Some(self.path_len),
        };
        match index {
            Some(i) if self.on_time && self.epoch > 0 => i as i32,
            _ => -1,
        }
    }

    /// Where it is in a committed prefix (`Assignment::n_prefix`) of the
    /// path it flies: `Ok(stops passed)` if at one of its stops (or landed
    /// at its end); `Err(true)` if past it (late: the prefix is done);
    /// `Err(false)` if the prefix is not of its path, or it is not on the
    /// path (then it flies the whole new path).
    fn joined(&self, a: &Assignment, n: usize) -> Result<usize, bool> {
        if n == 0 {
            return Err(false);
        }
        if a.commit_from != self.epoch {
            // A prefix of a later epoch it missed (assignments to a UAV busy
            // too long are dropped, not queued): its stops are copies of
            // the ones it flies, so the one it is at is found as is.
            let w = self.waypoints.front().filter(|w| w.index.is_some()).ok_or(false)?;
            let same = |s: &Stop| {
                node_from_wire(self.p, s.node) == Some(w.node)
                    && s.action == w.action as u32
                    && s.arrive.to_bits() == w.arrive.to_bits()
            };
            return a.stops()[..n].iter().position(same).ok_or(false);
        }
        let here = match self.waypoints.front() {
            Some(w) => w.index.ok_or(false)? as usize,
            None => self.path_len as usize,
        };
        let passed = here.checked_sub(a.prefix_from as usize).ok_or(false)?;
        // Landed at the end of its path, which the prefix ends with.
        let to_the_end = a.prefix_from as usize + n >= self.path_len as usize;
        if passed < n || to_the_end {
            Ok(passed.min(n))
        } else {
            Err(true)
        }
    }

    pub fn save(&mut self) {
        self.saved.at = self.at.map_or(self.saved.at, |n| node_to_wire(self.p, n));
        self.saved.energy_used = self.energy_used;
        self.saved.carried =
            self.carried.iter().map(|c| (c.reading.sink, c.reading.seq, c.payload.len() as u64)).collect();
        if let Err(e) = write_json(&self.dir.uav_state(self.u), &self.saved) {
            tracing::warn!("cannot save state: {e}");
        }
    }

    /// Check an assignment's path: known nodes, finite times, each hop a
    /// link of P (or the rest of the leg being flown), collections at
    /// sinks, a landing only at the end and at a base.
    fn checked_path(&self, a: &Assignment) -> Option<VecDeque<Waypoint>> {
        let mut out = VecDeque::with_capacity(a.stops().len());
        let stops = a.stops();
        // The first hop starts where the allocator last knew the UAV to be
        // (it may have moved on since): not checked; the rest must be
        // links of P.
        let mut prev = None;
        for (k, s) in stops.iter().enumerate() {
            let node = node_from_wire(self.p, s.node)?;
            let action = StopAction::from_wire(s.action)?;
            let times = [s.leg_m, s.arrive, s.ready_at, s.service, s.max_wait, s.latest];
            if !times.iter().all(|x| x.is_finite()) || s.leg_m < 0.0 || s.service < 0.0 {
                return None;
            }
            match (action, node) {
                (StopAction::Collect, Node::Sink(_)) | (StopAction::Pass, _) => {}
                (StopAction::Land, Node::Base(_)) if k + 1 == stops.len() => {}
                _ => return None,
            }
            // A hop flies straight: its planned length is the distance,
            // and that is the distance over P (a shortest path of its own).
            if let Some(from) = prev {
                let direct = (self.p.pos(node) - self.p.pos(from)).norm();
                let tol = 1e-6 * direct.max(1.0);
                if (direct - s.leg_m).abs() > tol || self.p.metric.dist(from, node) > direct + tol {
                    return None;
                }
            }
            prev = Some(node);
            out.push_back(Waypoint {
                node,
                action,
                leg_m: s.leg_m,
                arrive: s.arrive,
                ready_at: s.ready_at,
                service: s.service,
                max_wait: (s.max_wait >= 0.0).then_some(s.max_wait),
                latest: (s.latest >= 0.0).then_some(s.latest),
                planned: true,
                index: Some(k as u32),
            });
        }
        Some(out)
    }

    /// An assignment read while the UAV cannot act on it (waiting for a
    /// hand-over's answer).
    pub fn hear(&mut self, a: &Assignment) {
        // (Every UAV's assignments come on one service: keep only its own.)
        if a.uav as usize == self.u {
            self.heard.push_back((Box::new(*a), self.clock.now(), mono_ns()));
        }
    }

    /// Take the assignments heard, each at the time it was read: the flight
    /// model runs up to then under the plan it had (stopping at a hand-over
    /// due on the way), so the outcome is that of taking it at once.
    pub fn take_heard(&mut self) {
        while let Some((a, t, wall)) = self.heard.pop_front() {
            let _ = self.advance(t);
            self.assign_read(&a, t, wall);
        }
    }

    /// Take a newer assignment, received now at scenario time `now` (the
    /// model has run up to about then).
    pub fn assign(&mut self, a: &Assignment, now: f64) {
        self.assign_read(a, now, mono_ns());
    }

    /// Take a newer assignment, read at scenario time `now`, monotonic
    /// time `read_ns`.
    fn assign_read(&mut self, a: &Assignment, now: f64, read_ns: u64) {
        if a.uav as usize != self.u {
            return;
        }
        if a.epoch < self.epoch || !epoch_possible(a.epoch, read_ns) {
            self.saved.dropped_messages += 1;
            return;
        }
        if a.epoch == self.epoch {
            // A re-send of the assignment being flown.
            return;
        }
        let Some(mut path) = self.checked_path(a) else {
            self.saved.dropped_messages += 1;
            return;
        };
        // A committed prefix of the path it flies: it goes on from where it
        // is, exactly as planned (the prefix stops it has passed are done).
        // Late past the prefix, it skips it (done as well): what follows
        // was planned from its end, so it is off plan.
        let n_prefix = (a.n_prefix as usize).min(path.len());
        let joined = self.joined(a, n_prefix);
        let late = joined == Err(true);
        let skip = match joined {
            Ok(passed) => passed,
            Err(true) => n_prefix,
            Err(false) => 0,
        };
        let done = path.drain(..skip).filter(|w| w.action == StopAction::Collect).count() as u32;
        // Joined, it is as much on time as it was.
        if joined.is_err() {
            self.on_time = !late;
        }
        let joined = joined.ok();
        tracing::debug!(
            epoch = a.epoch,
            n_prefix,
            ?joined,
            late,
            was = self.epoch,
            commit_from = a.commit_from,
            at = ?self.at,
            front = ?self.waypoints.front().map(|w| w.index),
            "assignment"
        );
        // In flight, the leg is finished first: the plan starts at its end.
        if let (None, Some((_, to))) = (self.at, self.leg) {
            if path.front().is_none_or(|w| w.node != to) {
                let rest = (self.p.pos(to) - self.pos).norm();
                let arrive = self.t + rest / self.p.uavs[self.u].speed;
                path.push_front(Waypoint::hop(to, StopAction::Pass, rest, arrive, true));
            }
        }
        if let Some(here) = self.at {
            // Standing at a node: a path that starts there starts here (a
            // joined path's first stop is the one it is at).
            if joined.is_none() && path.front().is_some_and(|w| w.node == here && w.action == StopAction::Pass) {
                path.pop_front();
            }
            // The transfer time of a collection is spent whatever comes next.
            if let Some(AtStop { served_at: Some(start), .. }) = self.stop {
                let service = self.waypoints.front().map_or(0.0, |w| w.service);
                self.hold_until = self.hold_until.max(start + service);
            }
            match path.front() {
                Some(first) if first.node != here => {
                    // Leaving, free: no earlier than it hears of the plan
                    // (a stop it stood at is left at once, the rest of its
                    // transfer time spent).
                    if self.busy_until() < 0.0 {
                        self.t = self.t.max(now);
                    }
                    self.stop = None;
                    // It leaves when the plan says ([`Agent::advance`]; it
                    // is planned to leave a little after the plan is made,
                    // so its times hold), unless it heard of it too late.
                    let leave = first.arrive - first.leg_m / self.p.uavs[self.u].speed;
                    if first.planned && leave < self.t - EPS {
                        self.on_time = false;
                    }
                }
                Some(_) => {}
                None => self.stop = None,
            }
        }
        self.epoch = a.epoch;
        self.round = a.round;
        self.path_len = a.n_stops;
        self.epoch_recv_ns = read_ns;
        self.done = done;
        self.waypoints = path;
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
    /// landing base, or the nearest, over P.
    fn divert_home(&mut self) {
        let here = self.at.unwrap_or(Node::Base(self.p.uavs[self.u].base));
        let land = self.waypoints.iter().rev().find(|w| w.action == StopAction::Land).map(|w| w.node);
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
            self.log_arrival(d);
        }
    }

    /// Append a deviation to the run directory's record (opened at first
    /// use; a directory without `state/`, as in unit tests, records none).
    fn log_arrival(&mut self, d: f64) {
        use std::io::Write;
        if self.arrivals.is_none() {
            let path = self.dir.uav_arrivals(self.u);
            self.arrivals = std::fs::OpenOptions::new().create(true).append(true).open(path).ok();
        }
        if let Some(f) = &mut self.arrivals {
            if let Err(e) = writeln!(f, "{d}") {
                tracing::warn!("cannot record an arrival: {e}");
            }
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
mod tests {
    use super::*;
    use datamule_allocator::Picture;
    use datamule_planner::scenario::Format;
    use datamule_planner::Scenario;
    use datamule_wire::config::RuntimeConfig;

    /// The tiny network with a sparse P: sinks in a chain, each base linked
    /// to its 2 nearest, so legs pass over other sinks; `extra` goes into
    /// the scenario text (bounds, say).
    fn sparse_tiny(extra: &str) -> Scenario {
        let text = include_str!("../../scenarios/tiny.toml");
        let chain: Vec<String> = (1..8).map(|i| format!("[\"{i}\", \"{}\"]", i + 1)).collect();
        let text =
            text.replace("sink_sink = \"complete\"", &format!("sink_sink = \"none\"\nextra = [{}]", chain.join(", ")));
        let text = text.replace("[links]", &format!("{extra}\n[links]"));
        Scenario::parse(&text, "tiny-sparse", Format::Toml).expect("the sparse variant loads")
    }

    /// The round-start assignments the allocator's picture makes.
    fn assignments(p: &Problem) -> Vec<Assignment> {
        let mut pic = Picture::new(p, 60.0, &RuntimeConfig::default());
        for u in 0..p.uavs.len() {
            pic.on_telemetry(&Telemetry::standing(u as u32, 1, p.uavs[u].base as i32), 0);
        }
        pic.on_tick(0.0, 0);
        pic.plan(0.0, 1_000_000).expect("a round start plans").sent
    }

    fn agent<'a>(p: &'a Problem, u: usize, dir: &std::path::Path) -> Agent<'a> {
        let clock = SimClock { epoch_ns: mono_ns(), scale: 10.0 };
        let at = Node::Base(p.uavs[u].base);
        let mut a =
            Agent::new(u, p, clock, 1, RunDir::new(dir), at, Stamper::new(u as u32, 0, clock), UavSaved::default());
        a.t = 0.0;
        a
    }

    /// Fly `a` in ticks of `tick` scenario minutes, every hand-over answered
    /// at once; the nodes reached, in order.
    fn fly(agent: &mut Agent<'_>, a: &Assignment, tick: f64) -> Vec<Node> {
        agent.assign(a, 0.0);
        agent.trace = Some(Vec::new());
        let mut now = 0.0;
        while !agent.waypoints.is_empty() && now < 10_000.0 {
            now += tick;
            run_to(agent, now);
        }
        agent.trace.take().unwrap_or_default()
    }

    /// On time to the end, the energy and every arrival the planned ones.
    fn assert_flew_as_planned(ag: &Agent<'_>) {
        let c = &ag.saved.conformance;
        assert!(ag.on_time, "UAV {} kept to the plans it was sent", ag.u);
        assert!((c.energy_planned - c.energy_flown).abs() <= 1e-9 * (1.0 + c.energy_flown), "UAV {}", ag.u);
        assert!(c.arrival_deviation.iter().all(|d| d.abs() < 1e-6), "UAV {}: {:?}", ag.u, c.arrival_deviation);
    }

    /// Run the flight model up to `now`, every hand-over answered at once.
    fn run_to(agent: &mut Agent<'_>, now: f64) {
        loop {
            match agent.advance(now) {
                None => break,
                Some(Need::Collect(_)) => agent.collected(true, now),
                Some(Need::Deliver(_)) => agent.delivered(true, now),
            }
        }
    }

    fn temp_dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("datamule-agent-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("a temporary directory");
        d
    }

    #[test]
    fn readings_on_board_at_a_base_without_a_plan_are_delivered_there() {
        let s = sparse_tiny("");
        let p = &s.problem;
        let dir = temp_dir("idle");
        let mut ag = agent(p, 0, &dir);
        assert_eq!(ag.advance(0.5), None, "nothing on board: it stands idle");
        assert_eq!(ag.phase, UavPhase::Idle);
        ag.carried
            .push(Carried { reading: Reading { sink: 0, seq: 1, ..Reading::default() }, payload: vec![7; 8].into() });
        let base = p.uavs[0].base;
        assert_eq!(ag.advance(1.0), Some(Need::Deliver(base)));
        assert_eq!(ag.phase, UavPhase::Delivering, "not idle while it carries readings");
        // A failed delivery is tried again; a done one leaves it idle.
        ag.delivered(false, 1.0);
        assert_eq!(ag.advance(1.5), Some(Need::Deliver(base)));
        ag.carried.clear();
        ag.delivered(true, 1.5);
        assert_eq!(ag.advance(2.0), None);
        assert_eq!(ag.phase, UavPhase::Idle);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn flies_the_assignment_path_exactly_over_a_sparse_p() {
        let s = sparse_tiny("");
        let p = &s.problem;
        let dir = temp_dir("path");
        let mut passes = 0;
        for a in assignments(p) {
            let stops: Vec<Node> = a.stops().iter().map(|s| node_from_wire(p, s.node).unwrap()).collect();
            passes += a.stops().iter().filter(|s| s.action == StopAction::Pass as u32).count();
            // Coarse ticks: reaching a node mid-tick carries the rest on.
            let mut ag = agent(p, a.uav as usize, &dir);
            let flown = fly(&mut ag, &a, 0.37);
            assert_eq!(flown, stops, "UAV {}: flown path against the assignment's", a.uav);
            let c = &ag.saved.conformance;
            assert!((c.energy_flown - a.planned_energy).abs() <= 1e-9 * (1.0 + a.planned_energy), "UAV {}", a.uav);
            assert!((c.energy_planned - c.energy_flown).abs() <= 1e-9 * (1.0 + c.energy_flown));
            assert!(c.arrival_deviation.iter().all(|d| d.abs() < 1e-9), "UAV {}: {:?}", a.uav, c.arrival_deviation);
            assert_eq!(c.violations, [0; 4]);
        }
        assert!(passes > 0, "a sparse P makes some UAV pass over sinks");
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn keeps_w_zero_and_says_so_when_it_cannot() {
        let s = sparse_tiny("[bounds]\nmax_wait = 0.0\n");
        let p = &s.problem;
        let dir = temp_dir("wait");
        for a in assignments(p) {
            let mut ag = agent(p, a.uav as usize, &dir);
            fly(&mut ag, &a, 0.05);
            assert_eq!(ag.saved.conformance.violations[VIOLATION_WAITING], 0, "UAV {}", a.uav);
        }
        // An assignment that arrives a minute before the data is mature,
        // with W = 0: the UAV collects on arrival, no waiting, and counts
        // the broken bound.
        let mut a = assignments(p).into_iter().find(|a| a.n_collect > 0).expect("someone collects");
        let k = a.stops().iter().position(|s| s.action == StopAction::Collect as u32).unwrap();
        a.path[k].ready_at = a.path[k].arrive + 1.0;
        let mut ag = agent(p, a.uav as usize, &dir);
        fly(&mut ag, &a, 0.05);
        assert_eq!(ag.saved.conformance.violations[VIOLATION_WAITING], 1);
        assert!(ag.saved.conformance.arrival_deviation.iter().all(|d| d.abs() < 1e-9));
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn refuses_a_path_that_leaves_p() {
        let s = sparse_tiny("");
        let p = &s.problem;
        let dir = temp_dir("refuse");
        let mut a = assignments(p).into_iter().find(|a| a.n_stops > 2).expect("a route of some length");
        // Skip a node: the hop is no longer a link of P.
        let n = a.n_stops as usize;
        a.path.copy_within(2..n, 1);
        a.n_stops -= 1;
        let mut ag = agent(p, a.uav as usize, &dir);
        ag.assign(&a, 0.0);
        assert!(ag.waypoints.is_empty() && ag.saved.dropped_messages == 1 && ag.epoch == 0);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_battery_short_of_the_next_collection_flies_home_and_says_so() {
        let s = sparse_tiny("");
        let mut p = s.problem.clone();
        let a = assignments(&p).into_iter().find(|a| a.n_collect > 0).expect("someone collects");
        let u = a.uav as usize;
        // Enough to fly home from the base, not to go collecting.
        p.uavs[u].battery = Some(1.0);
        let dir = temp_dir("battery");
        let mut ag = agent(&p, u, &dir);
        let flown = fly(&mut ag, &a, 0.1);
        assert_eq!(ag.saved.conformance.violations[VIOLATION_BATTERY], 1);
        assert!(ag.waypoints.is_empty(), "it ends its way home");
        assert!(matches!(ag.at, Some(Node::Base(_))), "at a base: {flown:?}");
        assert_eq!(ag.done, 0, "nothing collected");
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_replan_in_flight_joins_the_committed_prefix_and_flies_exactly_as_planned() {
        // Fresh data weighted heavily: every UAV flies.
        let s = Scenario::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/paper-random-fresh.toml"
        )))
        .expect("the shipped scenario loads");
        let p = &s.problem;
        let dir = temp_dir("join");
        // A long dispatch lead (20 scenario minutes): the prefix runs through
        // several collections and the landing, and the new route leaves the
        // base when the plan says.
        let cfg = RuntimeConfig {
            uav_silence_ms: 1_000,
            resend_margin: 1.0,
            dispatch_lead_ms: 2_000.0,
            ..RuntimeConfig::default()
        };
        let mut pic = Picture::new(p, 60.0, &cfg);
        let mut agents: Vec<Agent<'_>> = (0..p.uavs.len()).map(|u| agent(p, u, &dir)).collect();
        for ag in &mut agents {
            pic.on_telemetry(&ag.telemetry(), 0);
        }
        pic.on_tick(0.0, 0);
        let first = pic.plan(0.0, 1_000_000).expect("a round start plans").sent;
        for a in &first {
            agents[a.uav as usize].assign(a, 0.0);
        }
        // Fly until every route is under way, reporting as a UAV does.
        let tick = 0.37;
        let mid = first.iter().filter_map(|a| a.stops().first().map(|s| s.arrive)).fold(0.0, f64::max) + 0.5;
        let mut now = 0.0;
        while now < mid {
            now += tick;
            for ag in &mut agents {
                run_to(ag, now);
            }
        }
        let wall = 2_000_000_000;
        for ag in agents.iter_mut().skip(1) {
            let t = ag.telemetry();
            assert!(t.path_index >= 0 || ag.waypoints.is_empty(), "UAV {} flies its plan on time", ag.u);
            pic.on_telemetry(&t, wall);
        }
        // UAV 0 falls silent: its sinks go to the others, whose routes are
        // repaired from where their plans have them.
        pic.on_tick(now, wall);
        let again = pic.plan(now, wall).expect("a lost UAV re-plans").sent;
        assert!(again.iter().any(|a| a.n_prefix > 0), "a re-plan in flight keeps a committed prefix");
        for a in &again {
            agents[a.uav as usize].assign(a, now);
            assert_eq!(agents[a.uav as usize].epoch, a.epoch, "UAV {} takes it", a.uav);
        }
        while agents.iter().skip(1).any(|ag| !ag.waypoints.is_empty()) && now < 10_000.0 {
            now += tick;
            for ag in agents.iter_mut().skip(1) {
                run_to(ag, now);
            }
        }
        for ag in agents.iter().skip(1) {
            assert_flew_as_planned(ag);
        }
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_prefix_from_an_epoch_it_missed_is_joined_at_the_stop_it_is_at() {
        let s = sparse_tiny("");
        let p = &s.problem;
        let dir = temp_dir("missed");
        let a = assignments(p).into_iter().max_by_key(|a| a.n_stops).expect("some route");
        let mut ag = agent(p, a.uav as usize, &dir);
        ag.assign(&a, 0.0);
        ag.trace = Some(Vec::new());
        // Fly until two stops are behind it.
        let mut now = 0.0;
        while ag.waypoints.front().and_then(|w| w.index).is_some_and(|i| i < 2) {
            now += 0.05;
            run_to(&mut ag, now);
        }
        let j = ag.waypoints.front().and_then(|w| w.index).expect("on its path") as usize;
        assert!(ag.on_time && j + 1 < a.n_stops as usize, "under way on time, stop {j}");
        // The allocator made epoch +1 (never heard) and then +2, whose
        // prefix is copied from +1: the stops from one it has passed on.
        let mut c = Assignment { epoch: a.epoch + 2, commit_from: a.epoch + 1, ..a };
        let rest = &a.stops()[j - 1..];
        c.path[..rest.len()].copy_from_slice(rest);
        c.n_stops = rest.len() as u32;
        c.n_prefix = rest.len() as u32;
        c.prefix_from = 7;
        ag.assign(&c, now);
        assert_eq!(ag.epoch, c.epoch, "it takes the plan");
        assert_eq!(ag.waypoints.front().and_then(|w| w.index), Some(1), "joined at the stop it flies to");
        while !ag.waypoints.is_empty() && now < 10_000.0 {
            now += 0.05;
            run_to(&mut ag, now);
        }
        let flown = ag.trace.take().unwrap_or_default();
        let planned: Vec<Node> = a.stops().iter().map(|s| node_from_wire(p, s.node).unwrap()).collect();
        assert_eq!(flown, planned, "the path as first planned, nothing flown twice");
        assert_flew_as_planned(&ag);
        let _ = std::fs::remove_dir_all(dir);
    }
}
