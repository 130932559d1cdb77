//! A process's resident memory, from `/proc/PID/status`: what the UAVs
//! record of themselves (their peak, in the summary) and what the soak
//! compares between its warm-up and its end.

use serde::{Deserialize, Serialize};

/// Resident memory, KiB: in all (`VmRSS`), and of it the process's own
/// anonymous memory (`RssAnon`) and the shared memory it has mapped and
/// touched (`RssShmem`: for a UAV its own delivery segment and its
/// connections; for a sink its hand-over segment).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Resident {
    pub total_kb: f64,
    pub anon_kb: f64,
    pub shmem_kb: f64,
}

/// Resident memory of process `pid` (`std::process::id()` for this one);
/// None if it is gone or unreadable. About 22 us a read here.
pub fn of(pid: u32) -> Option<Resident> {
    parse(&std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?)
}

fn parse(status: &str) -> Option<Resident> {
    let field = |name: &str| -> Option<f64> {
        status.lines().find(|l| l.starts_with(name))?.split_whitespace().nth(1)?.parse().ok()
    };
    Some(Resident { total_kb: field("VmRSS:")?, anon_kb: field("RssAnon:")?, shmem_kb: field("RssShmem:")? })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_three_fields_are_read_in_kib() {
        let s = "Name:\tx\nVmRSS:\t  2048 kB\nRssAnon:\t  1024 kB\nRssFile:\t 512 kB\nRssShmem:\t 512 kB\n";
        assert_eq!(parse(s), Some(Resident { total_kb: 2048.0, anon_kb: 1024.0, shmem_kb: 512.0 }));
        assert_eq!(parse("VmRSS:\t 1 kB\n"), None, "a field missing");
        let me = of(std::process::id()).expect("/proc/PID/status");
        assert!(me.total_kb > 0.0 && me.anon_kb > 0.0 && me.anon_kb + me.shmem_kb <= me.total_kb, "{me:?}");
    }
}
