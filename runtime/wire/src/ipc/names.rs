//! The names of a run's services and the sizes of what they buffer.

/// Read-only observers a run leaves room for on every service.
pub const PROBE_SLOTS: usize = 4;
/// Room on a many-sender service (telemetry, readiness, hand-over and
/// delivery clients, heartbeats) beyond its senders: the supervisor cleans
/// a dead child's ports before it starts the replacement, so this is only
/// slack for a cleaning that finds the node not yet gone. Services with one
/// sender (control, assignments, watermarks, the journal, each server)
/// have exactly one: a squatter on it makes the restart fail, loudly.
pub(crate) const RESTART_SLACK: usize = 2;
/// Batches a sink may send for one collection request (each at most
/// [`crate::abi::MAX_BATCH`] readings and [`crate::abi::MAX_BATCH_BYTES`]):
/// 4 MiB of small readings, 16 of 1 MiB (each in a message of its own).
pub const MAX_COLLECT_BATCHES: usize = 16;
/// Batches a UAV can carry: each collected batch is held in a loaned
/// delivery sample until it is delivered.
pub const MAX_ONBOARD_BATCHES: usize = 64;
/// Assignments one subscriber may hold unread on a UAV's service (a UAV
/// reads them even while it waits for an answer; a fuller buffer drops the
/// newest, and the allocator sends it again while the UAV's telemetry
/// shows an older epoch).
pub const ASSIGNMENT_BUFFER: usize = 16;
/// Payload room a port starts with; its segment grows by powers of two.
pub const INITIAL_SLICE_BYTES: usize = 64 << 10;
/// Readings of at least this many payload bytes are staged: written into a
/// sample of their sink process's payload service when produced, and that
/// sample handed over ([`crate::abi::uav_to_sink::Staged`]). Below it they
/// go in batches (several to one of [`crate::abi::MAX_BATCH_BYTES`]). At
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
/// Staged samples in one hand-over (the rest of it goes in batches).
pub const STAGED_PER_HANDOVER: usize = 16;
/// Staged samples a UAV's subscriber buffers unread: one hand-over's and
/// another UAV's at the same time (which it drops).
pub const STAGED_QUEUE: usize = 2 * STAGED_PER_HANDOVER;
/// Staged samples of one sink process a UAV may carry at once; beyond it
/// the UAV asks for batches only.
pub const MAX_HELD_STAGED: usize = 64;

pub const CONTROL: &str = "datamule/control";
pub const READINESS: &str = "datamule/readiness";
pub const TELEMETRY: &str = "datamule/telemetry";
/// Where every UAV's assignment service's name starts ([`assignment`]).
pub const ASSIGNMENT_PREFIX: &str = "datamule/assignment/";
pub const WATERMARK: &str = "datamule/watermark";
pub const DELIVER: &str = "datamule/deliver";
/// Every child's heartbeat, to the supervisor's watchdog.
pub const HEARTBEAT: &str = "datamule/heartbeat";
/// The allocator's journal (`probe record` subscribes).
pub const JOURNAL: &str = "datamule/allocator/journal";
/// A replay's input to its allocator (`probe replay` only).
pub const REPLAY: &str = "datamule/replay/input";
/// Chunks a journal subscriber may hold unread (4 KiB each).
pub const JOURNAL_BUFFER: usize = 512;
pub const WAKE_ALLOCATOR: &str = "datamule/wake/allocator";
pub const WAKE_LEDGER: &str = "datamule/wake/ledger";
/// A replay's allocator notifies this after each answered step.
pub const WAKE_REPLAYER: &str = "datamule/wake/replayer";

pub fn collect_service(sink_proc: usize) -> String {
    format!("datamule/collect/{sink_proc}")
}
/// Sink process `sink_proc`'s staged payloads (pub-sub, to every UAV).
pub fn payload_service(sink_proc: usize) -> String {
    format!("datamule/payload/{sink_proc}")
}
pub fn wake_sinks(sink_proc: usize) -> String {
    format!("datamule/wake/sinks/{sink_proc}")
}
/// UAV `uav`'s assignments: one service per UAV, so a UAV receives only
/// its own and the allocator's send reaches one UAV and the observers.
pub fn assignment(uav: usize) -> String {
    format!("{ASSIGNMENT_PREFIX}{uav}")
}
pub fn wake_uav(uav: usize) -> String {
    format!("datamule/wake/uav/{uav}")
}

/// Every wake-up service of a run: the allocator's, the ledger's, one per
/// sink process and one per UAV.
pub fn wake_services(sink_procs: usize, uavs: usize) -> Vec<String> {
    [WAKE_ALLOCATOR.to_owned(), WAKE_LEDGER.to_owned()]
        .into_iter()
        .chain((0..sink_procs).map(wake_sinks))
        .chain((0..uavs).map(wake_uav))
        .collect()
}
