//! The UAV agent process (`datamule uav --index U`): flies the node path of
//! its assignment over P in scenario time, exactly (each hop a link of P at
//! the scenario speed; a tick's time left after a node goes into the next
//! leg), leaves when the plan says, waits for data no longer than W_i,
//! spends the transfer time, publishes telemetry at a fixed rate and at
//! every node, collects at each sink (request-response), delivers where it
//! lands and drops its copies only after the ledger's ack. Battery use is
//! integrated, checked before each collection leg (with the way to the
//! nearest base kept) and reset when it lands and delivers (recharge);
//! memory limits are passed to each sink. It keeps the books of flown
//! against planned (`datamule_wire::files::uav::Conformance`).
//!
//! A newer assignment replaces the current one; the UAV first finishes the
//! leg it is on (the planner plans from the leg's end) and the transfer
//! time it is in. Its position is saved in the run directory at every stop
//! (by a writer thread, so the loop never waits on the disk),
//! so a restarted agent resumes where its predecessor last stood; what that
//! one carried is lost with it and handed out again by the sinks after
//! their lease.
//!
//! - [`agent`]: the state machine, pure (messages and times in, what to
//!   do, send and save out);
//! - [`onboard`]: what a hand-over puts on board, checked;
//! - [`link`]: its ports, requests (collect, deliver) and telemetry;
//! - [`process`]: the loop;
//! - [`saver`]: its saved state, written off the loop.

pub mod agent;
pub mod link;
pub mod onboard;
pub mod process;
pub mod saver;

pub use datamule_wire::files::uav::{MemoryPeak, UavSaved};
pub use onboard::{take_answer, take_batch, take_staged, Carried, Hold, Payload};
pub use process::{run, UavRunError};
