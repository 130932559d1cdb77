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

/// The printed report.
pub fn render(r: &SoakReport) -> String {
    let mut s = format!(
        "soak: seed {}, {:.1} s, {} kills {:?}, {} freezes, {} live checks\n\
         recovery (kill to first useful message, ms): p50 {:.0}, p99 {:.0}, max {:.0} over {} ({} unrecovered)\n\
         restarts: {:?}\nRSS growth (end / warm-up): {:?}\n/dev/shm entries: {} before, {} after\n\
         readings: {}\n",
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
