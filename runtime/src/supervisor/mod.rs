//! `datamule run`: the supervisor.
//!
//! 1. Load the scenario, make the run directory, pick a fresh iceoryx2
//!    prefix, create every service with its final limits.
//! 2. Start ledger, allocator, sinks, UAVs in that order, each counted as
//!    started only when it prints [`crate::READY_LINE`] (or failed after the
//!    start deadline). Then publish the start (the clock epoch).
//! 3. Watch: reap dead children and restart them with exponential backoff;
//!    more restarts than the policy's intensity allows stops the run with
//!    an error. Show progress (round, readings delivered, restarts).
//! 4. At the end (`--rounds` or `--duration`): drain (no new collections,
//!    UAVs deliver what they carry), then stop: SIGTERM, SIGKILL after the
//!    timeout, reap every child, remove dead nodes' iceoryx2 resources.
//! 5. Compute and write the summary from the durable state.

mod child;
pub mod fixture;

use std::path::{Path, PathBuf};
use std::process::Child;
use std::time::{Duration, Instant};

use crossbeam_channel::{unbounded, Receiver};
use datamule_planner::scenario::{Format, DEFAULT_SCENARIO};
use datamule_planner::{Cooperative, PlanState, Scenario, Solver};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde::Serialize;
use thiserror::Error;

pub use child::{backoff, ReadyMsg, Role, Supervised};

use crate::abi::supervisor_to_all::{Control, Phase};
use crate::abi::uav_to_allocator::{Telemetry, UavPhase};
use crate::abi::Header;
use crate::clock::wall_ns;
use crate::config::{RuntimeConfig, RuntimeConfigError};
use crate::ipc::{self, IpcError, Limits};
use crate::rundir::{write_json, RunDir, RunDirError, RunInfo};
use crate::summary::{self, Summary, SummaryError};

/// How the run ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Until {
    Rounds(u32),
    Wall(Duration),
}

/// `datamule run` options.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub scenario: Option<PathBuf>,
    pub until: Until,
    pub run_dir: Option<PathBuf>,
    /// Scenario minutes per wall second (overrides `[runtime] time_scale`).
    pub time_scale: Option<f64>,
    /// Sinks per sink process (overrides `[runtime] sinks_per_process`).
    pub sinks_per_process: Option<usize>,
    /// Echo children's output on the console.
    pub echo: bool,
    /// Print progress lines.
    pub progress: bool,
    /// Misbehaving stand-ins for named children (the supervisor's own tests):
    /// `(child name, kind)`, kinds as in [`fixture`].
    pub fixtures: Vec<(String, String)>,
}

#[derive(Debug, Error)]
pub enum SupervisorError {
    #[error(transparent)]
    Scenario(#[from] datamule_planner::ScenarioLoadError),
    #[error(transparent)]
    Runtime(#[from] RuntimeConfigError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Summary(#[from] SummaryError),
    #[error("run directory {0} is already used by another run (it has a run.json); give a new --run-dir")]
    RunDirInUse(PathBuf),
    #[error("cannot start {name}: {source}")]
    Spawn { name: String, source: std::io::Error },
    #[error("restart intensity exceeded: {restarts} restarts within {window_s} s (last: {name}, which {why}); stopping the run")]
    Intensity { name: String, why: String, restarts: u32, window_s: u64 },
    #[error("interrupted")]
    Interrupted,
}

/// The pids of the children, for tests and tools (`RUN_DIR/children.json`).
#[derive(Debug, Serialize)]
struct ChildrenFile<'a> {
    children: Vec<ChildEntry<'a>>,
}

#[derive(Debug, Serialize)]
struct ChildEntry<'a> {
    name: &'a str,
    role: &'static str,
    pid: Option<u32>,
    incarnation: u32,
    ready: bool,
}

struct Run {
    dir: RunDir,
    exe: PathBuf,
    cfg: RuntimeConfig,
    children: Vec<Supervised>,
    ready_rx: Receiver<ReadyMsg>,
    ready_tx: crossbeam_channel::Sender<ReadyMsg>,
    echo: bool,
    restart_times: Vec<Instant>,
}

impl Run {
    fn write_children(&self) {
        let file = ChildrenFile {
            children: self
                .children
                .iter()
                .map(|c| ChildEntry {
                    name: &c.name,
                    role: c.role.name(),
                    pid: c.pid(),
                    incarnation: c.incarnation,
                    ready: c.ready,
                })
                .collect(),
        };
        let _ = write_json(&self.dir.root.join("children.json"), &file);
    }

