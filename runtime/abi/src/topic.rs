//! Every service of a run as one value: its name, its message types, its
//! pattern, who sends and who receives on it, and its limits for a run of a
//! given size. The supervisor creates a run's services by walking this
//! table ([`walk`]); every process opens a service by naming its
//! [`Topic`], never a string; a bridge between hosts walks the same table
//! to learn what to carry and which way.
//!
//! Limits are final at creation: children only open. Every many-sender
//! service leaves [`RESTART_SLACK`] senders beyond its roles' (a dead
//! child's ports are cleaned before its replacement starts, so this is
//! only slack for a cleaning that finds the node not yet gone); services
//! of one sender (control, assignments, watermarks, the journal, each
//! server) have exactly one, so a squatter makes the restart fail loudly.

use core::fmt::Debug;
use core::marker::PhantomData;

use crate::allocator_journal::JournalChunk;
use crate::allocator_to_uav::Assignment;
use crate::child_to_supervisor::Heartbeat;
use crate::ledger_to_sink::Watermarks;
use crate::service::Kind;
use crate::sink_to_allocator::Readiness;
use crate::supervisor_to_all::Control;
use crate::uav_to_allocator::Telemetry;
use crate::uav_to_ledger::{Delivery, DeliveryAck};
use crate::uav_to_sink::{CollectBatch, CollectRequest, Staged};
use crate::WATERMARK_CHUNK;

/// Read-only observers a run leaves room for on every service.
pub const PROBE_SLOTS: usize = 4;
/// Senders (and receivers) beyond its roles' a many-party service allows.
pub const RESTART_SLACK: usize = 2;
/// Batches a sink may send for one collection request (each at most
/// [`crate::MAX_BATCH`] readings and [`crate::MAX_BATCH_BYTES`]): 4 MiB
/// of small readings, 16 of 1 MiB (each in a message of its own).
pub const MAX_COLLECT_BATCHES: usize = 16;
/// Batches a UAV can carry: each collected batch is held in a loaned
/// delivery sample until it is delivered.
pub const MAX_ONBOARD_BATCHES: usize = 64;
/// Assignments one subscriber may hold unread on a UAV's service (a UAV
/// reads them even while it waits for an answer; a fuller buffer drops the
/// newest, and the allocator sends it again while the UAV's telemetry
/// shows an older epoch).
pub const ASSIGNMENT_BUFFER: usize = 16;
/// Chunks a journal subscriber may hold unread (4 KiB each).
pub const JOURNAL_BUFFER: usize = 512;
/// Staged samples in one hand-over (the rest of it goes in batches).
pub const STAGED_PER_HANDOVER: usize = 16;
/// Staged samples a UAV's subscriber buffers unread: one hand-over's and
/// another UAV's at the same time (which it drops).
pub const STAGED_QUEUE: usize = 2 * STAGED_PER_HANDOVER;
/// Staged samples of one sink process a UAV may carry at once; beyond it
/// the UAV asks for batches only.
pub const MAX_HELD_STAGED: usize = 64;

/// A kind of process in a run. A process of a run is a role and an
/// index ([`Member`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// `datamule run` itself: creates the services, starts the children.
    Supervisor,
    Ledger,
    Allocator,
    /// A sink process (it hosts a range of sinks).
    Sink,
    Uav,
    /// A read-only observer: `datamule probe`, the soak's monitor.
    Probe,
    /// `probe replay`: stands in for the sinks, UAVs and supervisor of a
    /// recorded run, before a fresh allocator.
    Replayer,
}

impl Role {
    /// The supervised children, in start order.
    pub const CHILDREN: [Role; 4] = [Role::Ledger, Role::Allocator, Role::Sink, Role::Uav];

