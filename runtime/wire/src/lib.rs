//! The runtime kernel every process of a run shares (the ABI and the
//! table of services are `datamule-abi`'s): opening the services and
//! making ports ([`ipc`]), who may say what ([`authority`]), scenario time and
//! message stamping ([`clock`]), planner nodes on the wire ([`nodes`]), the
//! run directory every child reads its setup from ([`rundir`]) and the files
//! processes leave in it for others ([`files`]), the run's
//! start and time as readers outside it map them ([`start`]), the
//! `[runtime]` table ([`config`]), the skeleton of a child process's
//! loop ([`child`]), real-time scheduling for the re-plan path
//! ([`sched`]), and a process's resident memory ([`resident`]).
//!
//! Nothing here is one process's behaviour: the allocator, ledger, sinks
//! and UAVs live in their own crates and depend on this one; this crate
//! depends on no process.

pub mod authority;
pub mod child;
pub mod clock;
pub mod config;
pub mod files;
pub mod ipc;
pub mod nodes;
pub mod procstat;
pub mod refusals;
pub mod resident;
pub mod rundir;
pub mod sched;
pub mod seal;
pub mod start;

/// The line a child prints on stdout once it is ready; the supervisor
/// counts a child as started only when it has seen it.
pub const READY_LINE: &str = "datamule-ready";

/// Keep iceoryx2's own log to errors: its warnings (a dead node found and
/// cleaned, no config file) are expected events in a supervised run and
/// would flood the children's logs.
pub fn quiet_iceoryx2() {
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
}
