//! The sink-cluster process (`datamule sink --index K`): hosts sinks
//! `K * per .. (K + 1) * per`, produces their readings into a bounded
//! buffer, publishes readiness, and hands readings to a visiting UAV
//! (request-response), keeping its own copy until the ledger's watermark
//! passes it.
//!
//! The buffer is durable ([`store`]), so a killed sink process restarts
//! with every reading it had. A reading handed to a UAV and not in the
//! ledger after the hand-over lease is handed out again (the UAV may have
//! died); the ledger's key makes the repeat harmless. Overflow drops the
//! oldest reading and counts it. [`handover`] is the protocol (what is
//! served, freed and cut into messages), [`process`] the loop around the
//! store and the ports.

pub mod checkpoint;
pub mod handover;
pub mod process;
pub mod stage;
pub mod store;

pub use process::{run, send_batches, SinkRunError, LIMITS};
pub use stage::Stage;
pub use store::{BatchLimits, Counters, Handed, Hosted, SinkStore};
