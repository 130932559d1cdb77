//! Readiness: a sink's pending data, published after production and
//! hand-over. Telemetry-like (latest wins): overflow may drop old samples.

use iceoryx2::prelude::ZeroCopySend;
use zerocopy::{FromBytes, Immutable, IntoBytes};

use super::Header;

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Readiness")]
pub struct Readiness {
    pub header: Header,
    pub sink: u32,
    /// Readings held and not yet handed to a UAV.
    pub pending: u32,
    pub pending_bytes: u64,
    /// Readings held in all (handed or not), not yet below the watermark.
    pub buffered: u64,
    pub produced: u64,
    pub dropped: u64,
    /// Scenario time of the oldest pending reading (NaN: none).
    pub oldest_pending_at: f64,
    /// Scenario time of the last hand-over (negative: never).
    pub last_collected_at: f64,
    /// UAV index of the last hand-over (-1: never).
    pub last_collected_by: i32,
    pub _reserved: u32,
}

crate::sealed!(Readiness, "datamule.v9.Readiness");

impl Readiness {
    /// Whether its sink is hosted by the sink process that says it sent
    /// it, with `per_proc` sinks per process (sinks `k * per_proc ..` in
    /// process `k`).
    pub fn from_its_host(&self, per_proc: usize) -> bool {
        self.sink as usize / per_proc.max(1) == self.header.sender as usize
    }
}
