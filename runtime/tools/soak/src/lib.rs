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

mod check;
mod monitor;
pub mod report;
pub mod rss;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use datamule_supervisor::{Console, RunOptions, Spread, SupervisorError, Until};
use datamule_wire::config::RuntimeConfig;
use datamule_wire::files::ledger;
use datamule_wire::rundir::{write_json, RunDir};

use crate::monitor::Monitor;
pub use crate::report::{render, Recovery, SoakReport};

/// `datamule soak` options.
#[derive(Clone)]
pub struct SoakOptions {
    pub scenario: Option<PathBuf>,
    pub duration: Duration,
    pub kill_every: Duration,
    pub freeze_every: Option<Duration>,
    pub seed: u64,
    pub run_dir: Option<PathBuf>,
    pub time_scale: Option<f64>,
    /// The allocator's solver (None: the scenario's).
    pub solver: Option<datamule_planner::SolverName>,
    /// Payload bytes of every reading (None: the scenario's).
    pub reading_bytes: Option<u32>,
    /// Where the run's progress goes (the children's output is not shown).
    pub console: Option<Arc<dyn Console>>,
}

impl std::fmt::Debug for SoakOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SoakOptions")
            .field("scenario", &self.scenario)
            .field("duration", &self.duration)
            .field("kill_every", &self.kill_every)
            .field("freeze_every", &self.freeze_every)
            .field("seed", &self.seed)
            .field("run_dir", &self.run_dir)
            .field("time_scale", &self.time_scale)
            .field("solver", &self.solver)
            .finish()
    }
}

/// A process kind's RSS may grow by at most this factor from the warm-up
/// to the end of a soak, beyond what its payload peak grew by.
const MAX_RSS_GROWTH: f64 = 1.2;

