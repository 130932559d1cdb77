//! The run's time as every reader outside the run sees it (probes, the
//! recorder, the MCAP export, the live map): the run's start, its epoch
//! pair in `run.json`, and the one mapping of a monotonic instant to
//! scenario minutes and to wall time through it.
//!
//! The supervisor writes `run.json` twice: at set-up with `epoch_ns` 0,
//! then at the start, once every child is ready, with the epoch pair
//! (`epoch_ns` on the host's monotonic clock, `epoch_wall_ns` on the wall
//! clock, read together). A reader that attaches in between must wait:
//! mapped through a zero epoch, a monotonic instant reads as machine
//! uptime (scenario minutes in the tens of thousands, wall times in 1970).
//! [`wait_for_start`] waits for the second write (inotify on the run
//! directory: no polling of the file, no sleep), reports progress while
//! the children start, and fails clearly if the supervisor dies first.
//! [`RunTime`] never gives a time before the start: what happened before
//! it (a message read while the children were starting) is mapped to the
//! start itself.
//!
//! Not here: waiting for a run that never writes `run.json` at all is the
//! caller's to bound (the probes wait until stopped, as `ros2 topic echo`
//! does for a topic that has no publisher yet).

use std::os::fd::AsFd;
use std::path::{Path, PathBuf};
use std::time::Duration;

use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use nix::sys::inotify::{AddWatchFlags, InitFlags, Inotify};
use thiserror::Error;

use crate::clock::{mono_ns, SimClock};
use crate::rundir::{ChildrenFile, RunDir, RunDirError, RunInfo};

/// The run's clock from its start: scenario minutes and wall time of any
/// monotonic instant of the host, never before the start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunTime {
    /// Scenario time 0 on the host's monotonic clock, and the speed.
    pub clock: SimClock,
    /// The wall time (ns since the Unix epoch) read with `clock.epoch_ns`.
    pub epoch_wall_ns: u64,
}

impl RunTime {
    /// The run's time, once it has started (None before: `run.json` still
    /// has no epoch pair).
    pub fn of(info: &RunInfo) -> Option<RunTime> {
        (info.epoch_ns > 0 && info.epoch_wall_ns > 0)
            .then(|| RunTime { clock: info.clock(), epoch_wall_ns: info.epoch_wall_ns })
    }

    /// Scenario minutes at monotonic instant `mono_ns`; 0 before the start.
    pub fn minutes_at(&self, mono_ns: u64) -> f64 {
        self.clock.at(mono_ns).max(0.0)
    }

    /// Scenario minutes now.
    pub fn now(&self) -> f64 {
        self.minutes_at(mono_ns())
    }

    /// Wall time (ns since the Unix epoch) of monotonic instant `mono_ns`:
    /// the start's wall time plus the monotonic time since the start, so a
    /// step of the wall clock during the run moves nothing. The start
    /// itself for an instant before it.
    pub fn wall_ns_at(&self, mono_ns: u64) -> u64 {
        self.epoch_wall_ns.saturating_add(mono_ns.saturating_sub(self.clock.epoch_ns))
    }
}

/// Where a reader is while it waits for the start.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Waiting {
    /// The run directory or its `run.json` is not there yet.
    NoRun,
    /// The run is set up and starts its children: `ready` of `children`
    /// have said they are ready (0 of 0 before `children.json` exists).
    Starting { ready: usize, children: usize },
}

impl std::fmt::Display for Waiting {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Waiting::NoRun => write!(f, "waiting for the run to be set up"),
            Waiting::Starting { children: 0, .. } => write!(f, "waiting for the run to start its processes"),
            Waiting::Starting { ready, children } => {
                write!(f, "waiting for the run to start: {ready} of {children} processes ready")
            }
        }
    }
}

/// Why a reader stopped waiting for the start.
#[derive(Debug, Error)]
pub enum RunStartError {
    #[error(
        "the run in {dir} ended before it started (its supervisor, pid {pid}, is gone{summary}); see {dir}/logs/",
        summary = if *.summary { ", with a summary" } else { "" }
    )]
    Ended { dir: PathBuf, pid: u32, summary: bool },
    #[error("{0}")]
    RunDir(#[from] RunDirError),
    #[error("cannot watch {path} for the run's start: {source}")]
    Watch { path: PathBuf, source: nix::Error },
}

/// Whether the run's supervisor still lives and the run has no summary.
pub fn run_alive(dir: &RunDir, info: &RunInfo) -> bool {
    Path::new(&format!("/proc/{}", info.supervisor_pid)).exists() && !dir.summary().exists()
}

/// How often a waiting reader looks at the supervisor even without a file
/// event (a supervisor killed with SIGKILL writes nothing), and reports
/// progress: a person watching sees it change about this often.
const LOOK_EVERY: Duration = Duration::from_millis(500);

/// Wait for the run in `dir` to start (its `run.json` with the epoch
/// pair), calling `waiting` on every change of what it waits for. The
/// directory may not exist yet. Returns the started run's info and time.
pub fn wait_for_start(dir: &RunDir, mut waiting: impl FnMut(Waiting)) -> Result<(RunInfo, RunTime), RunStartError> {
    let mut last: Option<Waiting> = None;
    watch_until(&dir.root, || {
        let now = match dir.read_info() {
            Err(_) => Waiting::NoRun,
            Ok(info) => {
                if let Some(t) = RunTime::of(&info) {
                    return Ok(Some((info, t)));
                }
                if !run_alive(dir, &info) {
                    return Err(RunStartError::Ended {
                        dir: dir.root.clone(),
                        pid: info.supervisor_pid,
                        summary: dir.summary().exists(),
                    });
                }
                let children = ChildrenFile::read(dir).map_or_else(Vec::new, |c| c.children);
                Waiting::Starting { ready: children.iter().filter(|c| c.ready).count(), children: children.len() }
            }
        };
        if last != Some(now) {
            last = Some(now);
            waiting(now);
        }
        Ok(None)
    })
}

