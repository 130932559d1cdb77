//! `datamule soak`: the full process set at a fast time scale while, on a
//! seeded random schedule, children of every role are SIGKILLed and one at a
//! time is frozen (SIGSTOP, then SIGCONT after twice the UAV silence
//! deadline, so liveness handling is exercised). Invariants are checked
//! while it runs and at the end; any broken one is a violation.
//!
//! Checked while running (every second):
//! - accounting: every reading a sink has produced is in the ledger, in its
//!   sink's durable buffer or in its overflow record (a UAV's copy is never
//!   the only one: sinks keep theirs until the watermark passes), read sink
//!   first, then ledger, so a reading freed in between is already committed;
//! - no duplicate in the ledger;
//! - no sink assigned to two UAVs in one epoch (assignments observed live).
//!
//! At the end: the run's summary accounting per sink, no reading dropped
//! except by counted overflow (and none at all unless a buffer can
//! overflow), every sink delivered after the last fault, `/dev/shm` back to
//! its count before the run. Reported besides: kills, freezes, recovery time
//! (kill to the replacement's first useful message: telemetry for a UAV,
//! readiness for a sink, an assignment for the allocator, a watermark for
//! the ledger), restarts per role, and each process kind's RSS growth.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use rusqlite::{Connection, OpenFlags};
use serde::{Deserialize, Serialize};

use crate::abi::allocator_to_uav::Assignment;
use crate::abi::ledger_to_sink::Watermarks;
use crate::abi::sink_to_allocator::Readiness;
use crate::abi::uav_to_allocator::Telemetry;
use crate::ipc::{self, Ipc};
use crate::rundir::{write_json, RunDir};
use crate::summary::{Spread, Summary};
use crate::supervisor::{self, Role, RunOptions, Supervised, SupervisorError, Until, Watch, Watcher};

/// `datamule soak` options.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    pub scenario: Option<PathBuf>,
    pub duration: Duration,
    pub kill_every: Duration,
    pub freeze_every: Option<Duration>,
    pub seed: u64,
    pub run_dir: Option<PathBuf>,
    pub time_scale: Option<f64>,
}

/// Recovery time statistics, milliseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Recovery {
    #[serde(flatten)]
    pub spread: Spread,
    /// Kills whose replacement never sent a useful message.
    pub unrecovered: u64,
}

/// `RUN_DIR/soak-report.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SoakReport {
    pub seed: u64,
    pub duration_s: f64,
    pub violations: Vec<String>,
    pub kills: u64,
    pub kills_by_role: BTreeMap<String, u64>,
    pub freezes: u64,
    pub recovery_ms: Recovery,
    pub restarts: BTreeMap<String, u32>,
    /// RSS at the end over RSS after warm-up (30% of the run), per process
    /// kind: the mean over its processes alive at both times.
    pub rss_growth_ratio: BTreeMap<String, f64>,
    pub shm_entries_before: usize,
    pub shm_entries_after: usize,
    pub checks: u64,
    pub summary: Summary,
}

#[derive(Debug)]
struct Kill {
    role: Role,
    index: usize,
    incarnation: u32,
    at: Instant,
    recovered_ms: Option<f64>,
}

struct Ports {
    assignment: Subscriber<Ipc, Assignment, ()>,
    telemetry: Subscriber<Ipc, Telemetry, ()>,
    readiness: Subscriber<Ipc, Readiness, ()>,
    watermark: Subscriber<Ipc, Watermarks, ()>,
}

/// The soak's fault injector and live checks.
pub struct Monitor {
    rng: u64,
    kill_every: Duration,
    freeze_every: Option<Duration>,
    freeze_for: Duration,
    /// Faults stop after this share of the run, so recovery can be checked.
    faults_until: Duration,
    next_kill: Duration,
    next_freeze: Duration,
    frozen: Option<(i32, Instant)>,
    kills: Vec<Kill>,
    freezes: u64,
    role_turn: usize,
    ports: Option<Ports>,
    epochs: HashMap<u64, HashMap<u32, u32>>,
    violations: Vec<String>,
    last_check: Option<Instant>,
    checks: u64,
    last_fault_min: f64,
    rss_warm: Option<HashMap<u32, (&'static str, f64)>>,
    rss_end: HashMap<u32, (&'static str, f64)>,
    warm_after: Duration,
    sink_procs: usize,
    sinks_per_proc: usize,
    sink_ids: Vec<String>,
}

impl std::fmt::Debug for Monitor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Monitor").field("kills", &self.kills.len()).field("violations", &self.violations).finish()
    }
}

