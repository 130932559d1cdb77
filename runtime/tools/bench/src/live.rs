//! Whole runs measured: the live re-plan latency with `probe latency`
//! attached, and each process kind's CPU when there is nothing to do.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use datamule_supervisor::{ChildrenFile, Spread, Summary};
use datamule_wire::rundir::{read_json, RunDir};
use serde::Serialize;

/// Live re-plan latency of one network.
#[derive(Debug, Clone, Serialize)]
pub struct ReplanCase {
    pub network: String,
    pub sinks: usize,
    pub uavs: usize,
    pub processes: usize,
    pub seconds: f64,
    /// Scenario minutes per wall second the run flew at.
    pub time_scale: f64,
    /// In the allocator: an event taken in -> assignments sent, every event
    /// re-plan (the run's summary), microseconds.
    pub allocator_us: Spread,
    /// The same by event (`readiness`, `telemetry`, `clock`, `control`).
    pub allocator_by_trigger_us: BTreeMap<String, Spread>,
    /// The event each of those re-plans answered first: published -> taken
    /// in by the allocator, by kind (the run's summary).
    pub allocator_read_by_trigger_us: BTreeMap<String, Spread>,
    /// End to end: readiness published -> assignment received by the UAV
    /// (`probe latency`), microseconds.
    pub end_to_end_us: Spread,
    /// End to end from any event a re-plan answered (its publish, or when
    /// the clock's was due) -> assignment received by the UAV.
    pub end_to_end_event_us: Spread,
    /// The same by event (`readiness->uav`, `telemetry->uav`, ...).
    pub end_to_end_by_trigger_us: BTreeMap<String, Spread>,
    /// The last leg: assignment published -> received by the UAV.
    pub assignment_to_uav_us: Spread,
}

/// Scenario minutes per wall second of the 1,000-sink live re-plan case:
/// five times the scenario's own (2, what 2 cores keep up with), as every
/// figure of the case has been measured, for five times the events.
pub(crate) const BIG_REPLAN_TIME_SCALE: f64 = 10.0;

/// The 1,000-sink, 50-UAV network of the live re-plan case (shipped as
/// `scenarios/big-1000x50.toml`).
pub(crate) fn big_network() -> String {
    include_str!("../../../../scenarios/big-1000x50.toml").to_owned()
}

