//! Scenario time, in minutes, derived from the host's monotonic clock
//! (CLOCK_MONOTONIC): every process computes `(now - epoch) * scale` from
//! the same run epoch (`run.json`), so clocks agree across processes and
//! restarts without any message, and a step of the wall clock (NTP, a
//! user's `date -s`) moves nothing: not mission time, not plan epochs, not
//! deadlines. The wall clock is for display and names only ([`wall_ns`]).

use std::time::{SystemTime, UNIX_EPOCH};

/// Wall clock, ns since the Unix epoch: for display and unique names only,
/// never for durations or ordering (it can step).
pub fn wall_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// The host's monotonic clock (CLOCK_MONOTONIC), ns: one clock for every
/// process of the host, never stepped. Every time a message carries and
/// every deadline is on it.
pub fn mono_ns() -> u64 {
    use nix::time::{clock_gettime, ClockId};
    // CLOCK_MONOTONIC cannot fail on Linux; 0 would read as "long ago".
    clock_gettime(ClockId::CLOCK_MONOTONIC)
        .map_or(0, |t| (t.tv_sec() as u64).saturating_mul(1_000_000_000) + t.tv_nsec() as u64)
}

/// A plan epoch made at monotonic instant `mono_ns`: its microseconds.
/// Epochs so rise across allocator restarts, whatever the wall clock does.
pub fn epoch_at(mono_ns: u64) -> u64 {
    mono_ns / 1_000
}

/// How far an epoch may be ahead of a reader's monotonic clock (µs): one
/// clock for the host, so only the gap between the allocator's reading
/// and the read.
pub const EPOCH_AHEAD_US: u64 = 5_000_000;

/// Whether `epoch`, read at monotonic instant `mono_ns`, could have been
/// made by then: one from the future is a forgery (it would make every
/// real epoch after it look old).
pub fn epoch_possible(epoch: u64, mono_ns: u64) -> bool {
    epoch <= epoch_at(mono_ns) + EPOCH_AHEAD_US
}

/// The run's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimClock {
    /// [`mono_ns`] at scenario time 0.
    pub epoch_ns: u64,
    /// Scenario minutes per wall second.
    pub scale: f64,
}

impl SimClock {
    /// Scenario time now, minutes.
    pub fn now(&self) -> f64 {
        self.at(mono_ns())
    }

    /// Scenario time at a [`mono_ns`] instant.
    pub fn at(&self, mono_ns: u64) -> f64 {
        (mono_ns as f64 - self.epoch_ns as f64) / 1e9 * self.scale
    }

    /// Wall duration of `minutes` of scenario time.
    pub fn wall(&self, minutes: f64) -> std::time::Duration {
        std::time::Duration::from_secs_f64((minutes / self.scale).max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ten_minutes_per_second() {
        let c = SimClock { epoch_ns: 1_000_000_000, scale: 10.0 };
        assert!((c.at(1_500_000_000) - 5.0).abs() < 1e-12);
        assert_eq!(c.wall(1.0), std::time::Duration::from_millis(100));
    }

    #[test]
    fn scenario_time_follows_the_monotonic_clock() {
        let before = mono_ns();
        let c = SimClock { epoch_ns: before, scale: 60.0 };
        let t = c.now();
        let after = mono_ns();
        assert!(after >= before);
        assert!(t >= 0.0 && t <= (after - before) as f64 / 1e9 * 60.0 + 1e-9, "{t}");
    }
}

/// Stamps outgoing messages of one sender: its identity, a rising sequence
/// number, scenario and wall time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stamper {
    pub sender: u32,
    pub incarnation: u32,
    pub seq: u64,
    pub clock: SimClock,
}

impl Stamper {
    pub fn new(sender: u32, incarnation: u32, clock: SimClock) -> Self {
        Stamper { sender, incarnation, seq: 0, clock }
    }

    /// The header of the next message.
    pub fn stamp(&mut self) -> datamule_abi::Header {
        self.seq += 1;
        datamule_abi::Header {
            sender: self.sender,
            incarnation: self.incarnation,
            seq: self.seq,
            sim_time: self.clock.now(),
            mono_ns: mono_ns(),
            ..Default::default()
        }
    }
}
