//! The UAV agent process (`datamule uav --index U`): flies its assignment
//! kinematically at a fixed tick (straight legs at the scenario speed),
//! publishes telemetry at a fixed rate, collects at each sink
//! (request-response), delivers at its base and drops its copies only
//! after the ledger's ack. Battery use is integrated and reset when it lands
//! and delivers (recharge); memory limits are passed to each sink.
//!
//! A newer assignment replaces the current one; the UAV first finishes the
//! leg it is on (the planner plans from the leg's end). Its position is saved
//! in the run directory at every stop, so a restarted agent resumes where
//! its predecessor last stood; what that one carried is lost with it and
//! handed out again by the sinks after their lease.
//!
//! Deliberately simple: legs are straight lines between waypoints, so a
//! base-to-sink leg that P routes over another sink is flown direct.

use std::time::{Duration, Instant};

use datamule_planner::model::{Node, Pos, Problem};
use datamule_runtime::abi::allocator_to_uav::Assignment;
use datamule_runtime::abi::uav_to_allocator::{Telemetry, UavPhase};
use datamule_runtime::abi::uav_to_ledger::{Delivery, DeliveryAck};
use datamule_runtime::abi::uav_to_sink::{CollectBatch, CollectRequest};
use datamule_runtime::abi::{Header, Reading, MAX_BATCH, NO_NODE};
use datamule_runtime::allocator::{node_from_wire, node_to_wire};
use datamule_runtime::clock::SimClock;
use datamule_runtime::ipc::{self, IpcError};
use datamule_runtime::rundir::{read_json, write_json, RunDir, RunDirError};
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// How long to wait for a sink's or the ledger's answer before retrying.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

#[derive(Debug, Error)]
pub enum UavRunError {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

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

#[derive(Debug, Clone, Copy, PartialEq)]
enum Waypoint {
    Collect { sink: usize, ready_at: f64 },
    Pass(Node),
    Land(usize),
}

struct Ports {
    node: iceoryx2::node::Node<ipc::Ipc>,
    telemetry: Publisher<ipc::Ipc, Telemetry, ()>,
    assignments: Subscriber<ipc::Ipc, Assignment, ()>,
    deliver: Client<ipc::Ipc, Delivery, (), DeliveryAck, ()>,
    wake: Listener<ipc::Ipc>,
    wake_allocator: Notifier<ipc::Ipc>,
    wake_ledger: Notifier<ipc::Ipc>,
    /// One collection client and wake-up per sink process, opened at start
    /// so memory does not grow as the UAV meets new sinks.
    collect: Vec<CollectClient>,
    wake_sinks: Vec<Notifier<ipc::Ipc>>,
}

type CollectClient = Client<ipc::Ipc, CollectRequest, (), CollectBatch, ()>;

struct Agent<'a> {
    u: usize,
    p: &'a Problem,
    clock: SimClock,
    per_proc: usize,
    dir: RunDir,
    pos: Pos,
    at: Option<Node>,
    leg: Option<(Node, Node)>,
    waypoints: Vec<Waypoint>,
    epoch: u64,
    /// When the assignment of `epoch` arrived (wall ns).
    epoch_recv_ns: u64,
    done: u32,
    last_collected: i32,
    energy_used: f64,
    carried: Vec<Reading>,
    phase: UavPhase,
    stamp: datamule_runtime::clock::Stamper,
    saved: UavSaved,
    last_tick: Instant,
    last_telemetry: Instant,
}

