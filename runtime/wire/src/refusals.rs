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
use std::time::{Duration, Instant};

use crate::rundir::{read_json, write_json, RunDir};

pub const MALFORMED: &str = "malformed";
pub const UNAUTHORISED: &str = "unauthorised";

/// How often, at most, a child says in its log what it refused: a flood
/// of bad messages is counted, and becomes one line per period, not one
/// per message.
pub const SAY_EVERY: Duration = Duration::from_secs(10);

/// One child's refusal counts.
#[derive(Debug)]
pub struct Refusals {
    path: PathBuf,
    counts: BTreeMap<String, u64>,
    dirty: bool,
    unsaid: Unsaid,
}

/// Refusals not yet said in the log.
#[derive(Debug, Default)]
struct Unsaid {
    counts: BTreeMap<String, u64>,
    /// Why the latest was refused, when its receiver said.
    last: Option<String>,
    said_at: Option<Instant>,
}

impl Refusals {
    /// The counts of child `name` of the run in `dir`, as its predecessors
    /// left them.
    pub fn open(dir: &RunDir, name: &str) -> Self {
        let path = dir.refusals(name);
        let counts = read_json(&path).unwrap_or_default();
        Refusals { path, counts, dirty: false, unsaid: Unsaid::default() }
    }

    /// Count `n` refusals of `kind`.
    pub fn add(&mut self, kind: &str, n: u64) {
        if n > 0 {
            *self.counts.entry(kind.to_owned()).or_default() += n;
            *self.unsaid.counts.entry(kind.to_owned()).or_default() += n;
            self.dirty = true;
        }
    }

    /// Count one refusal of `kind`, for the reason `why` gives (the
    /// latest reason is kept, to be said with the counts).
    pub fn add_because(&mut self, kind: &str, why: impl FnOnce() -> String) {
        self.add(kind, 1);
        self.unsaid.last = Some(why());
    }

    /// The line to log at `now`, if refusals are unsaid and none was said
    /// within [`SAY_EVERY`]: how many of each kind since the last line,
    /// and why the latest was refused.
    pub fn summary(&mut self, now: Instant) -> Option<String> {
        let u = &mut self.unsaid;
        if u.counts.is_empty() || u.said_at.is_some_and(|t| now.duration_since(t) < SAY_EVERY) {
            return None;
        }
        let total: u64 = u.counts.values().sum();
        let kinds: Vec<String> = u.counts.iter().map(|(k, n)| format!("{k} {n}")).collect();
        let mut line = format!("refused {total} message{} ({})", if total == 1 { "" } else { "s" }, kinds.join(", "));
        if let Some(since) = u.said_at {
            line += &format!(" in the last {:.0} s", now.duration_since(since).as_secs_f64());
        }
        if let Some(why) = u.last.take() {
            line += &format!("; the latest: {why}");
        }
        u.counts.clear();
        u.said_at = Some(now);
        Some(line)
    }

    pub fn get(&self, kind: &str) -> u64 {
        self.counts.get(kind).copied().unwrap_or(0)
    }

    /// Write the counts if they changed since the last write (atomically:
    /// a reader or a crash never sees half a file).
    pub fn flush(&mut self) {
        if let Some(line) = self.summary(Instant::now()) {
            tracing::warn!("{line}");
        }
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

    #[test]
    fn a_flood_is_one_line_per_period() {
        let root = std::env::temp_dir().join(format!("datamule-refusals-say-{}", std::process::id()));
        let dir = RunDir::new(&root);
        dir.create().unwrap();
        let mut r = Refusals::open(&dir, "allocator");
        let t0 = Instant::now();
        assert_eq!(r.summary(t0), None, "nothing refused, nothing said");
        r.add_because(MALFORMED, || "telemetry of UAV 3: in the future".into());
        let first = r.summary(t0).unwrap();
        assert_eq!(first, "refused 1 message (malformed 1); the latest: telemetry of UAV 3: in the future");
        let mut made = 0;
        for i in 0..10_000 {
            r.add_because(MALFORMED, || {
                made += 1;
                format!("telemetry {i}")
            });
            assert_eq!(r.summary(t0 + Duration::from_millis(i / 2)), None, "said again within the period");
        }
        r.add(UNAUTHORISED, 2);
        let line = r.summary(t0 + SAY_EVERY).unwrap();
        assert_eq!(
            line,
            "refused 10002 messages (malformed 10000, unauthorised 2) in the last 10 s; the latest: telemetry 9999"
        );
        assert_eq!(r.summary(t0 + 3 * SAY_EVERY), None, "all said");
        assert_eq!(r.get(MALFORMED), 10_001, "every one counted");
        assert_eq!(made, 10_000);
        let _ = std::fs::remove_dir_all(&root);
    }
}
