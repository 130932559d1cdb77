//! What the allocator knows besides the problem: everything a journal
//! snapshot carries, so a replay can start in the middle of a run. Plain
//! data, shared by the picture (which updates it), the journal records
//! (which carry it) and the codec (which encodes it).

use datamule_wire::abi::allocator_to_uav::Assignment;
use datamule_wire::abi::sink_to_allocator::Readiness;
use datamule_wire::abi::supervisor_to_all::Phase;
use datamule_wire::abi::uav_to_allocator::Telemetry;

/// What the allocator knows of one UAV.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UavView {
    pub last: Option<Telemetry>,
    pub seen_wall: u64,
    pub alive: bool,
    /// Last base it was known to stand at (where a dead UAV is planned).
    pub base: usize,
}

/// Everything the allocator knows besides the problem: what a journal
/// snapshot carries, so a replay can start in the middle of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct PictureState {
    pub round: Option<u32>,
    pub phase: Phase,
    pub epoch: u64,
    pub uavs: Vec<UavView>,
    /// Round in which each sink was last collected.
    pub collected_round: Vec<Option<u32>>,
    pub readiness: Vec<Option<Readiness>>,
    pub current: Vec<Option<Assignment>>,
    pub sent_wall: Vec<u64>,
    pub dirty: bool,
    /// Receipt time of the readiness that made the picture dirty.
    pub trigger_wall: Option<u64>,
    /// And its publish time (its header's wall clock).
    pub trigger_published: Option<u64>,
    /// Malformed or stale messages dropped.
    pub dropped: u64,
    /// Wall time of the first planning attempt (the start waits to hear
    /// from every UAV) and of the last background improvement.
    pub started_wall: Option<u64>,
    pub improved_wall: u64,
    /// Recent time for an assignment to reach its UAV (decaying maximum,
    /// wall ns): a standing UAV is planned to leave no sooner.
    pub dispatch_ns: u64,
}