/// splitmix64: a seeded, dependency-free schedule; the same seed gives the
/// same sequence of victims on every machine.
fn next(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

fn rss_kb(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()
}

/// RSS of every live child, by pid, with its kind.
fn rss_by_pid(children: &[Supervised]) -> HashMap<u32, (&'static str, f64)> {
    children.iter().filter_map(|c| Some((c.pid()?, (c.role.name(), rss_kb(c.pid()?)?)))).collect()
}

/// Per kind, the mean of end / warm-up over processes alive at both (a
/// restarted process starts small again, so it is not compared).
fn growth(warm: &HashMap<u32, (&'static str, f64)>, end: &HashMap<u32, (&'static str, f64)>) -> BTreeMap<String, f64> {
    let mut sums: BTreeMap<String, (f64, f64)> = BTreeMap::new();
    for (pid, (kind, e)) in end {
        if let Some((_, w)) = warm.get(pid).filter(|(_, w)| *w > 0.0) {
            let s = sums.entry((*kind).to_owned()).or_default();
            s.0 += e / w;
            s.1 += 1.0;
        }
    }
    sums.into_iter().map(|(k, (s, n))| (k, s / n)).collect()
}

impl Monitor {
    fn new(o: &SoakOptions, silence_ms: u64, sink_procs: usize, sinks_per_proc: usize, sink_ids: Vec<String>) -> Self {
        let mut rng = o.seed;
        let jitter = |rng: &mut u64, every: Duration| every.mul_f64(0.5 + (next(rng) % 1000) as f64 / 1000.0);
        let next_kill = jitter(&mut rng, o.kill_every);
        let next_freeze = o.freeze_every.map_or(Duration::MAX, |f| jitter(&mut rng, f));
        Monitor {
            rng,
            kill_every: o.kill_every,
            freeze_every: o.freeze_every,
            freeze_for: Duration::from_millis(2 * silence_ms),
            faults_until: o.duration.mul_f64(0.7),
            next_kill,
            next_freeze,
            frozen: None,
            kills: Vec::new(),
            freezes: 0,
            role_turn: (o.seed % 4) as usize,
            ports: None,
            epochs: HashMap::new(),
            violations: Vec::new(),
            last_check: None,
            checks: 0,
            last_fault_min: 0.0,
            rss_warm: None,
            rss_end: HashMap::new(),
            warm_after: o.duration.mul_f64(0.3),
            sink_procs,
            sinks_per_proc,
            sink_ids,
        }
    }

    fn violation(&mut self, v: String) {
        if !self.violations.contains(&v) {
            eprintln!("soak: VIOLATION: {v}");
            self.violations.push(v);
        }
    }

    fn open_ports(&mut self, w: &Watch<'_>) -> Result<(), SupervisorError> {
        if self.ports.is_none() {
            let n = w.node;
            self.ports = Some(Ports {
                assignment: ipc::subscriber(&ipc::open_pubsub(n, ipc::ASSIGNMENT)?, ipc::ASSIGNMENT)?,
                telemetry: ipc::subscriber(&ipc::open_pubsub(n, ipc::TELEMETRY)?, ipc::TELEMETRY)?,
                readiness: ipc::subscriber(&ipc::open_pubsub(n, ipc::READINESS)?, ipc::READINESS)?,
                watermark: ipc::subscriber(&ipc::open_pubsub(n, ipc::WATERMARK)?, ipc::WATERMARK)?,
            });
        }
        Ok(())
    }

    /// Messages since the last tick: epoch uniqueness and recoveries.
    fn observe(&mut self) {
        let Some(ports) = &self.ports else { return };
        let mut seen: Vec<(Role, usize, u32)> = Vec::new();
        let mut dup = Vec::new();
        while let Ok(Some(a)) = ports.assignment.receive() {
            let a: &Assignment = a.payload();
            seen.push((Role::Allocator, 0, a.header.incarnation));
            let owners = self.epochs.entry(a.epoch).or_default();
            for &s in &a.collect[..(a.n_collect as usize).min(a.collect.len())] {
                if let Some(&other) = owners.get(&s) {
                    if other != a.uav {
                        dup.push(format!("sink {s} assigned to UAVs {other} and {} in epoch {}", a.uav, a.epoch));
                    }
                }
                owners.insert(s, a.uav);
            }
        }
        while let Ok(Some(t)) = ports.telemetry.receive() {
            seen.push((Role::Uav, t.payload().uav as usize, t.payload().header.incarnation));
        }
        while let Ok(Some(r)) = ports.readiness.receive() {
            seen.push((Role::Sink, r.payload().header.sender as usize, r.payload().header.incarnation));
        }
        while let Ok(Some(m)) = ports.watermark.receive() {
            seen.push((Role::Ledger, 0, m.payload().header.incarnation));
        }
        for v in dup {
            self.violation(v);
        }
        if self.epochs.len() > 10_000 {
            let keep: HashSet<u64> = {
                let mut e: Vec<u64> = self.epochs.keys().copied().collect();
                e.sort_unstable();
                e[e.len() - 100..].iter().copied().collect()
            };
            self.epochs.retain(|k, _| keep.contains(k));
        }
        for k in self.kills.iter_mut().filter(|k| k.recovered_ms.is_none()) {
            if seen.iter().any(|&(r, i, inc)| r == k.role && i == k.index && inc > k.incarnation) {
                k.recovered_ms = Some(k.at.elapsed().as_secs_f64() * 1e3);
            }
        }
    }

    fn inject(&mut self, w: &Watch<'_>) {
        if w.draining || w.elapsed > self.faults_until {
            if let Some((pid, _)) = self.frozen.take() {
                let _ = kill(Pid::from_raw(pid), Signal::SIGCONT);
            }
            return;
        }
        if let Some((pid, since)) = self.frozen {
            if since.elapsed() >= self.freeze_for {
                let _ = kill(Pid::from_raw(pid), Signal::SIGCONT);
                self.frozen = None;
            }
        }
        if w.elapsed >= self.next_kill {
            // Roles in turn, so every role is hit; the child within a role
            // at random.
            let roles = [Role::Uav, Role::Sink, Role::Allocator, Role::Ledger];
            let role = roles[self.role_turn % roles.len()];
            self.role_turn += 1;
            let candidates: Vec<&Supervised> = w.children.iter().filter(|c| c.role == role && c.ready).collect();
            if !candidates.is_empty() {
                let c = candidates[(next(&mut self.rng) % candidates.len() as u64) as usize];
                if let Some(pid) = c.pid() {
                    if self.frozen.is_some_and(|(f, _)| f == pid as i32) {
                        self.frozen = None;
                    }
                    if kill(Pid::from_raw(pid as i32), Signal::SIGKILL).is_ok() {
                        self.kills.push(Kill {
                            role,
                            index: c.index,
                            incarnation: c.incarnation,
                            at: Instant::now(),
                            recovered_ms: None,
                        });
                        self.last_fault_min = w.now_min;
                    }
                }
            }
            self.next_kill = w.elapsed + self.kill_every.mul_f64(0.5 + (next(&mut self.rng) % 1000) as f64 / 1000.0);
        }
        if let Some(every) = self.freeze_every {
            if w.elapsed >= self.next_freeze && self.frozen.is_none() {
                let candidates: Vec<&Supervised> =
                    w.children.iter().filter(|c| matches!(c.role, Role::Uav | Role::Sink) && c.ready).collect();
                if !candidates.is_empty() {
                    let c = candidates[(next(&mut self.rng) % candidates.len() as u64) as usize];
                    if let Some(pid) = c.pid() {
                        if kill(Pid::from_raw(pid as i32), Signal::SIGSTOP).is_ok() {
                            self.frozen = Some((pid as i32, Instant::now()));
                            self.freezes += 1;
                            self.last_fault_min = w.now_min;
                        }
                    }
                }
                self.next_freeze = w.elapsed + every.mul_f64(0.5 + (next(&mut self.rng) % 1000) as f64 / 1000.0);
            }
        }
    }

    /// The live accounting check: nothing produced is missing from the
    /// ledger, the sink buffers and the overflow records.
    fn check(&mut self, dir: &RunDir) {
        self.checks += 1;
        let ro = |p: &std::path::Path| Connection::open_with_flags(p, OpenFlags::SQLITE_OPEN_READ_ONLY).ok();
        let mut held: Vec<(usize, u64, HashSet<u64>)> = Vec::new();
        for k in 0..self.sink_procs {
            let Some(db) = ro(&dir.sink_db(k)) else { continue };
            let Ok(tx) = db.unchecked_transaction() else { continue };
            for local in 0..self.sinks_per_proc {
                let sink = k * self.sinks_per_proc + local;
                if sink >= self.sink_ids.len() {
                    break;
                }
                let produced: i64 = tx
                    .query_row("SELECT produced FROM counters WHERE sink = ?1", [sink as i64], |r| r.get(0))
                    .unwrap_or(0);
                let mut set = HashSet::new();
                for table in ["buffer", "dropped"] {
                    if let Ok(mut q) = tx.prepare(&format!("SELECT seq FROM {table} WHERE sink = ?1")) {
                        if let Ok(rows) = q.query_map([sink as i64], |r| r.get::<_, i64>(0)) {
                            set.extend(rows.flatten().map(|v| v as u64));
                        }
                    }
                }
                held.push((sink, produced as u64, set));
            }
        }
        let Some(ledger) = ro(&dir.ledger_db()) else { return };
        let ids: HashMap<&str, usize> = self.sink_ids.iter().enumerate().map(|(i, s)| (s.as_str(), i)).collect();
        let mut delivered: Vec<HashSet<u64>> = vec![HashSet::new(); self.sink_ids.len()];
        let mut rows = 0u64;
        if let Ok(mut q) = ledger.prepare("SELECT sink, seq FROM readings") {
            if let Ok(it) = q.query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)?))) {
                for (sink, seq) in it.flatten() {
                    rows += 1;
                    if let Some(&i) = ids.get(sink.as_str()) {
                        delivered[i].insert(seq as u64);
                    }
                }
            }
        }
        let distinct: u64 = delivered.iter().map(|d| d.len() as u64).sum();
        if distinct != rows {
            self.violation(format!("ledger has {} duplicate rows", rows - distinct));
        }
        for (sink, produced, set) in held {
            let missing = (1..=produced).filter(|q| !set.contains(q) && !delivered[sink].contains(q)).count();
            if missing > 0 {
                let v = format!(
                    "sink {}: {missing} produced readings in neither ledger, buffer nor overflow record",
                    self.sink_ids[sink]
                );
                self.violation(v);
            }
        }
    }
}