/// Run a soak; the report is written to `RUN_DIR/soak-report.json`.
pub fn soak(o: &SoakOptions) -> Result<(SoakReport, PathBuf), SupervisorError> {
    let run_dir = o
        .run_dir
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("soak-{}", datamule_wire::clock::wall_ns() / 1_000_000)));
    let scenario = match &o.scenario {
        Some(p) => datamule_planner::Scenario::load(p)?,
        None => datamule_planner::Scenario::default_scenario(),
    };
    let cfg = RuntimeConfig::of(&scenario)?;
    let sink_ids: Vec<String> = scenario.problem.sinks.iter().map(|s| s.id.clone()).collect();
    let sink_procs = sink_ids.len().div_ceil(cfg.sinks_per_process);
    let mut monitor =
        Monitor::new(o, cfg.uav_silence_ms, cfg.watchdog_ms, sink_procs, scenario.problem.uavs.len(), sink_ids);
    let opts = RunOptions {
        solver: o.solver,
        scenario: o.scenario.clone(),
        until: Until::Wall(o.duration),
        run_dir: Some(run_dir.clone()),
        time_scale: o.time_scale,
        sinks_per_process: None,
        reading_bytes: o.reading_bytes,
        console: o.console.clone(),
        launch_prefix: Vec::new(),
    };
    let started = Instant::now();
    let summary = datamule_supervisor::run_watched(&opts, Some(&mut monitor))?;
    let dir = RunDir::new(&run_dir);
    // This run's own shared memory (its prefix), not the host's: another
    // run or program on the host is none of this soak's business.
    let prefix = dir.read_info()?.prefix;
    let shm_left = datamule_supervisor::domain::shm_entries(&prefix).len();
    let mut m = monitor;
    m.check(&dir);
    if !summary.accounting_holds {
        m.violation(format!("accounting: {} readings lost (summary.json)", summary.totals.lost));
    }
    // Every delivery in a soak comes from a real UAV carrying what a sink
    // sealed: a refused MAC is a corruption somewhere on the path.
    if summary.ledger_forged_refused > 0 {
        m.violation(format!("{} readings failed their MAC on honest traffic", summary.ledger_forged_refused));
    }
    // No process but the run's sends in a soak: a refusal by authority is
    // an honest message taken for a forgery.
    for (who, kinds) in &summary.messages_refused {
        if let Some(n) = kinds.get(datamule_wire::refusals::UNAUTHORISED).filter(|n| **n > 0) {
            m.violation(format!("{who} refused {n} honest messages as unauthorised"));
        }
    }
    if summary.bytes.lost > 0 {
        m.violation(format!("accounting: {} payload bytes lost (summary.json)", summary.bytes.lost));
    }
    // With the default count a drop means the run fell behind where it
    // should not; at the byte bound (large readings, `buffer_bytes`) it is
    // the designed answer to overload: dropped and counted (the report's
    // `readings` line says how many), the disk never filled.
    // (The table in force: the scenario's with the command line's sizes.)
    let used = dir.read_info().map_or_else(|_| cfg.clone(), |i| i.runtime);
    let largest = used.sink_reading_bytes.values().copied().chain([used.reading_bytes]).max().unwrap_or(0);
    let bytes_bind = u64::from(largest).saturating_mul(used.buffer_capacity as u64) > used.buffer_bytes;
    if summary.totals.dropped > 0 && cfg.buffer_capacity >= 100_000 && !bytes_bind {
        m.violation(format!("{} readings dropped by overflow with the default buffer", summary.totals.dropped));
    }
    if shm_left > 0 {
        m.violation(format!("/dev/shm has {shm_left} entries of this run ({prefix}*) after it"));
    }
    if !summary.drained {
        m.violation("the final drain timed out: UAVs still carried readings".into());
    }
    delivered_after_last_fault(&mut m, &dir, &summary);
    let rss = m.rss_pairs();
    let rss_growth_ratio = rss::growth(&rss);
    let rss_whole_growth_ratio = rss::growth_by(&rss, rss::RssPair::whole_growth);
    for (k, r) in &rss_growth_ratio {
        if *r > MAX_RSS_GROWTH {
            m.violation(format!(
                "{k}: RSS grew by a factor of {r:.2} beyond its payload (goal: at most {MAX_RSS_GROWTH})"
            ));
        }
    }
    let mut kills_by_role = BTreeMap::new();
    for k in &m.kills {
        *kills_by_role.entry(k.role.name().to_owned()).or_insert(0) += 1;
    }
    let report = SoakReport {
        seed: o.seed,
        duration_s: started.elapsed().as_secs_f64(),
        violations: m.violations.clone(),
        kills: m.kills.len() as u64,
        kills_by_role,
        freezes: m.freezes,
        freezes_past_watchdog: m.long_freezes,
        recovery_ms: Recovery {
            spread: Spread::of(m.kills.iter().filter_map(|k| k.recovered_ms).collect()),
            unrecovered: m.kills.iter().filter(|k| k.recovered_ms.is_none()).count() as u64,
        },
        restarts: summary.restarts.clone(),
        rss_growth_ratio,
        rss_whole_growth_ratio,
        rss,
        shm_entries_left: shm_left,
        checks: m.checks,
        summary,
    };
    write_json(&dir.root.join("soak-report.json"), &report)?;
    Ok((report, dir.root))
}

/// Every sink that produced anything had a delivery after the last fault.
fn delivered_after_last_fault(m: &mut Monitor, dir: &RunDir, summary: &datamule_supervisor::Summary) {
    let Ok(db) = ledger::open_read_only(&dir.ledger_db()) else { return };
    for id in m.sink_ids.clone() {
        let after = ledger::delivered_after(&db, &id, m.last_fault_min).unwrap_or(0);
        let produced = summary.sinks.get(&id).map_or(0, |c| c.produced);
        if produced > 0 && after == 0 {
            m.violation(format!("sink {id}: nothing delivered after the last fault (t = {:.1} min)", m.last_fault_min));
        }
    }
}
