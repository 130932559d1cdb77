//! How a run's processes size what they hold in shared memory (the
//! services' own limits are in [`datamule_abi::topic`]).

pub use datamule_abi::topic::{
    ASSIGNMENT_BUFFER, JOURNAL_BUFFER, MAX_COLLECT_BATCHES, MAX_HELD_STAGED, MAX_ONBOARD_BATCHES, PROBE_SLOTS,
    STAGED_PER_HANDOVER, STAGED_QUEUE,
};

/// Payload room a port starts with; its segment grows by powers of two.
pub const INITIAL_SLICE_BYTES: usize = 64 << 10;
/// Readings of at least this many payload bytes are staged: written into a
/// sample of their sink process's payload service when produced, and that
/// sample handed over ([`datamule_abi::uav_to_sink::Staged`]). Below it they
/// go in batches (several to one of [`datamule_abi::MAX_BATCH_BYTES`]). At
/// 64 KiB, staged, the soak's UAVs grew 1.04x to 1.25x beyond their own
/// payload (their shared memory by up to 31 MiB, three runs; batched:
/// 1.00x to 1.06x), a growth not yet explained.
pub const STAGE_MIN_BYTES: usize = 256 << 10;

/// Whether a reading of `bytes` payload bytes is staged.
pub fn stages(bytes: usize) -> bool {
    bytes >= STAGE_MIN_BYTES
}
/// Staged samples a sink process holds ready (its newest readings; older
/// ones are read from its buffer at the hand-over, as small ones are).
pub const STAGE_LOANS: usize = 32;
