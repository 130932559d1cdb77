//! The allocator's picture of the run and its decisions (`Picture`), fed
//! by messages and time: no IPC inside, so it can be tested and replayed.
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

use datamule_planner::model::Node;
use datamule_planner::{Cooperative, Location, PlanState, Problem, SinkState, Solver, UavState};
use datamule_wire::abi::allocator_to_uav::Assignment;
use datamule_wire::abi::sink_to_allocator::Readiness;
use datamule_wire::abi::supervisor_to_all::{Control, Phase};
use datamule_wire::abi::uav_to_allocator::Telemetry;
use datamule_wire::abi::{MAX_ROUTE, MAX_VIA};
use datamule_wire::nodes::node_from_wire;

use crate::record::Record;
use crate::state::{PictureState, UavView};

/// Re-send an unacknowledged assignment after this long (wall).
const RESEND_NS: u64 = 200_000_000;

/// The allocator's picture and decisions, fed by messages and time: no
/// IPC inside, so it can be tested and replayed.
#[derive(Debug)]
pub struct Picture<'a> {
    problem: &'a Problem,
    round_minutes: f64,
    silence_ns: u64,
    st: PictureState,
}

impl<'a> Picture<'a> {
    pub fn new(problem: &'a Problem, round_minutes: f64, silence_ms: u64) -> Self {
        let nu = problem.uavs.len();
        Picture {
            problem,
            round_minutes,
            silence_ns: silence_ms * 1_000_000,
            st: PictureState {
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
                trigger_published: None,
                dropped: 0,
            },
        }
    }

    /// Malformed or stale messages dropped so far.
    pub fn dropped(&self) -> u64 {
        self.st.dropped
    }

    /// A copy of the state, for a journal snapshot.
    pub fn snapshot(&self) -> PictureState {
        self.st.clone()
    }

    /// Take over a snapshot's state; refused (false) if it was taken for
    /// a problem of another size.
    pub fn restore(&mut self, st: &PictureState) -> bool {
        let p = self.problem;
        let fits = st.uavs.len() == p.uavs.len()
            && st.current.len() == p.uavs.len()
            && st.sent_wall.len() == p.uavs.len()
            && st.readiness.len() == p.sinks.len()
            && st.collected_round.len() == p.sinks.len()
            && st.uavs.iter().all(|u| u.base < p.bases.len());
        if fits {
            self.st = st.clone();
        }
        fits
    }

    fn round_of(&self, t: f64) -> u32 {
        (t / self.round_minutes).floor().max(0.0) as u32
    }

    /// A readiness message.
    pub fn on_readiness(&mut self, r: &Readiness, recv_wall: u64) {
        let Some(slot) = self.st.readiness.get_mut(r.sink as usize) else {
            self.st.dropped += 1;
            return;
        };
        if let Some(prev) = slot {
            let same_sender = prev.header.incarnation == r.header.incarnation;
            if same_sender && r.header.seq <= prev.header.seq && prev.header.sender == r.header.sender {
                self.st.dropped += 1;
                return;
            }
        }
        let changed = slot.is_none_or(|p| p.last_collected_at != r.last_collected_at);
        *slot = Some(*r);
        if r.last_collected_at >= 0.0 && r.last_collected_at.is_finite() {
            let round = self.round_of(r.last_collected_at);
            let s = r.sink as usize;
            if self.st.collected_round[s].is_none_or(|c| c < round) {
                self.st.collected_round[s] = Some(round);
            }
        }
        if changed {
            self.mark_dirty(Some((recv_wall, r.header.wall_ns)));
        }
    }