    /// Its one spelling: in `children.json`, node names, files on disk.
    pub fn name(self) -> &'static str {
        match self {
            Role::Supervisor => "supervisor",
            Role::Ledger => "ledger",
            Role::Allocator => "allocator",
            Role::Sink => "sink",
            Role::Uav => "uav",
            Role::Probe => "probe",
            Role::Replayer => "replayer",
        }
    }

    /// Every role, in the order of its wire code.
    pub const ALL: [Role; 7] =
        [Role::Supervisor, Role::Ledger, Role::Allocator, Role::Sink, Role::Uav, Role::Probe, Role::Replayer];

    /// Its code in a message's header ([`crate::Header::role`]).
    pub fn wire(self) -> u32 {
        Role::ALL.iter().position(|r| *r == self).expect("listed") as u32 + 1
    }

    /// The role of a header's code; None for 0 or an unknown code.
    pub fn from_wire(code: u32) -> Option<Role> {
        Role::ALL.get((code as usize).checked_sub(1)?).copied()
    }

    /// Whether a run has one of it per index (sinks, UAVs) or one alone.
    pub fn indexed(self) -> bool {
        matches!(self, Role::Sink | Role::Uav)
    }
}

/// One process of a run: `sink-3` is [`Role::Sink`] index 3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Member {
    pub role: Role,
    /// Its index within its role (0 for the roles of one process).
    pub index: usize,
}

impl Member {
    pub const SUPERVISOR: Member = Member { role: Role::Supervisor, index: 0 };
    pub const LEDGER: Member = Member { role: Role::Ledger, index: 0 };
    pub const ALLOCATOR: Member = Member { role: Role::Allocator, index: 0 };
    pub const REPLAYER: Member = Member { role: Role::Replayer, index: 0 };

    pub fn sink(k: usize) -> Member {
        Member { role: Role::Sink, index: k }
    }
    pub fn uav(u: usize) -> Member {
        Member { role: Role::Uav, index: u }
    }

    /// Its name: `ledger`, `sink-3`, `uav-0` (in `children.json`, logs,
    /// and the start of its node's name).
    pub fn name(&self) -> String {
        if self.role.indexed() {
            format!("{}-{}", self.role.name(), self.index)
        } else {
            self.role.name().to_owned()
        }
    }

    /// The name of its node in incarnation `incarnation`: `sink-3-0`.
    pub fn node_name(&self, incarnation: u32) -> String {
        format!("{}-{incarnation}", self.name())
    }

    /// Its own wake-up service's topic and key (children only).
    pub fn wake(&self) -> Option<(&'static Topic<Wake>, usize)> {
        match self.role {
            Role::Ledger => Some((&WAKE_LEDGER, 0)),
            Role::Allocator => Some((&WAKE_ALLOCATOR, 0)),
            Role::Sink => Some((&WAKE_SINK, self.index)),
            Role::Uav => Some((&WAKE_UAV, self.index)),
            _ => None,
        }
    }
}

impl core::fmt::Display for Member {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(&self.name())
    }
}

/// The messaging pattern of a service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pattern {
    PublishSubscribe,
    RequestResponse,
    Event,
}

/// How many services of a topic a run has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Instances {
    One,
    /// One per UAV, keyed by its index.
    PerUav,
    /// One per sink process, keyed by its index.
    PerSinkProcess,
}

/// Which runs have a topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scope {
    /// Every run (created by the supervisor, or by a replayer for its own).
    Run,
    /// A replay only (created by the replayer).
    Replay,
}

/// How many of each process a run has: what limits are sized from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunSize {
    pub uavs: usize,
    pub sinks: usize,
    pub sink_procs: usize,
    pub sinks_per_proc: usize,
}

impl RunSize {
    /// Supervised children.
    pub fn children(&self) -> usize {
        2 + self.sink_procs + self.uavs
    }
    /// Nodes on any service: supervisor, children, probes, restarts.
    pub fn nodes(&self) -> usize {
        1 + self.children() + PROBE_SLOTS + 2 * RESTART_SLACK
    }
    /// Watermark messages that cover every sink.
    pub fn watermark_chunks(&self) -> usize {
        self.sinks.div_ceil(WATERMARK_CHUNK).max(1)
    }
    /// Services of a topic with `instances` in a run of this size.
    pub fn count(&self, instances: Instances) -> usize {
        match instances {
            Instances::One => 1,
            Instances::PerUav => self.uavs,
            Instances::PerSinkProcess => self.sink_procs,
        }
    }
}

