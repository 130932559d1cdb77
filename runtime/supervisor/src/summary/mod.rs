//! The end-of-run accounting, computed from what is durable on disk: the
//! ledger, the sinks' buffers and counters, the UAVs' final states.
//!
//! Each reading (sink, seq) with 1 <= seq <= produced is put in the first
//! of these that holds it: delivered (a ledger row), carried (on a UAV at
//! the end), buffered (in its sink's buffer), dropped (evicted by overflow).
//! A reading in none of them is *lost*; the accounting
//! `produced = delivered + buffered + carried + dropped` holds exactly when
//! nothing is lost, and the summary says whether it does rather than
//! assuming it.

use std::collections::BTreeMap;
use std::path::PathBuf;

use datamule_planner::Problem;
use datamule_wire::files::uav::{Arrivals, MemoryPeak};
use datamule_wire::rundir::RunDir;
use serde::{Deserialize, Serialize};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum SummaryError {
    #[error("{path}: {source}")]
    Db { path: String, source: rusqlite::Error },
}

/// Per-sink (and total) reading counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Counts {
    pub produced: u64,
    pub delivered: u64,
    pub buffered: u64,
    pub carried: u64,
    pub dropped: u64,
    pub lost: u64,
}

impl std::fmt::Display for Counts {
    /// `produced P, delivered D, buffered B, carried C, dropped X, lost L`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "produced {}, delivered {}, buffered {}, carried {}, dropped {}, lost {}",
            self.produced, self.delivered, self.buffered, self.carried, self.dropped, self.lost
        )
    }
}

impl Counts {
    fn add(&mut self, o: &Counts) {
        self.produced += o.produced;
        self.delivered += o.delivered;
        self.buffered += o.buffered;
        self.carried += o.carried;
        self.dropped += o.dropped;
        self.lost += o.lost;
    }
}

/// Mean, p95 and max of a sample.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub count: u64,
    pub mean: f64,
    pub p50: f64,
    pub p95: f64,
    pub p99: f64,
    #[serde(default)]
    pub p999: f64,
    pub max: f64,
}

impl Spread {
    pub fn of(mut v: Vec<f64>) -> Spread {
        if v.is_empty() {
            return Spread::default();
        }
        v.sort_by(f64::total_cmp);
        let q = |f: f64| v[((v.len() as f64 - 1.0) * f).round() as usize];
        Spread {
            count: v.len() as u64,
            mean: v.iter().sum::<f64>() / v.len() as f64,
            p50: q(0.5),
            p95: q(0.95),
            p99: q(0.99),
            p999: q(0.999),
            max: *v.last().unwrap_or(&0.0),
        }
    }
}

/// Flown against planned (`summary.json`'s `conformance`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Conformance {
    /// The solver the allocator planned with.
    pub solver: String,
    /// Flight energy of the legs flown: as planned (each leg's planned
    /// length) and as flown; totals, and per UAV under `uavs`.
    pub energy_planned: f64,
    pub energy_flown: f64,
    pub uavs: BTreeMap<String, UavConformance>,
    /// Flown minus planned arrival per collection and landing, scenario
    /// minutes.
    pub arrival_deviation_min: Spread,
    /// How far each UAV's flight model was behind the scenario clock at
    /// each collection and landing, scenario minutes: the wall time of
    /// hand-overs, which the plan does not count (the model catches up in
    /// scenario time, so arrivals keep to the plan, but late against the
    /// clock). Up to a tick is the loop's own granularity.
    #[serde(default)]
    pub model_lag_min: Spread,
    /// Hard bounds not kept, by kind.
    pub violations: Violations,
    /// Per round: Z of the round's first plan, and the realised cost of what
    /// was flown in it (Eq. 1 terms of the flown legs and collections).
    pub rounds: Vec<RoundConformance>,
}

