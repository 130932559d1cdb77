//! Who may say what. iceoryx2 has no access control beyond the Unix user:
//! any process of the run's user can open a service and send a
//! well-formed message. A receiver believes a message only from the
//! process the supervisor started for the role the message claims.
//!
//! - The sender's process is the pid in the iceoryx2 node id of the sample
//!   (written by the sender's iceoryx2 library: a process that goes
//!   around the library and writes shared memory by hand can forge it;
//!   nothing on one host under one user can do better, see the README).
//! - The process the supervisor started for a role is in `children.json`
//!   (its pid and incarnation), or `run.json` for the supervisor itself. A
//!   child started under a launch prefix (`strace -f`, `valgrind`) runs as
//!   a descendant of the recorded pid, which counts as the child.
//! - The claimed incarnation must be the one the supervisor started: a
//!   message cannot claim to be from a restart that has not happened
//!   (which would make every genuine message after it look older).
//!
//! Verdicts are cached per node id, so a message costs a hash lookup; a
//! node not (yet) in `children.json` is looked up again whenever the file
//! changes (a child's first message can race the file's rewrite).

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::SystemTime;

use iceoryx2::identifiers::UniqueNodeId;

use crate::ipc::Ipc;
use crate::procstat::ProcStat;
use crate::rundir::{read_json, ChildRecord, ChildrenFile, RunDir};

pub use datamule_abi::topic::{Member, Role};

#[derive(Debug, Clone, PartialEq, Eq)]
enum Verdict {
    Supervisor,
    Child {
        name: String,
        incarnation: u32,
    },
    /// Not a process of this run, as of `children.json` at `seen`.
    Stranger {
        seen: Option<SystemTime>,
    },
}

/// The run's processes as the supervisor started them, and the verdicts
/// on the nodes heard from so far.
#[derive(Debug)]
pub struct Roster {
    path: PathBuf,
    supervisor_pid: u32,
    children: Vec<ChildRecord>,
    loaded: Option<SystemTime>,
    verdicts: HashMap<u128, Verdict>,
}

impl Roster {
    /// The roster of the run in `dir`, whose supervisor is `supervisor_pid`.
    pub fn new(dir: &RunDir, supervisor_pid: u32) -> Self {
        Roster { path: dir.children(), supervisor_pid, children: Vec::new(), loaded: None, verdicts: HashMap::new() }
    }

    /// A roster of fixed children.
    #[cfg(test)]
    fn fixed(supervisor_pid: u32, children: Vec<ChildRecord>) -> Self {
        Roster {
            path: PathBuf::new(),
            supervisor_pid,
            children,
            loaded: Some(SystemTime::UNIX_EPOCH),
            verdicts: HashMap::new(),
        }
    }

    /// Whether a message from `node` claiming to come from `role`, at
    /// `incarnation` (None: the message carries none), is believed.
    pub fn allows(&mut self, node: &UniqueNodeId, role: Member, incarnation: Option<u32>) -> bool {
        // The pid is decoded only for a node not judged yet.
        let pid = || node.pid::<Ipc>().ok().and_then(|p| u32::try_from(p.value()).ok());
        self.judged(node.value(), pid, role, incarnation)
    }

    /// [`Roster::allows`] for node `id` of process `pid`.
    #[cfg(test)]
    fn allows_pid(&mut self, id: u128, pid: Option<u32>, role: Member, incarnation: Option<u32>) -> bool {
        self.judged(id, || pid, role, incarnation)
    }

    fn judged(&mut self, id: u128, pid: impl FnOnce() -> Option<u32>, role: Member, incarnation: Option<u32>) -> bool {
        let stale = match self.verdicts.get(&id) {
            None => true,
            Some(Verdict::Stranger { seen }) => self.modified() != *seen,
            Some(_) => false,
        };
        if stale {
            self.reload();
            let v = self.judge(pid());
            self.verdicts.insert(id, v);
        }
        match (&self.verdicts[&id], role) {
            (Verdict::Supervisor, r) => r.role == Role::Supervisor,
            (Verdict::Child { name, incarnation: inc }, role) => {
                role.role != Role::Supervisor && role.name() == *name && incarnation.is_none_or(|i| i == *inc)
            }
            _ => false,
        }
    }

    fn modified(&self) -> Option<SystemTime> {
        if self.path.as_os_str().is_empty() {
            return self.loaded;
        }
        std::fs::metadata(&self.path).and_then(|m| m.modified()).ok()
    }

    fn reload(&mut self) {
        let m = self.modified();
        if m.is_some() && m != self.loaded {
            if let Ok(f) = read_json::<ChildrenFile>(&self.path) {
                self.children = f.children;
                self.loaded = m;
            }
        }
    }

