//! Run control from the supervisor: the run's phase. Kept in the service's
//! history so a restarted child learns the phase at once.

use iceoryx2::prelude::ZeroCopySend;
use zerocopy::{FromBytes, Immutable, IntoBytes};

use super::Header;

/// Phase of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Phase {
    Run = 0,
    /// No new collections; UAVs deliver what they carry.
    Drain = 1,
}

impl Phase {
    /// The phase a control message announces. Anything but
    /// [`Phase::Drain`] reads as [`Phase::Run`].
    pub fn of(c: &Control) -> Phase {
        if c.phase == Phase::Drain as u32 {
            Phase::Drain
        } else {
            Phase::Run
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Control")]
pub struct Control {
    pub header: Header,
    /// [`Phase`] as u32.
    pub phase: u32,
    pub _pad: u32,
    /// The host's monotonic clock at scenario time 0 (`run.json`'s
    /// `epoch_ns`): children start their clocks when they first see it.
    pub epoch_ns: u64,
    /// Scenario minutes per wall second.
    pub scale: f64,
}

crate::sealed!(Control, "datamule.v9.Control");