/// A UAV's memory at its highest (its saved [`MemoryPeak`]), beside its
/// limit.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UavMemory {
    /// The scenario's `memory` for it, bytes (None: no limit).
    pub limit_bytes: Option<u64>,
    #[serde(flatten)]
    pub peak: MemoryPeak,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct UavConformance {
    pub energy_planned: f64,
    pub energy_flown: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Violations {
    pub waiting: u64,
    pub lateness: u64,
    pub battery: u64,
    pub memory: u64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RoundConformance {
    pub round: u32,
    pub planned_z: f64,
    pub realised_z: f64,
}

/// One line of `allocator-plans.jsonl`.
#[derive(Debug, Clone, Copy, Deserialize)]
struct PlanLine {
    round: u32,
    z: f64,
    background: bool,
}

/// `RUN_DIR/summary.json`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub scenario: String,
    pub totals: Counts,
    pub sinks: BTreeMap<String, Counts>,
    /// Restarts by role, and `total`.
    pub restarts: BTreeMap<String, u32>,
    /// Of those, children the watchdog killed (no heartbeat for
    /// `[runtime] watchdog_ms`, and hung: stopped, deadlocked, or running
    /// without progress), by role, and `total`.
    #[serde(default)]
    pub watchdog_restarts: BTreeMap<String, u32>,
    /// Looks at which the watchdog found a silent child starved (waiting
    /// for the disk or a CPU on a loaded host) and let it be, by role, and
    /// `total`.
    #[serde(default)]
    pub watchdog_spared: BTreeMap<String, u32>,
    /// Messages each process refused, by kind: `malformed` (shape, range,
    /// replay, stale epoch) and `unauthorised` (well-formed, from a process
    /// that is not the one started for the sender it names). Written as
    /// they change, so a crashed process's counts are here too.
    #[serde(default)]
    pub messages_refused: BTreeMap<String, BTreeMap<String, u64>>,
    /// Age of readings at delivery, scenario minutes.
    pub age_of_information_min: Spread,
    /// Event re-plans, the event taken in to the assignments published,
    /// microseconds: every re-plan the allocator made in answer to an
    /// event (the run's first plan and background improvements are not
    /// events).
    pub replan_latency_us: Spread,
    /// The same by the event answered: `readiness` (a collection done),
    /// `telemetry` (a UAV reached a stop, changed phase, broke a bound or
    /// came back), `clock` (a round's start, a UAV silent past its
    /// deadline) and `control` (the drain).
    #[serde(default)]
    pub replan_latency_by_trigger_us: BTreeMap<String, Spread>,
    /// For the event each of those re-plans answered first: published ->
    /// taken in by the allocator, by kind (microseconds; for the clock,
    /// how late the allocator woke for it). Where the allocator's wake-up
    /// is late, this is where it shows.
    #[serde(default)]
    pub event_read_delay_by_trigger_us: BTreeMap<String, Spread>,
    /// How the allocator was scheduled while it re-planned (`SCHED_FIFO 10`,
    /// or `normal`, with why a real-time request was refused); its last
    /// incarnation's.
    #[serde(default)]
    pub allocator_scheduling: String,
    /// How the UAVs were scheduled (`SCHED_FIFO 5`, `normal`, ...): how
    /// many UAVs, by their last incarnations, got each.
    #[serde(default)]
    pub uav_scheduling: BTreeMap<String, usize>,
    /// Each UAV's memory at its highest (resident, sampled at each start
    /// and after each collection and delivery, over its incarnations), by
    /// UAV id.
    #[serde(default)]
    pub uav_memory: BTreeMap<String, UavMemory>,
    /// Rows in the ledger (equals `totals.delivered`).
    pub ledger_rows: u64,
    /// Repeated deliveries the ledger's key refused (harmless, counted).
    pub ledger_duplicates_refused: u64,
    /// Malformed readings the ledger refused.
    pub ledger_rejected: u64,
    /// Readings the ledger refused because their MAC did not verify, or
    /// because they repeated a stored reading with other bytes.
    #[serde(default)]
    pub ledger_forged_refused: u64,
    /// Readings delivered twice under one (sink, seq) with different
    /// bytes, both sealed with the run's key: the key has leaked, and the
    /// stored reading is in doubt (counted in `ledger_forged_refused` too).
    #[serde(default)]
    pub ledger_conflicts: u64,
    /// Ledger rows of readings no sink produced (a seq beyond what its
    /// sink produced, or an unknown sink): forged with the run's key, and
    /// stored. Not counted as delivered.
    #[serde(default)]
    pub ledger_never_produced: u64,
    /// `produced = delivered + buffered + carried + dropped` for every
    /// sink, in readings and in payload bytes.
    pub accounting_holds: bool,
    /// Payload bytes of the readings in each place (as `totals` counts
    /// them; `lost`: produced bytes in none of them).
    #[serde(default)]
    pub bytes: Counts,
    /// Payload bytes delivered per wall second of the run.
    #[serde(default)]
    pub throughput_bytes_per_s: f64,
    /// Readings the sinks handed over (a reading handed again after its
    /// lease counts again), and how many of them went as staged samples
    /// (zero-copy: written at production, carried as they are).
    #[serde(default)]
    pub handed_over: HandedOver,
    pub rounds: u32,
    pub wall_seconds: f64,
    /// Whether every UAV was back at a base with nothing on board at the end.
    pub drained: bool,
    /// Whether SIGTERM or SIGINT stopped the run early (during the start or
    /// the flight): the summary is then of what was done until then.
    #[serde(default)]
    pub interrupted: bool,
    #[serde(default)]
    pub conformance: Conformance,
}

/// Hand-overs, in readings ([`Summary::handed_over`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct HandedOver {
    pub readings: u64,
    pub staged: u64,
}

