//! The run directory: what the supervisor writes for its children and what
//! every process leaves behind. Layout:
//!
//! ```text
//! RUN_DIR/run.json          run facts for children (prefix, clock, sizes)
//! RUN_DIR/scenario.(toml|json)  the scenario being run
//! RUN_DIR/key               the run's MAC key (32 raw bytes, 0600; see `seal`)
//! RUN_DIR/ledger.sqlite     delivered readings (the ledger)
//! RUN_DIR/state/            sink buffers (sqlite), UAV states, allocator stats
//! RUN_DIR/logs/             one log per child
//! RUN_DIR/children.json     the children and their pids, as they change
//! RUN_DIR/summary.json      the end-of-run summary
//! ```

use std::path::{Path, PathBuf};

use datamule_planner::scenario::{Format, Scenario};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::authority::Member;
use crate::clock::SimClock;
use crate::config::{Place, Rule, RuntimeConfig, RuntimeConfigError};

/// Facts every child needs, written once by the supervisor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// iceoryx2 prefix of this run's resources.
    pub prefix: String,
    /// The run's origin: the host's monotonic clock at scenario time 0
    /// ([`crate::clock::mono_ns`]; 0 until the start). Every process's
    /// scenario time is measured from it.
    pub epoch_ns: u64,
    /// Wall time of the origin, ns since the Unix epoch: for display only.
    #[serde(default)]
    pub epoch_wall_ns: u64,
    pub time_scale: f64,
    pub scenario_file: String,
    pub round_minutes: f64,
    pub handover_lease_min: f64,
    pub sink_procs: usize,
    /// UAVs in the scenario: one assignment service each.
    #[serde(default)]
    pub uavs: usize,
    pub supervisor_pid: u32,
    /// The `[runtime]` table in force: the scenario's, with the command
    /// line's overrides (children read it here, not from the scenario).
    pub runtime: RuntimeConfig,
}

impl RunInfo {
    pub fn clock(&self) -> SimClock {
        SimClock { epoch_ns: self.epoch_ns, scale: self.time_scale }
    }

    /// A run of one sink process and one UAV at time scale 10, set up by
    /// `supervisor_pid` and not started (`epoch_ns` 0): what a reader
    /// finds before the start, for tests of readers.
    pub fn example(supervisor_pid: u32) -> RunInfo {
        RunInfo {
            prefix: "example".into(),
            epoch_ns: 0,
            epoch_wall_ns: 0,
            time_scale: 10.0,
            scenario_file: "scenario.toml".into(),
            round_minutes: 1.0,
            handover_lease_min: 2.0,
            sink_procs: 1,
            uavs: 1,
            supervisor_pid,
            runtime: RuntimeConfig::default(),
        }
    }
}

/// `RUN_DIR/children.json`: the children and their pids, written by the
/// supervisor at every spawn, ready line and stop; what receivers check a
/// sender against ([`crate::authority`]).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ChildrenFile {
    pub children: Vec<ChildRecord>,
}

/// One child in `children.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChildRecord {
    /// `ledger`, `allocator`, `sink-K` or `uav-U`.
    pub name: String,
    /// `ledger`, `allocator`, `sink` or `uav`.
    pub role: String,
    /// None while it is not running.
    pub pid: Option<u32>,
    pub incarnation: u32,
    pub ready: bool,
    /// Its earlier processes, the latest last (at most [`FORMER_KEPT`]):
    /// their last messages may still be read after the restart, and are
    /// stale, not forged.
    #[serde(default)]
    pub former: Vec<Former>,
}

/// An earlier process of a child.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Former {
    pub pid: u32,
    pub incarnation: u32,
}

/// Earlier processes of a child kept in `children.json`.
pub const FORMER_KEPT: usize = 8;

impl ChildrenFile {
    /// The file of a run (None until the supervisor has written it).
    pub fn read(dir: &RunDir) -> Option<ChildrenFile> {
        read_json(&dir.children()).ok()
    }
}

