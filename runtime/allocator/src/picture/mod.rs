//! The allocator's picture of the run and its decisions (`Picture`), fed
//! by messages and time: no IPC inside, so it can be tested and replayed.
//!
//! It holds the live picture (sink readiness, UAV telemetry, batteries,
//! what each UAV carries) and publishes each UAV's assignment with a plan
//! epoch: the node path it must fly over P with the planned arrival at
//! every node ([`crate::path`]). One plan per epoch, so two UAVs are never
//! assigned the same sink in one epoch.
//!
//! It plans with the configured solver (`[runtime] solver`): `search`
//! repairs the plan being flown (the routes of the current assignments,
//! past the stops done) for the new state, so an event changes what it
//! touches and keeps the rest; `cooperative` re-solves the fleet. The
//! clock's events are answered by the repair alone, and its iterations
//! follow at the next step. Between events, idle ticks improve the plan in
//! the background, and a changed route is sent only if the plan gets
//! cheaper by a margin. Budgets are iterations, so a recording replays to
//! the same decisions.
//!
//! It re-plans on events: a round start, a sink collected (readiness or
//! telemetry says so), a UAV reaching a stop or going idle (with repair
//! alone, only off its plan), a UAV that could not keep a bound, a UAV
//! silent past its deadline (presumed dead: it is planned as unable to fly,
//! so its sinks go to others), a UAV back after a restart, and the drain
//! phase. Assignments are re-sent while a UAV's telemetry shows an older
//! epoch, so none is lost for good. A restarted allocator rebuilds its
//! picture from the services' history (last readiness of each sink, last
//! telemetry of each UAV) and fresh telemetry; epochs are microseconds of
//! the host's monotonic clock (the step's `wall`,
//! [`datamule_wire::clock::mono_ns`]) and so keep rising across restarts,
//! whatever the wall clock does.

use std::time::Duration;

use datamule_abi::allocator_to_uav::Assignment;
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::supervisor_to_all::{Control, Phase};
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_planner::model::Node;
use datamule_planner::{
    plan_of, Cooperative, Effort, Location, PlanState, Problem, Replanner, RoundPlan, SinkState, UavState,
};
use datamule_wire::authority::{SeqMark, SeqVerdict};
use datamule_wire::config::RuntimeConfig;
use datamule_wire::nodes::node_from_wire;

use crate::commit::{commit, Commit};
use crate::record::Record;
use crate::state::{PictureState, Trigger, TriggerKind, UavView};

mod publish;

/// The allocator's picture and decisions, fed by messages and time: no
/// IPC inside, so it can be tested and replayed.
#[derive(Debug)]
pub struct Picture<'a> {
    problem: &'a Problem,
    /// No leg is longer (metres, with a margin): at most twice the farthest
    /// node from the first base.
    longest_leg_m: f64,
    round_minutes: f64,
    silence_ns: u64,
    planner: Planner,
    /// [`RuntimeConfig::dispatch_lead_ms`], and scenario minutes per wall
    /// ns.
    lead_ns: f64,
    minutes_per_ns: f64,
    st: PictureState,
}

/// Background improvement runs at most this often (wall).
const IMPROVE_EVERY_NS: u64 = 250_000_000;
/// The lead is at least this many times the recent dispatch delay, and at
/// most this long.
const DISPATCH_SLACK: f64 = 1.5;
const MAX_LEAD_NS: f64 = 2e9;

/// How the picture plans (from `[runtime]`): with the solver's
/// [`Replanner`], and sending a new plan only when it is better by the
/// margin.
#[derive(Debug)]
pub struct Planner {
    pub replanner: Box<dyn Replanner>,
    pub margin: f64,
}

impl Planner {
    pub fn of(cfg: &RuntimeConfig) -> Self {
        let budget = (cfg.replan_budget_ms > 0.0).then(|| Duration::from_secs_f64(cfg.replan_budget_ms / 1e3));
        // The configuration was validated: its solver re-plans.
        let replanner = cfg
            .solver
            .replanner(cfg.replan_iterations, cfg.improve_iterations, budget)
            .unwrap_or_else(|| Box::new(Cooperative));
        Planner { replanner, margin: cfg.resend_margin }
    }
}