/// Compute the summary of a finished run.
pub fn compute(dir: &RunDir, p: &Problem, sink_procs: usize) -> Result<Summary, SummaryError> {
    let ledger = Delivered::read(dir, p)?;
    let uavs = UavBooks::read(dir, p);
    let held = held_at_sinks(dir, p, sink_procs)?;
    let mut summary = Summary {
        scenario: p.name.clone(),
        ledger_rows: ledger.rows,
        ledger_duplicates_refused: ledger.duplicates,
        ledger_rejected: ledger.rejected,
        ledger_forged_refused: ledger.forged,
        ledger_conflicts: ledger.conflicts,
        messages_refused: refusals(dir, p, sink_procs),
        ..Summary::default()
    };
    let mut holds = true;
    for (i, sink) in p.sinks.iter().enumerate() {
        let h = &held[i];
        summary.handed_over.readings += h.handed;
        summary.handed_over.staged += h.handed_staged;
        let (c, b, sound, never_produced) = account(h, &ledger.bytes[i], &uavs.carried[i]);
        holds &= sound;
        summary.ledger_never_produced += never_produced;
        summary.totals.add(&c);
        summary.bytes.add(&b);
        summary.sinks.insert(sink.id.clone(), c);
    }
    summary.ledger_never_produced += ledger.unknown_sink;
    summary.accounting_holds = holds && ledger.rows == summary.totals.delivered + summary.ledger_never_produced;
    summary.age_of_information_min = Spread::of(ledger.ages);
    let lat = std::fs::read_to_string(dir.allocator_stats()).unwrap_or_default();
    let lat = replan_latencies(&lat);
    summary.replan_latency_us = lat.all;
    summary.replan_latency_by_trigger_us = lat.by_trigger;
    summary.event_read_delay_by_trigger_us = lat.read_by_trigger;
    // How a process was scheduled, as its last incarnation wrote it.
    let scheduling =
        |path: PathBuf| std::fs::read_to_string(path).map_or_else(|_| "unknown".into(), |t| t.trim().to_owned());
    summary.allocator_scheduling = scheduling(dir.allocator_scheduling());
    let mut conf = uavs.conformance;
    let (mut deviations, mut lags) = (Vec::new(), Vec::new());
    for u in 0..p.uavs.len() {
        *summary.uav_scheduling.entry(scheduling(dir.uav_scheduling(u))).or_default() += 1;
        for a in Arrivals::read(dir, u) {
            deviations.push(a.deviation);
            lags.extend(a.lag);
        }
    }
    conf.arrival_deviation_min = Spread::of(deviations);
    conf.model_lag_min = Spread::of(lags);
    conf.rounds = planned_rounds(dir)
        .into_iter()
        .map(|(round, planned_z)| RoundConformance {
            round,
            planned_z,
            realised_z: uavs.realised.get(&round).copied().unwrap_or(0.0),
        })
        .collect();
    summary.conformance = conf;
    summary.uav_memory = uavs.memory;
    Ok(summary)
}

