//! Resident memory of the run's processes, from `/proc`, and its growth
//! between the warm-up and the end of a soak.

use std::collections::{BTreeMap, HashMap};

use datamule_supervisor::Supervised;
use serde::{Deserialize, Serialize};

/// Resident memory of one process, KiB (`/proc/PID/status`): in all, and
/// of it the process's own anonymous memory and the shared memory it has
/// touched (for a UAV, the pages of the sinks' hand-over segments it read).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Rss {
    pub total_kb: f64,
    pub anon_kb: f64,
    pub shmem_kb: f64,
}

/// RSS of one process.
pub fn rss_of(pid: u32) -> Option<Rss> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let field = |name: &str| -> Option<f64> {
        s.lines().find(|l| l.starts_with(name))?.split_whitespace().nth(1)?.parse().ok()
    };
    Some(Rss { total_kb: field("VmRSS:")?, anon_kb: field("RssAnon:")?, shmem_kb: field("RssShmem:")? })
}

/// RSS of every live child started at least `settled` ago, by pid, with
/// its kind. A child sampled while it still starts is small and would
/// read as growth: in one CI soak a sink was killed about when the warm-up
/// was sampled, and the sinks' growth read 1.28 (1.00 in the runs beside
/// it).
pub fn rss_by_pid(children: &[Supervised], settled: std::time::Duration) -> HashMap<u32, (&'static str, Rss)> {
    children
        .iter()
        .filter(|c| c.ready && c.spawned_at.elapsed() >= settled)
        .filter_map(|c| Some((c.pid()?, (c.role.name(), rss_of(c.pid()?)?))))
        .collect()
}

/// One process compared: its kind, pid and RSS at the warm-up and at the
/// end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RssPair {
    pub kind: String,
    pub pid: u32,
    pub warm: Rss,
    pub end: Rss,
}

/// The processes alive at both times (a restarted process starts small
/// again, so it is not compared), by kind and pid.
pub fn pairs(warm: &HashMap<u32, (&'static str, Rss)>, end: &HashMap<u32, (&'static str, Rss)>) -> Vec<RssPair> {
    let mut out: Vec<RssPair> = end
        .iter()
        .filter_map(|(&pid, &(kind, end))| {
            let &(_, warm) = warm.get(&pid).filter(|(_, w)| w.total_kb > 0.0)?;
            Some(RssPair { kind: kind.to_owned(), pid, warm, end })
        })
        .collect();
    out.sort_by(|a, b| (&a.kind, a.pid).cmp(&(&b.kind, b.pid)));
    out
}

/// Per kind, the mean of end / warm-up of the whole RSS over `pairs`.
pub fn growth(pairs: &[RssPair]) -> BTreeMap<String, f64> {
    let mut sums: BTreeMap<String, (f64, f64)> = BTreeMap::new();
    for p in pairs {
        let s = sums.entry(p.kind.clone()).or_default();
        s.0 += p.end.total_kb / p.warm.total_kb;
        s.1 += 1.0;
    }
    sums.into_iter().map(|(k, (s, n))| (k, s / n)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_processes_alive_at_both_times_are_compared_and_averaged_by_kind() {
        let kb = |total_kb| Rss { total_kb, ..Rss::default() };
        let warm = HashMap::from([
            (1, ("uav", kb(100.0))),
            (2, ("uav", kb(50.0))),
            (4, ("sink", kb(80.0))),
            (5, ("uav", kb(0.0))),
        ]);
        // 2 died, 3 is its replacement (not sampled at the warm-up), 5 had
        // no RSS to compare with.
        let end = HashMap::from([
            (1, ("uav", kb(150.0))),
            (3, ("uav", kb(10.0))),
            (4, ("sink", kb(80.0))),
            (5, ("uav", kb(9.0))),
        ]);
        let p = pairs(&warm, &end);
        assert_eq!(p.iter().map(|p| p.pid).collect::<Vec<_>>(), [4, 1], "by kind, then pid");
        let g = growth(&p);
        assert_eq!(g["uav"], 1.5);
        assert_eq!(g["sink"], 1.0);
        assert_eq!(g.len(), 2);
    }

    #[test]
    fn this_process_has_a_resident_size_of_which_some_is_its_own() {
        let r = rss_of(std::process::id()).expect("/proc/self/status");
        assert!(r.total_kb > 0.0 && r.anon_kb > 0.0 && r.anon_kb + r.shmem_kb <= r.total_kb, "{r:?}");
    }
}