/// Call `look` until it gives a value (or an error), looking again each
/// time a file in `dir` is created, written or renamed into it, and at
/// least every [`LOOK_EVERY`]. `dir` may not exist yet: its nearest
/// existing ancestor is watched until it does.
pub fn watch_until<T, E: From<RunStartError>>(
    dir: &Path,
    mut look: impl FnMut() -> Result<Option<T>, E>,
) -> Result<T, E> {
    let watch_err = |path: &Path| {
        let path = path.to_owned();
        move |source| RunStartError::Watch { path, source }
    };
    let ino = Inotify::init(InitFlags::IN_NONBLOCK | InitFlags::IN_CLOEXEC).map_err(watch_err(dir))?;
    let mask = AddWatchFlags::IN_CREATE
        | AddWatchFlags::IN_MODIFY
        | AddWatchFlags::IN_CLOSE_WRITE
        | AddWatchFlags::IN_MOVED_TO;
    let mut watched: Vec<PathBuf> = Vec::new();
    loop {
        // Watch before looking, so a change after the look wakes the poll:
        // the directory itself once it exists, else its nearest ancestor.
        let target = std::iter::successors(Some(dir), |d| d.parent())
            .find(|d| d.as_os_str().is_empty() || d.exists())
            .map(|d| if d.as_os_str().is_empty() { Path::new(".") } else { d })
            .unwrap_or(dir);
        if !watched.iter().any(|w| w == target) {
            ino.add_watch(target, mask).map_err(watch_err(target))?;
            watched.push(target.to_owned());
        }
        if let Some(v) = look()? {
            return Ok(v);
        }
        let timeout = PollTimeout::try_from(LOOK_EVERY).expect("a short timeout");
        let mut fds = [PollFd::new(ino.as_fd(), PollFlags::POLLIN)];
        match poll(&mut fds, timeout) {
            // A signal (the user's Ctrl-C is the process's to handle).
            Err(nix::errno::Errno::EINTR) => {}
            Err(source) => return Err(RunStartError::Watch { path: dir.to_owned(), source }.into()),
            Ok(_) => {}
        }
        let _ = ino.read_events();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn time(epoch_ns: u64, epoch_wall_ns: u64, scale: f64) -> RunTime {
        RunTime { clock: SimClock { epoch_ns, scale }, epoch_wall_ns }
    }

    #[test]
    fn an_instant_maps_to_minutes_and_wall_time_from_the_start() {
        let t = time(5_000_000_000, 1_700_000_000_000_000_000, 10.0);
        // 1.5 s after the start: 15 scenario minutes, 1.5 s of wall time.
        assert!((t.minutes_at(6_500_000_000) - 15.0).abs() < 1e-9);
        assert_eq!(t.wall_ns_at(6_500_000_000), 1_700_000_001_500_000_000);
    }

    #[test]
    fn nothing_maps_before_the_start() {
        let t = time(5_000_000_000, 1_700_000_000_000_000_000, 10.0);
        assert_eq!(t.minutes_at(1_000), 0.0);
        assert_eq!(t.wall_ns_at(0), 1_700_000_000_000_000_000);
    }

    #[test]
    fn a_run_without_its_epoch_pair_has_not_started() {
        let dir = std::env::temp_dir().join(format!("datamule-start-unit-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let info = RunInfo::example(std::process::id());
        assert!(RunTime::of(&info).is_none());
        assert!(RunTime::of(&RunInfo { epoch_ns: 7, epoch_wall_ns: 9, ..info.clone() }).is_some());
        // A dead supervisor before the start: an error, not a wait forever.
        let rd = RunDir::new(&dir);
        crate::rundir::write_json(&rd.info_path(), &RunInfo { supervisor_pid: u32::MAX, ..info }).unwrap();
        let mut seen = Vec::new();
        let err = wait_for_start(&rd, |w| seen.push(w)).unwrap_err();
        assert!(matches!(err, RunStartError::Ended { summary: false, .. }), "{err}");
        assert!(err.to_string().contains("ended before it started"), "{err}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_wait_ends_when_the_start_is_written() {
        let dir = std::env::temp_dir().join(format!("datamule-start-wait-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let rd = RunDir::new(dir.join("run"));
        let writer = {
            let rd = rd.clone();
            std::thread::spawn(move || {
                // Set up (not started), then started: the waiter sees both.
                rd.create().unwrap();
                let mut info = RunInfo { time_scale: 2.0, ..RunInfo::example(std::process::id()) };
                crate::rundir::write_json(&rd.info_path(), &info).unwrap();
                info.epoch_ns = mono_ns();
                info.epoch_wall_ns = crate::clock::wall_ns();
                crate::rundir::write_json(&rd.info_path(), &info).unwrap();
            })
        };
        let (info, t) = wait_for_start(&rd, |_| {}).unwrap();
        writer.join().unwrap();
        assert!(info.epoch_ns > 0);
        assert_eq!(t.clock.scale, 2.0);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
