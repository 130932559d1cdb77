//! A run from set-up to summary: the run directory and `run.json`
//! ([`Setup`]), the run's services as the supervisor holds them
//! ([`Domain`]), the flight between the start and the end of the drain
//! ([`Flight`]), then stop, clean and summarise.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use datamule_abi::child_to_supervisor::Heartbeat;
use datamule_abi::supervisor_to_all::{Control, Phase};
use datamule_abi::uav_to_allocator::{Telemetry, UavPhase};
use datamule_abi::Header;
use datamule_planner::scenario::{Format, DEFAULT_SCENARIO};
use datamule_planner::{Cooperative, PlanState, Scenario, Solver};
use datamule_wire::authority::{Member, SeqMark, SeqVerdict};
use datamule_wire::clock::{mono_ns, wall_ns};
use datamule_wire::config::{Overrides, RuntimeConfig};
use datamule_wire::files::ledger;
use datamule_wire::ipc::{self, topic, Ipc, Notifier, Publisher, RunServices, RunSize, Subscriber};
use datamule_wire::refusals::{Refusals, UNAUTHORISED};
use datamule_wire::rundir::{write_json, RunDir, RunDirError, RunInfo};
use datamule_wire::seal::Keyring;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::{Node, PayloadHeader};

use crate::children::{Children, RunKeys};
use crate::console::Progress;
use crate::summary::{self, Summary};
use crate::{domain, Role, RunOptions, SupervisorError, Until, Watch, Watcher};

/// How often the supervisor reaps, restarts, reads telemetry and asks the
/// watcher; a child's death is noticed within this.
const TICK: Duration = Duration::from_millis(50);
/// How often the progress line is shown (and the ledger counted for it).
const PROGRESS_EVERY: Duration = Duration::from_secs(1);
/// The fleet is checked for being home only this long after the drain was
/// published: telemetry older than the drain says nothing about it.
const DRAIN_SETTLE: Duration = Duration::from_millis(500);

/// Run a scenario with the full process set.
pub fn run(opts: &RunOptions) -> Result<Summary, SupervisorError> {
    run_watched(opts, None)
}

/// Run a scenario with the full process set and an optional watcher.
pub fn run_watched<'w>(
    opts: &RunOptions,
    mut watcher: Option<&mut (dyn Watcher + 'w)>,
) -> Result<Summary, SupervisorError> {
    let started = Instant::now();
    let Setup { scenario, cfg, dir, mut info, keys } = Setup::prepare(opts)?;
    let p = &scenario.problem;
    let size = RunSize {
        uavs: p.uavs.len(),
        sinks: p.sinks.len(),
        sink_procs: info.sink_procs,
        sinks_per_proc: cfg.sinks_per_process,
    };
    let mut domain = Domain::open(&dir, &info, &size, Keyring::everyone(&keys.master, Member::SUPERVISOR, &size))?;
    let mut children =
        Children::new(&dir, &keys, &cfg, &size, &opts.launch_prefix, opts.console.clone(), &domain.config)?;
    let drain_timeout = cfg.drain_timeout_ms.map_or_else(
        || Duration::from_secs(30).max(info.clock().wall(4.0 * info.round_minutes)),
        Duration::from_millis,
    );
    let mut flight = Flight {
        opts,
        dir: &dir,
        info: &mut info,
        children: &mut children,
        domain: &mut domain,
        watcher: watcher.as_deref_mut(),
        latest: vec![None; p.uavs.len()],
        refusals: Refusals::open(&dir, "supervisor"),
        drain_timeout,
    };
    let result = flight.fly();
    flight.refusals.flush();
    let refused = flight.refusals.get(UNAUTHORISED);
    if let Some(w) = watcher {
        w.before_stop(&children.list);
    }
    children.stop();
    let leftover = domain.close(&info.prefix);
    if let (true, Some(c)) = (leftover > 0, &opts.console) {
        let s = if leftover == 1 { "y" } else { "ies" };
        c.note(&format!("removed {leftover} shared-memory entr{s} of this run's domain"));
    }
    // Every process that held the key has stopped: it goes on disk now,
    // for `datamule ledger verify` (however the flight ended; after the
    // domain is cleaned, so a run directory gone meanwhile leaves nothing
    // in /dev/shm).
    let kept = keys.readings.write_new(&dir.key());
    let Flown { rounds, drained, interrupted } = result?;
    kept?;
    let mut summary = summary::compute(&dir, p, info.sink_procs)?;
    summary.rounds = rounds;
    summary.drained = drained;
    summary.interrupted = interrupted;
    summary.wall_seconds = started.elapsed().as_secs_f64();
    summary.throughput_bytes_per_s = summary.bytes.delivered as f64 / summary.wall_seconds.max(1e-9);
    summary.restarts = restarts_by_role(&children);
    summary.watchdog_restarts = children.watchdog_kills();
    summary.watchdog_spared = children.watchdog_spared();
    if refused > 0 {
        let own = summary.messages_refused.entry("supervisor".into()).or_default();
        own.insert(UNAUTHORISED.into(), refused);
    }
    summary.conformance.solver = cfg.solver.to_string();
    // The drain round is planned but not flown.
    summary.conformance.rounds.retain(|r| r.round < rounds);
    write_json(&dir.summary(), &summary)?;
    Ok(summary)
}

