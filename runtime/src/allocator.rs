//! The central allocator process (`datamule allocator`).
//!
//! It holds the live picture (sink readiness, UAV telemetry, batteries,
//! what each UAV carries) and publishes each UAV's assignment with a plan
//! epoch, planned by the planner's cooperative solver from the UAVs'
//! current positions ([`datamule_planner::PlanState`]). One plan per epoch,
//! so two UAVs are never assigned the same sink in one epoch.
//!
//! It re-plans on events: a round start, a sink collected (readiness or
//! telemetry says so), a UAV reaching a stop or going idle, a UAV silent
//! past its deadline (presumed dead: it is planned as unable to fly, so its
//! sinks go to others), a UAV back after a restart, and the drain phase.
//! Assignments are re-sent while a UAV's telemetry shows an older epoch, so
//! none is lost for good. A restarted allocator rebuilds its picture from
//! the services' history (last readiness of each sink, last telemetry of
//! each UAV) and fresh telemetry; epochs come from the wall clock and so keep
//! rising across restarts.

use std::io::Write;
use std::time::Duration;

use datamule_planner::model::Node;
use datamule_planner::{Cooperative, Location, PlanState, Problem, SinkState, Solver, UavState};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use thiserror::Error;

use crate::abi::allocator_to_uav::Assignment;
use crate::abi::sink_to_allocator::Readiness;
use crate::abi::supervisor_to_all::{Control, Phase};
use crate::abi::uav_to_allocator::Telemetry;
use crate::abi::{Header, WireNode, MAX_ROUTE, MAX_VIA};
use crate::clock::{wall_ns, SimClock};
use crate::ipc::{self, IpcError};
use crate::rundir::{RunDir, RunDirError};

/// How often the allocator checks deadlines, rounds and retransmissions.
const TICK: Duration = Duration::from_millis(50);
/// Re-send an unacknowledged assignment after this long (wall).
const RESEND_NS: u64 = 200_000_000;

#[derive(Debug, Error)]
pub enum AllocatorRunError {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Decode a wire node; None for `NO_NODE` or out of range.
pub fn node_from_wire(p: &Problem, n: WireNode) -> Option<Node> {
    let nb = p.bases.len() as i32;
    match n {
        n if n < 0 => None,
        n if n < nb => Some(Node::Base(n as usize)),
        n if ((n - nb) as usize) < p.sinks.len() => Some(Node::Sink((n - nb) as usize)),
        _ => None,
    }
}

/// Encode a planner node.
pub fn node_to_wire(p: &Problem, n: Node) -> WireNode {
    match n {
        Node::Base(b) => b as WireNode,
        Node::Sink(s) => (p.bases.len() + s) as WireNode,
    }
}

#[derive(Debug, Clone, Default)]
struct UavView {
    last: Option<Telemetry>,
    seen_wall: u64,
    alive: bool,
    /// Last base it was known to stand at (where a dead UAV is planned).
    base: usize,
}

/// The allocator's picture and decisions, fed by messages and time: no
/// IPC inside, so it can be tested and replayed.
#[derive(Debug)]
pub struct Picture<'a> {
    problem: &'a Problem,
    round_minutes: f64,
    silence_ns: u64,
    round: Option<u32>,
    phase: Phase,
    epoch: u64,
    uavs: Vec<UavView>,
    /// Round in which each sink was last collected.
    collected_round: Vec<Option<u32>>,
    readiness: Vec<Option<Readiness>>,
    current: Vec<Option<Assignment>>,
    sent_wall: Vec<u64>,
    dirty: bool,
    /// Receipt time of the readiness that made the picture dirty.
    trigger_wall: Option<u64>,
    /// Malformed or stale messages dropped.
    pub dropped: u64,
}

impl<'a> Picture<'a> {
    pub fn new(problem: &'a Problem, round_minutes: f64, silence_ms: u64) -> Self {
        let nu = problem.uavs.len();
        Picture {
            problem,
            round_minutes,
            silence_ns: silence_ms * 1_000_000,
            round: None,
            phase: Phase::Run,
            epoch: 0,
            uavs: problem.uavs.iter().map(|u| UavView { base: u.base, ..UavView::default() }).collect(),
            collected_round: vec![None; problem.sinks.len()],
            readiness: vec![None; problem.sinks.len()],
            current: vec![None; nu],
            sent_wall: vec![0; nu],
            dirty: false,
            trigger_wall: None,
            dropped: 0,
        }
    }

