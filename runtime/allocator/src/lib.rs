//! The central allocator process of a run (`datamule allocator`): it keeps
//! a picture of the run (sink readiness, UAV telemetry, batteries, what
//! each UAV carries) and publishes each UAV's assignment with a plan epoch.
//!
//! - [`state`]: what the allocator knows, as plain data (what a journal
//!   snapshot carries);
//! - [`picture`]: [`Picture`], the state machine from messages and time to
//!   decisions; no IPC inside, one path for live and replay
//!   ([`Picture::apply`]);
//! - [`path`]: a planned route as the node path a UAV flies, with times;
//! - [`commit`]: the prefix a UAV on plan flies before a new plan reaches it;
//! - [`record`]: journal entries, the inputs and outputs of decisions;
//! - [`codec`]: their binary encoding (the only user of bincode);
//! - [`journal`]: records on the wire, cut into chunks and put together;
//! - [`process`]: the process loop around the picture.
//!
//! Depends only on the wire contract and the planner; probes read the
//! journal through [`codec`] and [`journal`].

pub mod codec;
pub mod commit;
pub mod journal;
pub mod path;
pub mod picture;
pub mod process;
pub mod record;
pub mod state;

pub use picture::{Applied, Picture, Planned, Planner};
pub use process::{run, AllocatorRunError};
