//! Resident memory of the run's processes, from `/proc`, and its growth
//! between the warm-up and the end of a soak.

use std::collections::{BTreeMap, HashMap};

use datamule_supervisor::Supervised;
use datamule_wire::resident::Resident;
use serde::{Deserialize, Serialize};

/// Resident memory of one process ([`Resident`], KiB); for a UAV also the
/// most payload it had carried at once in its own memory so far, KiB
/// (from its telemetry; a staged reading is carried as its sink's sample,
/// not copied): its payload buffers are kept up to that peak.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Rss {
    #[serde(flatten)]
    pub mem: Resident,
    #[serde(default)]
    pub payload_peak_kb: f64,
}

/// RSS of every live child started at least `settled` ago, by pid, with
/// its kind. A child sampled while it still starts is small and would
/// read as growth: in one CI soak a sink was killed about when the warm-up
/// was sampled, and the sinks' growth read 1.28 (1.00 in the runs beside
/// it).
/// `payload_peak`: a child's most payload carried at once so far, bytes.
pub fn rss_by_pid(
    children: &[Supervised],
    settled: std::time::Duration,
    payload_peak: impl Fn(&Supervised) -> u64,
) -> HashMap<u32, (&'static str, Rss)> {
    children
        .iter()
        .filter(|c| c.ready && c.spawned_at.elapsed() >= settled)
        .filter_map(|c| {
            let mem = datamule_wire::resident::of(c.pid()?)?;
            let rss = Rss { mem, payload_peak_kb: payload_peak(c) as f64 / 1024.0 };
            Some((c.pid()?, (c.role.name(), rss)))
        })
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
            let &(_, warm) = warm.get(&pid).filter(|(_, w)| w.mem.total_kb > 0.0)?;
            Some(RssPair { kind: kind.to_owned(), pid, warm, end })
        })
        .collect();
    out.sort_by(|a, b| (&a.kind, a.pid).cmp(&(&b.kind, b.pid)));
    out
}

impl RssPair {
    /// End over warm-up of the whole RSS.
    pub fn whole_growth(&self) -> f64 {
        self.end.mem.total_kb / self.warm.mem.total_kb
    }

    /// End over warm-up of the RSS less what its payload peak grew by in
    /// between: memory beyond the payload it carries. A UAV's payload
    /// buffers are its own copies of the readings on board, kept for reuse
    /// up to the most it has carried at once (`uavs::onboard::Pool`), so a
    /// UAV that meets a longer tour after the warm-up holds more, and that
    /// is data, not a leak; anything else that grows still shows.
    pub fn growth(&self) -> f64 {
        let payload = (self.end.payload_peak_kb - self.warm.payload_peak_kb).max(0.0);
        (self.end.mem.total_kb - payload) / self.warm.mem.total_kb
    }
}

/// Per kind, the mean over `pairs` of `f` (a ratio of one pair).
pub fn growth_by(pairs: &[RssPair], f: impl Fn(&RssPair) -> f64) -> BTreeMap<String, f64> {
    let mut sums: BTreeMap<String, (f64, f64)> = BTreeMap::new();
    for p in pairs {
        let s = sums.entry(p.kind.clone()).or_default();
        s.0 += f(p);
        s.1 += 1.0;
    }
    sums.into_iter().map(|(k, (s, n))| (k, s / n)).collect()
}

/// Per kind, the mean of [`RssPair::growth`] over `pairs`.
pub fn growth(pairs: &[RssPair]) -> BTreeMap<String, f64> {
    growth_by(pairs, RssPair::growth)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_processes_alive_at_both_times_are_compared_and_averaged_by_kind() {
        let kb = |total_kb| Rss { mem: Resident { total_kb, ..Resident::default() }, ..Rss::default() };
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
    fn growth_discounts_only_what_the_payload_peak_grew_by() {
        let at = |total_kb, payload_peak_kb| Rss { mem: Resident { total_kb, ..Resident::default() }, payload_peak_kb };
        let pair = |warm, end| RssPair { kind: "uav".into(), pid: 1, warm, end };
        // 100 -> 150 KiB while the payload peak went 10 -> 50: 40 of the 50
        // are payload, so 110 / 100.
        let p = pair(at(100.0, 10.0), at(150.0, 50.0));
        assert_eq!((p.whole_growth(), p.growth()), (1.5, 1.1));
        // A peak that did not grow discounts nothing: a leak still shows.
        assert_eq!(pair(at(100.0, 50.0), at(150.0, 50.0)).growth(), 1.5);
        // Nor does a peak lower at the end (it cannot be; say it were).
        assert_eq!(pair(at(100.0, 50.0), at(150.0, 10.0)).growth(), 1.5);
        let g = growth_by(&[p.clone(), pair(at(100.0, 0.0), at(130.0, 0.0))], RssPair::whole_growth);
        assert_eq!(g["uav"], 1.4);
    }
}
