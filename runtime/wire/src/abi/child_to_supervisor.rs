//! Heartbeats: every child beats from its loop, between steps, four times
//! per `[runtime] watchdog_ms`; the supervisor kills and restarts a ready
//! child it has not heard from for a whole watchdog period (hung,
//! deadlocked, stopped). Telemetry-like: the latest beat is all that
//! matters. The supervisor knows a beat's sender by its node's pid, not by
//! what the message says.

use iceoryx2::prelude::ZeroCopySend;

use super::Header;

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("datamule.v6.Heartbeat")]
pub struct Heartbeat {
    pub header: Header,
    /// Steps the child has taken since it started (it is not merely
    /// alive: its loop goes round).
    pub steps: u64,
}