/// A service's limits, fixed when the supervisor creates it. What each
/// field bounds depends on the pattern: publishers, clients or notifiers
/// are its senders; subscribers, servers or listeners its receivers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Limits {
    pub senders: usize,
    pub receivers: usize,
    /// Pub-sub: samples kept for a late subscriber.
    pub history: usize,
    /// Pub-sub: a subscriber's buffer. Request-response: a pending
    /// response's buffer.
    pub buffer: usize,
    /// Pub-sub: samples a subscriber may hold at once (0: iceoryx2's
    /// default). Request-response: responses a client may hold at once.
    pub borrowed: usize,
    /// Request-response: requests a client may have in flight.
    pub in_flight: usize,
    /// Request-response: requests a client may hold loaned (0: default).
    pub loaned: usize,
    /// A full buffer refuses a new sample (lossless) instead of
    /// overwriting the oldest (telemetry-like).
    pub lossless: bool,
    pub nodes: usize,
}

/// Publish-subscribe of `T` with user header `H`.
#[derive(Debug)]
pub struct Msg<T: ?Sized, H = ()>(PhantomData<fn(&T, &H)>);
/// Request-response: requests `Q` with user header `QH`, responses `R`
/// with user header `RH`.
#[derive(Debug)]
pub struct Rpc<Q: ?Sized, R: ?Sized, QH = (), RH = ()>(PhantomData<fn(&Q, &R, &QH, &RH)>);
/// An event service: a wake-up.
#[derive(Debug)]
pub struct Wake;

/// One topic: a service (or one per UAV or sink process) of a run.
pub struct Topic<K> {
    /// Its name; keyed instances append `/` and their index.
    pub name: &'static str,
    /// The short name probes take (`probe echo telemetry`).
    pub short: &'static str,
    pub instances: Instances,
    pub scope: Scope,
    /// Who may send on it and who receives (beyond probes, which may
    /// receive on every pub-sub topic).
    pub senders: &'static [Role],
    pub receivers: &'static [Role],
    pub limits: fn(&RunSize) -> Limits,
    kind: PhantomData<fn() -> K>,
}

impl<K> Debug for Topic<K> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Topic").field("name", &self.name).field("instances", &self.instances).finish_non_exhaustive()
    }
}

impl<K: Kind> Topic<K> {
    pub const PATTERN: Pattern = K::PATTERN;

    /// The service name of instance `key` (ignored for a topic of one).
    pub fn name_of(&self, key: usize) -> String {
        self.info().name_of(key)
    }

    /// The service names of this topic in a run of `size`.
    pub fn names(&self, size: &RunSize) -> Vec<String> {
        self.info().names(size)
    }

    /// The key of service `name` if it is an instance of this topic.
    pub fn key_of(&self, name: &str) -> Option<usize> {
        self.info().key_of(name)
    }

    /// The topic as a plain value, for a program that walks the table.
    pub fn info(&self) -> TopicInfo {
        TopicInfo {
            name: self.name,
            short: self.short,
            pattern: K::PATTERN,
            instances: self.instances,
            scope: self.scope,
            senders: self.senders,
            receivers: self.receivers,
            limits: self.limits,
        }
    }
}

/// A topic without its types.
#[derive(Debug, Clone, Copy)]
pub struct TopicInfo {
    pub name: &'static str,
    pub short: &'static str,
    pub pattern: Pattern,
    pub instances: Instances,
    pub scope: Scope,
    pub senders: &'static [Role],
    pub receivers: &'static [Role],
    pub limits: fn(&RunSize) -> Limits,
}

impl TopicInfo {
    /// The service name of instance `key` (ignored for a topic of one).
    pub fn name_of(&self, key: usize) -> String {
        match self.instances {
            Instances::One => self.name.to_owned(),
            _ => format!("{}/{key}", self.name),
        }
    }

    /// The service names of this topic in a run of `size`.
    pub fn names(&self, size: &RunSize) -> Vec<String> {
        (0..size.count(self.instances)).map(|k| self.name_of(k)).collect()
    }

    /// The key of service `name` if it is an instance of this topic.
    pub fn key_of(&self, name: &str) -> Option<usize> {
        match self.instances {
            Instances::One => (name == self.name).then_some(0),
            _ => name.strip_prefix(self.name)?.strip_prefix('/')?.parse().ok(),
        }
    }
}