/// Fly `scenario` (None: the built-in network) for `seconds` at
/// `time_scale` (None: the scenario's own) and measure its re-plans with a
/// latency probe attached.
pub(crate) fn replan_live(
    label: &str,
    scenario: Option<&str>,
    seconds: u64,
    time_scale: Option<f64>,
) -> std::io::Result<ReplanCase> {
    let root = std::env::temp_dir().join(format!("datamule-bench-replan-{}-{label}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root)?;
    let dir = RunDir::new(root.join("run"));
    let mut cmd = std::process::Command::new(std::env::current_exe()?);
    cmd.arg("run");
    if let Some(text) = scenario {
        let path = root.join("scenario.toml");
        std::fs::write(&path, text)?;
        cmd.arg(path);
    }
    if let Some(scale) = time_scale {
        cmd.args(["--time-scale", &scale.to_string()]);
    }
    let mut run = cmd
        .args(["--duration", &format!("{seconds}s"), "--quiet", "--run-dir"])
        .arg(&dir.root)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let started = Instant::now();
    let info = loop {
        match dir.read_info() {
            Ok(i) if i.epoch_ns > 0 => break i,
            _ if started.elapsed() > Duration::from_secs(120) => {
                let _ = run.kill();
                return Err(std::io::Error::other(format!("{label}: the run did not start")));
            }
            _ => std::thread::sleep(Duration::from_millis(100)),
        }
    };
    // The run flies `seconds` from its start (the epoch), after every child
    // is up: the probe listens until a second before the drain.
    let since_epoch = datamule_wire::clock::mono_ns().saturating_sub(info.epoch_ns) as f64 / 1e9;
    let left = (seconds as f64 - since_epoch - 1.0).max(1.0);
    let mut paths = datamule_probe::latency(&dir, left).map_err(|e| std::io::Error::other(e.to_string()))?;
    let status = run.wait()?;
    let summary: Summary = read_json(&dir.summary())
        .map_err(|e| std::io::Error::other(format!("{label}: summary: {e} (run exited {status})")))?;
    let allocator_us = summary.replan_latency_us;
    let allocator_by_trigger_us = summary.replan_latency_by_trigger_us;
    let allocator_read_by_trigger_us = summary.event_read_delay_by_trigger_us;
    let (scenario, _) = dir.scenario(&info).map_err(|e| std::io::Error::other(e.to_string()))?;
    let p = &scenario.problem;
    let _ = std::fs::remove_dir_all(&root);
    Ok(ReplanCase {
        network: p.name.clone(),
        sinks: p.sinks.len(),
        uavs: p.uavs.len(),
        processes: 2 + info.sink_procs + p.uavs.len(),
        seconds: seconds as f64,
        time_scale: info.time_scale,
        allocator_us,
        allocator_by_trigger_us,
        allocator_read_by_trigger_us,
        end_to_end_us: paths.get(datamule_probe::REPLAN_PATH).cloned().unwrap_or_default(),
        end_to_end_event_us: paths.remove(datamule_probe::EVENT_PATH).unwrap_or_default(),
        assignment_to_uav_us: paths.remove(datamule_probe::ASSIGNMENT_PATH).unwrap_or_default(),
        end_to_end_by_trigger_us: paths.into_iter().filter(|(k, _)| k.ends_with("->uav")).collect(),
    })
}

/// CPU time (utime + stime, clock ticks) of a process.
fn cpu_ticks(pid: u64) -> Option<u64> {
    datamule_wire::procstat::ProcStat::of(u32::try_from(pid).ok()?).map(|s| s.cpu_ticks)
}

/// Run the process set with nothing to do and measure each kind's CPU.
pub(crate) fn idle_cpu() -> std::io::Result<std::collections::BTreeMap<String, f64>> {
    let dir = std::env::temp_dir().join(format!("datamule-bench-idle-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut run = std::process::Command::new(std::env::current_exe()?)
        .args(["run", "--duration", "1h", "--time-scale", "0.001", "--quiet", "--run-dir"])
        .arg(&dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let run_dir = RunDir::new(&dir);
    let children = || -> Vec<(String, u64)> {
        let file = ChildrenFile::read(&run_dir).map_or_else(Vec::new, |f| f.children);
        file.into_iter().filter_map(|c| Some((c.role, u64::from(c.pid?)))).collect()
    };
    let start = Instant::now();
    while run_dir.read_info().map_or(true, |i| i.epoch_ns == 0) {
        if start.elapsed() > Duration::from_secs(60) {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(2));
    let before: Vec<(String, u64, u64)> =
        children().into_iter().filter_map(|(r, p)| Some((r, p, cpu_ticks(p)?))).collect();
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs(10));
    let secs = t0.elapsed().as_secs_f64();
    let hz = 100.0; // USER_HZ on Linux
    let mut by_kind: std::collections::BTreeMap<String, (f64, f64)> = std::collections::BTreeMap::new();
    for (role, pid, t) in before {
        if let Some(t1) = cpu_ticks(pid) {
            let e = by_kind.entry(role).or_default();
            e.0 += (t1.saturating_sub(t)) as f64 / hz / secs * 100.0;
            e.1 += 1.0;
        }
    }
    // Nothing would ever drain at this time scale: stop the run (SIGTERM to
    // the supervisor stops its children in order and cleans up).
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(run.id() as i32), nix::sys::signal::Signal::SIGTERM);
    let _ = run.wait();
    let _ = std::fs::remove_dir_all(&dir);
    Ok(by_kind.into_iter().map(|(k, (sum, n))| (k, sum / n)).collect())
}

/// A whole run with real payloads (`scenarios/payload-1mib.toml`: 1 MiB
/// readings on the built-in network).
#[derive(Debug, Clone, Serialize)]
pub struct PayloadRun {
    pub scenario: String,
    pub rounds: u32,
    pub wall_seconds: f64,
    pub bytes_delivered: u64,
    /// Payload bytes delivered per wall second.
    pub bytes_per_s: f64,
    /// CPU seconds of every process of the run (user + system, from
    /// `getrusage(RUSAGE_CHILDREN)` once the run has exited) per GiB
    /// delivered.
    pub cpu_s_per_gib: f64,
    pub accounting_holds: bool,
    pub lost: u64,
    pub forged_refused: u64,
}

/// The 1 MiB scenario of the payload run.
pub(crate) fn payload_network() -> String {
    include_str!("../../../../scenarios/payload-1mib.toml").to_owned()
}

/// Fly the 1 MiB scenario for `rounds` rounds as a child process and
/// measure what it delivered and the CPU all its processes used.
pub(crate) fn payload_run(rounds: u32) -> std::io::Result<PayloadRun> {
    use nix::sys::resource::{getrusage, UsageWho};
    let root = std::env::temp_dir().join(format!("datamule-bench-payload-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root)?;
    let scenario = root.join("payload-1mib.toml");
    std::fs::write(&scenario, payload_network())?;
    let cpu = || -> std::io::Result<f64> {
        let u = getrusage(UsageWho::RUSAGE_CHILDREN).map_err(std::io::Error::from)?;
        let t = |tv: nix::sys::time::TimeVal| tv.tv_sec() as f64 + tv.tv_usec() as f64 * 1e-6;
        Ok(t(u.user_time()) + t(u.system_time()))
    };
    let before = cpu()?;
    let status = std::process::Command::new(std::env::current_exe()?)
        .arg("run")
        .arg(&scenario)
        .args(["--rounds", &rounds.to_string(), "--quiet", "--run-dir"])
        .arg(root.join("run"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .status()?;
    // The supervisor waited for its children, so their CPU is in its own
    // children's count, which is in ours now.
    let cpu_s = cpu()? - before;
    if !status.success() {
        return Err(std::io::Error::other(format!("the payload run failed ({status}); see {}", root.display())));
    }
    let s: Summary = read_json(&RunDir::new(root.join("run")).summary()).map_err(std::io::Error::other)?;
    let _ = std::fs::remove_dir_all(&root);
    let gib = s.bytes.delivered as f64 / (1u64 << 30) as f64;
    Ok(PayloadRun {
        scenario: s.scenario.clone(),
        rounds: s.rounds,
        wall_seconds: s.wall_seconds,
        bytes_delivered: s.bytes.delivered,
        bytes_per_s: s.throughput_bytes_per_s,
        cpu_s_per_gib: cpu_s / gib.max(1e-12),
        accounting_holds: s.accounting_holds,
        lost: s.totals.lost,
        forged_refused: s.ledger_forged_refused,
    })
}
