//! Assignments: one UAV's route for one plan epoch. Must not be lost: the
//! service does not overwrite unread samples, and the allocator re-sends a
//! UAV's current assignment while its telemetry shows an older epoch.

use iceoryx2::prelude::ZeroCopySend;

use super::{Header, MAX_ROUTE, MAX_VIA};

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("datamule.v2.Assignment")]
pub struct Assignment {
    pub header: Header,
    /// Plan epoch: strictly increasing across allocator restarts.
    pub epoch: u64,
    pub uav: u32,
    pub round: u32,
    /// Sinks to collect, in order, and when each one's data is mature.
    pub n_collect: u32,
    /// Base to deliver to (-1: stay where it is).
    pub base: i32,
    pub collect: [u32; MAX_ROUTE],
    pub ready_at: [f64; MAX_ROUTE],
    pub n_via: u32,
    pub _pad: u32,
    pub via: [u32; MAX_VIA],
    /// Publish time (wall ns) of the readiness that triggered this plan
    /// (0: another event did), so probes can time readiness -> assignment.
    pub trigger_published_ns: u64,
}

impl Default for Assignment {
    fn default() -> Self {
        Assignment {
            header: Header::default(),
            epoch: 0,
            uav: 0,
            round: 0,
            n_collect: 0,
            base: -1,
            collect: [0; MAX_ROUTE],
            ready_at: [0.0; MAX_ROUTE],
            n_via: 0,
            _pad: 0,
            via: [0; MAX_VIA],
            trigger_published_ns: 0,
        }
    }
}