const fn topic<K>(
    name: &'static str,
    short: &'static str,
    instances: Instances,
    senders: &'static [Role],
    receivers: &'static [Role],
    limits: fn(&RunSize) -> Limits,
) -> Topic<K> {
    Topic { name, short, instances, scope: Scope::Run, senders, receivers, limits, kind: PhantomData }
}

const CHILDREN: &[Role] = &Role::CHILDREN;

/// The run's phase and clock epoch, from the supervisor to every child;
/// its history holds the latest for a restarted child.
pub const CONTROL: Topic<Msg<Control>> =
    topic("datamule/control", "control", Instances::One, &[Role::Supervisor], CHILDREN, |s| Limits {
        senders: 1,
        receivers: s.children() + PROBE_SLOTS + RESTART_SLACK,
        history: 1,
        buffer: 4,
        nodes: s.nodes(),
        ..Limits::default()
    });

/// Each UAV's state at 10 Hz, to the allocator and the supervisor.
pub const TELEMETRY: Topic<Msg<Telemetry>> =
    topic("datamule/telemetry", "telemetry", Instances::One, &[Role::Uav], &[Role::Allocator, Role::Supervisor], |s| {
        Limits {
            senders: s.uavs + RESTART_SLACK,
            receivers: 2 + PROBE_SLOTS + RESTART_SLACK,
            history: 1,
            buffer: 64,
            nodes: s.nodes(),
            ..Limits::default()
        }
    });

/// Each sink's pending data, after production and hand-over; its history
/// holds the latest of one process's sinks.
pub const READINESS: Topic<Msg<Readiness>> =
    topic("datamule/readiness", "readiness", Instances::One, &[Role::Sink], &[Role::Allocator], |s| Limits {
        senders: s.sink_procs + RESTART_SLACK,
        receivers: 2 + PROBE_SLOTS + RESTART_SLACK,
        history: s.sinks_per_proc,
        buffer: s.sinks_per_proc.max(16) * 4,
        nodes: s.nodes(),
        ..Limits::default()
    });

/// One UAV's assignments: never overwritten unread; the history holds the
/// latest for a restarted UAV or a late probe (delivered when the
/// allocator's publisher next looks for new subscribers: at a send, and
/// once a second).
pub const ASSIGNMENT: Topic<Msg<Assignment>> =
    topic("datamule/assignment", "assignment", Instances::PerUav, &[Role::Allocator], &[Role::Uav], |s| Limits {
        senders: 1,
        receivers: 1 + PROBE_SLOTS + RESTART_SLACK,
        history: 1,
        buffer: ASSIGNMENT_BUFFER,
        lossless: true,
        nodes: s.nodes(),
        ..Limits::default()
    });

/// The ledger's delivered watermarks, to the sinks (republished whole
/// periodically, so a lost sample costs a delay).
pub const WATERMARK: Topic<Msg<Watermarks>> =
    topic("datamule/watermark", "watermark", Instances::One, &[Role::Ledger], &[Role::Sink], |s| Limits {
        senders: 1,
        receivers: s.sink_procs + PROBE_SLOTS + RESTART_SLACK,
        history: s.watermark_chunks(),
        buffer: s.watermark_chunks() * 4,
        nodes: s.nodes(),
        ..Limits::default()
    });

/// The allocator's journal, to `probe record`. Lossy: a slow recorder
/// loses chunks (and sees the gap); the allocator never waits for it.
pub const JOURNAL: Topic<Msg<JournalChunk>> =
    topic("datamule/allocator/journal", "journal", Instances::One, &[Role::Allocator], &[Role::Probe], |s| Limits {
        senders: 1,
        receivers: PROBE_SLOTS + RESTART_SLACK,
        history: 0,
        buffer: JOURNAL_BUFFER,
        nodes: s.nodes(),
        ..Limits::default()
    });

/// Every child's heartbeat, to the supervisor's watchdog.
pub const HEARTBEAT: Topic<Msg<Heartbeat>> =
    topic("datamule/heartbeat", "heartbeat", Instances::One, CHILDREN, &[Role::Supervisor], |s| Limits {
        senders: s.children() + RESTART_SLACK,
        receivers: 1 + PROBE_SLOTS,
        history: 0,
        buffer: 4 * s.children(),
        nodes: s.nodes(),
        ..Limits::default()
    });

