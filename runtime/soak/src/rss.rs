//! Resident memory of the run's processes, from `/proc`, and its growth
//! between the warm-up and the end of a soak.

use std::collections::{BTreeMap, HashMap};

use datamule_supervisor::Supervised;

/// RSS of one process, KiB.
pub fn rss_kb(pid: u32) -> Option<f64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()
}

/// RSS of every live child started at least `settled` ago, by pid, with
/// its kind. A child sampled while it still starts is small and would
/// read as growth: in one CI soak a sink was killed about when the warm-up
/// was sampled, and the sinks' growth read 1.28 (1.00 in the runs beside
/// it).
pub fn rss_by_pid(children: &[Supervised], settled: std::time::Duration) -> HashMap<u32, (&'static str, f64)> {
    children
        .iter()
        .filter(|c| c.ready && c.spawned_at.elapsed() >= settled)
        .filter_map(|c| Some((c.pid()?, (c.role.name(), rss_kb(c.pid()?)?))))
        .collect()
}

/// Per kind, the mean of end / warm-up over processes alive at both (a
/// restarted process starts small again, so it is not compared).
pub fn growth(
    warm: &HashMap<u32, (&'static str, f64)>,
    end: &HashMap<u32, (&'static str, f64)>,
) -> BTreeMap<String, f64> {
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
