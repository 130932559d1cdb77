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
//! repairs the plan being flown (the routes of the current assignments, past
//! the stops done) for the new state, so an event changes what it touches
//! and keeps the rest; `cooperative` re-solves the fleet. Between events,
//! idle ticks improve the plan in the background, and a changed route is
//! sent only if the plan gets cheaper by a margin. Budgets are iterations,
//! so a recording replays to the same decisions.
//!
//! It re-plans on events: a round start, a sink collected (readiness or
//! telemetry says so), a UAV reaching a stop or going idle, a UAV that
//! could not keep a bound, a UAV silent past its deadline (presumed dead:
//! it is planned as unable to fly, so its sinks go to others), a UAV back
//! after a restart, and the drain phase. Assignments are re-sent while a
//! UAV's telemetry shows an older epoch, so none is lost for good. A
//! restarted allocator rebuilds its picture from the services' history
//! (last readiness of each sink, last telemetry of each UAV) and fresh
//! telemetry; epochs are microseconds of the host's monotonic clock (the
//! step's `wall`, [`datamule_wire::clock::mono_ns`]) and so keep rising
//! across restarts, whatever the wall clock does.

use std::time::Duration;

use datamule_planner::model::Node;
use datamule_planner::plan::Route;
use datamule_planner::{
    plan_of, Cooperative, Location, PlanState, Problem, RoundPlan, Search, SearchCache, SinkState, Solver, UavState,
};
use datamule_wire::abi::allocator_to_uav::{Assignment, StopAction};
use datamule_wire::abi::sink_to_allocator::Readiness;
use datamule_wire::abi::supervisor_to_all::{Control, Phase};
use datamule_wire::abi::uav_to_allocator::Telemetry;
use datamule_wire::abi::MAX_PATH;
use datamule_wire::config::{RuntimeConfig, RuntimeSolver};
use datamule_wire::nodes::node_from_wire;

use crate::commit::{commit, Commit};
use crate::path::route_path;
use crate::record::Record;
use crate::state::{PictureState, UavView};

/// Re-send an unacknowledged assignment after this long (wall).
const RESEND_NS: u64 = 200_000_000;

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
    /// What the search derives from the problem alone, built once.
    cache: Option<SearchCache>,
    st: PictureState,
}

/// Background improvement runs at most this often (wall).
const IMPROVE_EVERY_NS: u64 = 250_000_000;
/// The lead is at least this many times the recent dispatch delay, and at
/// most this long.
const DISPATCH_SLACK: f64 = 1.5;
const MAX_LEAD_NS: f64 = 2e9;

/// How the picture plans (from `[runtime]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Planner {
    pub solver: RuntimeSolver,
    pub replan: Search,
    pub improve: Search,
    pub margin: f64,
}

impl Planner {
    pub fn of(cfg: &RuntimeConfig) -> Self {
        let budget = (cfg.replan_budget_ms > 0.0).then(|| Duration::from_secs_f64(cfg.replan_budget_ms / 1e3));
        let search = |iterations| Search { budget, iterations: Some(iterations), seed: 1, local_search: false };
        Planner {
            solver: cfg.solver,
            replan: search(cfg.replan_iterations),
            improve: search(cfg.improve_iterations),
            margin: cfg.resend_margin,
        }
    }
}