    fn round_of(&self, t: f64) -> u32 {
        (t / self.round_minutes).floor().max(0.0) as u32
    }

    /// A readiness message.
    pub fn on_readiness(&mut self, r: &Readiness, recv_wall: u64) {
        let Some(slot) = self.readiness.get_mut(r.sink as usize) else {
            self.dropped += 1;
            return;
        };
        if let Some(prev) = slot {
            let same_sender = prev.header.incarnation == r.header.incarnation;
            if same_sender && r.header.seq <= prev.header.seq && prev.header.sender == r.header.sender {
                self.dropped += 1;
                return;
            }
        }
        let changed = slot.is_none_or(|p| p.last_collected_at != r.last_collected_at);
        *slot = Some(*r);
        if r.last_collected_at >= 0.0 && r.last_collected_at.is_finite() {
            let round = self.round_of(r.last_collected_at);
            let s = r.sink as usize;
            if self.collected_round[s].is_none_or(|c| c < round) {
                self.collected_round[s] = Some(round);
            }
        }
        if changed {
            self.mark_dirty(Some(recv_wall));
        }
    }

    /// A telemetry message.
    pub fn on_telemetry(&mut self, t: &Telemetry, recv_wall: u64) {
        let u = t.uav as usize;
        if u >= self.uavs.len() || !t.pos.iter().all(|x| x.is_finite()) || !t.energy_used.is_finite() {
            self.dropped += 1;
            return;
        }
        let view = &mut self.uavs[u];
        let mut replan = !view.alive;
        if let Some(prev) = &view.last {
            let h = &t.header;
            if h.incarnation < prev.header.incarnation
                || (h.incarnation == prev.header.incarnation && h.seq <= prev.header.seq)
            {
                self.dropped += 1;
                return;
            }
            replan |= h.incarnation != prev.header.incarnation || t.done != prev.done || t.phase != prev.phase;
        }
        view.last = Some(*t);
        view.seen_wall = recv_wall;
        view.alive = true;
        if let Some(Node::Base(b)) = node_from_wire(self.problem, t.at) {
            view.base = b;
        }
        if t.last_collected >= 0 && (t.last_collected as usize) < self.collected_round.len() {
            let round = self.round_of(t.header.sim_time);
            let c = &mut self.collected_round[t.last_collected as usize];
            if c.is_none_or(|c| c < round) && replan {
                *c = Some(round);
            }
        }
        if replan {
            self.mark_dirty(None);
        }
    }

    /// The run's phase.
    pub fn on_control(&mut self, c: &Control) {
        let phase = if c.phase == Phase::Drain as u32 { Phase::Drain } else { Phase::Run };
        if phase != self.phase {
            self.phase = phase;
            self.mark_dirty(None);
        }
    }

    fn mark_dirty(&mut self, trigger: Option<u64>) {
        self.dirty = true;
        if let Some(t) = trigger {
            self.trigger_wall.get_or_insert(t);
        }
    }

    /// Time passes: round starts and silent UAVs.
    pub fn on_tick(&mut self, now: f64, wall: u64) {
        let round = self.round_of(now);
        if self.round != Some(round) {
            self.round = Some(round);
            self.mark_dirty(None);
        }
        for v in &mut self.uavs {
            if v.alive && wall.saturating_sub(v.seen_wall) > self.silence_ns {
                v.alive = false;
                self.dirty = true;
            }
        }
    }

    /// The planner's view of now.
    pub fn state(&self, now: f64) -> PlanState {
        let p = self.problem;
        let round = self.round.unwrap_or(0);
        let round_start = round as f64 * self.round_minutes;
        let uavs = p
            .uavs
            .iter()
            .zip(&self.uavs)
            .map(|(u, v)| match (&v.last, v.alive) {
                (Some(t), true) => {
                    let at = match (node_from_wire(p, t.at), node_from_wire(p, t.leg_from), node_from_wire(p, t.leg_to))
                    {
                        (Some(Node::Base(b)), _, _) => Location::Base(b),
                        (Some(Node::Sink(s)), _, _) => Location::Sink(s),
                        (None, Some(from), Some(to)) => {
                            Location::Flying { from, to, remaining_m: t.leg_remaining_m.max(0.0) }
                        }
                        _ => Location::Base(v.base),
                    };
                    UavState {
                        at,
                        battery_left: u.battery.map(|b| (b - t.energy_used).max(0.0)),
                        carried_bytes: t.carried_bytes,
                    }
                }
                // Unknown or presumed dead: planned as unable to fly.
                _ => UavState { at: Location::Base(v.base), battery_left: Some(0.0), carried_bytes: 0 },
            })
            .collect();
        let sinks = p
            .sinks
            .iter()
            .enumerate()
            .map(|(i, s)| SinkState {
                ready_at: round_start + s.revisit,
                taken: self.phase == Phase::Drain || self.collected_round[i] == Some(round),
                bytes: self.readiness[i].map_or(s.bytes, |r| r.pending_bytes),
            })
            .collect();
        PlanState { now, uavs, sinks }
    }

