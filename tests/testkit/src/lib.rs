//! Test-only executables the end-to-end tests start as real processes,
//! kept out of the shipped `datamule` binary:
//!
//! - `datamule-rogue` ([`rogue`]): sends into a live run what no
//!   well-behaved process would, or connects with another ABI's layout;
//! - `datamule-fixture` ([`fixture`]): misbehaving stand-ins for a child
//!   (crash at once, ignore SIGTERM, never report ready), started through
//!   `datamule run --launch-prefix`.

pub mod fixture;
pub mod rogue;