/// A plan made: what to send, and the figures of the plan.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Planned {
    pub sent: Vec<Assignment>,
    /// Receipt wall time of the readiness that triggered it.
    pub trigger: Option<u64>,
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
            cache: None,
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
                started_wall: None,
                improved_wall: 0,
                dispatch_ns: 0,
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
            && r.pending_bytes <= u64::from(r.pending) * datamule_wire::abi::MAX_READING_BYTES as u64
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
            self.mark_dirty(Some((recv_wall, r.header.mono_ns)));
        }
    }

    /// A telemetry message.
    pub fn on_telemetry(&mut self, t: &Telemetry, recv_wall: u64) {
        let u = t.uav as usize;
        let finite =
            t.pos.iter().chain([&t.energy_used, &t.at_time, &t.busy_until, &t.leg_remaining_m]).all(|x| x.is_finite());
        let nodes = (self.problem.bases.len() + self.problem.sinks.len()) as i32;
        let node_ok = |n: i32| n == datamule_wire::abi::NO_NODE || (0..nodes).contains(&n);
        // Every number in range before it reaches the planner: a leg no
        // longer than the longest distance between two nodes, energy used
        // not negative, nodes of the network, a path index of a path.
        let in_range = (0.0..=self.longest_leg_m).contains(&t.leg_remaining_m)
            && t.energy_used >= 0.0
            && [t.at, t.leg_from, t.leg_to].into_iter().all(node_ok)
            && (-1..=datamule_wire::abi::MAX_PATH as i32).contains(&t.path_index)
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
        if let Some(prev) = &view.last {
            let h = &t.header;
            if h.incarnation < prev.header.incarnation
                || (h.incarnation == prev.header.incarnation && h.seq <= prev.header.seq)
            {
                self.st.dropped += 1;
                return;
            }
            replan |= h.incarnation != prev.header.incarnation
                || t.done != prev.done
                || t.phase != prev.phase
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
                let (Some(cur), Some(t), true) = (&self.st.current[u], &self.st.uavs[u].last, self.st.uavs[u].alive)
                else {
                    return None;
                };
                commit(p, u, cur, t, now + lead_min, bytes)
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
            return None;
        }
        if !self.st.dirty {
            return self.improve(now, wall);
        }
        self.st.dirty = false;
        let trigger = self.st.trigger_wall.take();
        let published = self.st.trigger_published.take().unwrap_or(0);
        let p = self.problem;
        let (state, commits) = self.view(now);
        let plan = match self.planner.solver {
            RuntimeSolver::Cooperative => Cooperative.solve(p, &state).ok()?,
            RuntimeSolver::Search => match self.flown_plan(&state) {
                // The repair changes what the event touched; the search's
                // plan replaces it only if worth the churn.
                Some(prev) => {
                    let cache = self.cache.get_or_insert_with(|| SearchCache::new(p));
                    let (repaired, improved) =
                        self.planner.replan.repair_and_improve_cached(cache, p, &prev, &state).ok()?;
                    if self.worth_it(&repaired, &improved) {
                        improved
                    } else {
                        repaired
                    }
                }
                None => self.planner.replan.solve(p, &state).ok()?,
            },
        };
        let mut out = self.publish(&state, &commits, plan, published, wall, false);
        out.trigger = trigger;
        Some(out)
    }

    /// Idle: improve the plan being flown; send it only if it is cheaper by
    /// the margin (or visits more).
    fn improve(&mut self, now: f64, wall: u64) -> Option<Planned> {
        if self.planner.solver != RuntimeSolver::Search
            || self.planner.improve.iterations == Some(0)
            || wall.saturating_sub(self.st.improved_wall) < IMPROVE_EVERY_NS
        {
            return None;
        }
        self.st.improved_wall = wall;
        let (state, commits) = self.view(now);
        let prev = self.flown_plan(&state)?;
        let cache = self.cache.get_or_insert_with(|| SearchCache::new(self.problem));
        let (_, better) = self.planner.improve.repair_and_improve_cached(cache, self.problem, &prev, &state).ok()?;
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
        let p = self.problem;
        if self.st.current.iter().all(Option::is_none) {
            return None;
        }
        let collect = (0..p.uavs.len())
            .map(|u| {
                let (Some(a), Some(t), true) = (&self.st.current[u], &self.st.uavs[u].last, self.st.uavs[u].alive)
                else {
                    return Vec::new();
                };
                let done = done_under(a, t);
                a.collections()
                    .skip(done)
                    .filter_map(|n| match node_from_wire(p, n) {
                        Some(Node::Sink(s)) if !state.sinks[s].taken => Some(s),
                        _ => None,
                    })
                    .collect()
            })
            .collect();
        plan_of(p, state, collect).ok()
    }

    /// Turn a plan into assignments (routes whose path does not fit an
    /// assignment are cut where it does, and land), keep them as current,
    /// and return those that changed.
    fn publish(
        &mut self,
        state: &PlanState,
        commits: &[Option<Commit>],
        mut plan: RoundPlan,
        published: u64,
        wall: u64,
        background: bool,
    ) -> Planned {
        let p = self.problem;
        // The prefix, then the route from where it ends.
        let full = |r: &Route| {
            let tail = route_path(p, state, r)?;
            let Some(c) = &commits[r.uav] else { return Some(tail) };
            let mut path = c.stops.clone();
            // A prefix that lands, with more to fly: a pass over the base,
            // where the UAV delivers what it carries and goes on.
            if let (Some(last), false) = (path.last_mut(), tail.is_empty()) {
                if last.action == StopAction::Land as u32 {
                    last.action = StopAction::Pass as u32;
                }
            }
            path.extend(tail);
            Some(path)
        };
        let prefix_collects = |u: usize| commits[u].as_ref().map_or(0, |c| c.sinks.len());
        let mut paths: Vec<Option<Vec<_>>> = plan.routes.iter().map(full).collect();
        for _ in 0..8 {
            let long: Vec<usize> =
                (0..paths.len()).filter(|&u| paths[u].as_ref().is_some_and(|x| x.len() > MAX_PATH)).collect();
            if long.is_empty() {
                break;
            }
            let mut collect: Vec<Vec<usize>> = plan.routes.iter().map(|r| r.collect.clone()).collect();
            for &u in &long {
                // Keep the collections whose path fits, with room to land.
                let stops = paths[u].as_ref().expect("long paths exist");
                let fits =
                    stops[..MAX_PATH - MAX_PATH / 8].iter().filter(|s| s.action == StopAction::Collect as u32).count();
                let keep = fits.saturating_sub(prefix_collects(u)).min(collect[u].len().saturating_sub(1));
                collect[u].truncate(keep);
            }
            let Ok(cut) = plan_of(p, state, collect) else { break };
            plan = cut;
            paths = plan.routes.iter().map(full).collect();
        }
        let round = self.st.round.unwrap_or(0);
        self.st.epoch = datamule_wire::clock::epoch_at(wall).max(self.st.epoch + 1);
        // Z of what the fleet will fly: the plan and the committed prefixes.
        let z = plan.cost.total + commits.iter().flatten().map(|c| c.cost).sum::<f64>();
        let mut out = Planned { round, z, unvisited: plan.unvisited.len(), background, ..Planned::default() };
        for (r, path) in plan.routes.iter().zip(paths) {
            let Some(path) = path.filter(|x| x.len() <= MAX_PATH) else {
                tracing::warn!("UAV {}: no path over P fits an assignment; not sent", r.uav);
                continue;
            };
            if !self.st.uavs[r.uav].alive {
                continue;
            }
            let mut a = Assignment {
                epoch: self.st.epoch,
                uav: r.uav as u32,
                round,
                n_stops: path.len() as u32,
                n_collect: (r.collect.len() + prefix_collects(r.uav)) as u32,
                planned_cost: r.eval.terms.total,
                planned_energy: r.eval.terms.travel + r.eval.terms.delivery,
                trigger_published_ns: published,
                ..Assignment::default()
            };
            if let Some(c) = &commits[r.uav] {
                a.commit_from = c.epoch;
                a.prefix_from = c.from;
                a.n_prefix = c.stops.len() as u32;
            }
            a.path[..path.len()].copy_from_slice(&path);
            if self.flying_it_already(state, r.uav, &a) {
                continue;
            }
            tracing::debug!(
                uav = r.uav,
                epoch = a.epoch,
                background,
                "route changed: from {:?}, {:?} landing {:?}, was {:?} landing {:?}",
                state.uavs[r.uav].at,
                a.collections().collect::<Vec<_>>(),
                a.land(),
                self.st.current[r.uav].map(|c| c.collections().collect::<Vec<_>>()),
                self.st.current[r.uav].and_then(|c| c.land())
            );
            self.st.current[r.uav] = Some(a);
            self.st.sent_wall[r.uav] = wall;
            out.sent.push(a);
        }
        out.changed = out.sent.len();
        out
    }

    /// Whether the UAV already flies `a`'s route: it has acknowledged its
    /// current assignment, and what is left of that (past the collections it
    /// has done) is `a`'s collections and landing, in order. Then it keeps
    /// its epoch and is not woken; a re-plan sends only the routes that
    /// changed.
    fn flying_it_already(&self, state: &PlanState, u: usize, a: &Assignment) -> bool {
        let Some(cur) = &self.st.current[u] else { return false };
        // A UAV that says it flies nothing (restarted) has lost it.
        let holds_nothing = self.st.uavs[u].last.is_some_and(|t| t.epoch == 0);
        if cur.round != a.round || holds_nothing {
            return false;
        }
        // Not acknowledged yet: done is what its prefix has passed (re-sends
        // take care of a lost one, with its own epoch). A sink whose
        // collection is known (from the sink, before the UAV says so) is
        // done as well.
        let last = self.st.uavs[u].last;
        let done = last.map_or(0, |t| done_under(cur, &t));
        let t = last.filter(|t| t.epoch == cur.epoch);
        let open = |n: &i32| match node_from_wire(self.problem, *n) {
            Some(Node::Sink(s)) => !state.sinks[s].taken,
            _ => false,
        };
        // (A committed prefix's collections are taken: only the rest counts.)
        let rest_same = cur.collections().skip(done).filter(open).eq(a.collections().filter(open));
        // Landed where it was sent, with nothing more to do: staying is
        // the same route.
        let landed = a.land().is_none() && t.is_some_and(|t| cur.land() == Some(t.at));
        rest_same && (cur.land() == a.land() || landed)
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

/// Collections of `a` the UAV has done, from its telemetry `t`: those it
/// says if it flies `a`; if it flies the epoch `a`'s prefix comes from,
/// those of the prefix it has passed; otherwise none.
fn done_under(a: &Assignment, t: &Telemetry) -> usize {
    if t.epoch == a.epoch {
        return t.done as usize;
    }
    if t.epoch != a.commit_from || a.commit_from == 0 || t.path_index < 0 {
        return 0;
    }
    let passed = (t.path_index as usize).saturating_sub(a.prefix_from as usize).min(a.n_prefix as usize);
    a.stops()[..passed.min(a.stops().len())].iter().filter(|s| s.action == StopAction::Collect as u32).count()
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
mod tests {
    use super::*;
    use datamule_planner::Scenario;
    use datamule_wire::abi::{Header, WireNode};

    fn telemetry(u: u32, seq: u64, at: WireNode) -> Telemetry {
        Telemetry::standing(u, seq, at)
    }

    fn picture<'a>(p: &'a Problem, cfg: RuntimeConfig) -> Picture<'a> {
        let mut pic = Picture::new(p, 10.0, &cfg);
        for u in 0..p.uavs.len() {
            pic.on_telemetry(&telemetry(u as u32, 1, p.uavs[u].base as i32), 0);
        }
        pic
    }

    fn collections(a: &Assignment) -> Vec<i32> {
        a.collections().collect()
    }

    /// Every UAV acknowledges the epoch it was sent, nothing done yet.
    fn acknowledge(pic: &mut Picture<'_>, p: &Problem, sent: &[Assignment], seq: u64) {
        for a in sent {
            let mut t = telemetry(a.uav, seq, p.uavs[a.uav as usize].base as i32);
            t.epoch = a.epoch;
            pic.on_telemetry(&t, 1_000);
        }
    }

    #[test]
    fn out_of_range_numbers_never_reach_the_planner() {
        let s = Scenario::default_scenario();
        let p = &s.problem;
        let mut pic = picture(p, RuntimeConfig::default());
        let good = telemetry(0, 1, 0);
        let bad: [fn(&mut Telemetry); 6] = [
            |t| t.leg_remaining_m = f64::INFINITY,
            |t| t.leg_remaining_m = 1e12,
            |t| t.energy_used = -5.0,
            |t| t.at = 10_000,
            |t| t.path_index = -7,
            |t| t.last_collected = 10_000,
        ];
        for (k, spoil) in bad.iter().enumerate() {
            let mut t = Telemetry { header: Header { seq: 10 + k as u64, ..good.header }, ..good };
            spoil(&mut t);
            pic.on_telemetry(&t, 0);
        }
        assert_eq!(pic.dropped(), 6);
        // None of them was taken: a genuine message with a lower sequence
        // number than theirs is still new.
        pic.on_telemetry(&Telemetry { header: Header { seq: 2, ..good.header }, ..good }, 0);
        assert_eq!(pic.dropped(), 6);
        let fine =
            Readiness { sink: 0, pending: 1, pending_bytes: 256, buffered: 1, produced: 1, ..Readiness::default() };
        let spoilt: [fn(&mut Readiness); 4] =
            [|r| r.pending = 5, |r| r.buffered = 9, |r| r.last_collected_by = 99, |r| r.last_collected_at = f64::NAN];
        for (k, spoil) in spoilt.iter().enumerate() {
            let mut r =
                Readiness { header: Header { seq: 1 + k as u64, ..Header::default() }, last_collected_by: -1, ..fine };
            spoil(&mut r);
            pic.on_readiness(&r, 0);
        }
        assert_eq!(pic.dropped(), 10);
        pic.on_readiness(
            &Readiness {
                header: Header { seq: 9, ..Header::default() },
                last_collected_by: -1,
                last_collected_at: -1.0,
                ..fine
            },
            0,
        );
        assert_eq!(pic.dropped(), 10, "a consistent readiness is taken");
    }

    #[test]
    fn plans_each_sink_once_and_drops_replays_and_nan() {
        for solver in [RuntimeSolver::Search, RuntimeSolver::Cooperative] {
            let s = Scenario::default_scenario();
            let p = &s.problem;
            let mut pic = picture(p, RuntimeConfig { uav_silence_ms: 1_000, solver, ..RuntimeConfig::default() });
            pic.on_telemetry(&telemetry(0, 1, 0), 0);
            let mut nan = telemetry(1, 5, 1);
            nan.pos[0] = f64::NAN;
            pic.on_telemetry(&nan, 0);
            pic.on_telemetry(&telemetry(99, 9, 0), 0);
            assert_eq!(pic.dropped(), 3);
            pic.on_tick(0.0, 0);
            let planned = pic.plan(0.0, 1_000_000).expect("a round start plans");
            assert_eq!(planned.sent.len(), p.uavs.len());
            let mut seen = std::collections::HashSet::new();
            for a in &planned.sent {
                for s in a.collections() {
                    assert!(seen.insert(s), "sink {s} assigned twice in one epoch");
                }
            }
            assert_eq!(seen.len(), p.sinks.len());
            assert!(pic.plan(0.0, 2_000_000).is_none(), "nothing changed: no re-plan");
            // A UAV silent past its deadline is planned as unable to fly.
            pic.on_tick(0.1, 2_000_000_000);
            let again = pic.plan(0.1, 2_000_000_000).expect("silence re-plans");
            assert!(again.sent.is_empty(), "no UAV alive, nothing to send");
        }
    }

    #[test]
    fn a_replan_sends_only_routes_that_changed() {
        let s = Scenario::default_scenario();
        let p = &s.problem;
        let mut pic = picture(p, RuntimeConfig { uav_silence_ms: 10_000, ..RuntimeConfig::default() });
        pic.on_tick(0.0, 0);
        let first = pic.plan(0.0, 1_000_000).expect("a round start plans").sent;
        assert_eq!(first.len(), p.uavs.len());
        acknowledge(&mut pic, p, &first, 2);
        // UAV 0 restarts: it has no assignment any more.
        let mut t = telemetry(0, 1, p.uavs[0].base as i32);
        t.header.incarnation = 1;
        pic.on_telemetry(&t, 2_000);
        let again = pic.plan(0.0, 3_000_000).expect("a restart re-plans").sent;
        let to: Vec<u32> = again.iter().map(|a| a.uav).collect();
        assert_eq!(to, vec![0], "only the restarted UAV needs its route again");
        let before = first.iter().find(|a| a.uav == 0).unwrap();
        assert_eq!(collections(&again[0]), collections(before));
        assert!(again[0].epoch > before.epoch);
    }

    #[test]
    fn a_warm_replan_after_a_uav_is_lost_keeps_the_other_routes() {
        // Fresh data weighted heavily: every UAV flies.
        let s = Scenario::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../scenarios/paper-random-fresh.toml"
        )))
        .expect("the shipped scenario loads");
        let p = &s.problem;
        // No improvement is worth a change here: what is sent is the repair.
        let cfg = RuntimeConfig { uav_silence_ms: 1_000, resend_margin: 1.0, ..RuntimeConfig::default() };
        let mut pic = picture(p, cfg);
        pic.on_tick(0.0, 0);
        let first = pic.plan(0.0, 1_000_000).expect("a round start plans").sent;
        let flying = first.iter().filter(|a| a.n_collect > 0).count();
        assert!(flying >= 3, "the network needs several UAVs flying, {flying} do");
        acknowledge(&mut pic, p, &first, 2);
        // UAV 0 falls silent; the others keep talking.
        for a in first.iter().filter(|a| a.uav != 0) {
            let mut t = telemetry(a.uav, 3, p.uavs[a.uav as usize].base as i32);
            t.epoch = a.epoch;
            pic.on_telemetry(&t, 1_500_000_000);
        }
        pic.on_tick(0.0, 1_600_000_000);
        let lost = collections(first.iter().find(|a| a.uav == 0).unwrap());
        let again = pic.plan(0.0, 1_600_000_000).expect("a lost UAV re-plans").sent;
        assert!(again.iter().all(|a| a.uav != 0), "nothing is sent to a UAV presumed dead");
        let mut now_assigned: Vec<i32> = Vec::new();
        for a in &first {
            if a.uav == 0 {
                continue;
            }
            let new = again.iter().find(|b| b.uav == a.uav).map_or_else(|| collections(a), collections);
            // What it flew before is still its route, in order; the lost
            // UAV's sinks may have been added.
            let old = collections(a);
            let mut it = new.iter();
            assert!(old.iter().all(|s| it.any(|x| x == s)), "UAV {}: {old:?} not kept in {new:?}", a.uav);
            now_assigned.extend(new);
        }
        assert!(lost.iter().all(|s| now_assigned.contains(s)), "every sink of the lost UAV is taken over");
    }

    #[test]
    fn assignments_carry_the_path_over_p_and_the_plan_times() {
        // A sparse P: the tiny network's sinks linked in a chain, each base
        // to its 2 nearest, so legs pass over other sinks.
        let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/tiny.toml"))
            .expect("tiny scenario");
        let chain: Vec<String> = (1..8).map(|i| format!("[\"{i}\", \"{}\"]", i + 1)).collect();
        let sparse =
            text.replace("sink_sink = \"complete\"", &format!("sink_sink = \"none\"\nextra = [{}]", chain.join(", ")));
        let s = Scenario::parse(&sparse, "tiny-sparse", datamule_planner::scenario::Format::Toml)
            .expect("a sparse variant loads");
        let p = &s.problem;
        assert!(!p.metric.is_complete());
        let mut pic = picture(p, RuntimeConfig::default());
        pic.on_tick(0.0, 0);
        let planned = pic.plan(0.0, 1_000_000).expect("a round start plans");
        let state = pic.state(0.0);
        let mut passes = 0;
        for a in &planned.sent {
            let stops = a.stops();
            let u = a.uav as usize;
            let mut from = Node::Base(p.uavs[u].base);
            let mut energy = 0.0;
            for st in stops {
                let node = node_from_wire(p, st.node).expect("a known node");
                let d = (p.pos(node) - p.pos(from)).norm();
                assert!((d - st.leg_m).abs() < 1e-9, "hop {from:?} -> {node:?}: leg {} m, distance {d}", st.leg_m);
                assert!((p.metric.dist(from, node) - d).abs() < 1e-6, "hop {from:?} -> {node:?} is not a link of P");
                energy += p.uavs[u].energy_per_m * d;
                passes += usize::from(st.action == StopAction::Pass as u32);
                from = node;
            }
            assert!(
                (energy - a.planned_energy).abs() < 1e-6 * (1.0 + energy),
                "UAV {u}: path energy against the plan's"
            );
            // The collections' planned arrivals are the cost model's.
            let collect: Vec<usize> = a.collections().map(|n| n as usize - p.bases.len()).collect();
            let route = datamule_planner::cost::evaluate_route(p, &state, u, &collect, None);
            let arrivals: Vec<f64> =
                stops.iter().filter(|s| s.action == StopAction::Collect as u32).map(|s| s.arrive).collect();
            assert_eq!(arrivals, route.arrivals, "UAV {u}");
            if !collect.is_empty() {
                assert_eq!(stops.last().map(|s| s.action), Some(StopAction::Land as u32), "UAV {u} lands");
            }
        }
        assert!(passes > 0, "a sparse P makes the UAVs pass over sinks");
    }

    #[test]
    fn a_route_too_long_for_an_assignment_is_cut_and_lands() {
        // One UAV and 400 sinks: its route's path does not fit MAX_PATH.
        let text = "name = \"long\"\n[cost]\nalpha = 0.5\nbeta = 0.5\ngamma = 1.0\n\
                    [links]\nsink_sink = \"complete\"\nbase_sink = { nearest = 3 }\n\
                    [generate]\nseed = 3\nsinks = 400\nbases = 2\narea = [3000.0, 3000.0]\n\
                    energy = [1.0, 5.0]\nrevisit = [0.0, 1.0]\n\
                    [[uav]]\nid = \"U\"\nbase = \"B1\"\nspeed = 500.0\n";
        let s = Scenario::parse(text, "long", datamule_planner::scenario::Format::Toml).expect("loads");
        let p = &s.problem;
        for solver in [RuntimeSolver::Cooperative, RuntimeSolver::Search] {
            let mut pic = picture(p, RuntimeConfig { solver, ..RuntimeConfig::default() });
            pic.on_tick(0.0, 0);
            let planned = pic.plan(0.0, 1_000_000).expect("a round start plans");
            let a = &planned.sent[0];
            let stops = a.stops();
            assert!(stops.len() <= MAX_PATH && a.n_collect > 100, "{} stops, {} collections", stops.len(), a.n_collect);
            assert_eq!(stops.last().map(|s| s.action), Some(StopAction::Land as u32), "a cut route lands");
            assert!(planned.unvisited > 0, "the cut sinks wait for the next plan");
        }
    }
}