/// How many drain timeouts the drain may last in all while it makes
/// progress.
const DRAIN_PATIENCE: u32 = 10;

/// The drain's progress: what the fleet carried at the last look, the
/// most readings the ledger held, and when either last moved. The fleet
/// carrying more is progress too: a drain collects what the sinks still
/// hold before it delivers it.
#[derive(Debug)]
struct DrainProgress {
    last: Instant,
    carried: Option<u64>,
    most_delivered: u64,
}

impl Default for DrainProgress {
    fn default() -> Self {
        DrainProgress { last: Instant::now(), carried: None, most_delivered: 0 }
    }
}

impl DrainProgress {
    /// Note what the fleet carries and the ledger holds at `now`.
    fn see(&mut self, carried: u64, delivered: u64, now: Instant) {
        if self.carried != Some(carried) || delivered > self.most_delivered {
            self.last = now;
        }
        self.carried = Some(carried);
        self.most_delivered = self.most_delivered.max(delivered);
    }
}

/// How a flight ended.
#[derive(Debug, Clone, Copy)]
struct Flown {
    /// Rounds flown (before the drain).
    rounds: u32,
    /// Every UAV home with nothing on board at the end.
    drained: bool,
    /// Stopped by SIGTERM or SIGINT.
    interrupted: bool,
}

/// Restarts by role, and `total`.
fn restarts_by_role(children: &Children) -> BTreeMap<String, u32> {
    let mut restarts = BTreeMap::new();
    for role in Role::CHILDREN {
        let n = children.list.iter().filter(|c| c.role == role).map(|c| c.restarts).sum();
        restarts.insert(role.name().to_owned(), n);
    }
    restarts.insert("total".into(), children.restarts());
    restarts
}

/// A run set up on disk: its scenario and runtime table (with the command
/// line's overrides), its directory, and `run.json` written (the clock
/// epoch is 0 until the start).
struct Setup {
    scenario: Scenario,
    cfg: RuntimeConfig,
    dir: RunDir,
    info: RunInfo,
    /// The readings' MAC key (in memory until the run ends) and the
    /// master of every process's own key (never written).
    keys: RunKeys,
}