    /// Plan if something changed; returns the new assignments and, when a
    /// readiness message triggered it, the wall time it was received.
    pub fn plan(&mut self, now: f64, wall: u64) -> Option<(Vec<Assignment>, Option<u64>)> {
        if !self.dirty || self.round.is_none() {
            return None;
        }
        self.dirty = false;
        let trigger = self.trigger_wall.take();
        let p = self.problem;
        let state = self.state(now);
        let plan = Cooperative.solve(p, &state).ok()?;
        self.epoch = (wall / 1_000).max(self.epoch + 1);
        let mut out = Vec::new();
        for r in &plan.routes {
            if !self.uavs[r.uav].alive {
                continue;
            }
            let mut a = Assignment {
                epoch: self.epoch,
                uav: r.uav as u32,
                round: self.round.unwrap_or(0),
                ..Assignment::default()
            };
            let n = r.collect.len().min(MAX_ROUTE);
            a.n_collect = n as u32;
            for (k, &s) in r.collect.iter().take(n).enumerate() {
                a.collect[k] = s as u32;
                a.ready_at[k] = state.sinks[s].ready_at;
            }
            a.base = r.end_base().map_or(-1, |b| b as i32);
            if n < r.collect.len() {
                // Cut: the UAV delivers from its last listed stop; the
                // rest is re-planned when it gets there.
                a.base = -1;
            }
            if let Some(d) = &r.delivery {
                let nv = d.via.len().min(MAX_VIA);
                a.n_via = nv as u32;
                for (k, &s) in d.via.iter().take(nv).enumerate() {
                    a.via[k] = s as u32;
                }
            }
            self.current[r.uav] = Some(a);
            self.sent_wall[r.uav] = wall;
            out.push(a);
        }
        Some((out, trigger))
    }

    /// Assignments to send again: the UAV's telemetry shows an older epoch.
    pub fn resends(&mut self, wall: u64) -> Vec<Assignment> {
        let mut out = Vec::new();
        for (u, a) in self.current.iter().enumerate() {
            let (Some(a), v) = (a, &self.uavs[u]) else { continue };
            let behind = v.last.is_none_or(|t| t.epoch < a.epoch);
            if v.alive && behind && wall.saturating_sub(self.sent_wall[u]) > RESEND_NS {
                out.push(*a);
            }
        }
        for a in &out {
            self.sent_wall[a.uav as usize] = wall;
        }
        out
    }
}

