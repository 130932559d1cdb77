//! The summary's readers: the ledger, the UAVs' saved books, the sinks'
//! buffers and the allocator's plans, each through its file's reader
//! (`datamule_wire::files`); and one sink's accounting.

use std::collections::{BTreeMap, HashMap};

use datamule_planner::Problem;
use datamule_wire::files::ledger;
use datamule_wire::files::sink::{self as sink_file, Held};
use datamule_wire::files::uav::UavSaved;
use datamule_wire::rundir::RunDir;

use super::{Conformance, Counts, PlanLine, Spread, SummaryError, UavConformance, UavMemory};

/// Every child's refusal counts (those that refused anything).
pub(super) fn refusals(dir: &RunDir, p: &Problem, sink_procs: usize) -> BTreeMap<String, BTreeMap<String, u64>> {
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

/// What the ledger holds: each sink's readings (seq -> payload bytes),
/// their ages, and its refusal counters.
#[derive(Debug, Default)]
pub(super) struct Delivered {
    pub(super) bytes: Vec<HashMap<u64, u64>>,
    pub(super) ages: Vec<f64>,
    pub(super) rows: u64,
    /// Rows of a sink the scenario does not have.
    pub(super) unknown_sink: u64,
    pub(super) duplicates: u64,
    pub(super) rejected: u64,
    pub(super) forged: u64,
    pub(super) conflicts: u64,
}

impl Delivered {
    /// Read the run's ledger (none yet: nothing delivered).
    pub(super) fn read(dir: &RunDir, p: &Problem) -> Result<Self, SummaryError> {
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
            match index.get(row.sink.as_str()) {
                Some(&i) => {
                    out.bytes[i].insert(row.seq, row.bytes);
                }
                None => out.unknown_sink += 1,
            }
            out.ages.push(row.delivered_at - row.produced_at);
        }
        out.duplicates = ledger::counter(&db, "duplicates");
        out.rejected = ledger::counter(&db, "rejected");
        out.forged = ledger::counter(&db, "forged");
        out.conflicts = ledger::counter(&db, "conflicts");
        Ok(out)
    }
}

/// The UAVs' saved books: what each sink's readings are on board (seq ->
/// bytes), energy and violations, realised cost per round, memory.
#[derive(Debug, Default)]
pub(super) struct UavBooks {
    pub(super) carried: Vec<HashMap<u64, u64>>,
    pub(super) conformance: Conformance,
    pub(super) realised: BTreeMap<u32, f64>,
    pub(super) memory: BTreeMap<String, UavMemory>,
}

impl UavBooks {
    pub(super) fn read(dir: &RunDir, p: &Problem) -> Self {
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
pub(super) fn held_at_sinks(dir: &RunDir, p: &Problem, sink_procs: usize) -> Result<Vec<Held>, SummaryError> {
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
/// on board, buffered, dropped; else lost), counted and in bytes; whether
/// its accounting holds (nothing lost, no bytes out of place); and the
/// ledger rows of readings it never made (seq 0 or beyond what it
/// produced: forged, counted apart, not as delivered).
pub(super) fn account(
    h: &Held,
    delivered: &HashMap<u64, u64>,
    carried: &HashMap<u64, u64>,
) -> (Counts, Counts, bool, u64) {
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
    // A ledger row outside 1..=produced is a reading nobody made.
    let never_produced = delivered.keys().filter(|&&s| s == 0 || s > h.produced).count() as u64;
    let sound = c.lost == 0 && placed == b.produced;
    (c, b, sound, never_produced)
}

/// What each round was planned to cost: its first event plan (later lines
/// are re-plans and background improvements).
pub(super) fn planned_rounds(dir: &RunDir) -> BTreeMap<u32, f64> {
    let plans = std::fs::read_to_string(dir.allocator_plans()).unwrap_or_default();
    let mut planned: BTreeMap<u32, f64> = BTreeMap::new();
    for line in plans.lines().filter_map(|l| serde_json::from_str::<PlanLine>(l).ok()) {
        if !line.background {
            planned.entry(line.round).or_insert(line.z);
        }
    }
    planned
}

/// The allocator's re-plan timings (`state/allocator-latency.txt`).
pub(super) struct ReplanLatencies {
    /// Event taken in -> assignments sent, every event re-plan.
    pub(super) all: Spread,
    /// The same by the kind of event answered.
    pub(super) by_trigger: BTreeMap<String, Spread>,
    /// The event published -> taken in by the allocator, by kind.
    pub(super) read_by_trigger: BTreeMap<String, Spread>,
}

/// One line per event re-plan: `kind us [read_us]` (an older run's
/// readiness: a bare `us`; older runs have no read delay).
pub(super) fn replan_latencies(text: &str) -> ReplanLatencies {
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