impl Setup {
    fn prepare(opts: &RunOptions) -> Result<Setup, SupervisorError> {
        let (scenario, text, format) = match &opts.scenario {
            Some(path) => {
                let s = Scenario::load(path)?;
                let text =
                    std::fs::read_to_string(path).map_err(|source| RunDirError::Io { path: path.clone(), source })?;
                let json = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json"));
                (s, text, if json { Format::Json } else { Format::Toml })
            }
            None => (Scenario::default_scenario(), DEFAULT_SCENARIO.to_owned(), Format::Toml),
        };
        let cfg = RuntimeConfig::of(&scenario)?.with(&Overrides {
            time_scale: opts.time_scale,
            sinks_per_process: opts.sinks_per_process,
            solver: opts.solver,
            reading_bytes: opts.reading_bytes,
        })?;
        // The supervisor holds the readings' key in memory: not readable
        // through /proc by another process of the same user.
        if let Err(e) = datamule_wire::child::private_memory() {
            tracing::warn!("cannot make the supervisor non-dumpable: {e}");
        }
        // The run directory, its logs, ledger and buffers are the user's
        // alone: children inherit the mask.
        nix::sys::stat::umask(nix::sys::stat::Mode::from_bits_truncate(0o077));
        let root = opts
            .run_dir
            .clone()
            .unwrap_or_else(|| PathBuf::from("runs").join(format!("run-{}", wall_ns() / 1_000_000)));
        let dir = RunDir::new(&root);
        if dir.info_path().exists() {
            return Err(SupervisorError::RunDirInUse(root));
        }
        dir.create()?;
        // The MAC key of the run's readings: sinks and ledger get it on
        // their standard input (`Children`); on disk only once the run ends.
        let keys = RunKeys::generate()?;
        let scenario_file = dir.write_scenario(&text, format)?;
        let round_minutes = cfg.round_minutes.unwrap_or_else(|| (1.5 * makespan(&scenario)).ceil().max(1.0));
        let info = RunInfo {
            prefix: domain::fresh_prefix(),
            epoch_ns: 0,
            epoch_wall_ns: 0,
            time_scale: cfg.time_scale,
            scenario_file,
            round_minutes,
            handover_lease_min: cfg.handover_lease_min.unwrap_or(2.0 * round_minutes),
            sink_procs: scenario.problem.sinks.len().div_ceil(cfg.sinks_per_process),
            uavs: scenario.problem.uavs.len(),
            supervisor_pid: std::process::id(),
            runtime: cfg.clone(),
        };
        write_json(&dir.info_path(), &info)?;
        Ok(Setup { scenario, cfg, dir, info, keys })
    }
}

/// The process that sent a sample (its node id's pid).
fn sender_pid(node: &iceoryx2::identifiers::UniqueNodeId) -> Option<u32> {
    node.pid::<Ipc>().ok().and_then(|p| u32::try_from(p.value()).ok())
}

/// The first round's planned makespan, minutes.
fn makespan(s: &Scenario) -> f64 {
    let p = &s.problem;
    let state = PlanState::round_start(p);
    let Ok(plan) = Cooperative.solve(p, &state) else { return 1.0 };
    plan.routes
        .iter()
        .map(|r| {
            let last = r.eval.arrivals.last().copied().unwrap_or(0.0);
            last + r.delivery.as_ref().map_or(0.0, |d| d.length / p.uavs[r.uav].speed)
        })
        .fold(0.0, f64::max)
}

/// The run's services as the supervisor holds them: every service (alive
/// for the run's length), the control publisher, a telemetry subscriber
/// (for the drain check) and a notifier on every wake-up.
struct Domain {
    config: iceoryx2::config::Config,
    node: Node<Ipc>,
    services: RunServices,
    control: Publisher<Control>,
    telemetry: Subscriber<Telemetry>,
    heartbeat: Subscriber<Heartbeat>,
    wakes: Vec<Notifier>,
    seq: u64,
    /// Every process's key: the supervisor seals control with its own and
    /// checks heartbeats and telemetry with the sender's.
    keys: Keyring,
}

