//! The messages a child refused, by kind, kept on disk as they change
//! (`state/refused-<child>.json`): a crash loses at most the counts of the
//! step it crashed in, and a restarted child goes on from its
//! predecessor's counts, so `summary.json` has them whatever happened.
//!
//! Kinds: [`MALFORMED`] (a shape or range check failed, a replay, a stale
//! epoch) and [`UNAUTHORISED`] (well-formed, from a process that is not
//! the one the supervisor started for the role it claims,
//! [`crate::authority`]).

use std::collections::BTreeMap;
use std::path::PathBuf;

use crate::rundir::{read_json, write_json, RunDir};

pub const MALFORMED: &str = "malformed";
pub const UNAUTHORISED: &str = "unauthorised";

/// One child's refusal counts.
#[derive(Debug)]
pub struct Refusals {
    path: PathBuf,
    counts: BTreeMap<String, u64>,
    dirty: bool,
}

impl Refusals {
    /// The counts of child `name` of the run in `dir`, as its predecessors
    /// left them.
    pub fn open(dir: &RunDir, name: &str) -> Self {
        let path = dir.refusals(name);
        let counts = read_json(&path).unwrap_or_default();
        Refusals { path, counts, dirty: false }
    }

    /// Count `n` refusals of `kind`.
    pub fn add(&mut self, kind: &str, n: u64) {
        if n > 0 {
            *self.counts.entry(kind.to_owned()).or_default() += n;
            self.dirty = true;
        }
    }

    pub fn get(&self, kind: &str) -> u64 {
        self.counts.get(kind).copied().unwrap_or(0)
    }

    /// Write the counts if they changed since the last write (atomically:
    /// a reader or a crash never sees half a file).
    pub fn flush(&mut self) {
        if self.dirty {
            match write_json(&self.path, &self.counts) {
                Ok(()) => self.dirty = false,
                Err(e) => tracing::warn!("refusal counts not saved: {e}"),
            }
        }
    }

    /// The counts of a run's child as last written (summaries, tests).
    pub fn read(dir: &RunDir, name: &str) -> BTreeMap<String, u64> {
        read_json(&dir.refusals(name)).unwrap_or_default()
    }
}

/// Adds the growth of a count kept elsewhere (a picture's, an agent's) to
/// a [`Refusals`] kind.
#[derive(Debug, Clone, Copy)]
pub struct Follow {
    kind: &'static str,
    last: u64,
}

impl Follow {
    /// Follow a count of `kind` that stands at `now`.
    pub fn new(kind: &'static str, now: u64) -> Self {
        Follow { kind, last: now }
    }

    /// The count stands at `now`: add what it grew by.
    pub fn sync(&mut self, r: &mut Refusals, now: u64) {
        r.add(self.kind, now.saturating_sub(self.last));
        self.last = self.last.max(now);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_survive_a_restart_and_are_written_only_when_changed() {
        let root = std::env::temp_dir().join(format!("datamule-refusals-{}", std::process::id()));
        let dir = RunDir::new(&root);
        dir.create().unwrap();
        let mut r = Refusals::open(&dir, "uav-0");
        r.add(UNAUTHORISED, 2);
        r.flush();
        let written = std::fs::metadata(dir.refusals("uav-0")).unwrap().modified().unwrap();
        r.flush();
        assert_eq!(std::fs::metadata(dir.refusals("uav-0")).unwrap().modified().unwrap(), written);
        // The next incarnation goes on from there.
        let mut again = Refusals::open(&dir, "uav-0");
        let mut f = Follow::new(MALFORMED, 0);
        f.sync(&mut again, 3);
        f.sync(&mut again, 3);
        again.flush();
        let read = Refusals::read(&dir, "uav-0");
        assert_eq!(read.get(UNAUTHORISED), Some(&2));
        assert_eq!(read.get(MALFORMED), Some(&3));
        let _ = std::fs::remove_dir_all(&root);
    }
}
