//! The UAV agent process: kinematics, battery, collect, deliver
//! (DESIGN.md). Not built yet: part of the runtime issue (#3); this crate
//! exports nothing so far.
#![forbid(unsafe_code)]