impl Domain {
    fn open(dir: &RunDir, info: &RunInfo, size: &RunSize, keys: Keyring) -> Result<Domain, SupervisorError> {
        let config = dir.ipc_config(info)?;
        // Within the children's start timeout, as theirs.
        let limit = Duration::from_millis(info.runtime.start_timeout_ms);
        let node = datamule_wire::child::bounded(limit, "creating the supervisor's iceoryx2 node", || {
            ipc::node(&config, "supervisor")
        })?;
        // iceoryx2 catches SIGTERM and SIGINT from its first wait on: from
        // here on, then, a signal stops the run through the node's wait
        // (the start asks it too) instead of killing the supervisor.
        if node.wait(Duration::ZERO).is_err() {
            return Err(SupervisorError::Interrupted);
        }
        let services = ipc::create_all(&node, size)?;
        // (The first node made the domain's management segment; the
        // children come later.)
        let opened = domain::make_private(&info.prefix);
        if opened > 0 {
            tracing::debug!("{opened} shared-memory entries of the domain made private (0600)");
        }
        let control = ipc::publisher(&node, &topic::CONTROL, 0)?;
        let telemetry = ipc::subscriber(&node, &topic::TELEMETRY, 0)?;
        let heartbeat = ipc::subscriber(&node, &topic::HEARTBEAT, 0)?;
        let wakes = services.notifiers()?;
        Ok(Domain { config, node, services, control, telemetry, heartbeat, wakes, seq: 0, keys })
    }

    /// Publish the run's phase and clock, and wake every process.
    fn publish(&mut self, phase: Phase, info: &RunInfo) {
        self.seq += 1;
        let c = Control {
            header: Header { seq: self.seq, sim_time: info.clock().now(), mono_ns: mono_ns(), ..Header::default() },
            phase: phase as u32,
            _pad: 0,
            epoch_ns: info.epoch_ns,
            scale: info.time_scale,
        };
        let _ = self.control.send_copy(self.keys.sealed(c));
        for w in &self.wakes {
            let _ = w.notify();
        }
    }

    /// Drop every port and service, then clean the domain (once every
    /// child is gone). Returns the shared-memory entries removed.
    fn close(self, prefix: &str) -> usize {
        let Domain { config, node, services, control, telemetry, heartbeat, wakes, .. } = self;
        drop((control, telemetry, heartbeat, wakes, services));
        drop(node);
        domain::clean(&config, prefix)
    }
}

/// The run between the start and the end of the drain.
struct Flight<'a, 'w> {
    opts: &'a RunOptions,
    dir: &'a RunDir,
    info: &'a mut RunInfo,
    children: &'a mut Children,
    domain: &'a mut Domain,
    watcher: Option<&'a mut (dyn Watcher + 'w)>,
    /// Each UAV's latest telemetry, and when it came (and in monotonic ns).
    latest: Vec<Option<(Telemetry, Instant, u64)>>,
    /// Telemetry and heartbeats not from the child they name (counted,
    /// dropped).
    refusals: Refusals,
    drain_timeout: Duration,
}

