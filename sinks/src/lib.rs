//! The sink-cluster process: readings, readiness, hand-over to a visiting
//! UAV (DESIGN.md). Not built yet: part of the runtime issue (#3); this
//! crate exports nothing so far.
#![forbid(unsafe_code)]
