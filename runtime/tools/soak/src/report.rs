//! The soak's report (`RUN_DIR/soak-report.json`) and its printed form.

use std::collections::BTreeMap;

use datamule_supervisor::{Spread, Summary};
use serde::{Deserialize, Serialize};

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
    /// Of those, freezes longer than the watchdog (the child must have been
    /// killed and restarted: a violation otherwise).
    #[serde(default)]
    pub freezes_past_watchdog: u64,
    pub recovery_ms: Recovery,
    pub restarts: BTreeMap<String, u32>,
    /// RSS at the end over RSS after warm-up (30% of the run), less what
    /// the process's payload peak grew by in between (UAVs: the most
    /// payload carried at once; see `rss::RssPair::growth`), per process
    /// kind: the mean over its processes alive at both times. The checked
    /// figure.
    pub rss_growth_ratio: BTreeMap<String, f64>,
    /// The same of the whole RSS, nothing discounted.
    #[serde(default)]
    pub rss_whole_growth_ratio: BTreeMap<String, f64>,
    /// The processes compared for it, with their RSS at both times (KiB).
    #[serde(default)]
    pub rss: Vec<crate::rss::RssPair>,
    /// This run's shared-memory entries (its iceoryx2 prefix) left after it.
    #[serde(default)]
    pub shm_entries_left: usize,
    pub checks: u64,
    pub summary: Summary,
}

/// For each kind, the process whose RSS grew most (all are in the JSON).
fn largest_growth_line(pairs: &[crate::rss::RssPair]) -> String {
    let mut largest: BTreeMap<&str, &crate::rss::RssPair> = BTreeMap::new();
    let ratio = crate::rss::RssPair::growth;
    for p in pairs {
        let e = largest.entry(p.kind.as_str()).or_insert(p);
        if ratio(p) > ratio(e) {
            *e = p;
        }
    }
    let mib = |kb: f64| kb / 1024.0;
    let parts: Vec<String> = largest
        .values()
        .map(|p| {
            format!(
                "{} pid {} {:.0} -> {:.0} (own {:.0} -> {:.0}, shared {:.0} -> {:.0}, own payload peak {:.0} -> {:.0})",
                p.kind,
                p.pid,
                mib(p.warm.mem.total_kb),
                mib(p.end.mem.total_kb),
                mib(p.warm.mem.anon_kb),
                mib(p.end.mem.anon_kb),
                mib(p.warm.mem.shmem_kb),
                mib(p.end.mem.shmem_kb),
                mib(p.warm.payload_peak_kb),
                mib(p.end.payload_peak_kb)
            )
        })
        .collect();
    if parts.is_empty() {
        "none".into()
    } else {
        parts.join(", ")
    }
}

fn ratios(by_kind: &BTreeMap<String, f64>) -> Vec<String> {
    by_kind.iter().map(|(k, v)| format!("{k} {v:.2}")).collect()
}

/// The printed report.
pub fn render(r: &SoakReport) -> String {
    let mut s = format!(
        "soak: seed {}, {:.1} s, {} kills {:?}, {} freezes ({} past the watchdog), {} live checks\n\
         recovery (kill to first useful message, ms): p50 {:.0}, p99 {:.0}, max {:.0} over {} ({} unrecovered)\n\
         restarts: {:?}, {} by the watchdog\nRSS growth (end / warm-up, less the payload peak's growth): {:?}; of the whole RSS: {:?}\n  largest by kind (MiB, warm-up -> end): {}\n/dev/shm entries of the run left: {}\n\
         readings: {}\n",
        r.seed,
        r.duration_s,
        r.kills,
        r.kills_by_role,
        r.freezes,
        r.freezes_past_watchdog,
        r.checks,
        r.recovery_ms.spread.p50,
        r.recovery_ms.spread.p99,
        r.recovery_ms.spread.max,
        r.recovery_ms.spread.count,
        r.recovery_ms.unrecovered,
        r.restarts,
        r.summary.watchdog_restarts.get("total").copied().unwrap_or(0),
        ratios(&r.rss_growth_ratio),
        ratios(&r.rss_whole_growth_ratio),
        largest_growth_line(&r.rss),
        r.shm_entries_left,
        r.summary.totals,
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
