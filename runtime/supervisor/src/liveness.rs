//! Telling a hung child from a starved one. A child beats between the
//! steps of its loop; one that has not beaten for its watchdog is either
//! hung (stopped, deadlocked, looping without progress) or starved (waiting
//! for the disk or a CPU on a host under load). Under overload the second
//! is common: a soak with 256 KiB readings had UAVs at `SCHED_FIFO` and
//! sinks writing 30 buffers, heartbeats 3 to 7 s late, and the watchdog
//! killed healthy processes 30 times until the restart intensity stopped
//! the run. So before it kills, the watchdog looks at the process
//! (`/proc/PID/stat`: its state and CPU time, twice, [`PROBE`] apart) and
//! at the host's pressure (`/proc/pressure/{cpu,io}`), and kills only what
//! is hung; a starved child is given up to [`STARVED_GRACE`] watchdogs.

use std::time::Duration;

/// How long the two looks at a silent child are apart.
pub const PROBE: Duration = Duration::from_millis(200);
/// A starved child is killed anyway once it has been silent this many
/// watchdogs (a host that never lets it run is a host it cannot serve).
pub const STARVED_GRACE: u32 = 5;
/// Host pressure (`some avg10`, percent of time some task waited) above
/// which a sleeping child is taken for starved, not deadlocked.
const PRESSURE_PERCENT: f64 = 20.0;

/// A look at a process: its scheduler state and CPU time so far.
pub type Look = datamule_wire::procstat::ProcStat;

/// What a silent child is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Silence {
    /// Kill it: it will not beat again by itself.
    Hung(&'static str),
    /// Let it be: it waits for the host, not on itself.
    Starved(&'static str),
}

/// The host's pressure: the larger `some avg10` of CPU and I/O, percent
/// (0 where the kernel has no pressure information).
pub fn host_pressure() -> f64 {
    ["cpu", "io"]
        .iter()
        .filter_map(|r| std::fs::read_to_string(format!("/proc/pressure/{r}")).ok())
        .map(|t| pressure(&t))
        .fold(0.0, f64::max)
}

/// `some avg10=...` of a `/proc/pressure/*` file.
fn pressure(text: &str) -> f64 {
    text.lines()
        .find(|l| l.starts_with("some "))
        .and_then(|l| l.split_whitespace().find_map(|f| f.strip_prefix("avg10=")))
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0)
}

/// Judge a child silent past its watchdog from two looks [`PROBE`] apart
/// and the host's pressure.
pub fn judge(first: &Look, then: &Look, pressure: f64) -> Silence {
    let ran = then.cpu_ticks > first.cpu_ticks;
    match then.state {
        'T' | 't' => Silence::Hung("stopped"),
        'D' => Silence::Starved("waiting on the disk"),
        'R' if ran => Silence::Hung("running without a heartbeat: a loop that makes no progress"),
        'R' => Silence::Starved("runnable, not given a CPU"),
        _ if pressure >= PRESSURE_PERCENT => Silence::Starved("asleep while the host is under pressure"),
        _ => Silence::Hung("asleep past its watchdog on an idle host: deadlocked"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_what_will_not_beat_again_by_itself_is_hung() {
        let look = |state, cpu| Look { comm: "datamule".into(), state, ppid: 1, cpu_ticks: cpu };
        assert_eq!(judge(&look('T', 5), &look('T', 5), 0.0), Silence::Hung("stopped"));
        assert!(matches!(judge(&look('R', 5), &look('R', 9), 90.0), Silence::Hung(_)), "spinning, pressure or not");
        assert!(matches!(judge(&look('R', 5), &look('R', 5), 90.0), Silence::Starved(_)), "waiting for a CPU");
        assert!(matches!(judge(&look('D', 5), &look('D', 5), 0.0), Silence::Starved(_)), "waiting for the disk");
        assert!(matches!(judge(&look('S', 5), &look('S', 5), 35.0), Silence::Starved(_)), "a loaded host");
        assert!(matches!(judge(&look('S', 5), &look('S', 5), 1.0), Silence::Hung(_)), "an idle host: deadlocked");
        assert_eq!(pressure("some avg10=31.50 avg60=6.69 avg300=6.87 total=1\nfull avg10=0.00"), 31.5);
    }
}
