//! `datamule probe`: attach read-only to a live run, the way `ros2 topic`
//! or `iox2` do. Probes only subscribe (the supervisor leaves room for
//! [`ipc::PROBE_SLOTS`] of them on every service) and never publish; on
//! telemetry-like topics a slow probe loses samples rather than slowing a
//! publisher, and assignment publishers drop for a full probe rather than
//! block.
//!
//! Topics: `telemetry`, `readiness`, `assignment`, `watermark`, `control`.
//!
//! - [`message`]: a subscription to any topic and what it receives, typed;
//! - [`list`], [`echo`], [`rate`], [`latency`], [`status`]: the probes;
//! - [`web`]: `probe web`, a live map in the browser;
//! - [`record`], [`replay`]: `probe record` and `probe replay` of the
//!   allocator's journal; [`export`]: a recording as MCAP.

pub mod echo;
pub mod export;
pub mod latency;
pub mod list;
pub mod message;
pub mod rate;
pub mod record;
pub mod replay;
pub mod status;
pub mod web;

use std::path::{Path, PathBuf};

use datamule_wire::ipc::{self, Ipc, IpcError};
use datamule_wire::rundir::{RunDir, RunDirError, RunInfo};
use datamule_wire::start::{self, run_alive, RunStartError, RunTime};
use iceoryx2::prelude::Node;
use thiserror::Error;

pub use echo::echo;
pub use latency::{latency, ASSIGNMENT_PATH, EVENT_PATH, REPLAN_PATH};
pub use list::list;
pub use rate::{hz, Rate};
pub use status::status;

/// The topics a probe can subscribe to.
pub const TOPICS: [&str; 5] = ["telemetry", "readiness", "assignment", "watermark", "control"];

/// Why a probe could not attach or read.
#[derive(Debug, Error)]
pub enum ProbeError {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("no running run found under {0} (start one with `datamule run`, or give --run-dir)")]
    NoRun(PathBuf),
    #[error("several runs are running; give --run-dir: {0}")]
    Ambiguous(String),
    #[error("unknown topic `{0}` (one of telemetry, readiness, assignment, watermark, control)")]
    Topic(String),
    #[error("probe web: {0}")]
    Web(String),
    #[error(
        "the run's info.json names no UAVs (a run started by an older datamule): its assignments cannot be tapped"
    )]
    NoUavs,
    #[error(transparent)]
    Start(#[from] RunStartError),
    #[error("the run in {0} has not started yet (wait for its start first: wire::start::wait_for_start)")]
    NotStarted(PathBuf),
}

/// The run's info and time, which must have started (the caller waited
/// with [`start::wait_for_start`]).
pub(crate) fn started(dir: &RunDir) -> Result<(RunInfo, RunTime), ProbeError> {
    let info = dir.read_info()?;
    let time = RunTime::of(&info).ok_or_else(|| ProbeError::NotStarted(dir.root.clone()))?;
    Ok((info, time))
}

/// The run to follow: the given directory (which may not exist yet: the
/// follower waits for it), or the only live run under `./runs`, waiting
/// for one to appear there if there is none yet (`waiting` is told).
pub fn find_or_await_run(run_dir: Option<&Path>, mut waiting: impl FnMut()) -> Result<RunDir, ProbeError> {
    if run_dir.is_some() {
        return find_run(run_dir);
    }
    let root = PathBuf::from("runs");
    let mut told = false;
    start::watch_until(&root, || match find_run(None) {
        Ok(d) => Ok(Some(d)),
        Err(ProbeError::NoRun(_)) => {
            if !told {
                told = true;
                waiting();
            }
            Ok(None)
        }
        Err(e) => Err(e),
    })
}

/// The run to attach to: the given directory, or the only live run under
/// `./runs`.
pub fn find_run(run_dir: Option<&Path>) -> Result<RunDir, ProbeError> {
    if let Some(d) = run_dir {
        return Ok(RunDir::new(d));
    }
    let root = PathBuf::from("runs");
    let mut live = Vec::new();
    for e in std::fs::read_dir(&root).into_iter().flatten().flatten() {
        let dir = RunDir::new(e.path());
        if dir.read_info().is_ok_and(|info| run_alive(&dir, &info)) {
            live.push(dir);
        }
    }
    match live.len() {
        0 => Err(ProbeError::NoRun(root)),
        1 => Ok(live.remove(0)),
        _ => {
            Err(ProbeError::Ambiguous(live.iter().map(|d| d.root.display().to_string()).collect::<Vec<_>>().join(", ")))
        }
    }
}

/// A node of the run's domain for a probe.
pub(crate) fn attach(dir: &RunDir) -> Result<(RunInfo, Node<Ipc>), ProbeError> {
    let info = dir.read_info()?;
    let node = node_of(dir, &info)?;
    Ok((info, node))
}

/// A probe's node in the domain of the run of `info`.
pub(crate) fn node_of(dir: &RunDir, info: &RunInfo) -> Result<Node<Ipc>, ProbeError> {
    let config = dir.ipc_config(info)?;
    Ok(ipc::node(&config, &format!("probe-{}", std::process::id()))?)
}
