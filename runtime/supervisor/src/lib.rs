//! `datamule run`: the supervisor.
//!
//! 1. Load the scenario, make the run directory, pick a fresh iceoryx2
//!    prefix, create every service with its final limits.
//! 2. Start ledger, allocator, sinks, UAVs in that order, each counted as
//!    started only when it prints its ready line (or failed after the
//!    start deadline). Then publish the start (the clock epoch).
//! 3. Watch: reap dead children and restart them with exponential backoff;
//!    more restarts than the policy's intensity allows stops the run with
//!    an error. Show progress (round, readings delivered, restarts).
//! 4. At the end (`--rounds` or `--duration`): drain (no new collections,
//!    UAVs deliver what they carry), then stop: SIGTERM, SIGKILL after the
//!    timeout, reap every child, remove dead nodes' iceoryx2 resources.
//! 5. Compute and write the summary from the durable state.
//!
//! - [`child`]: one child's command line, process, log and restart count;
//! - [`children`]: all of them under the restart policy;
//! - [`run`]: the run from set-up to summary;
//! - [`domain`]: the run's iceoryx2 prefix and its clean-up;
//! - [`summary`]: the accounting from what is durable on disk;
//! - [`console`]: what a person watching sees (the library prints nothing).

pub mod child;
pub mod children;
pub mod console;
pub mod domain;
pub mod liveness;
pub mod run;
pub mod summary;

use datamule_planner::SolverName;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use datamule_wire::config::RuntimeConfigError;
use datamule_wire::ipc::{Ipc, IpcError};
use datamule_wire::rundir::{RunDir, RunDirError, RunInfo};
use iceoryx2::prelude::Node;
use thiserror::Error;

pub use child::{backoff, ReadyMsg, Role, Supervised};
pub use console::{Console, Progress};
pub use datamule_wire::rundir::{ChildRecord, ChildrenFile};
pub use run::{run, run_watched};
pub use summary::{Spread, Summary};

/// How the run ends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Until {
    Rounds(u32),
    Wall(Duration),
}

/// `datamule run` options.
#[derive(Clone)]
pub struct RunOptions {
    pub scenario: Option<PathBuf>,
    pub until: Until,
    pub run_dir: Option<PathBuf>,
    /// Scenario minutes per wall second (overrides `[runtime] time_scale`).
    pub time_scale: Option<f64>,
    /// Sinks per sink process (overrides `[runtime] sinks_per_process`).
    pub sinks_per_process: Option<usize>,
    /// The allocator's solver (overrides `[runtime] solver`).
    pub solver: Option<SolverName>,
    /// Payload bytes of every reading (overrides `[runtime] reading_bytes`
    /// and `sink_reading_bytes`).
    pub reading_bytes: Option<u32>,
    /// Where children's output, progress and notes go (None: nowhere; the
    /// children's logs are written either way).
    pub console: Option<Arc<dyn Console>>,
    /// Programs to start children under: (a child's name such as `uav-0`,
    /// or a role such as `uav` for all of them; the program and its
    /// arguments).
    pub launch_prefix: Vec<(String, Vec<String>)>,
}

impl std::fmt::Debug for RunOptions {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunOptions")
            .field("scenario", &self.scenario)
            .field("until", &self.until)
            .field("run_dir", &self.run_dir)
            .field("time_scale", &self.time_scale)
            .field("sinks_per_process", &self.sinks_per_process)
            .field("solver", &self.solver)
            .field("reading_bytes", &self.reading_bytes)
            .field("console", &self.console.is_some())
            .field("launch_prefix", &self.launch_prefix)
            .finish()
    }
}

/// Why a run could not be started or was stopped.
#[derive(Debug, Error)]
pub enum SupervisorError {
    #[error(transparent)]
    Scenario(#[from] datamule_planner::ScenarioLoadError),
    #[error(transparent)]
    Runtime(#[from] RuntimeConfigError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Summary(#[from] summary::SummaryError),
    #[error("the run's key: {0}")]
    Key(#[from] datamule_wire::seal::KeyError),
    #[error("run directory {0} is already used by another run (it has a run.json); give a new --run-dir")]
    RunDirInUse(PathBuf),
    #[error("--launch-prefix names `{name}`, which is neither a child nor a role of this run (children: {children})")]
    NoSuchChild { name: String, children: String },
    #[error("cannot start {name}: {source}")]
    Spawn { name: String, source: std::io::Error },
    #[error("restart intensity exceeded: {restarts} restarts within {window_s} s (last: {name}, which {why}); stopping the run")]
    Intensity { name: String, why: String, restarts: u32, window_s: u64 },
    #[error("{name} failed {attempts} starts in a row (the last: it {why}; it said: {said}); stopping the run")]
    CannotStart { name: String, attempts: u32, why: String, said: String },
    #[error("interrupted")]
    Interrupted,
}

/// Something watching a run from inside the supervisor's loop (the soak's
/// fault injector and invariant checks). Called on the supervisor's thread,
/// so it may own iceoryx2 ports made from `Watch::node`.
pub trait Watcher {
    /// Every supervisor tick (about 50 ms) while the run goes on.
    fn tick(&mut self, w: &Watch<'_>) -> Result<(), SupervisorError>;
    /// Once before the children are stopped (e.g. resume a frozen one).
    fn before_stop(&mut self, _children: &[Supervised]) {}
}

/// What a [`Watcher`] sees.
#[derive(Debug)]
pub struct Watch<'a> {
    pub node: &'a Node<Ipc>,
    pub children: &'a [Supervised],
    pub dir: &'a RunDir,
    pub info: &'a RunInfo,
    /// Scenario time now, minutes.
    pub now_min: f64,
    /// Wall time since the run started (after every child was ready).
    pub elapsed: Duration,
    pub draining: bool,
}
