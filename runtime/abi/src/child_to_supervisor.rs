//! Heartbeats: every child beats from its loop, between steps, four times
//! per `[runtime] watchdog_ms`; the supervisor kills and restarts a ready
//! child it has not heard from for a whole watchdog period (hung,
//! deadlocked, stopped). Telemetry-like: the latest beat is all that
//! matters. The supervisor knows a beat's sender by its node's pid, not by
//! what the message says.

use iceoryx2::prelude::ZeroCopySend;
use zerocopy::{FromBytes, Immutable, IntoBytes};

use super::Header;

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Heartbeat")]
pub struct Heartbeat {
    /// Sent from the child's loop between steps, so a beat says the loop
    /// goes round, not merely that the process exists.
    pub header: Header,
}

crate::sealed!(Heartbeat, "datamule.v9.Heartbeat");
