//! UAV telemetry at a fixed rate (10 Hz default). Telemetry-like.

use iceoryx2::prelude::ZeroCopySend;
use zerocopy::{FromBytes, Immutable, IntoBytes};

use super::{Header, WireNode};

/// What a UAV is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum UavPhase {
    /// At a base, nothing to do.
    Idle = 0,
    Flying = 1,
    /// At a sink, waiting for its data to mature.
    Waiting = 2,
    /// At a base, handing readings to the ledger.
    Delivering = 3,
}

impl UavPhase {
    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Idle),
            1 => Some(Self::Flying),
            2 => Some(Self::Waiting),
            3 => Some(Self::Delivering),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Telemetry")]
pub struct Telemetry {
    pub header: Header,
    pub uav: u32,
    /// [`UavPhase`] as u32.
    pub phase: u32,
    /// Position, metres (scenario frame).
    pub pos: [f64; 3],
    /// Node it stands at, or the leg it flies: from, to, metres left.
    pub at: WireNode,
    pub leg_from: WireNode,
    pub leg_to: WireNode,
    /// On plan: the index, in the path of the assignment of `epoch`, of the
    /// stop it stands at or flies to, having flown that path on time so far
    /// (its arrivals were the planned ones); the number of stops once all
    /// are done. -1: off plan (late, on its own way home, or no plan), and
    /// the allocator plans it from the position above.
    pub path_index: i32,
    pub leg_remaining_m: f64,
    /// Flight energy used this round.
    pub energy_used: f64,
    pub carried_readings: u32,
    /// The index, in the path of the assignment of `epoch`, of the stop it
    /// stands at or flies to, on plan or off (the number of stops once all
    /// are done); -1: none (no plan, or a leg or way home of its own). Off
    /// plan, the allocator times the rest of a route it must finish from
    /// here.
    pub stop_index: i32,
    pub carried_bytes: u64,
    /// Of those, the bytes of staged readings: samples in their sinks'
    /// segments, not copies in the UAV's own memory.
    pub carried_staged_bytes: u64,
    /// Assignment epoch being flown (0: none yet).
    pub epoch: u64,
    /// Stops of that assignment already collected.
    pub done: u32,
    /// Sink index of the last collection (-1: none since start).
    pub last_collected: i32,
    /// When this UAV received the assignment of `epoch` (wall ns; 0: none).
    pub epoch_recv_ns: u64,
    /// Scenario time of the position and leg above (the agent's flight
    /// model runs in scenario time; the allocator extrapolates from it).
    pub at_time: f64,
    /// Standing at `at` and committed to it (waiting for data, collecting,
    /// spending the transfer time) until this scenario time; negative: free.
    pub busy_until: f64,
    /// Hard bounds it could not keep so far (this incarnation), by kind:
    /// [`VIOLATION_WAITING`], lateness, battery, memory. A count that rises
    /// makes the allocator re-plan.
    pub violations: [u32; 4],
}

crate::sealed!(Telemetry, "datamule.v9.Telemetry");

impl Telemetry {
    /// Whether the UAV it is about is the one that says it sent it.
    pub fn from_its_uav(&self) -> bool {
        self.header.sender == self.uav
    }

    /// A UAV standing at node `at` with nothing done yet (tests, benches,
    /// a picture's first view).
    pub fn standing(uav: u32, seq: u64, at: WireNode) -> Self {
        Telemetry {
            header: Header { seq, ..Header::default() },
            uav,
            at,
            leg_from: super::NO_NODE,
            leg_to: super::NO_NODE,
            path_index: -1,
            stop_index: -1,
            last_collected: -1,
            ..Telemetry::default()
        }
    }
}

/// Indices of [`Telemetry::violations`].
pub const VIOLATION_WAITING: usize = 0;
pub const VIOLATION_LATENESS: usize = 1;
pub const VIOLATION_BATTERY: usize = 2;
pub const VIOLATION_MEMORY: usize = 3;