    fn spawn(&mut self, slot: usize) -> Result<(), SupervisorError> {
        let c = &mut self.children[slot];
        c.spawn(slot, &self.exe, &self.dir.root, self.echo, &self.ready_tx)
            .map_err(|source| SupervisorError::Spawn { name: c.name.clone(), source })?;
        self.write_children();
        Ok(())
    }

    fn drain_ready(&mut self) {
        let mut changed = false;
        while let Ok(m) = self.ready_rx.try_recv() {
            let c = &mut self.children[m.slot];
            if c.incarnation == m.incarnation && c.process.is_some() && !c.ready {
                c.ready = true;
                changed = true;
            }
        }
        // Every spawn writes the file itself; here only a new ready flag.
        if changed {
            self.write_children();
        }
    }

    /// Count a failure of child `slot` against the restart policy; returns
    /// its backoff, or the intensity error.
    fn note_failure(&mut self, slot: usize, why: &str) -> Result<Duration, SupervisorError> {
        let policy = self.cfg.restart.clone();
        let now = Instant::now();
        let c = &mut self.children[slot];
        let window = Duration::from_secs(policy.window_s);
        if c.ready && now.duration_since(c.spawned_at) > window {
            c.streak = 0;
        }
        c.process = None;
        c.ready = false;
        c.restarts += 1;
        c.streak += 1;
        let delay = backoff(policy.initial_backoff_ms, policy.max_backoff_ms, c.streak);
        self.restart_times.push(now);
        self.restart_times.retain(|t| now.duration_since(*t) <= window);
        if self.restart_times.len() as u32 > policy.max_restarts {
            return Err(SupervisorError::Intensity {
                name: c.name.clone(),
                why: why.to_owned(),
                restarts: self.restart_times.len() as u32,
                window_s: policy.window_s,
            });
        }
        eprintln!("supervisor: {} {why}; restart {} in {} ms", c.name, c.restarts, delay.as_millis());
        Ok(delay)
    }

    /// Start one child and wait for its ready line. A child that exits
    /// first, or stays silent past the start deadline, has failed: it is
    /// started again after its backoff, within the restart intensity.
    fn start_and_wait(&mut self, slot: usize) -> Result<(), SupervisorError> {
        loop {
            self.spawn(slot)?;
            let timeout = Duration::from_millis(self.cfg.start_timeout_ms);
            let why = loop {
                if let Ok(m) = self.ready_rx.recv_timeout(Duration::from_millis(20)) {
                    let c = &mut self.children[m.slot];
                    if c.incarnation == m.incarnation {
                        c.ready = true;
                    }
                }
                let c = &mut self.children[slot];
                if c.ready {
                    self.write_children();
                    return Ok(());
                }
                if let Some(why) = c.start_failure(timeout) {
                    break why;
                }
            };
            let delay = self.note_failure(slot, &why)?;
            std::thread::sleep(delay);
            self.children[slot].incarnation += 1;
        }
    }

    /// Reap dead children, schedule and perform restarts.
    fn supervise(&mut self) -> Result<(), SupervisorError> {
        self.drain_ready();
        let now = Instant::now();
        for slot in 0..self.children.len() {
            let c = &mut self.children[slot];
            let failed = if c.ready {
                match c.process.as_mut().map(Child::try_wait) {
                    Some(Ok(Some(status))) => Some(format!("died ({status})")),
                    _ => None,
                }
            } else {
                c.start_failure(Duration::from_millis(self.cfg.start_timeout_ms))
            };
            if let Some(why) = failed {
                let delay = self.note_failure(slot, &why)?;
                self.children[slot].restart_at = Some(now + delay);
            }
            let c = &mut self.children[slot];
            if c.process.is_none() && c.restart_at.is_some_and(|t| now >= t) {
                c.incarnation += 1;
                self.spawn(slot)?;
            }
        }
        Ok(())
    }