    fn judge(&self, pid: Option<u32>) -> Verdict {
        let Some(pid) = pid else { return Verdict::Stranger { seen: self.loaded } };
        if pid == self.supervisor_pid {
            return Verdict::Supervisor;
        }
        // The child's process now, or one it had (whose last messages are
        // stale, which the receiver's own checks see by the incarnation).
        let find = |p: u32| {
            self.children.iter().find_map(|c| {
                if c.pid == Some(p) {
                    return Some((c.name.clone(), c.incarnation));
                }
                c.former.iter().find(|f| f.pid == p).map(|f| (c.name.clone(), f.incarnation))
            })
        };
        match by_pid_or_ancestor(pid, find) {
            Some((name, incarnation)) => Verdict::Child { name, incarnation },
            None => Verdict::Stranger { seen: self.loaded },
        }
    }
}

/// What `find` says of process `pid`, or else of its nearest ancestor it
/// knows (a child under a launch prefix that forks is the recorded pid's
/// descendant). The ancestors are read only if `pid` itself is unknown.
pub fn by_pid_or_ancestor<T>(pid: u32, mut find: impl FnMut(u32) -> Option<T>) -> Option<T> {
    find(pid).or_else(|| ancestors(pid).into_iter().find_map(find))
}

/// Whether `pid` is a datamule process (running, stopped, or a zombie not
/// reaped: its command name is kept when its command line is not).
pub fn is_datamule_process(pid: u32) -> bool {
    ProcStat::of(pid).is_some_and(|s| s.comm.starts_with("datamule"))
}

/// The parent, grandparent, ... of `pid` (at most 8, stopping at init).
pub fn ancestors(pid: u32) -> Vec<u32> {
    let mut out = Vec::new();
    let mut p = pid;
    for _ in 0..8 {
        let Some(parent) = parent_of(p) else { break };
        if parent <= 1 {
            break;
        }
        out.push(parent);
        p = parent;
    }
    out
}

fn parent_of(pid: u32) -> Option<u32> {
    ProcStat::of(pid).map(|s| s.ppid)
}

/// Whether this process is `children.json`'s `name` at `incarnation` (or a
/// descendant of it, under a launch prefix).
pub fn lists_me(file: &ChildrenFile, name: &str, incarnation: u32) -> bool {
    let me = std::process::id();
    let mine: Vec<u32> = std::iter::once(me).chain(ancestors(me)).collect();
    file.children
        .iter()
        .any(|c| c.name == name && c.incarnation == incarnation && c.pid.is_some_and(|p| mine.contains(&p)))
}

/// Sequence numbers a sender's message may carry beyond its previous one
/// at once, besides one a microsecond since: a burst (a sink process
/// stamps a readiness per hosted sink, then its hand-overs' batches, back
/// to back) can go faster than that, and this covers it.
pub const SEQ_SLACK: u64 = 4_096;
/// The most a first message (or a new incarnation's) may carry: far more
/// than any sender sends in a run (a million a second for 12 days), far
/// less than a seq meant to make every later message look old (2^62).
pub const SEQ_FIRST_MAX: u64 = 1 << 40;
/// The rate the bound allows over time: one message a microsecond, far
/// above any sender's (telemetry at 10 Hz, readiness once a second).
const SEQ_NS_PER_MESSAGE: u64 = 1_000;

/// The newest message taken from one sender: its incarnation and seq, and
/// when it was taken (monotonic ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SeqMark {
    pub incarnation: u32,
    pub seq: u64,
    pub at_ns: u64,
}

/// What a message's (incarnation, seq) is against the sender's mark.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqVerdict {
    /// Newer, and within what the sender could have sent: take it (and
    /// mark it).
    New,
    /// Not newer: a repeat or a replay.
    Old,
    /// Further ahead than the sender could have sent since its last
    /// message: a seq meant to push every genuine one away.
    TooFar,
}

impl SeqMark {
    /// The mark of message `h`, taken at `now_ns`.
    pub fn of(h: &datamule_abi::Header, now_ns: u64) -> SeqMark {
        SeqMark { incarnation: h.incarnation, seq: h.seq, at_ns: now_ns }
    }

