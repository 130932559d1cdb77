//! The datamule runtime: the wire ABI, the supervisor, the allocator, the
//! base-station ledger and the probes, over iceoryx2 (DESIGN.md).
//!
//! Not built yet: this crate is the subject of the runtime issue (#3). It
//! exists now so that the workspace has its final shape and dependency
//! direction (planner <- runtime <- sinks, uavs <- CLI); it exports nothing.
#![forbid(unsafe_code)]