/// Deliveries, UAV to ledger: payload bytes with the readings' metadata as
/// request header, answered by an ack. A UAV carries what it collected in
/// loaned delivery requests.
pub const DELIVER: Topic<Rpc<[u8], DeliveryAck, Delivery, ()>> =
    topic("datamule/deliver", "deliver", Instances::One, &[Role::Uav], &[Role::Ledger], |s| Limits {
        senders: s.uavs + RESTART_SLACK,
        receivers: 1,
        buffer: 4,
        in_flight: 4,
        loaned: MAX_ONBOARD_BATCHES,
        lossless: true,
        nodes: s.nodes(),
        ..Limits::default()
    });

/// Hand-overs, UAV to one sink process: a request, answered by payload
/// bytes with the readings' metadata as response header. A UAV copies
/// each batch out and drops it before the next.
pub const COLLECT: Topic<Rpc<CollectRequest, [u8], (), CollectBatch>> =
    topic("datamule/collect", "collect", Instances::PerSinkProcess, &[Role::Uav], &[Role::Sink], |s| Limits {
        senders: s.uavs + RESTART_SLACK,
        receivers: 1,
        buffer: MAX_COLLECT_BATCHES,
        borrowed: 2,
        in_flight: 2,
        lossless: true,
        nodes: s.nodes(),
        ..Limits::default()
    });

/// One sink process's staged payloads, to every UAV: lossless into a
/// buffer (a full one drops the sample for that UAV alone, which then
/// leaves the reading to the lease); a UAV carries what it was handed.
pub const PAYLOAD: Topic<Msg<[u8], Staged>> =
    topic("datamule/payload", "payload", Instances::PerSinkProcess, &[Role::Sink], &[Role::Uav], |s| Limits {
        senders: 1,
        receivers: s.uavs + RESTART_SLACK,
        history: 0,
        buffer: STAGED_QUEUE,
        borrowed: MAX_HELD_STAGED,
        lossless: true,
        nodes: s.nodes(),
        ..Limits::default()
    });

fn wake_limits(s: &RunSize) -> Limits {
    Limits {
        senders: s.children() + 1 + PROBE_SLOTS + RESTART_SLACK,
        receivers: 1 + PROBE_SLOTS + RESTART_SLACK,
        nodes: s.nodes(),
        ..Limits::default()
    }
}

/// The allocator's wake-up: readiness and telemetry arrived.
pub const WAKE_ALLOCATOR: Topic<Wake> = topic(
    "datamule/wake/allocator",
    "wake-allocator",
    Instances::One,
    &[Role::Sink, Role::Uav, Role::Supervisor],
    &[Role::Allocator],
    wake_limits,
);
/// The ledger's wake-up: a delivery arrived.
pub const WAKE_LEDGER: Topic<Wake> =
    topic("datamule/wake/ledger", "wake-ledger", Instances::One, &[Role::Uav], &[Role::Ledger], wake_limits);
/// A sink process's wake-up: a hand-over request or watermarks arrived.
pub const WAKE_SINK: Topic<Wake> = topic(
    "datamule/wake/sink",
    "wake-sink",
    Instances::PerSinkProcess,
    &[Role::Uav, Role::Ledger],
    &[Role::Sink],
    wake_limits,
);
/// A UAV's wake-up: an assignment or an answer arrived.
pub const WAKE_UAV: Topic<Wake> = topic(
    "datamule/wake/uav",
    "wake-uav",
    Instances::PerUav,
    &[Role::Allocator, Role::Sink, Role::Ledger],
    &[Role::Uav],
    wake_limits,
);

/// A replay's input to its allocator: lossless, one publisher.
pub const REPLAY: Topic<Msg<JournalChunk>> = Topic {
    scope: Scope::Replay,
    ..topic("datamule/replay/input", "replay", Instances::One, &[Role::Replayer], &[Role::Allocator], |_| Limits {
        senders: 1,
        receivers: 1 + PROBE_SLOTS + RESTART_SLACK,
        history: 0,
        buffer: JOURNAL_BUFFER,
        lossless: true,
        ..Limits::default()
    })
};
/// A replay's allocator notifies this after each answered step.
pub const WAKE_REPLAYER: Topic<Wake> = Topic {
    scope: Scope::Replay,
    ..topic("datamule/wake/replayer", "wake-replayer", Instances::One, &[Role::Allocator], &[Role::Replayer], |_| {
        Limits::default()
    })
};

