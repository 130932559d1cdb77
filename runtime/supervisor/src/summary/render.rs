//! The summary as the lines `datamule run` prints.

use std::collections::BTreeMap;

use super::{Spread, Summary};

/// A flight model lagging the clock by more than this at p99 (scenario
/// minutes) is said in the summary.
const LAG_WARN_MIN: f64 = 1.0;

/// What the ledger holds that the run's key alone let in (empty if
/// nothing): readings no sink made, readings in doubt.
pub fn stored_forgeries(s: &Summary) -> String {
    if s.ledger_never_produced + s.ledger_conflicts == 0 {
        return String::new();
    }
    format!(
        "; FORGED WITH THE RUN'S KEY: {} rows of readings no sink produced, {} readings in doubt (delivered again with other bytes)",
        s.ledger_never_produced, s.ledger_conflicts
    )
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
         ledger: {rows} rows, {dup} repeated deliveries refused, {rej} malformed refused, {forged} forged refused{stored_forged}\n\
         age of information at delivery (min): mean {am:.2}, p95 {a95:.2}, max {amax:.2}\n\
         re-plan latency (event to assignment, us): p50 {l50:.0}, p99 {l99:.0} over {ln} re-plans (scheduling: allocator {sched}; UAVs {uav_sched})\n\
         \x20 by event, p50/p99 (re-plans): {by_trigger}\n\
         \x20 event published -> read by the allocator, p50/p99 (re-plans): {read_by_trigger}\n\
         restarts: total {rt} (ledger {rl}, allocator {ra}, sink {rs}, uav {ru}), {wd} by the watchdog{spared}\n\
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
        stored_forged = stored_forgeries(s),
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
        spared = match s.watchdog_spared.get("total").copied().unwrap_or(0) {
            0 => String::new(),
            n => format!(" ({n} looks found a silent child starved, not hung, and spared it)"),
        },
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
        drained = match (s.interrupted, s.drained) {
            (true, _) => "\nwarning: interrupted (SIGTERM or SIGINT): this is what was done until then, no drain",
            (false, true) => "",
            (false, false) => "\nwarning: the drain timed out; some UAVs had not delivered",
        },
        lagged = lag_warning(&s.conformance.model_lag_min),
    )
}

/// The summary's warning when the UAVs' flight models ran well behind the
/// scenario clock (empty otherwise).
pub(super) fn lag_warning(lag: &Spread) -> String {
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
