//! The datamule runtime: the plan flown in real time by separate processes
//! that talk through iceoryx2 shared memory on one host (DESIGN.md).
//!
//! - [`abi`]: the wire types, defined once.
//! - [`ipc`]: service names, limits and the per-run iceoryx2 config.
//! - [`clock`]: scenario time from the wall clock, shared by every process.
//! - [`config`]: the scenario's `[runtime]` table.
//! - [`ledger`], [`allocator`]: two of the processes; the sink and UAV
//!   processes live in their own crates.
//! - [`supervisor`]: `datamule run`: creates the services, starts and
//!   restarts the children, drains, stops and reaps them, writes the summary.
//! - [`summary`]: the end-of-run accounting, from the durable state on disk.
//! - [`probe`]: read-only observers of a live run; [`journal`], [`codec`]
//!   and [`recording`]: the allocator's journal, its binary encoding (the
//!   only use of bincode) and `probe record` / `probe replay`.
//! - [`soak`], [`rogue`]: faults and malformed messages against a live run.
//! - [`bench`]: `datamule bench`.

pub mod abi;
pub mod allocator;
pub mod bench;
pub mod clock;
pub mod codec;
pub mod config;
pub mod ipc;
pub mod journal;
pub mod ledger;
pub mod probe;
pub mod recording;
pub mod rogue;
pub mod rundir;
pub mod soak;
pub mod summary;
pub mod supervisor;

/// The line a child prints on stdout once it is ready; the supervisor
/// counts a child as started only when it has seen it.
pub const READY_LINE: &str = "datamule-ready";

/// Keep iceoryx2's own log to errors: its warnings (a dead node found and
/// cleaned, no config file) are expected events in a supervised run and
/// would flood the children's logs.
pub fn quiet_iceoryx2() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
}