    /// SIGTERM every child, SIGKILL those still alive after the timeout,
    /// reap them all.
    fn stop(&mut self) {
        for c in self.children.iter().rev() {
            if let Some(pid) = c.pid() {
                let _ = kill(Pid::from_raw(pid as i32), Signal::SIGTERM);
            }
        }
        let deadline = Instant::now() + Duration::from_millis(self.cfg.stop_timeout_ms);
        loop {
            let mut alive = 0;
            for c in &mut self.children {
                if let Some(p) = c.process.as_mut() {
                    match p.try_wait() {
                        Ok(Some(_)) | Err(_) => c.process = None,
                        Ok(None) => alive += 1,
                    }
                }
            }
            if alive == 0 {
                break;
            }
            if Instant::now() > deadline {
                for c in &mut self.children {
                    if let Some(p) = c.process.as_mut() {
                        eprintln!("supervisor: {} ignored SIGTERM; killing it", c.name);
                        let _ = p.kill();
                        let _ = p.wait();
                        c.process = None;
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.write_children();
    }
}

/// A new iceoryx2 prefix, unique on this host.
pub(crate) fn fresh_prefix() -> String {
    let n = wall_ns() ^ ((std::process::id() as u64) << 32);
    format!("dm{:012x}_", n & 0xffff_ffff_ffff)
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

/// Something watching a run from inside the supervisor's loop (the soak's
/// fault injector and invariant checks). Called on the supervisor's thread,
/// so it may own iceoryx2 ports made from `Watch::node`.
pub trait Watcher {
    /// Every supervisor tick (about 50 ms) while the run goes on.
    fn tick(&mut self, w: &Watch<'_>) -> Result<(), SupervisorError>;
    /// Once before the children are stopped (e.g. resume a frozen one).
    fn before_stop(&mut self, _children: &[Supervised]) {}
}

/// What a [`Watcher`] sees.
#[derive(Debug)]
pub struct Watch<'a> {
    pub node: &'a Node<ipc::Ipc>,
    pub children: &'a [Supervised],
    pub dir: &'a RunDir,
    pub info: &'a RunInfo,
    /// Scenario time now, minutes.
    pub now_min: f64,
    /// Wall time since the run started (after every child was ready).
    pub elapsed: Duration,
    pub draining: bool,
}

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
    let (scenario, text, format) = match &opts.scenario {
        Some(path) => {
            let s = Scenario::load(path)?;
            let text =
                std::fs::read_to_string(path).map_err(|source| RunDirError::Io { path: path.clone(), source })?;
            let format = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) {
                Format::Json
            } else {
                Format::Toml
            };
            (s, text, format)
        }
        None => (Scenario::default_scenario(), DEFAULT_SCENARIO.to_owned(), Format::Toml),
    };
    let mut cfg = RuntimeConfig::from_table(scenario.raw.runtime.as_ref(), &scenario.source)?;
    if opts.time_scale.is_some() || opts.sinks_per_process.is_some() {
        cfg.time_scale = opts.time_scale.unwrap_or(cfg.time_scale);
        cfg.sinks_per_process = opts.sinks_per_process.unwrap_or(cfg.sinks_per_process);
        cfg = RuntimeConfig::from_table(Some(&serde_json::to_value(&cfg).expect("serialisable")), "command line")?;
    }
    let p = &scenario.problem;
    // The run directory, its logs, ledger and buffers are the user's alone:
    // children inherit the mask.
    nix::sys::stat::umask(nix::sys::stat::Mode::from_bits_truncate(0o077));
    let root =
        opts.run_dir.clone().unwrap_or_else(|| PathBuf::from("runs").join(format!("run-{}", wall_ns() / 1_000_000)));
    let dir = RunDir::new(&root);
    if dir.info_path().exists() {
        return Err(SupervisorError::RunDirInUse(root));
    }
    dir.create()?;
    let scenario_file = dir.write_scenario(&text, format)?;
    let round_minutes = cfg.round_minutes.unwrap_or_else(|| (1.5 * makespan(&scenario)).ceil().max(1.0));
    let sink_procs = p.sinks.len().div_ceil(cfg.sinks_per_process);
    let mut info = RunInfo {
        prefix: fresh_prefix(),
        epoch_ns: 0,
        time_scale: cfg.time_scale,
        scenario_file,
        round_minutes,
        handover_lease_min: cfg.handover_lease_min.unwrap_or(2.0 * round_minutes),
        sink_procs,
        supervisor_pid: std::process::id(),
    };
    write_json(&dir.info_path(), &info)?;

    let config = ipc::run_config(&info.prefix)?;
    let node = ipc::node(&config, "supervisor")?;
    let limits = Limits { uavs: p.uavs.len(), sinks: p.sinks.len(), sink_procs, sinks_per_proc: cfg.sinks_per_process };
    let services = ipc::create_all(&node, &limits)?;
    let control = ipc::publisher(&services.control, ipc::CONTROL)?;
    let telemetry = ipc::subscriber(&services.telemetry, ipc::TELEMETRY)?;
    let wake_names: Vec<String> = [ipc::WAKE_ALLOCATOR.to_owned(), ipc::WAKE_LEDGER.to_owned()]
        .into_iter()
        .chain((0..sink_procs).map(ipc::wake_sinks))
        .chain((0..p.uavs.len()).map(ipc::wake_uav))
        .collect();
    let wakes: Vec<_> = wake_names.iter().map(|n| ipc::notifier(&node, n)).collect::<Result<_, _>>()?;

    let (ready_tx, ready_rx) = unbounded();
    let mut children = vec![Supervised::new(Role::Ledger, 0), Supervised::new(Role::Allocator, 0)];
    children.extend((0..sink_procs).map(|k| Supervised::new(Role::Sink, k)));
    children.extend((0..p.uavs.len()).map(|u| Supervised::new(Role::Uav, u)));
    for (name, kind) in &opts.fixtures {
        match children.iter_mut().find(|c| &c.name == name) {
            Some(c) => c.fixture = Some(kind.clone()),
            None => eprintln!("supervisor: --fixture names no child `{name}`"),
        }
    }
    let exe = std::env::current_exe().map_err(|source| SupervisorError::Spawn { name: "datamule".into(), source })?;
    let mut run = Run {
        dir: dir.clone(),
        exe,
        cfg: cfg.clone(),
        children,
        ready_rx,
        ready_tx,
        echo: opts.echo,
        restart_times: Vec::new(),
    };

    let result = supervise_run(
        &mut run,
        &node,
        &control,
        &telemetry,
        &wakes,
        &mut info,
        opts,
        p.uavs.len(),
        watcher.as_deref_mut(),
    );
    if let Some(w) = watcher {
        w.before_stop(&run.children);
    }
    run.stop();
    drop((control, telemetry, wakes, services));
    drop(node);
    clean_stale(&config);
    let leftover = remove_shm(&info.prefix);
    if leftover > 0 && opts.progress {
        println!(
            "[run] removed {leftover} shared-memory entr{} of this run's domain",
            if leftover == 1 { "y" } else { "ies" }
        );
    }
    let (rounds, drained) = result?;
    let mut summary = summary::compute(&dir, p, sink_procs)?;
    summary.rounds = rounds;
    summary.drained = drained;
    summary.wall_seconds = started.elapsed().as_secs_f64();
    let mut restarts = std::collections::BTreeMap::new();
    for role in [Role::Ledger, Role::Allocator, Role::Sink, Role::Uav] {
        restarts
            .insert(role.name().to_owned(), run.children.iter().filter(|c| c.role == role).map(|c| c.restarts).sum());
    }
    restarts.insert("total".into(), run.children.iter().map(|c| c.restarts).sum());
    summary.restarts = restarts;
    write_json(&dir.summary(), &summary)?;
    Ok(summary)
}

#[allow(clippy::too_many_arguments)]
fn supervise_run<'w>(
    run: &mut Run,
    node: &Node<ipc::Ipc>,
    control: &iceoryx2::port::publisher::Publisher<ipc::Ipc, Control, ()>,
    telemetry: &iceoryx2::port::subscriber::Subscriber<ipc::Ipc, Telemetry, ()>,
    wakes: &[iceoryx2::port::notifier::Notifier<ipc::Ipc>],
    info: &mut RunInfo,
    opts: &RunOptions,
    n_uavs: usize,
    mut watcher: Option<&mut (dyn Watcher + 'w)>,
) -> Result<(u32, bool), SupervisorError> {
    for slot in 0..run.children.len() {
        run.start_and_wait(slot)?;
    }
    info.epoch_ns = wall_ns();
    write_json(&run.dir.info_path(), info)?;
    let clock = info.clock();
    let mut seq = 0u64;
    let publish = |phase: Phase, seq: &mut u64| {
        *seq += 1;
        let c = Control {
            header: Header { sender: 0, incarnation: 0, seq: *seq, sim_time: clock.now(), wall_ns: wall_ns() },
            phase: phase as u32,
            _pad: 0,
            epoch_ns: info.epoch_ns,
            scale: info.time_scale,
        };
        let _ = control.send_copy(c);
        for w in wakes {
            let _ = w.notify();
        }
    };
    publish(Phase::Run, &mut seq);
    let t0 = Instant::now();
    let mut last_progress = Instant::now();
    let mut latest: Vec<Option<Telemetry>> = vec![None; n_uavs];
    let mut draining: Option<Instant> = None;
    let drain_timeout = run
        .cfg
        .drain_timeout_ms
        .map_or_else(|| Duration::from_secs(30).max(clock.wall(4.0 * info.round_minutes)), Duration::from_millis);
    let ledger_db = run.dir.ledger_db();
    let mut delivered = 0u64;
    let mut rounds_flown = 0;
    loop {
        if node.wait(Duration::from_millis(50)).is_err() {
            return Err(SupervisorError::Interrupted);
        }
        run.supervise()?;
        // History (the run's phase and clock) reaches a late subscriber,
        // such as a restarted child, only when the publisher looks for
        // new connections: there are no background threads to do it.
        let _ = control.update_connections();
        while let Ok(Some(t)) = telemetry.receive() {
            let t: Telemetry = *t.payload();
            if (t.uav as usize) < n_uavs {
                latest[t.uav as usize] = Some(t);
            }
        }
        let now_min = clock.now();
        let round = (now_min / info.round_minutes).floor().max(0.0) as u32;
        if let Some(w) = watcher.as_deref_mut() {
            let watch = Watch {
                node,
                children: &run.children,
                dir: &run.dir,
                info,
                now_min,
                elapsed: t0.elapsed(),
                draining: draining.is_some(),
            };
            w.tick(&watch)?;
        }
        if last_progress.elapsed() >= Duration::from_secs(1) {
            delivered = count_rows(&ledger_db).unwrap_or(delivered);
            if opts.progress {
                let restarts: u32 = run.children.iter().map(|c| c.restarts).sum();
                let phase = if draining.is_some() { "draining" } else { "running" };
                println!(
                    "[run] {phase}: round {round}, t = {now_min:.1} min, delivered {delivered}, restarts {restarts}"
                );
            }
            last_progress = Instant::now();
        }
        let done = match opts.until {
            Until::Rounds(n) => now_min >= n as f64 * info.round_minutes,
            Until::Wall(d) => t0.elapsed() >= d,
        };
        if done && draining.is_none() {
            publish(Phase::Drain, &mut seq);
            draining = Some(Instant::now());
            rounds_flown = round;
        }
        if let Some(since) = draining {
            // Re-publish so a child restarted during the drain sees it.
            if since.elapsed() > Duration::from_millis(500) {
                let all_home = latest.iter().all(|t| {
                    t.is_some_and(|t| {
                        UavPhase::from_wire(t.phase) == Some(UavPhase::Idle)
                            && t.carried_readings == 0
                            && t.header.wall_ns > since_wall(since)
                    })
                });
                let all_up = run.children.iter().all(|c| c.process.is_some() && c.ready);
                if all_home && all_up {
                    return Ok((rounds_flown, true));
                }
                if since.elapsed() > drain_timeout {
                    eprintln!("supervisor: drain timed out after {:?}", since.elapsed());
                    return Ok((rounds_flown, false));
                }
            }
        }
    }
}

/// The wall time (ns) an Instant in the past corresponds to.
fn since_wall(t: Instant) -> u64 {
    wall_ns().saturating_sub(t.elapsed().as_nanos() as u64)
}

fn count_rows(path: &Path) -> Option<u64> {
    let db = rusqlite::Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY).ok()?;
    db.query_row("SELECT COUNT(*) FROM readings", [], |r| r.get::<_, i64>(0)).ok().map(|n| n as u64)
}

/// Shared-memory entries of a run's iceoryx2 domain (its prefix).
pub fn shm_entries(prefix: &str) -> Vec<PathBuf> {
    std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect()
}

/// Remove what is left of a run's domain once every process of it is gone:
/// iceoryx2 keeps a per-domain management segment (its node counter) by
/// design, and the prefix is this run's alone.
pub(crate) fn remove_shm(prefix: &str) -> usize {
    shm_entries(prefix).into_iter().filter(|p| std::fs::remove_file(p).is_ok()).count()
}

/// Remove what dead nodes of this run left behind.
pub(crate) fn clean_stale(config: &iceoryx2::config::Config) {
    let _ = Node::<ipc::Ipc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
}
