//! Scenario time, in minutes, derived from the wall clock: every process
//! computes `(now - epoch) * scale` from the same run epoch, so clocks agree
//! across processes and restarts without any message.

use std::time::{SystemTime, UNIX_EPOCH};

/// Wall clock, ns since the Unix epoch.
pub fn wall_ns() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64)
}

/// The run's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimClock {
    /// Wall time of scenario time 0, ns since the Unix epoch.
    pub epoch_ns: u64,
    /// Scenario minutes per wall second.
    pub scale: f64,
}

impl SimClock {
    /// Scenario time now, minutes.
    pub fn now(&self) -> f64 {
        self.at(wall_ns())
    }

    /// Scenario time at a wall instant.
    pub fn at(&self, wall_ns: u64) -> f64 {
        (wall_ns as f64 - self.epoch_ns as f64) / 1e9 * self.scale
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
    pub fn stamp(&mut self) -> crate::abi::Header {
        self.seq += 1;
        crate::abi::Header {
            sender: self.sender,
            incarnation: self.incarnation,
            seq: self.seq,
            sim_time: self.clock.now(),
            wall_ns: wall_ns(),
        }
    }
}