    /// A telemetry message.
    pub fn on_telemetry(&mut self, t: &Telemetry, recv_wall: u64) {
        let u = t.uav as usize;
        if u >= self.st.uavs.len() || !t.pos.iter().all(|x| x.is_finite()) || !t.energy_used.is_finite() {
            self.st.dropped += 1;
            return;
        }
        let view = &mut self.st.uavs[u];
        let mut replan = !view.alive;
        if let Some(prev) = &view.last {
            let h = &t.header;
            if h.incarnation < prev.header.incarnation
                || (h.incarnation == prev.header.incarnation && h.seq <= prev.header.seq)
            {
                self.st.dropped += 1;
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
        if t.last_collected >= 0 && (t.last_collected as usize) < self.st.collected_round.len() {
            let round = self.round_of(t.header.sim_time);
            let c = &mut self.st.collected_round[t.last_collected as usize];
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
        self.on_phase(Phase::of(c));
    }

    /// The run's phase, from a control message or the run's start.
    pub fn on_phase(&mut self, phase: Phase) {
        if phase != self.st.phase {
            self.st.phase = phase;
            self.mark_dirty(None);
        }
    }

    /// `trigger`: (receipt, publish) wall times of a readiness message.
    fn mark_dirty(&mut self, trigger: Option<(u64, u64)>) {
        self.st.dirty = true;
        if let Some((received, published)) = trigger {
            if self.st.trigger_wall.is_none() {
                self.st.trigger_wall = Some(received);
                self.st.trigger_published = Some(published);
            }
        }
    }

    /// Time passes: round starts and silent UAVs.
    pub fn on_tick(&mut self, now: f64, wall: u64) {
        let round = self.round_of(now);
        if self.st.round != Some(round) {
            self.st.round = Some(round);
            self.mark_dirty(None);
        }
        for v in &mut self.st.uavs {
            if v.alive && wall.saturating_sub(v.seen_wall) > self.silence_ns {
                v.alive = false;
                self.st.dirty = true;
            }
        }
    }

    /// The planner's view of now.
    pub fn state(&self, now: f64) -> PlanState {
        let p = self.problem;
        let round = self.st.round.unwrap_or(0);
        let round_start = round as f64 * self.round_minutes;
        let uavs = p
            .uavs
            .iter()
            .zip(&self.st.uavs)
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
                taken: self.st.phase == Phase::Drain || self.st.collected_round[i] == Some(round),
                bytes: self.st.readiness[i].map_or(s.bytes, |r| r.pending_bytes),
            })
            .collect();
        PlanState { now, uavs, sinks }
    }

    /// Plan if something changed; returns the new assignments and, when a
    /// readiness message triggered it, the wall time it was received.
    pub fn plan(&mut self, now: f64, wall: u64) -> Option<(Vec<Assignment>, Option<u64>)> {
        if !self.st.dirty || self.st.round.is_none() {
            return None;
        }
        self.st.dirty = false;
        let trigger = self.st.trigger_wall.take();
        let published = self.st.trigger_published.take().unwrap_or(0);
        let p = self.problem;
        let state = self.state(now);
        let plan = Cooperative.solve(p, &state).ok()?;
        self.st.epoch = (wall / 1_000).max(self.st.epoch + 1);
        let mut out = Vec::new();
        for r in &plan.routes {
            if !self.st.uavs[r.uav].alive {
                continue;
            }
            let mut a = Assignment {
                epoch: self.st.epoch,
                uav: r.uav as u32,
                round: self.st.round.unwrap_or(0),
                trigger_published_ns: published,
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
            if self.flying_it_already(r.uav, &a) {
                continue;
            }
            self.st.current[r.uav] = Some(a);
            self.st.sent_wall[r.uav] = wall;
            out.push(a);
        }
        Some((out, trigger))
    }

    /// Whether the UAV already flies `a`'s route: it has acknowledged its
    /// current assignment, and what is left of that (past the stops it has
    /// done) is `a` stop for stop. Then it keeps its epoch and is not
    /// woken; a re-plan sends only the routes that changed.
    fn flying_it_already(&self, u: usize, a: &Assignment) -> bool {
        let (Some(cur), Some(t)) = (&self.st.current[u], &self.st.uavs[u].last) else { return false };
        if t.epoch != cur.epoch || cur.round != a.round || cur.base != a.base || cur.n_via != a.n_via {
            return false;
        }
        let total = (cur.n_collect as usize).min(MAX_ROUTE);
        let done = (t.done as usize).min(total);
        let rest = total - done;
        let nv = (a.n_via as usize).min(MAX_VIA);
        rest == a.n_collect as usize
            && cur.collect[done..total] == a.collect[..rest]
            && cur.ready_at[done..total] == a.ready_at[..rest]
            && cur.via[..nv] == a.via[..nv]
    }

    /// Assignments to send again: the UAV's telemetry shows an older epoch.
    pub fn resends(&mut self, wall: u64) -> Vec<Assignment> {
        let mut out = Vec::new();
        for (u, a) in self.st.current.iter().enumerate() {
            let (Some(a), v) = (a, &self.st.uavs[u]) else { continue };
            let behind = v.last.is_none_or(|t| t.epoch < a.epoch);
            if v.alive && behind && wall.saturating_sub(self.st.sent_wall[u]) > RESEND_NS {
                out.push(*a);
            }
        }
        for a in &out {
            self.st.sent_wall[a.uav as usize] = wall;
        }
        out
    }
}

/// What one journal record made the allocator do.
#[derive(Debug, Default)]
pub struct Applied {
    /// Assignments to send, in order (new plan first, then re-sends).
    pub sent: Vec<Assignment>,
    /// Receipt time of the readiness that triggered the new plan.
    pub trigger: Option<u64>,
    /// A snapshot that does not fit the problem was refused.
    pub refused: bool,
}

impl Picture<'_> {
    /// Feed one journal record: the single path from inputs to decisions,
    /// live and in a replay.
    pub fn apply(&mut self, r: &Record) -> Applied {
        let mut out = Applied::default();
        match r {
            Record::Snapshot(st) => out.refused = !self.restore(st),
            Record::Control(c) => self.on_control(c),
            Record::Readiness { msg, recv_wall } => self.on_readiness(msg, *recv_wall),
            Record::Telemetry { msg, recv_wall } => self.on_telemetry(msg, *recv_wall),
            Record::Step { now, wall } => {
                self.on_tick(*now, *wall);
                if let Some((assignments, trigger)) = self.plan(*now, *wall) {
                    out.sent = assignments;
                    out.trigger = trigger;
                }
                out.sent.extend(self.resends(*wall));
            }
            Record::Decision(_) | Record::End | Record::Gap { .. } => {}
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use datamule_planner::Scenario;
    use datamule_wire::abi::{Header, WireNode, NO_NODE};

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
        assert_eq!(pic.dropped(), 3);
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

    #[test]
    fn a_replan_sends_only_routes_that_changed() {
        let s = Scenario::default_scenario();
        let p = &s.problem;
        let mut pic = Picture::new(p, 10.0, 10_000);
        for u in 0..p.uavs.len() {
            pic.on_telemetry(&telemetry(u as u32, 1, p.uavs[u].base as i32), 0);
        }
        pic.on_tick(0.0, 0);
        let (first, _) = pic.plan(0.0, 1_000_000).expect("a round start plans");
        assert_eq!(first.len(), p.uavs.len());
        // Every UAV acknowledges its epoch, nothing done yet.
        for a in &first {
            let mut t = telemetry(a.uav, 2, p.uavs[a.uav as usize].base as i32);
            t.epoch = a.epoch;
            pic.on_telemetry(&t, 1_000);
        }
        // UAV 0 restarts: it has no assignment any more.
        let mut t = telemetry(0, 1, p.uavs[0].base as i32);
        t.header.incarnation = 1;
        pic.on_telemetry(&t, 2_000);
        let (again, _) = pic.plan(0.0, 3_000_000).expect("a restart re-plans");
        let to: Vec<u32> = again.iter().map(|a| a.uav).collect();
        assert_eq!(to, vec![0], "only the restarted UAV needs its route again");
        let before = first.iter().find(|a| a.uav == 0).unwrap();
        assert_eq!(again[0].collect, before.collect);
        assert!(again[0].epoch > before.epoch);
    }
}
