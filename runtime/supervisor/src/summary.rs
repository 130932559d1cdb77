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

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;

use datamule_planner::Problem;
use datamule_wire::files::ledger;
use datamule_wire::files::sink::{self as sink_file, Held};
use datamule_wire::files::uav::{Arrivals, MemoryPeak, UavSaved};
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

/// A flight model lagging the clock by more than this at p99 (scenario
/// minutes) is said in the summary.
const LAG_WARN_MIN: f64 = 1.0;

/// The summary's warning when the UAVs' flight models ran well behind the
/// scenario clock (empty otherwise).
fn lag_warning(lag: &Spread) -> String {
    if lag.p99 <= LAG_WARN_MIN {
        return String::new();
    }
    format!(
        "\nwarning: the UAVs' flight models ran behind the scenario clock by up to {:.1} min (p99 {:.1}): \
         hand-overs took more wall time than the plan gives them at this time scale, and the arrival \
         figures above are in the models' own time; a lower --time-scale keeps them on the clock",
        lag.max, lag.p99
    )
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
    /// `[runtime] watchdog_ms`: hung or stopped), by role, and `total`.
    #[serde(default)]
    pub watchdog_restarts: BTreeMap<String, u32>,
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
    /// Readings the ledger refused because their MAC did not verify.
    #[serde(default)]
    pub ledger_forged_refused: u64,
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
    #[serde(default)]
    pub conformance: Conformance,
}

/// Hand-overs, in readings ([`Summary::handed_over`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct HandedOver {
    pub readings: u64,
    pub staged: u64,
}

/// Every child's refusal counts (those that refused anything).
fn refusals(dir: &RunDir, p: &Problem, sink_procs: usize) -> BTreeMap<String, BTreeMap<String, u64>> {
    use datamule_wire::authority::Member;
    [Member::LEDGER, Member::ALLOCATOR]
        .into_iter()
        .chain((0..sink_procs).map(Member::sink))
        .chain((0..p.uavs.len()).map(Member::uav))
        .map(|m| m.name())
        .map(|name| {
            let counts = datamule_wire::refusals::Refusals::read(dir, &name);
            (name, counts)
        })
        .filter(|(_, c)| c.values().any(|&n| n > 0))
        .collect()
}

fn db_error(path: &std::path::Path) -> impl Fn(rusqlite::Error) -> SummaryError + '_ {
    move |source| SummaryError::Db { path: path.display().to_string(), source }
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
        messages_refused: refusals(dir, p, sink_procs),
        ..Summary::default()
    };
    let mut holds = true;
    for (i, sink) in p.sinks.iter().enumerate() {
        let h = &held[i];
        summary.handed_over.readings += h.handed;
        summary.handed_over.staged += h.handed_staged;
        let (c, b, sound) = account(h, &ledger.bytes[i], &uavs.carried[i]);
        holds &= sound;
        summary.totals.add(&c);
        summary.bytes.add(&b);
        summary.sinks.insert(sink.id.clone(), c);
    }
    summary.accounting_holds = holds && ledger.rows == summary.totals.delivered;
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

/// What the ledger holds: each sink's readings (seq -> payload bytes),
/// their ages, and its refusal counters.
#[derive(Debug, Default)]
struct Delivered {
    bytes: Vec<HashMap<u64, u64>>,
    ages: Vec<f64>,
    rows: u64,
    duplicates: u64,
    rejected: u64,
    forged: u64,
}

impl Delivered {
    /// Read the run's ledger (none yet: nothing delivered).
    fn read(dir: &RunDir, p: &Problem) -> Result<Self, SummaryError> {
        let mut out = Delivered { bytes: vec![HashMap::new(); p.sinks.len()], ..Delivered::default() };
        let path = dir.ledger_db();
        if !path.exists() {
            return Ok(out);
        }
        let e = db_error(&path);
        let db = ledger::open_read_only(&path).map_err(&e)?;
        let index: HashMap<&str, usize> = p.sinks.iter().enumerate().map(|(i, s)| (s.id.as_str(), i)).collect();
        for row in ledger::rows(&db).map_err(&e)? {
            out.rows += 1;
            if let Some(&i) = index.get(row.sink.as_str()) {
                out.bytes[i].insert(row.seq, row.bytes);
            }
            out.ages.push(row.delivered_at - row.produced_at);
        }
        out.duplicates = ledger::counter(&db, "duplicates");
        out.rejected = ledger::counter(&db, "rejected");
        out.forged = ledger::counter(&db, "forged");
        Ok(out)
    }
}

