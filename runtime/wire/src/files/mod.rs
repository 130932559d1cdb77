//! Every file a process writes into the run directory that another
//! process or the summary reads, with its typed reader and writer (or,
//! for a SQLite file, its schema and reader), so the readers need not
//! import the writer's crate: the UAVs' state and arrivals ([`uav`]), the
//! sinks' buffers ([`sink`]) and the ledger ([`ledger`]).

pub mod ledger;
pub mod sink;
pub mod uav;