impl Agent<'_> {
    fn header(&mut self) -> Header {
        self.stamp.stamp()
    }

    fn carried_bytes(&self) -> u64 {
        self.carried.iter().map(|r| r.bytes as u64).sum()
    }

    fn telemetry(&mut self, ports: &Ports) {
        let (from, to, remaining) = match (self.at, self.leg) {
            (None, Some((a, b))) => {
                (node_to_wire(self.p, a), node_to_wire(self.p, b), (self.p.pos(b) - self.pos).norm())
            }
            _ => (NO_NODE, NO_NODE, 0.0),
        };
        let t = Telemetry {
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
        };
        let _ = ports.telemetry.send_copy(t);
        let _ = ports.wake_allocator.notify();
        self.last_telemetry = Instant::now();
    }

    fn save(&mut self) {
        self.saved.at = self.at.map_or(self.saved.at, |n| node_to_wire(self.p, n));
        self.saved.energy_used = self.energy_used;
        self.saved.carried = self.carried.iter().map(|r| (r.sink, r.seq)).collect();
        if let Err(e) = write_json(&self.dir.uav_state(self.u), &self.saved) {
            eprintln!("uav {}: cannot save state: {e}", self.u);
        }
    }

    /// Take a newer assignment.
    fn assign(&mut self, a: &Assignment) {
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
        self.epoch_recv_ns = datamule_runtime::clock::wall_ns();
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

    fn target(&self) -> Option<Node> {
        self.waypoints.first().map(|w| match *w {
            Waypoint::Collect { sink, .. } => Node::Sink(sink),
            Waypoint::Pass(n) => n,
            Waypoint::Land(b) => Node::Base(b),
        })
    }

    /// Advance the kinematics by one tick; returns a reached waypoint.
    fn fly(&mut self) -> Option<Waypoint> {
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

/// Wait for answers to one request, keeping telemetry going; None on
/// timeout or termination.
fn await_answers<Q: std::fmt::Debug + ZeroCopySend, R: std::fmt::Debug + ZeroCopySend + Copy>(
    agent: &mut Agent<'_>,
    ports: &Ports,
    pending: &iceoryx2::pending_response::PendingResponse<ipc::Ipc, Q, (), R, ()>,
    done: impl Fn(&R) -> bool,
) -> Option<Vec<R>> {
    let start = Instant::now();
    let mut out = Vec::new();
    let period = Duration::from_secs_f64(1.0 / 10.0);
    let take = |out: &mut Vec<R>| {
        while let Ok(Some(r)) = pending.receive() {
            let r = *r.payload();
            out.push(r);
            if done(&r) {
                return true;
            }
        }
        false
    };
    // A server that answers at once is caught spinning, without a wake-up
    // on either side (`datamule bench --only answer`).
    if ipc::spin_for(ipc::ANSWER_SPIN, || take(&mut out)) {
        return Some(out);
    }
    while start.elapsed() < ANSWER_TIMEOUT {
        if take(&mut out) {
            return Some(out);
        }
        if ports.node.wait(Duration::ZERO).is_err() {
            return None;
        }
        let _ = ports.wake.timed_wait(|_| {}, Duration::from_millis(5));
        if agent.last_telemetry.elapsed() >= period {
            agent.telemetry(ports);
        }
    }
    None
}

fn collect(agent: &mut Agent<'_>, ports: &Ports, sink: usize) -> bool {
    let k = sink / agent.per_proc;
    let (Some(client), Some(wake)) = (ports.collect.get(k), ports.wake_sinks.get(k)) else { return false };
    let max_bytes = agent.p.uavs[agent.u].memory.map_or(u64::MAX, |m| m.saturating_sub(agent.carried_bytes()));
    let req = CollectRequest { header: agent.header(), uav: agent.u as u32, sink: sink as u32, max_bytes };
    let Ok(pending) = client.send_copy(req) else { return false };
    let _ = wake.notify();
    let Some(batches) = await_answers(agent, ports, &pending, |b: &CollectBatch| b.more == 0) else { return false };
    for b in batches {
        if b.status != 0 || b.sink as usize != sink {
            continue;
        }
        let n = (b.count as usize).min(MAX_BATCH);
        agent.carried.extend(b.readings[..n].iter().filter(|r| r.sink as usize == sink && r.seq > 0));
    }
    true
}

fn deliver(agent: &mut Agent<'_>, ports: &Ports, base: usize) -> bool {
    while !agent.carried.is_empty() {
        let n = agent.carried.len().min(MAX_BATCH);
        let mut d = Delivery {
            header: agent.header(),
            uav: agent.u as u32,
            base: base as u32,
            count: n as u32,
            ..Delivery::default()
        };
        d.readings[..n].copy_from_slice(&agent.carried[..n]);
        let pending = match ports.deliver.send_copy(d) {
            Ok(p) => p,
            Err(e) => {
                eprintln!("uav {}: delivery not sent: {e:?}", agent.u);
                return false;
            }
        };
        let _ = ports.wake_ledger.notify();
        let Some(acks) = await_answers(agent, ports, &pending, |_| true) else {
            eprintln!("uav {}: no delivery ack within {ANSWER_TIMEOUT:?}", agent.u);
            return false;
        };
        match acks.first() {
            Some(a) if a.status == 0 => {
                agent.saved.delivered += a.accepted as u64;
                agent.saved.duplicates += a.duplicates as u64;
                agent.carried.drain(..n);
            }
            _ => return false,
        }
    }
    true
}

/// Run UAV `u` until SIGTERM.
pub fn run(dir: &RunDir, u: usize, incarnation: u32) -> Result<(), UavRunError> {
    let info = dir.read_info()?;
    let (scenario, cfg) = dir.scenario(&info)?;
    let p = &scenario.problem;
    let config = ipc::run_config(&info.prefix)?;
    let node = ipc::node(&config, &format!("uav-{u}-{incarnation}"))?;
    let deliver_f = ipc::open_rr::<Delivery, DeliveryAck>(&node, ipc::DELIVER)?;
    let mut collect = Vec::new();
    let mut wake_sinks = Vec::new();
    for k in 0..info.sink_procs {
        let name = ipc::collect_service(k);
        let f = ipc::open_rr::<CollectRequest, CollectBatch>(&node, &name)?;
        collect.push(f.client_builder().create().map_err(|e| IpcError {
            action: "be a client of",
            service: name.clone(),
            detail: format!("{e:?}"),
        })?);
        wake_sinks.push(ipc::notifier(&node, &ipc::wake_sinks(k))?);
    }
    let ports = Ports {
        collect,
        wake_sinks,
        telemetry: ipc::publisher(&ipc::open_pubsub::<Telemetry>(&node, ipc::TELEMETRY)?, ipc::TELEMETRY)?,
        assignments: ipc::subscriber(&ipc::open_pubsub::<Assignment>(&node, ipc::ASSIGNMENT)?, ipc::ASSIGNMENT)?,
        deliver: deliver_f.client_builder().create().map_err(|e| IpcError {
            action: "be a client of",
            service: ipc::DELIVER.into(),
            detail: format!("{e:?}"),
        })?,
        wake: ipc::listener(&node, &ipc::wake_uav(u))?,
        wake_allocator: ipc::notifier(&node, ipc::WAKE_ALLOCATOR)?,
        wake_ledger: ipc::notifier(&node, ipc::WAKE_LEDGER)?,
        node,
    };
    let control = ipc::subscriber(
        &ipc::open_pubsub::<datamule_runtime::abi::supervisor_to_all::Control>(&ports.node, ipc::CONTROL)?,
        ipc::CONTROL,
    )?;
    println!("{}", datamule_runtime::READY_LINE);
    let Some(start) = ipc::await_start(&ports.node, &control, &ports.wake) else { return Ok(()) };
    let saved: UavSaved =
        read_json(&dir.uav_state(u)).unwrap_or(UavSaved { at: p.uavs[u].base as i32, ..UavSaved::default() });
    let at = node_from_wire(p, saved.at).unwrap_or(Node::Base(p.uavs[u].base));
    let mut agent = Agent {
        u,
        p,
        clock: SimClock { epoch_ns: start.epoch_ns, scale: start.scale },
        per_proc: cfg.sinks_per_process,
        dir: dir.clone(),
        pos: p.pos(at),
        at: Some(at),
        leg: None,
        waypoints: Vec::new(),
        epoch: 0,
        epoch_recv_ns: 0,
        done: 0,
        last_collected: -1,
        energy_used: saved.energy_used,
        carried: Vec::new(),
        phase: if matches!(at, Node::Base(_)) { UavPhase::Idle } else { UavPhase::Waiting },
        stamp: datamule_runtime::clock::Stamper::new(
            u as u32,
            incarnation,
            SimClock { epoch_ns: start.epoch_ns, scale: start.scale },
        ),
        saved: UavSaved { carried: Vec::new(), ..saved },
        last_tick: Instant::now(),
        last_telemetry: Instant::now(),
    };
    agent.save();
    let waitset = WaitSetBuilder::new().create::<ipc::Ipc>().map_err(|e| ipc::wait_error(&e))?;
    let wake_guard = waitset.attach_notification(&ports.wake).map_err(|e| ipc::wait_error(&e))?;
    let _tick = waitset.attach_interval(Duration::from_millis(cfg.tick_ms)).map_err(|e| ipc::wait_error(&e))?;
    let telemetry_period = Duration::from_secs_f64(1.0 / cfg.telemetry_hz);
    agent.telemetry(&ports);
    loop {
        let mut woke = false;
        let result = waitset.wait_and_process_once(|id| {
            woke |= id.has_event_from(&wake_guard);
            CallbackProgression::Continue
        });
        match result {
            Ok(r) if ipc::should_stop(&ports.node, &r) => break,
            Ok(_) => {}
            Err(e) => return Err(ipc::wait_error(&e).into()),
        }
        if woke {
            let _ = ports.wake.try_wait(|_| {});
        }
        while let Ok(Some(a)) = ports.assignments.receive() {
            agent.assign(a.payload());
        }
        step(&mut agent, &ports);
        if agent.last_telemetry.elapsed() >= telemetry_period {
            agent.telemetry(&ports);
        }
    }
    agent.save();
    Ok(())
}

/// One tick of the state machine: fly, and act at a reached waypoint.
fn step(agent: &mut Agent<'_>, ports: &Ports) {
    let Some(reached) = agent.fly() else {
        if agent.waypoints.is_empty() && matches!(agent.at, Some(Node::Base(_))) {
            agent.phase = UavPhase::Idle;
        }
        return;
    };
    match reached {
        Waypoint::Pass(Node::Base(base)) if !agent.carried.is_empty() => {
            // Passing over a base with readings on board: deliver them.
            agent.phase = UavPhase::Delivering;
            if deliver(agent, ports, base) {
                agent.waypoints.remove(0);
                agent.energy_used = 0.0;
                agent.save();
                agent.telemetry(ports);
            }
        }
        Waypoint::Pass(_) => {
            agent.waypoints.remove(0);
            agent.save();
        }
        Waypoint::Collect { sink, ready_at } => {
            if agent.clock.now() < ready_at {
                agent.phase = UavPhase::Waiting;
                return;
            }
            if collect(agent, ports, sink) {
                agent.waypoints.remove(0);
                agent.done += 1;
                agent.last_collected = sink as i32;
                agent.phase = UavPhase::Flying;
                agent.save();
                agent.telemetry(ports);
            }
        }
        Waypoint::Land(base) => {
            agent.phase = UavPhase::Delivering;
            if deliver(agent, ports, base) {
                agent.waypoints.remove(0);
                agent.energy_used = 0.0;
                agent.phase = UavPhase::Idle;
                agent.save();
                agent.telemetry(ports);
            }
        }
    }
}