mod read;
mod render;

use read::{account, held_at_sinks, planned_rounds, refusals, replan_latencies, Delivered, UavBooks};
pub use render::{human_bytes, render, stored_forgeries};

#[cfg(test)]
mod tests {
    use super::render::lag_warning;
    use super::*;
    use datamule_wire::files::sink::Held;
    use std::collections::{HashMap, HashSet};

    #[test]
    fn a_ledger_row_of_a_reading_never_produced_is_counted_apart_not_as_lost() {
        let held = Held {
            produced: 3,
            produced_bytes: 30,
            buffered: HashSet::from([3]),
            buffered_bytes: HashMap::from([(3, 10)]),
            ..Held::default()
        };
        let delivered = HashMap::from([(1, 10), (2, 10), (9, 10)]);
        let (c, b, sound, never_produced) = account(&held, &delivered, &HashMap::new());
        assert_eq!((c.delivered, c.buffered, c.lost), (2, 1, 0));
        assert_eq!((b.delivered, b.lost), (20, 0));
        assert!(sound, "every reading the sink made is in its place");
        assert_eq!(never_produced, 1, "seq 9 of a sink that made 3");
        let (c, _, sound, _) = account(&held, &HashMap::from([(1, 10)]), &HashMap::new());
        assert!(!sound && c.lost == 1, "a reading in no place is lost");
        let s = Summary { ledger_never_produced: 1, ledger_conflicts: 2, ..Summary::default() };
        let said = stored_forgeries(&s);
        assert!(said.contains("1 rows of readings no sink produced") && said.contains("2 readings in doubt"), "{said}");
        assert_eq!(stored_forgeries(&Summary::default()), "");
    }

    #[test]
    fn a_flight_model_well_behind_the_clock_is_said() {
        let lag = |v: Vec<f64>| lag_warning(&Spread::of(v));
        assert_eq!(lag(vec![0.1; 100]), "", "a tick's lag is the loop's own");
        assert_eq!(lag(Vec::new()), "", "no arrivals");
        let w = lag((0..100).map(|i| f64::from(i) / 10.0).collect());
        assert!(w.contains("behind the scenario clock by up to 9.9 min (p99 9.8)"), "{w}");
    }

    #[test]
    fn event_replans_are_told_apart_by_what_they_answer() {
        let lat = replan_latencies("readiness 200 35\nclock 900\n150\ntelemetry x\n\ntelemetry 400 12\nclock 700 x\n");
        assert_eq!(lat.all.count, 5, "every well-formed line, the bare number an older run's readiness");
        assert_eq!(lat.all.max, 900.0);
        let counts: Vec<(&str, u64)> = lat.by_trigger.iter().map(|(k, v)| (k.as_str(), v.count)).collect();
        assert_eq!(counts, [("clock", 2), ("readiness", 2), ("telemetry", 1)]);
        assert_eq!(lat.by_trigger["readiness"].max, 200.0);
        // The read delay where a line has one (a run before it had none).
        let read: Vec<(&str, f64)> = lat.read_by_trigger.iter().map(|(k, v)| (k.as_str(), v.max)).collect();
        assert_eq!(read, [("readiness", 35.0), ("telemetry", 12.0)]);
    }
}