/// What walks the table: called with each topic and its types.
pub trait Visit {
    fn topic<K: Kind>(&mut self, topic: &Topic<K>);
}

/// Walk every topic, in one order: the table itself.
pub fn walk(v: &mut impl Visit) {
    v.topic(&CONTROL);
    v.topic(&TELEMETRY);
    v.topic(&READINESS);
    v.topic(&ASSIGNMENT);
    v.topic(&WATERMARK);
    v.topic(&JOURNAL);
    v.topic(&HEARTBEAT);
    v.topic(&DELIVER);
    v.topic(&COLLECT);
    v.topic(&PAYLOAD);
    v.topic(&WAKE_ALLOCATOR);
    v.topic(&WAKE_LEDGER);
    v.topic(&WAKE_SINK);
    v.topic(&WAKE_UAV);
    v.topic(&REPLAY);
    v.topic(&WAKE_REPLAYER);
}

/// Every topic as a plain value, in the table's order.
pub fn all() -> Vec<TopicInfo> {
    struct Collect(Vec<TopicInfo>);
    impl Visit for Collect {
        fn topic<K: Kind>(&mut self, t: &Topic<K>) {
            self.0.push(t.info());
        }
    }
    let mut c = Collect(Vec::new());
    walk(&mut c);
    c.0
}

/// The topic a service name belongs to, with the instance's key.
pub fn find(name: &str) -> Option<(TopicInfo, usize)> {
    all().into_iter().find_map(|t| Some((t, t.key_of(name)?)))
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIZE: RunSize = RunSize { uavs: 3, sinks: 300, sink_procs: 2, sinks_per_proc: 150 };

    #[test]
    fn names_are_unique_and_found_back() {
        let mut names: Vec<String> = Vec::new();
        for t in all() {
            for k in 0..SIZE.count(t.instances) {
                let name = t.name_of(k);
                let (found, key) = find(&name).unwrap_or_else(|| panic!("{name} not found"));
                assert_eq!((found.name, key), (t.name, k));
                names.push(name);
            }
        }
        let n = names.len();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), n, "two services share a name");
        assert!(find("datamule/assignment/x").is_none() && find("datamule/nothing").is_none());
        assert_eq!(ASSIGNMENT.key_of("datamule/assignment/2"), Some(2));
        assert_eq!(ASSIGNMENT.name_of(2), "datamule/assignment/2");
    }

    #[test]
    fn every_topic_has_senders_receivers_and_room() {
        for t in all() {
            assert!(!t.senders.is_empty() && !t.receivers.is_empty(), "{}", t.name);
            let l = (t.limits)(&SIZE);
            assert!(l.senders >= 1 && l.receivers >= 1 || t.pattern == Pattern::Event, "{}: {l:?}", t.name);
            // Every sending role fits: one sender per process of the role.
            if t.pattern != Pattern::Event && t.scope == Scope::Run {
                let need: usize = t
                    .senders
                    .iter()
                    .map(|r| match r {
                        Role::Uav => SIZE.uavs,
                        Role::Sink if t.instances == Instances::One => SIZE.sink_procs,
                        _ => 1,
                    })
                    .sum();
                assert!(l.senders >= need, "{}: {} senders for {need}", t.name, l.senders);
            }
        }
        let shorts: Vec<_> = all().iter().map(|t| t.short).collect();
        let mut dedup = shorts.clone();
        dedup.sort();
        dedup.dedup();
        assert_eq!(dedup.len(), shorts.len());
    }

    #[test]
    fn members_have_one_spelling() {
        assert_eq!(Member::sink(3).name(), "sink-3");
        assert_eq!(Member::sink(3).node_name(1), "sink-3-1");
        assert_eq!(Member::LEDGER.name(), "ledger");
        assert_eq!(Member::uav(0).wake().map(|(t, k)| t.name_of(k)), Some("datamule/wake/uav/0".into()));
    }
}
