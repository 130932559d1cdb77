//! Every file a process writes into the run directory that another
//! process or the summary reads, with its typed reader and writer, so the
//! readers need not import the writer's crate: the UAVs' state and
//! arrivals ([`uav`]). (The ledger's and the sinks' SQLite files are read
//! through `datamule-ledger` and `datamule-sinks` still.)

pub mod uav;