/// Why a child could not set itself up from the run directory.
#[derive(Debug, Error)]
pub enum RunDirError {
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    Json { path: PathBuf, source: serde_json::Error },
    #[error(transparent)]
    Scenario(#[from] datamule_planner::ScenarioLoadError),
    #[error(transparent)]
    Runtime(#[from] RuntimeConfigError),
}

/// Paths of a run directory.
#[derive(Debug, Clone)]
pub struct RunDir {
    pub root: PathBuf,
}

impl RunDir {
    pub fn new(root: impl Into<PathBuf>) -> Self {
        RunDir { root: root.into() }
    }
    pub fn info_path(&self) -> PathBuf {
        self.root.join("run.json")
    }
    /// The run's own iceoryx2 root (its node and service files): inside
    /// the run directory (0700), so no other user can see or stall the
    /// run's domain, and nothing of it depends on who made `/tmp/iceoryx2`.
    pub fn iceoryx2_root(&self) -> PathBuf {
        self.root.join("iceoryx2")
    }

    /// The iceoryx2 configuration of the run in this directory: its prefix
    /// (`run.json`) and its own root ([`RunDir::iceoryx2_root`]).
    pub fn ipc_config(&self, info: &RunInfo) -> Result<iceoryx2::config::Config, crate::ipc::IpcError> {
        crate::ipc::run_config_in(&info.prefix, &self.iceoryx2_root())
    }

    /// The run's MAC key ([`crate::seal`]).
    pub fn key(&self) -> PathBuf {
        self.root.join("key")
    }
    pub fn ledger_db(&self) -> PathBuf {
        self.root.join("ledger.sqlite")
    }
    pub fn state(&self) -> PathBuf {
        self.root.join("state")
    }
    pub fn logs(&self) -> PathBuf {
        self.root.join("logs")
    }
    pub fn summary(&self) -> PathBuf {
        self.root.join("summary.json")
    }
    /// The children and their pids (written by the supervisor).
    pub fn children(&self) -> PathBuf {
        self.root.join("children.json")
    }
    pub fn sink_db(&self, proc_index: usize) -> PathBuf {
        self.state().join(format!("{}.sqlite", Member::sink(proc_index).name()))
    }
    pub fn uav_state(&self, uav: usize) -> PathBuf {
        self.state().join(format!("uav-{uav}.json"))
    }

    /// A UAV's flown-minus-planned arrivals, one per line, appended by each
    /// of its incarnations.
    pub fn uav_arrivals(&self, uav: usize) -> PathBuf {
        self.state().join(format!("uav-{uav}-arrivals.txt"))
    }
    /// Messages a child refused, by kind ([`crate::refusals`]), kept
    /// across its restarts.
    pub fn refusals(&self, child: &str) -> PathBuf {
        self.state().join(format!("refused-{child}.json"))
    }
    pub fn allocator_stats(&self) -> PathBuf {
        self.state().join("allocator-latency.txt")
    }

    /// How the allocator is scheduled ([`crate::sched::Scheduling`], as
    /// text), written by each of its incarnations.
    pub fn allocator_scheduling(&self) -> PathBuf {
        self.state().join("allocator-scheduling.txt")
    }

    /// How UAV `u` is scheduled (as [`RunDir::allocator_scheduling`]),
    /// written by each of its incarnations.
    pub fn uav_scheduling(&self, u: usize) -> PathBuf {
        self.state().join(format!("uav-{u}-scheduling.txt"))
    }

    /// One JSON line per plan the allocator made: round, Z, unvisited
    /// sinks, whether it was a background improvement.
    pub fn allocator_plans(&self) -> PathBuf {
        self.state().join("allocator-plans.jsonl")
    }

    /// Make the directory and its `logs/` and `state/`, readable by the
    /// owner only (the ledger and logs are the mission's data).
    pub fn create(&self) -> Result<(), RunDirError> {
        use std::os::unix::fs::PermissionsExt;
        for d in [self.root.clone(), self.logs(), self.state()] {
            std::fs::create_dir_all(&d).map_err(|source| RunDirError::Io { path: d.clone(), source })?;
            std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700))
                .map_err(|source| RunDirError::Io { path: d.clone(), source })?;
        }
        Ok(())
    }

    pub fn read_info(&self) -> Result<RunInfo, RunDirError> {
        read_json(&self.info_path())
    }

    /// The scenario of this run and its runtime table.
    pub fn scenario(&self, info: &RunInfo) -> Result<(Scenario, RuntimeConfig), RunDirError> {
        let path = self.root.join(&info.scenario_file);
        let s = Scenario::load(&path)?;
        // The supervisor checked it before it wrote it; a child checks it
        // again, as it checks every message: the file is the user's.
        let cfg = info.runtime.clone();
        cfg.validate().and_then(|()| cfg.check_sinks(&s.problem)).map_err(|Rule { field, rule }| {
            RuntimeConfigError::Invalid { at: Place::named(self.info_path().display().to_string()), field, rule }
        })?;
        Ok((s, cfg))
    }

    /// Write the scenario text into the run directory; returns its file name.
    pub fn write_scenario(&self, text: &str, format: Format) -> Result<String, RunDirError> {
        let name = match format {
            Format::Toml => "scenario.toml",
            Format::Json => "scenario.json",
        };
        let path = self.root.join(name);
        std::fs::write(&path, text).map_err(|source| RunDirError::Io { path, source })?;
        Ok(name.to_owned())
    }
}

/// Read a JSON file.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, RunDirError> {
    let text = std::fs::read_to_string(path).map_err(|source| RunDirError::Io { path: path.to_owned(), source })?;
    serde_json::from_str(&text).map_err(|source| RunDirError::Json { path: path.to_owned(), source })
}

/// Write a JSON file atomically (temporary file, then rename), so a reader
/// or a crash never sees half of it.
pub fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), RunDirError> {
    let tmp = path.with_extension("tmp");
    let text =
        serde_json::to_string_pretty(value).map_err(|source| RunDirError::Json { path: path.to_owned(), source })?;
    std::fs::write(&tmp, text).map_err(|source| RunDirError::Io { path: tmp.clone(), source })?;
    std::fs::rename(&tmp, path).map_err(|source| RunDirError::Io { path: path.to_owned(), source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_refuses_a_run_whose_runtime_table_breaks_a_rule() {
        let root = std::env::temp_dir().join(format!("datamule-rundir-{}", std::process::id()));
        std::fs::create_dir_all(&root).unwrap();
        let dir = RunDir::new(&root);
        let text = include_str!("../../../scenarios/tiny.toml");
        let file = dir.write_scenario(text, Format::Toml).unwrap();
        let good = RunInfo { scenario_file: file, ..RunInfo::example(std::process::id()) };
        assert!(dir.scenario(&good).is_ok(), "the run as the supervisor wrote it");
        let mut bad = good.clone();
        bad.runtime.time_scale = -1.0;
        let e = dir.scenario(&bad).expect_err("a time scale below 0 is refused").to_string();
        assert!(e.contains("run.json") && e.contains("runtime.time_scale"), "{e}");
        let _ = std::fs::remove_dir_all(&root);
    }
}
