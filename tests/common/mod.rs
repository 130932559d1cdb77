//! Helpers shared by the end-to-end tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

pub mod cdp;
pub mod qgc;

/// A test's run directory under the system's temp directory
/// (`datamule-NAME-PID`), emptied when made and removed when the test
/// passes. A failed test keeps it, and says where, to look into: a run
/// directory holds a ledger, buffers and logs (6 to 42 MB here), and the
/// suite left about 240 MB behind on every pass before (2.7 GB in /tmp
/// here after a few days).
pub struct Scratch(PathBuf);

impl Scratch {
    pub fn new(name: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("datamule-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        Scratch(dir)
    }
}

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept {} for a look", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A test-only executable of the `datamule-testkit` crate, which is built
/// beside `datamule` by `cargo test --workspace` (its own tests need it).
pub fn testkit_bin(name: &str) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_BIN_EXE_datamule")).with_file_name(name);
    assert!(
        path.exists(),
        "{} is not built: run the tests with `cargo test --workspace`, or `cargo build -p datamule-testkit` first",
        path.display()
    );
    path
}

/// Wait until `ready` gives a value, looking again each time a file in
/// `dir` is created, written or renamed into it (inotify; the run's files
/// are written there: `run.json`, `children.json`, the ledger and its
/// write-ahead log). No sleeps: a busy machine only makes it wait longer,
/// up to `deadline`, where it fails naming `what`. `dir` may not exist
/// yet: its parent is watched until it does.
pub fn wait_on_files<T>(
    dir: &std::path::Path,
    deadline: std::time::Instant,
    what: &str,
    mut ready: impl FnMut() -> Option<T>,
) -> T {
    use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
    use nix::sys::inotify::{AddWatchFlags, InitFlags, Inotify};
    use std::os::fd::AsFd;
    let ino = Inotify::init(InitFlags::IN_NONBLOCK | InitFlags::IN_CLOEXEC).expect("inotify");
    let mask = AddWatchFlags::IN_CREATE
        | AddWatchFlags::IN_MODIFY
        | AddWatchFlags::IN_CLOSE_WRITE
        | AddWatchFlags::IN_MOVED_TO;
    if let Some(parent) = dir.parent() {
        ino.add_watch(parent, mask).expect("watch the run directory's parent");
    }
    let mut watching = false;
    loop {
        // Watch before looking, so a change after the look wakes the poll.
        if !watching && dir.exists() {
            watching = ino.add_watch(dir, mask).is_ok();
        }
        if let Some(v) = ready() {
            return v;
        }
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        assert!(!left.is_zero(), "{what}: not within the deadline");
        let timeout = PollTimeout::try_from(left.min(std::time::Duration::from_secs(1))).expect("a short timeout");
        let mut fds = [PollFd::new(ino.as_fd(), PollFlags::POLLIN)];
        let _ = poll(&mut fds, timeout);
        let _ = ino.read_events();
    }
}
