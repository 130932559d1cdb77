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

/// The `/dev/shm` entries of the run in `dir` (its iceoryx2 prefix, from
/// `run.json`; the supervisor's own listing, `domain::shm_entries`).
pub fn shm_of(dir: &std::path::Path) -> Vec<PathBuf> {
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    datamule_supervisor::domain::shm_entries(info["prefix"].as_str().unwrap())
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
/// `dir` is created, written or renamed into it (the product's own
/// inotify watch, `datamule_wire::start::watch_until`; the run's files are
/// written there: `run.json`, `children.json`, the ledger and its
/// write-ahead log). No sleeps: a busy machine only makes it wait longer,
/// up to `deadline`, where it fails naming `what`. `dir` may not exist
/// yet: its nearest existing ancestor is watched until it does.
pub fn wait_on_files<T>(
    dir: &std::path::Path,
    deadline: std::time::Instant,
    what: &str,
    mut ready: impl FnMut() -> Option<T>,
) -> T {
    datamule_wire::start::watch_until(dir, || {
        if let Some(v) = ready() {
            return Ok(Some(v));
        }
        assert!(std::time::Instant::now() < deadline, "{what}: not within the deadline");
        Ok::<_, datamule_wire::start::RunStartError>(None)
    })
    .unwrap_or_else(|e| panic!("{what}: {e}"))
}