/// A plan made: what to send, and the figures of the plan.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Planned {
    pub sent: Vec<Assignment>,
    /// The event it answers (None: the first plan, or a background
    /// improvement).
    pub trigger: Option<Trigger>,
    pub round: u32,
    /// Z of what the fleet will fly (the plan and the committed prefixes)
    /// and the plan's unvisited sinks.
    pub z: f64,
    pub unvisited: usize,
    /// A background improvement (not an event's re-plan).
    pub background: bool,
    /// Routes changed (assignments sent).
    pub changed: usize,
}

impl<'a> Picture<'a> {
    pub fn new(problem: &'a Problem, round_minutes: f64, cfg: &RuntimeConfig) -> Self {
        let nu = problem.uavs.len();
        let first = datamule_planner::model::Node::Base(0);
        let farthest = (0..problem.bases.len())
            .map(datamule_planner::model::Node::Base)
            .chain((0..problem.sinks.len()).map(datamule_planner::model::Node::Sink))
            .map(|n| problem.dist(first, n))
            .fold(0.0, f64::max);
        Picture {
            problem,
            longest_leg_m: 2.0 * farthest + 1.0,
            round_minutes,
            silence_ns: cfg.uav_silence_ms * 1_000_000,
            planner: Planner::of(cfg),
            lead_ns: cfg.dispatch_lead_ms * 1e6,
            minutes_per_ns: cfg.time_scale / 1e9,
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
                trigger: None,
                dropped: 0,
                started_wall: None,
                improved_wall: 0,
                dispatch_ns: 0,
                refine: false,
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
        // Counts that cannot be true together, or a UAV that does not exist.
        let consistent = u64::from(r.pending) <= r.buffered
            && r.pending_bytes <= u64::from(r.pending) * datamule_abi::MAX_READING_BYTES as u64
            && r.buffered <= r.produced
            && r.dropped <= r.produced
            && (-1..self.problem.uavs.len() as i32).contains(&r.last_collected_by)
            && !r.last_collected_at.is_nan()
            && !r.oldest_pending_at.is_infinite();
        let slot = self.st.readiness.get_mut(r.sink as usize).filter(|_| consistent);
        let Some(slot) = slot else {
            self.st.dropped += 1;
            return;
        };
        // Newer than the last from the same sink process, and not further
        // ahead than it could have sent since (its previous message's
        // stamp): a seq far ahead would make every genuine one look old.
        let mark = slot
            .as_ref()
            .filter(|prev| prev.header.sender == r.header.sender)
            .map(|prev| SeqMark { at_ns: prev.header.mono_ns, ..SeqMark::of(&prev.header, 0) });
        if SeqMark::judge(mark.as_ref(), &r.header, recv_wall) != SeqVerdict::New {
            self.st.dropped += 1;
            return;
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
            self.mark_dirty(Some(Trigger {
                kind: TriggerKind::Readiness,
                received: recv_wall,
                published: r.header.mono_ns,
            }));
        }
    }

    /// A telemetry message.
    pub fn on_telemetry(&mut self, t: &Telemetry, recv_wall: u64) {
        let u = t.uav as usize;
        let finite =
            t.pos.iter().chain([&t.energy_used, &t.at_time, &t.busy_until, &t.leg_remaining_m]).all(|x| x.is_finite());
        let nodes = (self.problem.bases.len() + self.problem.sinks.len()) as i32;
        let node_ok = |n: i32| n == datamule_abi::NO_NODE || (0..nodes).contains(&n);
        // Every number in range before it reaches the planner: a leg no
        // longer than the longest distance between two nodes, energy used
        // not negative, nodes of the network, a path index of a path.
        let in_range = (0.0..=self.longest_leg_m).contains(&t.leg_remaining_m)
            && t.energy_used >= 0.0
            && [t.at, t.leg_from, t.leg_to].into_iter().all(node_ok)
            && [t.path_index, t.stop_index].iter().all(|i| (-1..=datamule_abi::MAX_PATH as i32).contains(i))
            && t.last_collected >= -1
            && t.last_collected < self.problem.sinks.len() as i32;
        if u >= self.st.uavs.len() || !finite || !in_range {
            self.st.dropped += 1;
            return;
        }
        // How long the assignment took to reach the UAV (from the step that
        // planned it), once per epoch: a decaying maximum sets the lead.
        if let Some(a) = &self.st.current[u] {
            let first_ack = self.st.uavs[u].last.is_none_or(|p| p.epoch != t.epoch);
            if t.epoch == a.epoch && first_ack && t.epoch_recv_ns > 0 {
                let delay = t.epoch_recv_ns.saturating_sub(self.st.sent_wall[u]).min(MAX_LEAD_NS as u64);
                self.st.dispatch_ns = delay.max(self.st.dispatch_ns - self.st.dispatch_ns / 8);
            }
        }
        let view = &mut self.st.uavs[u];
        let mut replan = !view.alive;
        // Newer than the UAV's last, and not further ahead than it could
        // have sent since then.
        let mark = view.last.as_ref().map(|prev| SeqMark { at_ns: view.seen_wall, ..SeqMark::of(&prev.header, 0) });
        if SeqMark::judge(mark.as_ref(), &t.header, recv_wall) != SeqVerdict::New {
            self.st.dropped += 1;
            return;
        }
        if let Some(prev) = &view.last {
            let h = &t.header;
            // News is what the plan being flown does not have: a restart,
            // a collection (named in `last_collected`, and counted in
            // `done` within one epoch's path), a bound not kept, a phase
            // taken off plan. A phase taken on plan (leaving when the route
            // says, waiting at a sink reached on time, landing, idle at the
            // route's end) is not, nor is the first report under a new
            // epoch (the acknowledgement, whose count restarts). Such a
            // report can change the plan only through the search's
            // iterations or a greedy re-solve, so it is skipped where an
            // event is the repair alone (the shipped 1,000-sink scenario).
            // There (20 to 30 s runs) that took telemetry re-plans from
            // about 4,900 to 3,700, and a round start no longer re-plans at
            // the acknowledgements while UAVs are still hearing their
            // routes. With iterations it is kept: dropping it cost 2.5% of
            // realised Z on the default network (3 rounds, 14,471 ->
            // 14,829, two and three runs).
            let repair_only = self.planner.replanner.repairs_only();
            let collected = (t.done != prev.done && t.epoch == prev.epoch) || t.last_collected != prev.last_collected;
            let changed = t.done != prev.done || t.phase != prev.phase;
            replan |= h.incarnation != prev.header.incarnation
                || collected
                || (t.phase != prev.phase && t.path_index < 0)
                || (changed && !repair_only)
                || t.violations != prev.violations;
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
            let h = &t.header;
            self.mark_dirty(Some(Trigger { kind: TriggerKind::Telemetry, received: recv_wall, published: h.mono_ns }));
        }
    }

    /// The supervisor's control message: the run's phase. (Its receipt is
    /// not recorded, so a drain's re-plan is timed from its publish.)
    pub fn on_control(&mut self, c: &Control) {
        let at = c.header.mono_ns;
        self.set_phase(Phase::of(c), Some(Trigger { kind: TriggerKind::Control, received: at, published: at }));
    }

    /// The run's phase at its start: the first plan, not timed.
    pub fn on_phase(&mut self, phase: Phase) {
        self.set_phase(phase, None);
    }

    fn set_phase(&mut self, phase: Phase, trigger: Option<Trigger>) {
        if phase != self.st.phase {
            self.st.phase = phase;
            self.mark_dirty(trigger);
        }
    }

    /// The picture must be planned again; the first event since the last
    /// plan is the one the re-plan is timed from.
    fn mark_dirty(&mut self, trigger: Option<Trigger>) {
        self.st.dirty = true;
        if self.st.trigger.is_none() {
            self.st.trigger = trigger;
        }
    }

    /// Time passes: round starts and silent UAVs, each timed from when it
    /// was due.
    pub fn on_tick(&mut self, now: f64, wall: u64) {
        let round = self.round_of(now);
        if self.st.round != Some(round) {
            // The first round is the start, not an event.
            let trigger = self.st.round.map(|_| {
                let since_ns = (now - round as f64 * self.round_minutes).max(0.0) / self.minutes_per_ns;
                Trigger { kind: TriggerKind::Clock, received: wall, published: wall.saturating_sub(since_ns as u64) }
            });
            self.st.round = Some(round);
            self.mark_dirty(trigger);
        }
        let silence_ns = self.silence_ns;
        let mut silent_since: Option<u64> = None;
        for v in &mut self.st.uavs {
            if v.alive && wall.saturating_sub(v.seen_wall) > silence_ns {
                v.alive = false;
                let due = v.seen_wall + silence_ns;
                silent_since = Some(silent_since.map_or(due, |d| d.min(due)));
            }
        }
        if let Some(due) = silent_since {
            self.mark_dirty(Some(Trigger { kind: TriggerKind::Clock, received: wall, published: due }));
        }
    }

    /// Wall time of the clock's next event (a round's start, a live UAV's
    /// silence deadline), given the step's `now` and `wall`: the allocator
    /// wakes then rather than at its next tick.
    pub fn next_due(&self, now: f64, wall: u64) -> Option<u64> {
        let round = self.st.round?;
        if self.st.refine {
            // A clock event's repair is refined at once.
            return Some(wall);
        }
        let to_round_ns = ((round + 1) as f64 * self.round_minutes - now).max(0.0) / self.minutes_per_ns;
        let round_due = wall.saturating_add(to_round_ns.min(u64::MAX as f64) as u64);
        let silence = self.st.uavs.iter().filter(|v| v.alive).map(|v| v.seen_wall + self.silence_ns + 1).min();
        Some(silence.map_or(round_due, |s| s.min(round_due)))
    }

    /// The planner's view of now.
    pub fn state(&self, now: f64) -> PlanState {
        self.view(now).0
    }

    /// The planner's view of now, and each UAV's committed prefix
    /// ([`crate::commit`]): a UAV flying its plan on time is planned from
    /// where that plan has it once a new one can reach it.
    fn view(&self, now: f64) -> (PlanState, Vec<Option<Commit>>) {
        let p = self.problem;
        // A UAV standing is planned to leave once the plan can have reached
        // it: the configured lead, or more when assignments have lately
        // taken longer to arrive (a loaded machine).
        let lead_ns = self.lead_ns.max(DISPATCH_SLACK * self.st.dispatch_ns as f64).min(MAX_LEAD_NS);
        let lead_min = lead_ns * self.minutes_per_ns;
        let round = self.st.round.unwrap_or(0);
        let round_start = round as f64 * self.round_minutes;
        let bytes = |i: usize| self.st.readiness[i].map_or(p.sinks[i].bytes, |r| r.pending_bytes);
        let commits: Vec<Option<Commit>> = (0..p.uavs.len())
            .map(|u| {
                let (Some(cur), true) = (&self.st.current[u], self.st.uavs[u].alive) else {
                    return None;
                };
                commit(p, u, cur, &self.st.uavs[u], now + lead_min, round, bytes)
            })
            .collect();
        let uavs = p
            .uavs
            .iter()
            .zip(&self.st.uavs)
            .zip(&commits)
            .map(|((u, v), c)| match (&v.last, v.alive, c) {
                // (A prefix exists only for a live UAV heard from.)
                (_, _, Some(c)) => UavState {
                    at: c.at,
                    battery_left: u.battery.map(|b| (b - c.energy_used).max(0.0)),
                    carried_bytes: c.carried_bytes,
                },
                (Some(t), true, None) => {
                    let at = match (node_from_wire(p, t.at), node_from_wire(p, t.leg_from), node_from_wire(p, t.leg_to))
                    {
                        (Some(Node::Base(b)), _, _) => Location::Base(b),
                        (Some(Node::Sink(s)), _, _) => Location::Sink(s),
                        (None, Some(from), Some(to)) => {
                            // Where it is now: the leg is flown at its speed.
                            let flown = u.speed * (now - t.at_time).max(0.0);
                            Location::Flying { from, to, remaining_m: (t.leg_remaining_m - flown).max(0.0) }
                        }
                        _ => Location::Base(v.base),
                    };
                    // Standing: it leaves when its commitment ends, and
                    // no sooner than the plan can reach it.
                    let at = match (at, node_from_wire(p, t.at)) {
                        (Location::Base(_) | Location::Sink(_), Some(node)) => {
                            Location::Busy { at: node, until: t.busy_until.max(now + lead_min) }
                        }
                        (at, _) => at,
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
        let mut sinks: Vec<SinkState> = p
            .sinks
            .iter()
            .enumerate()
            .map(|(i, s)| match self.st.phase {
                // Draining: nothing more is produced; a sink still holding
                // readings not handed out is collected once more, at once,
                // so everything made before the drain reaches the ledger.
                Phase::Drain => SinkState {
                    ready_at: now,
                    taken: self.st.readiness[i].is_none_or(|r| r.pending == 0),
                    bytes: bytes(i),
                },
                _ => SinkState {
                    ready_at: round_start + s.revisit,
                    taken: self.st.collected_round[i] == Some(round),
                    bytes: bytes(i),
                },
            })
            .collect();
        // What a prefix collects is not for the new plan.
        for s in commits.iter().flatten().flat_map(|c| &c.sinks) {
            sinks[*s].taken = true;
        }
        (PlanState { now, uavs, sinks }, commits)
    }

    /// Plan if something changed (an event's re-plan), or else improve the
    /// plan in the background; returns what to send and the plan's figures.
    pub fn plan(&mut self, now: f64, wall: u64) -> Option<Planned> {
        self.st.round?;
        // At the start, wait to hear from every UAV (or for its silence
        // deadline), so the first plan is made for the whole fleet.
        let started = *self.st.started_wall.get_or_insert(wall);
        let unheard = self.st.uavs.iter().any(|v| v.last.is_none());
        if unheard && wall.saturating_sub(started) <= self.silence_ns {
            // An event heard meanwhile waits for the fleet, not for a
            // re-plan: it is not timed as one.
            self.st.trigger = None;
            return None;
        }
        if !self.st.dirty {
            if std::mem::take(&mut self.st.refine) {
                return self.refine(now, wall);
            }
            return self.improve(now, wall);
        }
        self.st.dirty = false;
        self.st.refine = false;
        // The first plan (nothing flown yet: the run's start, or a restarted
        // allocator's) answers no event: it is not timed as a re-plan.
        let trigger = self.st.trigger.take().filter(|_| self.st.current.iter().any(Option::is_some));
        let published = trigger.map_or(0, |t| t.published);
        let p = self.problem;
        let (state, commits) = self.view(now);
        let flown = self.flown_routes(&state).filter(|_| self.planner.replanner.repairs());
        let plan = match flown {
            // The repair changes what the event touched; the search's plan
            // replaces it only if worth the churn. (The routes flown are
            // repaired as lists: pricing them first would cost a pass over
            // the fleet for nothing.)
            Some(prev) => {
                // The clock's events (a round's start re-inserts every
                // sink; a silent UAV's sinks go to others) change many
                // routes at once: the repair is sent at once and the
                // iterations refine it at the next step, so the UAVs hear a
                // route without waiting for them (on the default network
                // they were 330 to 800 us of a round start's re-plan).
                let clock = trigger.is_some_and(|t| t.kind == TriggerKind::Clock);
                let effort = if clock && !self.planner.replanner.repairs_only() {
                    self.st.refine = true;
                    Effort::RepairOnly
                } else {
                    Effort::Event
                };
                let r = self.planner.replanner.repair(p, &prev, &state, effort).ok()?;
                if self.worth_it(&r.repaired, &r.improved) {
                    r.improved
                } else {
                    r.repaired
                }
            }
            None => self.planner.replanner.plan(p, &state).ok()?,
        };
        let mut out = self.publish(&state, &commits, plan, published, wall, false);
        out.trigger = trigger;
        Some(out)
    }

    /// Idle: improve the plan being flown; send it only if it is cheaper by
    /// the margin (or visits more).
    fn improve(&mut self, now: f64, wall: u64) -> Option<Planned> {
        if !self.planner.replanner.improves() || wall.saturating_sub(self.st.improved_wall) < IMPROVE_EVERY_NS {
            return None;
        }
        self.st.improved_wall = wall;
        self.improve_with(Effort::Background, now, wall)
    }

    /// The step after a clock event's repair: the event re-plan's own
    /// iterations, from the plan being flown (the repair), sent only if
    /// worth the churn; a background improvement, not timed as an event.
    fn refine(&mut self, now: f64, wall: u64) -> Option<Planned> {
        self.improve_with(Effort::Event, now, wall)
    }

    /// `search` from the plan being flown; the plan if worth sending.
    fn improve_with(&mut self, effort: Effort, now: f64, wall: u64) -> Option<Planned> {
        let (state, commits) = self.view(now);
        let prev = self.flown_plan(&state)?;
        let better = self.planner.replanner.improve(self.problem, &prev, &state, effort)?.ok()?;
        if !self.worth_it(&prev, &better) {
            return None;
        }
        Some(self.publish(&state, &commits, better, 0, wall, true))
    }

    /// Whether `new` should replace `old`: it visits more sinks, or as many
    /// at a Z lower by more than the margin.
    fn worth_it(&self, old: &RoundPlan, new: &RoundPlan) -> bool {
        let ((ou, oz), (nu, nz)) = (old.key(), new.key());
        nu < ou || (nu == ou && nz < oz - self.planner.margin * oz.abs())
    }

    /// The plan being flown, for `state`: each live UAV's current route past
    /// the collections it has done (None before the first plan).
    fn flown_plan(&self, state: &PlanState) -> Option<RoundPlan> {
        plan_of(self.problem, state, self.flown_routes(state)?).ok()
    }

    /// [`Picture::flown_plan`]'s collections, UAV by UAV, unpriced.
    fn flown_routes(&self, state: &PlanState) -> Option<Vec<Vec<usize>>> {
        let p = self.problem;
        if self.st.current.iter().all(Option::is_none) {
            return None;
        }
        // Repairing alone (no iterations), a round's start is seeded with
        // the routes flown last round: each UAV's collections of that round
        // in the order the sinks' readiness says it made them, then what its
        // assignment still holds. Else a round's start inserts every sink
        // afresh: at 1,000 x 50 its re-plan took 8 to 11 ms, seeded so 1.4
        // to 1.8 ms (the last assignments alone hold only the round's last
        // part: 3 to 4 ms), and rounds 1 and 2 flew 7% cheaper (one run
        // each). With iterations to improve it, a fresh start flew 4%
        // cheaper on the default network than the last-assignment seed
        // (one run each).
        let seeding = self.planner.replanner.repairs_only();
        // (The sinks are looked through only when a route needs its seed,
        // not at every event.)
        let earlier = self.st.current.iter().flatten().any(|a| Some(a.round) < self.st.round);
        let mut flown: Vec<Vec<(f64, usize)>> = vec![Vec::new(); p.uavs.len()];
        if let (true, Some(last)) = (seeding && earlier, self.st.round.and_then(|r| r.checked_sub(1))) {
            for (s, r) in self.st.readiness.iter().enumerate() {
                let Some(r) = r.filter(|r| r.last_collected_by >= 0 && r.last_collected_at >= 0.0) else { continue };
                if self.round_of(r.last_collected_at) == last {
                    flown[r.last_collected_by as usize].push((r.last_collected_at, s));
                }
            }
            flown.iter_mut().for_each(|f| f.sort_by(|x, y| x.0.total_cmp(&y.0)));
        }
        let collect = (0..p.uavs.len())
            .map(|u| {
                let (Some(a), true) = (&self.st.current[u], self.st.uavs[u].alive) else {
                    return Vec::new();
                };
                let seed = seeding && Some(a.round) < self.st.round;
                let done = if seed { 0 } else { self.st.uavs[u].done_under(a) };
                let before = flown[u].iter().filter(|_| seed).map(|&(_, s)| s);
                let still = a.collections().skip(done).filter_map(|n| match node_from_wire(p, n) {
                    Some(Node::Sink(s)) => Some(s),
                    _ => None,
                });
                // (A sink twice in the list is kept where it comes first.)
                before.chain(still).filter(|&s| !state.sinks[s].taken).collect()
            })
            .collect();
        Some(collect)
    }
}

/// What one journal record made the allocator do.
#[derive(Debug, Default)]
pub struct Applied {
    /// Assignments to send, in order (new plan first, then re-sends).
    pub sent: Vec<Assignment>,
    /// The event the new plan answers.
    pub trigger: Option<Trigger>,
    /// A snapshot that does not fit the problem was refused.
    pub refused: bool,
    /// The plan made, if one was.
    pub planned: Option<Planned>,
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
                if let Some(mut planned) = self.plan(*now, *wall) {
                    out.sent = std::mem::take(&mut planned.sent);
                    out.trigger = planned.trigger;
                    out.planned = Some(planned);
                }
                out.sent.extend(self.resends(*wall));
            }
            Record::Decision(_) | Record::End | Record::Gap { .. } => {}
        }
        out
    }
}

#[cfg(test)]
mod tests;