/// Run the allocator until SIGTERM.
pub fn run(dir: &RunDir, incarnation: u32) -> Result<(), AllocatorRunError> {
    let info = dir.read_info()?;
    let (scenario, cfg) = dir.scenario(&info)?;
    let p = &scenario.problem;
    let config = ipc::run_config(&info.prefix)?;
    let node = ipc::node(&config, &format!("allocator-{incarnation}"))?;
    let readiness = ipc::subscriber(&ipc::open_pubsub::<Readiness>(&node, ipc::READINESS)?, ipc::READINESS)?;
    let telemetry = ipc::subscriber(&ipc::open_pubsub::<Telemetry>(&node, ipc::TELEMETRY)?, ipc::TELEMETRY)?;
    let control = ipc::subscriber(&ipc::open_pubsub::<Control>(&node, ipc::CONTROL)?, ipc::CONTROL)?;
    let assign_pub = ipc::publisher(&ipc::open_pubsub::<Assignment>(&node, ipc::ASSIGNMENT)?, ipc::ASSIGNMENT)?;
    let wakes: Vec<Notifier<ipc::Ipc>> =
        (0..p.uavs.len()).map(|u| ipc::notifier(&node, &ipc::wake_uav(u))).collect::<Result<_, _>>()?;
    let wake = ipc::listener(&node, ipc::WAKE_ALLOCATOR)?;
    let waitset = WaitSetBuilder::new().create::<ipc::Ipc>().map_err(|e| ipc::wait_error(&e))?;
    let wake_guard = waitset.attach_notification(&wake).map_err(|e| ipc::wait_error(&e))?;
    let _tick = waitset.attach_interval(TICK).map_err(|e| ipc::wait_error(&e))?;
    let mut picture = Picture::new(p, info.round_minutes, cfg.uav_silence_ms);
    let mut latencies = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(dir.allocator_stats())
        .map_err(|source| RunDirError::Io { path: dir.allocator_stats(), source })?;
    let mut seq = 0u64;
    println!("{}", crate::READY_LINE);
    let Some(start) = ipc::await_start(&node, &control, &wake) else { return Ok(()) };
    let clock = SimClock { epoch_ns: start.epoch_ns, scale: start.scale };
    picture.on_control(&start);
    let mut on_event = |id: WaitSetAttachmentId<ipc::Ipc>| {
        if id.has_event_from(&wake_guard) {
            let _ = wake.try_wait(|_| {});
        }
        while let Ok(Some(s)) = control.receive() {
            picture.on_control(s.payload());
        }
        while let Ok(Some(s)) = readiness.receive() {
            picture.on_readiness(s.payload(), wall_ns());
        }
        while let Ok(Some(s)) = telemetry.receive() {
            picture.on_telemetry(s.payload(), wall_ns());
        }
        let (now, wall) = (clock.now(), wall_ns());
        picture.on_tick(now, wall);
        let send = |a: &Assignment, seq: &mut u64| {
            *seq += 1;
            let mut a = *a;
            a.header = Header { sender: 0, incarnation, seq: *seq, sim_time: clock.now(), wall_ns: wall_ns() };
            let _ = assign_pub.send_copy(a);
            let _ = wakes[a.uav as usize].notify();
        };
        if let Some((assignments, trigger)) = picture.plan(now, wall) {
            for a in &assignments {
                send(a, &mut seq);
            }
            if let Some(t) = trigger {
                let us = wall_ns().saturating_sub(t) / 1_000;
                let _ = writeln!(latencies, "{us}");
            }
        }
        for a in picture.resends(wall) {
            send(&a, &mut seq);
        }
        CallbackProgression::Continue
    };
    ipc::dispatch_until_stopped(&node, &waitset, &mut on_event)?;
    let _ = std::fs::write(dir.dropped_counter("allocator"), picture.dropped.to_string());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::abi::NO_NODE;
    use datamule_planner::Scenario;

    fn telemetry(u: u32, seq: u64, at: WireNode) -> Telemetry {
        Telemetry {
            header: Header { seq, ..Header::default() },
            uav: u,
            at,
            leg_from: NO_NODE,
            leg_to: NO_NODE,
            last_collected: -1,
            ..Telemetry::default()
        }
    }

    #[test]
    fn plans_each_sink_once_and_drops_replays_and_nan() {
        let s = Scenario::default_scenario();
        let p = &s.problem;
        let mut pic = Picture::new(p, 10.0, 1_000);
        for u in 0..p.uavs.len() {
            pic.on_telemetry(&telemetry(u as u32, 1, p.uavs[u].base as i32), 0);
        }
        pic.on_telemetry(&telemetry(0, 1, 0), 0);
        let mut nan = telemetry(1, 5, 1);
        nan.pos[0] = f64::NAN;
        pic.on_telemetry(&nan, 0);
        pic.on_telemetry(&telemetry(99, 9, 0), 0);
        assert_eq!(pic.dropped, 3);
        pic.on_tick(0.0, 0);
        let (assignments, _) = pic.plan(0.0, 1_000_000).expect("a round start plans");
        assert_eq!(assignments.len(), p.uavs.len());
        let mut seen = std::collections::HashSet::new();
        for a in &assignments {
            for &s in &a.collect[..a.n_collect as usize] {
                assert!(seen.insert(s), "sink {s} assigned twice in one epoch");
            }
        }
        assert_eq!(seen.len(), p.sinks.len());
        assert!(pic.plan(0.0, 2_000_000).is_none(), "nothing changed: no re-plan");
        // A UAV silent past its deadline is planned as unable to fly.
        pic.on_tick(0.1, 2_000_000_000);
        let (again, _) = pic.plan(0.1, 2_000_000_000).expect("silence re-plans");
        assert!(again.is_empty(), "no UAV alive, nothing to send");
    }
}