impl Flight<'_, '_> {
    /// Start every child, publish the start, supervise until the end and
    /// the drain (or a SIGTERM or SIGINT, start-up included); returns the
    /// rounds flown and how it ended.
    fn fly(&mut self) -> Result<Flown, SupervisorError> {
        // A SIGTERM or SIGINT during the start (iceoryx2's handler, which
        // the node's wait asks) stops it too.
        let node = &self.domain.node;
        let interrupted = || node.wait(Duration::ZERO).is_err();
        for slot in 0..self.children.list.len() {
            match self.children.start_and_wait(slot, &interrupted) {
                Err(SupervisorError::Interrupted) => return Ok(Flown { rounds: 0, drained: false, interrupted: true }),
                started => started?,
            }
        }
        self.info.epoch_ns = mono_ns();
        self.info.epoch_wall_ns = wall_ns();
        write_json(&self.dir.info_path(), &*self.info)?;
        self.domain.publish(Phase::Run, self.info);
        self.children.arm_watchdog();
        let t0 = Instant::now();
        let mut last_progress = Instant::now();
        let mut delivered = 0u64;
        let mut draining: Option<(Instant, u32)> = None;
        // The drain's last progress: when the fleet last carried fewer
        // readings, or the ledger held more, than ever before in the drain.
        let mut drain_progress = DrainProgress::default();
        loop {
            if self.domain.node.wait(TICK).is_err() {
                let round = (self.info.clock().now() / self.info.round_minutes).floor().max(0.0) as u32;
                return Ok(Flown { rounds: draining.map_or(round, |(_, r)| r), drained: false, interrupted: true });
            }
            self.read_heartbeats();
            self.children.supervise()?;
            // History (the run's phase and clock) reaches a late subscriber,
            // such as a restarted child, only when the publisher looks for
            // new connections: there are no background threads to do it.
            let _ = self.domain.control.update_connections();
            self.read_telemetry();
            // Counted as they happen, as every child counts.
            self.refusals.flush();
            let now_min = self.info.clock().now();
            let round = (now_min / self.info.round_minutes).floor().max(0.0) as u32;
            self.watch(now_min, t0.elapsed(), draining.is_some())?;
            if last_progress.elapsed() >= PROGRESS_EVERY {
                delivered = ledger::open_read_only(&self.dir.ledger_db())
                    .and_then(|db| ledger::row_count(&db))
                    .unwrap_or(delivered);
                self.progress(&Progress {
                    draining: draining.is_some(),
                    round,
                    now_min,
                    delivered,
                    restarts: self.children.restarts(),
                });
                last_progress = Instant::now();
            }
            let done = match self.opts.until {
                Until::Rounds(n) => now_min >= n as f64 * self.info.round_minutes,
                Until::Wall(d) => t0.elapsed() >= d,
            };
            if done && draining.is_none() {
                self.domain.publish(Phase::Drain, self.info);
                draining = Some((Instant::now(), round));
            }
            if let Some((since, rounds)) = draining {
                let carried = self.latest.iter().flatten().map(|(t, _, _)| u64::from(t.carried_readings)).sum();
                drain_progress.see(carried, delivered, Instant::now());
                if since.elapsed() > DRAIN_SETTLE {
                    if self.all_home(since) && self.children.all_up() {
                        return Ok(Flown { rounds, drained: true, interrupted: false });
                    }
                    // Given up after the timeout with no reading moved (a
                    // fleet still collecting or delivering an overload goes
                    // on), and at most DRAIN_PATIENCE timeouts in all.
                    let stalled = drain_progress.last.elapsed() > self.drain_timeout;
                    if stalled || since.elapsed() > DRAIN_PATIENCE * self.drain_timeout {
                        let why = if stalled { "no reading collected or delivered" } else { "still moving readings" };
                        tracing::warn!(
                            "drain timed out after {:?} ({why} for {:?}); the fleet as last heard: {}",
                            since.elapsed(),
                            drain_progress.last.elapsed(),
                            self.fleet_line()
                        );
                        return Ok(Flown { rounds, drained: false, interrupted: false });
                    }
                }
            }
        }
    }

    /// Heartbeats since the last tick, each credited to the child whose
    /// process sent it (by its node's pid, not by what it says).
    fn read_heartbeats(&mut self) {
        while let Ok(Some(b)) = self.domain.heartbeat.receive() {
            let pid = sender_pid(&b.header().node_id());
            let beat: Heartbeat = *b.payload();
            let keys = &self.domain.keys;
            let known = pid.is_some_and(|p| self.children.beat(p, &beat, keys) || self.children.was_child(p));
            if !known {
                self.refusals.add(UNAUTHORISED, 1);
            }
        }
    }

