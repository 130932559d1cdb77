//! One entry of the allocator's journal, and the header of a recording
//! file. The allocator's decisions depend only on its picture's state, the
//! messages it drains and the (scenario time, wall time) at which it steps;
//! a [`Record`] carries exactly those, and `Picture::apply` is the one
//! place that turns records into decisions, live and in a replay alike.

use datamule_abi::allocator_to_uav::Assignment;
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::supervisor_to_all::Control;
use datamule_abi::uav_to_allocator::Telemetry;

use crate::state::PictureState;

/// One journal entry.
#[derive(Debug, Clone, PartialEq)]
pub enum Record {
    /// The allocator's whole state: first in a recording, and again after
    /// an allocator restart.
    Snapshot(Box<PictureState>),
    Control(Control),
    Readiness {
        msg: Readiness,
        recv_wall: u64,
    },
    Telemetry {
        msg: Telemetry,
        recv_wall: u64,
    },
    /// Time passes (round starts, silent UAVs); then plan and re-send.
    Step {
        now: f64,
        wall: u64,
    },
    /// An assignment the allocator sent, header cleared (the header is
    /// transport: who, when; not what was decided).
    Decision(Box<Assignment>),
    /// End of a replay's input.
    End,
    /// The recorder lost this many chunks here (a slow recorder on a lossy
    /// service); what follows cannot be replayed faithfully.
    Gap {
        lost_chunks: u64,
    },
}

/// The first frame of a recording file.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordingHeader {
    pub format: u32,
    pub abi: u32,
    /// The recorded run's `run.json`.
    pub info_json: String,
    /// Its scenario file, verbatim.
    pub scenario_text: String,
    /// Where it was recorded from (the run directory).
    pub source: String,
    pub started_wall_ns: u64,
}
