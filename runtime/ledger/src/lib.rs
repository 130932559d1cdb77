//! The base stations' ledger process (`datamule ledger`).
//!
//! It answers deliveries (request-response): each batch is committed to
//! SQLite on disk in one transaction before the ack goes out, so an acked
//! reading survives the ledger's death. The key (sink, seq) makes a repeated
//! delivery harmless: it is counted as a duplicate, never stored twice.
//! Malformed readings (unknown sink, seq 0, non-finite time) are counted and
//! dropped. It publishes per-sink delivered watermarks (every reading up to
//! `upto` is in the ledger) after each commit and periodically, so sinks can
//! free their copies; a restarted ledger recomputes them from the table.
//!
//! - [`db`]: the schema, the commit of a delivery, the watermarks' prefix,
//!   and the readers of the table;
//! - [`process`]: the process loop.

pub mod db;
pub mod process;

pub use process::{run, LedgerRunError};