    /// Telemetry since the last tick, from each UAV's own process only (the
    /// drain ends on what it says).
    fn read_telemetry(&mut self) {
        while let Ok(Some(s)) = self.domain.telemetry.receive() {
            let t: Telemetry = *s.payload();
            let pid = sender_pid(&s.header().node_id());
            let from_it = pid.and_then(|p| self.children.slot_of(p)).is_some_and(|slot| {
                let c = &self.children.list[slot];
                c.role == Role::Uav && c.index == t.uav as usize && c.incarnation == t.header.incarnation
            }) && self.domain.keys.check(Member::uav(t.uav as usize), &t).is_ok();
            let now = mono_ns();
            match self.latest.get_mut(t.uav as usize) {
                // Newer than the UAV's last, not pushed far ahead: the
                // drain ends on what it says, so a replay must not count.
                Some(slot) if from_it => {
                    let mark =
                        slot.as_ref().map(|(last, _, at_ns)| SeqMark { at_ns: *at_ns, ..SeqMark::of(&last.header, 0) });
                    if SeqMark::judge(mark.as_ref(), &t.header, now) == SeqVerdict::New {
                        *slot = Some((t, Instant::now(), now));
                    } else {
                        self.refusals.add(UNAUTHORISED, 1);
                    }
                }
                // A dead UAV's last words, read after its restart: stale.
                _ if pid.is_some_and(|p| self.children.was_child(p)) => {}
                _ => self.refusals.add(UNAUTHORISED, 1),
            }
        }
    }

    fn watch(&mut self, now_min: f64, elapsed: Duration, draining: bool) -> Result<(), SupervisorError> {
        let Some(w) = self.watcher.as_deref_mut() else { return Ok(()) };
        w.tick(&Watch {
            node: &self.domain.node,
            children: &self.children.list,
            dir: self.dir,
            info: self.info,
            now_min,
            elapsed,
            draining,
        })
    }

    fn progress(&self, p: &Progress) {
        if let Some(c) = &self.opts.console {
            c.progress(p);
        }
    }

    /// Each UAV as last heard: phase, node, readings carried, and how long
    /// ago (what a drain that timed out waited for).
    fn fleet_line(&self) -> String {
        let each = self.latest.iter().enumerate().map(|(u, t)| match t {
            Some((t, at, _)) => format!(
                "uav-{u} {:?} at node {} carrying {} ({:.1} s ago)",
                UavPhase::from_wire(t.phase),
                t.at,
                t.carried_readings,
                at.elapsed().as_secs_f64()
            ),
            None => format!("uav-{u} not heard"),
        });
        each.collect::<Vec<_>>().join("; ")
    }

    /// Whether every UAV reported, since the drain began, that it is idle
    /// at a base with nothing on board.
    fn all_home(&self, since: Instant) -> bool {
        self.latest.iter().all(|t| {
            t.is_some_and(|(t, at, _)| {
                UavPhase::from_wire(t.phase) == Some(UavPhase::Idle) && t.carried_readings == 0 && at > since
            })
        })
    }
}

#[cfg(test)]
mod tests {
    use super::DrainProgress;

    #[test]
    fn the_drain_progresses_while_readings_move() {
        let t0 = std::time::Instant::now();
        let at = |s: u64| t0 + std::time::Duration::from_secs(s);
        let mut p = DrainProgress::default();
        p.see(10, 5, at(1));
        assert_eq!(p.last, at(1), "the first look is progress");
        // Nothing moved: no progress.
        p.see(10, 5, at(2));
        assert_eq!(p.last, at(1));
        // Collected (more carried), delivered (fewer carried, more in the
        // ledger): progress.
        p.see(12, 5, at(3));
        assert_eq!(p.last, at(3));
        p.see(9, 8, at(4));
        assert_eq!(p.last, at(4));
        // The ledger's count read again, unchanged: not progress.
        p.see(9, 8, at(5));
        p.see(9, 7, at(6));
        assert_eq!(p.last, at(4), "a count read lower is not progress");
        assert_eq!((p.carried, p.most_delivered), (Some(9), 8));
    }
}