impl Watcher for Monitor {
    fn tick(&mut self, w: &Watch<'_>) -> Result<(), SupervisorError> {
        self.open_ports(w)?;
        self.observe();
        self.inject(w);
        if self.last_check.is_none_or(|t| t.elapsed() >= Duration::from_secs(1)) {
            // /proc is read at the check's 1 s cadence, not every tick.
            if self.rss_warm.is_none() && w.elapsed >= self.warm_after {
                self.rss_warm = Some(rss_by_pid(w.children));
            }
            if !w.draining {
                self.rss_end = rss_by_pid(w.children);
            }
            self.check(w.dir);
            self.last_check = Some(Instant::now());
        }
        Ok(())
    }

    fn before_stop(&mut self, _children: &[Supervised]) {
        if let Some((pid, _)) = self.frozen.take() {
            let _ = kill(Pid::from_raw(pid), Signal::SIGCONT);
        }
    }
}

/// Run a soak; the report is written to `RUN_DIR/soak-report.json`.
pub fn soak(o: &SoakOptions) -> Result<(SoakReport, PathBuf), SupervisorError> {
    let run_dir = o
        .run_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("soak-{}", crate::clock::wall_ns() / 1_000_000)));
    let scenario = match &o.scenario {
        Some(p) => datamule_planner::Scenario::load(p)?,
        None => datamule_planner::Scenario::default_scenario(),
    };
    let cfg = crate::config::RuntimeConfig::from_table(scenario.raw.runtime.as_ref(), &scenario.source)?;
    let sink_ids: Vec<String> = scenario.problem.sinks.iter().map(|s| s.id.clone()).collect();
    let sink_procs = sink_ids.len().div_ceil(cfg.sinks_per_process);
    let mut monitor = Monitor::new(o, cfg.uav_silence_ms, sink_procs, cfg.sinks_per_process, sink_ids);
    let shm_before = std::fs::read_dir("/dev/shm").map_or(0, |d| d.count());
    let opts = RunOptions {
        scenario: o.scenario.clone(),
        until: Until::Wall(o.duration),
        run_dir: Some(run_dir.clone()),
        time_scale: o.time_scale,
        sinks_per_process: None,
        echo: false,
        progress: true,
        fixtures: Vec::new(),
    };
    let started = Instant::now();
    let summary = supervisor::run_watched(&opts, Some(&mut monitor))?;
    let shm_after = std::fs::read_dir("/dev/shm").map_or(0, |d| d.count());
    let dir = RunDir::new(&run_dir);
    monitor.check(&dir);
    let mut m = monitor;
    if !summary.accounting_holds {
        m.violation(format!("accounting: {} readings lost (summary.json)", summary.totals.lost));
    }
    if summary.totals.dropped > 0 && cfg.buffer_capacity >= 100_000 {
        m.violation(format!("{} readings dropped by overflow with the default buffer", summary.totals.dropped));
    }
    if shm_after > shm_before {
        m.violation(format!("/dev/shm has {shm_after} entries after the run, {shm_before} before"));
    }
    if !summary.drained {
        m.violation("the final drain timed out: UAVs still carried readings".into());
    }
    // Every sink delivered after the last fault (when it produced since).
    if let Ok(db) = Connection::open_with_flags(dir.ledger_db(), OpenFlags::SQLITE_OPEN_READ_ONLY) {
        for id in &m.sink_ids.clone() {
            let after: i64 = db
                .query_row(
                    "SELECT COUNT(*) FROM readings WHERE sink = ?1 AND delivered_at > ?2",
                    rusqlite::params![id, m.last_fault_min],
                    |r| r.get(0),
                )
                .unwrap_or(0);
            let produced = summary.sinks.get(id).map_or(0, |c| c.produced);
            if produced > 0 && after == 0 {
                m.violation(format!(
                    "sink {id}: nothing delivered after the last fault (t = {:.1} min)",
                    m.last_fault_min
                ));
            }
        }
    }
    let rec: Vec<f64> = m.kills.iter().filter_map(|k| k.recovered_ms).collect();
    let spread = Spread::of(rec);
    let mut kills_by_role = BTreeMap::new();
    for k in &m.kills {
        *kills_by_role.entry(k.role.name().to_owned()).or_insert(0) += 1;
    }
    let rss_growth_ratio = growth(&m.rss_warm.clone().unwrap_or_default(), &m.rss_end);
    for (k, r) in &rss_growth_ratio {
        if *r > 1.2 {
            m.violation(format!("{k}: RSS grew by a factor of {r:.2} (goal: at most 1.2)"));
        }
    }
    let report = SoakReport {
        seed: o.seed,
        duration_s: started.elapsed().as_secs_f64(),
        violations: m.violations.clone(),
        kills: m.kills.len() as u64,
        kills_by_role,
        freezes: m.freezes,
        recovery_ms: Recovery {
            spread,
            unrecovered: m.kills.iter().filter(|k| k.recovered_ms.is_none()).count() as u64,
        },
        restarts: summary.restarts.clone(),
        rss_growth_ratio,
        shm_entries_before: shm_before,
        shm_entries_after: shm_after,
        checks: m.checks,
        summary,
    };
    write_json(&dir.root.join("soak-report.json"), &report)?;
    Ok((report, dir.root))
}