    /// Judge `h` at `now_ns` against the sender's mark (None: nothing
    /// taken from it yet). (The incarnation itself is checked against the
    /// supervisor's count by [`Roster`].)
    pub fn judge(mark: Option<&SeqMark>, h: &datamule_abi::Header, now_ns: u64) -> SeqVerdict {
        match mark {
            // Every sender counts from 1.
            _ if h.seq == 0 => SeqVerdict::Old,
            Some(m) if h.incarnation < m.incarnation => SeqVerdict::Old,
            Some(m) if h.incarnation == m.incarnation => {
                let could = now_ns.saturating_sub(m.at_ns) / SEQ_NS_PER_MESSAGE + SEQ_SLACK;
                if h.seq <= m.seq {
                    SeqVerdict::Old
                } else if h.seq - m.seq > could {
                    SeqVerdict::TooFar
                } else {
                    SeqVerdict::New
                }
            }
            _ if h.seq > SEQ_FIRST_MAX => SeqVerdict::TooFar,
            _ => SeqVerdict::New,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_seq_is_taken_only_newer_and_within_what_its_sender_could_send() {
        let h = |incarnation, seq| datamule_abi::Header { incarnation, seq, ..datamule_abi::Header::default() };
        let judge = SeqMark::judge;
        assert_eq!(judge(None, &h(0, 1), 0), SeqVerdict::New);
        assert_eq!(judge(None, &h(0, 0), 0), SeqVerdict::Old, "no sender sends seq 0");
        assert_eq!(judge(None, &h(0, 1 << 62), 0), SeqVerdict::TooFar, "a first message cannot push");
        let m = SeqMark::of(&h(0, 100), 1_000_000);
        assert_eq!(judge(Some(&m), &h(0, 100), 2_000_000), SeqVerdict::Old, "a repeat");
        assert_eq!(judge(Some(&m), &h(0, 99), 2_000_000), SeqVerdict::Old);
        assert_eq!(judge(Some(&m), &h(0, 101), 1_000_000), SeqVerdict::New);
        assert_eq!(judge(Some(&m), &h(0, 100 + SEQ_SLACK), 1_000_000), SeqVerdict::New, "a burst");
        assert_eq!(judge(Some(&m), &h(0, 101 + SEQ_SLACK), 1_000_000), SeqVerdict::TooFar);
        // A second later, a million more could have been sent.
        assert_eq!(judge(Some(&m), &h(0, 100 + SEQ_SLACK + 1_000_000), 1_001_000_000), SeqVerdict::New);
        assert_eq!(judge(Some(&m), &h(0, 1 << 62), 1_001_000_000), SeqVerdict::TooFar);
        // A restart counts from 1 again; an older incarnation is stale.
        let later = SeqMark::of(&h(2, 50), 0);
        assert_eq!(judge(Some(&later), &h(3, 1), 0), SeqVerdict::New);
        assert_eq!(judge(Some(&later), &h(3, 1 << 62), 0), SeqVerdict::TooFar);
        assert_eq!(judge(Some(&later), &h(1, 1_000), 0), SeqVerdict::Old);
    }

    fn child(name: &str, pid: u32, incarnation: u32) -> ChildRecord {
        ChildRecord {
            name: name.into(),
            role: name.split('-').next().unwrap().into(),
            pid: Some(pid),
            incarnation,
            ready: true,
            former: Vec::new(),
        }
    }

    #[test]
    fn only_the_process_started_for_a_role_speaks_for_it() {
        let mut r = Roster::fixed(10, vec![child("allocator", 11, 0), child("uav-0", 12, 2), child("sink-0", 13, 0)]);
        assert!(r.allows_pid(1, Some(10), Member::SUPERVISOR, None));
        assert!(r.allows_pid(2, Some(11), Member::ALLOCATOR, Some(0)));
        assert!(r.allows_pid(3, Some(12), Member::uav(0), Some(2)));
        // Another role, another index, an incarnation not started, a stranger.
        assert!(!r.allows_pid(2, Some(11), Member::SUPERVISOR, None));
        assert!(!r.allows_pid(3, Some(12), Member::uav(1), Some(2)));
        assert!(!r.allows_pid(3, Some(12), Member::uav(0), Some(u32::MAX)));
        assert!(!r.allows_pid(3, Some(12), Member::uav(0), Some(1)));
        assert!(!r.allows_pid(4, Some(99), Member::uav(0), Some(2)));
        assert!(!r.allows_pid(5, None, Member::sink(0), Some(0)));
        // A verdict sticks to its node id.
        assert!(!r.allows_pid(4, Some(12), Member::uav(0), Some(2)));
        // A former process speaks as what it was (its messages are stale).
        let mut restarted = child("uav-0", 14, 3);
        restarted.former = vec![crate::rundir::Former { pid: 12, incarnation: 2 }];
        let mut r = Roster::fixed(10, vec![restarted]);
        assert!(r.allows_pid(3, Some(12), Member::uav(0), Some(2)));
        assert!(!r.allows_pid(3, Some(12), Member::uav(0), Some(3)));
        assert!(r.allows_pid(6, Some(14), Member::uav(0), Some(3)));
    }

    #[test]
    fn a_descendant_of_the_recorded_pid_is_the_child() {
        // This test process descends from its parent: recorded as the
        // parent's child, it is believed; recorded as nobody, it is not.
        let me = std::process::id();
        let parent = ancestors(me).first().copied().expect("a parent");
        let mut r = Roster::fixed(1, vec![child("ledger", parent, 0)]);
        assert!(r.allows_pid(7, Some(me), Member::LEDGER, Some(0)));
        let file = ChildrenFile { children: vec![child("ledger", parent, 0)] };
        assert!(lists_me(&file, "ledger", 0));
        assert!(!lists_me(&file, "ledger", 1));
        assert!(!lists_me(&ChildrenFile::default(), "ledger", 0));
    }
}
