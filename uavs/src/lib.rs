//! The UAV agent process (`datamule uav --index U`): flies its assignment
//! kinematically at a fixed tick (straight legs at the scenario speed),
//! publishes telemetry at a fixed rate, collects at each sink
//! (request-response), delivers at its base and drops its copies only
//! after the ledger's ack. Battery use is integrated and reset when it lands
//! and delivers (recharge); memory limits are passed to each sink.
//!
//! A newer assignment replaces the current one; the UAV first finishes the
//! leg it is on (the planner plans from the leg's end). Its position is saved
//! in the run directory at every stop, so a restarted agent resumes where
//! its predecessor last stood; what that one carried is lost with it and
//! handed out again by the sinks after their lease.
//!
//! Deliberately simple: legs are straight lines between waypoints, so a
//! base-to-sink leg that P routes over another sink is flown direct.
//!
//! - [`agent`]: the state machine, without IPC;
//! - [`link`]: its requests (collect, deliver) and telemetry;
//! - [`process`]: the loop.

pub mod agent;
pub mod link;
pub mod process;

pub use agent::UavSaved;
pub use process::{run, UavRunError};