/// The UAVs' saved books: what each sink's readings are on board (seq ->
/// bytes), energy and violations, realised cost per round, memory.
#[derive(Debug, Default)]
struct UavBooks {
    carried: Vec<HashMap<u64, u64>>,
    conformance: Conformance,
    realised: BTreeMap<u32, f64>,
    memory: BTreeMap<String, UavMemory>,
}

impl UavBooks {
    fn read(dir: &RunDir, p: &Problem) -> Self {
        let mut out = UavBooks { carried: vec![HashMap::new(); p.sinks.len()], ..UavBooks::default() };
        for (u, uav) in p.uavs.iter().enumerate() {
            let Some(saved) = UavSaved::read(dir, u) else { continue };
            let c = &saved.conformance;
            let conf = &mut out.conformance;
            conf.energy_planned += c.energy_planned;
            conf.energy_flown += c.energy_flown;
            conf.uavs.insert(
                uav.id.clone(),
                UavConformance { energy_planned: c.energy_planned, energy_flown: c.energy_flown },
            );
            let [waiting, lateness, battery, memory] = c.violations;
            let v = &mut conf.violations;
            v.waiting += waiting;
            v.lateness += lateness;
            v.battery += battery;
            v.memory += memory;
            for (&r, &z) in &c.realised {
                *out.realised.entry(r).or_default() += z;
            }
            out.memory.insert(uav.id.clone(), UavMemory { limit_bytes: uav.memory, peak: saved.memory });
            for c in saved.carried {
                if let Some(on_board) = out.carried.get_mut(c.sink as usize) {
                    on_board.insert(c.seq, c.bytes);
                }
            }
        }
        out
    }
}

/// What every sink process's buffer holds, per sink (a process that never
/// opened its buffer holds nothing).
fn held_at_sinks(dir: &RunDir, p: &Problem, sink_procs: usize) -> Result<Vec<Held>, SummaryError> {
    let mut held: Vec<Held> = vec![Held::default(); p.sinks.len()];
    for k in 0..sink_procs {
        let path = dir.sink_db(k);
        if !path.exists() {
            continue;
        }
        for (s, h) in sink_file::read_held(&path).map_err(db_error(&path))? {
            if let Some(slot) = held.get_mut(s as usize) {
                *slot = h;
            }
        }
    }
    Ok(held)
}

/// One sink's readings, each in the first place it is found (delivered,
/// on board, buffered, dropped; else lost), counted and in bytes; and
/// whether its accounting holds: nothing lost, no bytes out of place, no
/// ledger row of a reading it never made.
fn account(h: &Held, delivered: &HashMap<u64, u64>, carried: &HashMap<u64, u64>) -> (Counts, Counts, bool) {
    let mut c = Counts { produced: h.produced, ..Counts::default() };
    let mut b = Counts { produced: h.produced_bytes, ..Counts::default() };
    let size = |m: &HashMap<u64, u64>, seq| m.get(&seq).copied().unwrap_or(0);
    for seq in 1..=h.produced {
        if let Some(&bytes) = delivered.get(&seq) {
            c.delivered += 1;
            b.delivered += bytes;
        } else if let Some(&bytes) = carried.get(&seq) {
            c.carried += 1;
            b.carried += bytes;
        } else if h.buffered.contains(&seq) {
            c.buffered += 1;
            b.buffered += size(&h.buffered_bytes, seq);
        } else if h.dropped.contains(&seq) {
            c.dropped += 1;
            b.dropped += size(&h.dropped_bytes, seq);
        } else {
            c.lost += 1;
        }
    }
    // Bytes in no place (or more in places than were produced) break the
    // accounting as a lost reading does.
    let placed = b.delivered + b.carried + b.buffered + b.dropped;
    b.lost = b.produced.saturating_sub(placed);
    // A ledger row outside 1..=produced would be a reading nobody made.
    let phantom = delivered.keys().filter(|&&s| s == 0 || s > h.produced).count() as u64;
    let sound = c.lost == 0 && phantom == 0 && placed == b.produced;
    (c, b, sound)
}

/// What each round was planned to cost: its first event plan (later lines
/// are re-plans and background improvements).
fn planned_rounds(dir: &RunDir) -> BTreeMap<u32, f64> {
    let plans = std::fs::read_to_string(dir.allocator_plans()).unwrap_or_default();
    let mut planned: BTreeMap<u32, f64> = BTreeMap::new();
    for line in plans.lines().filter_map(|l| serde_json::from_str::<PlanLine>(l).ok()) {
        if !line.background {
            planned.entry(line.round).or_insert(line.z);
        }
    }
    planned
}