/// The printed report.
pub fn render(r: &SoakReport) -> String {
    let mut s = format!(
        "soak: seed {}, {:.1} s, {} kills {:?}, {} freezes, {} live checks\n\
         recovery (kill to first useful message, ms): p50 {:.0}, p99 {:.0}, max {:.0} over {} ({} unrecovered)\n\
         restarts: {:?}\nRSS growth (end / warm-up): {:?}\n/dev/shm entries: {} before, {} after\n\
         readings: produced {}, delivered {}, buffered {}, carried {}, dropped {}, lost {}\n",
        r.seed,
        r.duration_s,
        r.kills,
        r.kills_by_role,
        r.freezes,
        r.checks,
        r.recovery_ms.spread.p50,
        r.recovery_ms.spread.p99,
        r.recovery_ms.spread.max,
        r.recovery_ms.spread.count,
        r.recovery_ms.unrecovered,
        r.restarts,
        r.rss_growth_ratio.iter().map(|(k, v)| format!("{k} {v:.2}")).collect::<Vec<_>>(),
        r.shm_entries_before,
        r.shm_entries_after,
        r.summary.totals.produced,
        r.summary.totals.delivered,
        r.summary.totals.buffered,
        r.summary.totals.carried,
        r.summary.totals.dropped,
        r.summary.totals.lost,
    );
    if r.violations.is_empty() {
        s.push_str("violations: none\n");
    } else {
        s.push_str(&format!("violations ({}):\n", r.violations.len()));
        for v in &r.violations {
            s.push_str(&format!("  - {v}\n"));
        }
    }
    s
}