/// `1.50 MiB`, `312 B`.
pub fn human_bytes(b: f64) -> String {
    const UNITS: [&str; 4] = ["B", "KiB", "MiB", "GiB"];
    let mut v = b;
    let mut u = 0;
    while v >= 1024.0 && u + 1 < UNITS.len() {
        v /= 1024.0;
        u += 1;
    }
    if u == 0 {
        format!("{v:.0} {}", UNITS[u])
    } else {
        format!("{v:.2} {}", UNITS[u])
    }
}

/// `a, b, c`, or `none` for no parts.
fn comma_list_or_none(parts: &[String]) -> String {
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

/// `allocator 3 unauthorised, uav-0 2 malformed`, or `none`.
fn refused_line(s: &Summary) -> String {
    let parts: Vec<String> = s
        .messages_refused
        .iter()
        .flat_map(|(who, kinds)| kinds.iter().filter(|(_, n)| **n > 0).map(move |(k, n)| format!("{who} {n} {k}")))
        .collect();
    comma_list_or_none(&parts)
}

/// The allocator's re-plan timings (`state/allocator-latency.txt`).
struct ReplanLatencies {
    /// Event taken in -> assignments sent, every event re-plan.
    all: Spread,
    /// The same by the kind of event answered.
    by_trigger: BTreeMap<String, Spread>,
    /// The event published -> taken in by the allocator, by kind.
    read_by_trigger: BTreeMap<String, Spread>,
}

/// One line per event re-plan: `kind us [read_us]` (an older run's
/// readiness: a bare `us`; older runs have no read delay).
fn replan_latencies(text: &str) -> ReplanLatencies {
    let mut all = Vec::new();
    let mut by: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    let mut read: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for line in text.lines() {
        let mut words = line.split_whitespace();
        let (kind, us, read_us) = match (words.next(), words.next(), words.next()) {
            (Some(us), None, _) => ("readiness", us, None),
            (Some(kind), Some(us), read_us) => (kind, us, read_us),
            _ => continue,
        };
        if let Ok(us) = us.parse::<f64>() {
            all.push(us);
            by.entry(kind.to_owned()).or_default().push(us);
            if let Some(Ok(r)) = read_us.map(str::parse::<f64>) {
                read.entry(kind.to_owned()).or_default().push(r);
            }
        }
    }
    let spreads = |m: BTreeMap<String, Vec<f64>>| m.into_iter().map(|(k, v)| (k, Spread::of(v))).collect();
    ReplanLatencies { all: Spread::of(all), by_trigger: spreads(by), read_by_trigger: spreads(read) }
}

/// `kind p50/p99 (count)` for each kind of event re-plan.
fn by_trigger_line(by: &BTreeMap<String, Spread>) -> String {
    let parts: Vec<String> = by.iter().map(|(k, v)| format!("{k} {:.0}/{:.0} ({})", v.p50, v.p99, v.count)).collect();
    comma_list_or_none(&parts)
}

/// `SCHED_FIFO 5 (50)`, or each way the UAVs were scheduled with its count.
fn uav_scheduling_line(s: &Summary) -> String {
    let parts: Vec<String> = s.uav_scheduling.iter().map(|(k, n)| format!("{k} ({n})")).collect();
    comma_list_or_none(&parts)
}

/// The UAV with the highest resident memory: `U2 187 MiB (own 147, shared
/// 30), payload peak 128 MiB of a 128 MiB limit`.
fn uav_memory_line(s: &Summary) -> String {
    let top = s.uav_memory.iter().max_by(|a, b| a.1.peak.rss.total_kb.total_cmp(&b.1.peak.rss.total_kb));
    let Some((id, m)) = top else { return "none".into() };
    let kib = |kb: f64| human_bytes(kb * 1024.0);
    let limit = m.limit_bytes.map_or_else(|| "no limit".into(), |b| format!("a {} limit", human_bytes(b as f64)));
    format!(
        "{id} {} (own {}, shared {}), payload peak {} of {limit}",
        kib(m.peak.rss.total_kb),
        kib(m.peak.rss.anon_kb),
        kib(m.peak.rss.shmem_kb),
        human_bytes(m.peak.payload_peak_bytes as f64)
    )
}

/// The printed summary.
pub fn render(s: &Summary) -> String {
    let r = |k: &str| s.restarts.get(k).copied().unwrap_or(0);
    format!(
        "summary of {scenario}: {rounds} rounds in {wall:.1} s\n\
         readings: {totals}\n\
         payload bytes: {bytes} ({throughput} delivered per wall second)\n\
         accounting produced = delivered + buffered + carried + dropped: {holds}\n\
         hand-overs: {handed} readings, {staged} of them staged (zero-copy)\n\
         ledger: {rows} rows, {dup} repeated deliveries refused, {rej} malformed refused, {forged} with a bad MAC refused\n\
         age of information at delivery (min): mean {am:.2}, p95 {a95:.2}, max {amax:.2}\n\
         re-plan latency (event to assignment, us): p50 {l50:.0}, p99 {l99:.0} over {ln} re-plans (scheduling: allocator {sched}; UAVs {uav_sched})\n\
         \x20 by event, p50/p99 (re-plans): {by_trigger}\n\
         \x20 event published -> read by the allocator, p50/p99 (re-plans): {read_by_trigger}\n\
         restarts: total {rt} (ledger {rl}, allocator {ra}, sink {rs}, uav {ru}), {wd} by the watchdog\n\
         messages refused: {refused}\n\
         flown against planned ({solver}): energy {ef:.1} flown / {ep:.1} planned ({ed:+.3}%), \
         arrival deviation (min) p50 {d50:.4}, p99 {d99:.4}, max {dmax:.4}\n\
         flight model behind the clock at arrivals (min): p50 {g50:.2}, p99 {g99:.2}, max {gmax:.2}\n\
         bound violations: waiting {vw}, lateness {vl}, battery {vb}, memory {vm}\n\
         UAV memory at its highest (resident): {uav_memory}\n\
         rounds (planned Z -> realised): {rounds_z}{drained}{lagged}",
        scenario = s.scenario,
        rounds = s.rounds,
        wall = s.wall_seconds,
        totals = s.totals,
        bytes = s.bytes,
        throughput = human_bytes(s.throughput_bytes_per_s),
        forged = s.ledger_forged_refused,
        handed = s.handed_over.readings,
        staged = s.handed_over.staged,
        holds = if s.accounting_holds { "holds" } else { "BROKEN" },
        rows = s.ledger_rows,
        dup = s.ledger_duplicates_refused,
        rej = s.ledger_rejected,
        am = s.age_of_information_min.mean,
        a95 = s.age_of_information_min.p95,
        amax = s.age_of_information_min.max,
        l50 = s.replan_latency_us.p50,
        l99 = s.replan_latency_us.p99,
        ln = s.replan_latency_us.count,
        by_trigger = by_trigger_line(&s.replan_latency_by_trigger_us),
        read_by_trigger = by_trigger_line(&s.event_read_delay_by_trigger_us),
        sched = s.allocator_scheduling,
        uav_sched = uav_scheduling_line(s),
        rt = r("total"),
        wd = s.watchdog_restarts.get("total").copied().unwrap_or(0),
        refused = refused_line(s),
        rl = r("ledger"),
        ra = r("allocator"),
        rs = r("sink"),
        ru = r("uav"),
        solver = s.conformance.solver,
        ef = s.conformance.energy_flown,
        ep = s.conformance.energy_planned,
        ed = 100.0 * (s.conformance.energy_flown / s.conformance.energy_planned.max(1e-12) - 1.0),
        d50 = s.conformance.arrival_deviation_min.p50,
        d99 = s.conformance.arrival_deviation_min.p99,
        dmax = s.conformance.arrival_deviation_min.max,
        g50 = s.conformance.model_lag_min.p50,
        g99 = s.conformance.model_lag_min.p99,
        gmax = s.conformance.model_lag_min.max,
        vw = s.conformance.violations.waiting,
        vl = s.conformance.violations.lateness,
        vb = s.conformance.violations.battery,
        vm = s.conformance.violations.memory,
        uav_memory = uav_memory_line(s),
        rounds_z = s
            .conformance
            .rounds
            .iter()
            .map(|r| format!("{}: {:.1} -> {:.1}", r.round, r.planned_z, r.realised_z))
            .collect::<Vec<_>>()
            .join(", "),
        drained = if s.drained { "" } else { "\nwarning: the drain timed out; some UAVs had not delivered" },
        lagged = lag_warning(&s.conformance.model_lag_min),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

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
