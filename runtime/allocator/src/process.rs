//! The allocator process (`datamule allocator`): the picture fed from the
//! run's services, its decisions published, its journal while recorded.
//! Or, in replay mode (`probe replay`), fed from a replayer's journal.

use std::io::Write;
use std::time::{Duration, Instant};

use datamule_abi::allocator_to_uav::Assignment;
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::topic;
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_abi::Header;
use datamule_wire::authority::Member;
use datamule_wire::child::{Child, ChildSetupError};
use datamule_wire::clock::{epoch_possible, mono_ns, SimClock};
use datamule_wire::ipc::{self, IpcError, Notifier, Publisher};
use datamule_wire::refusals::{Follow, MALFORMED, UNAUTHORISED};
use datamule_wire::rundir::{RunDir, RunDirError};
use datamule_wire::seal::Keyring;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::PayloadHeader;
use thiserror::Error;

use crate::codec;
use crate::journal::{Assembled, JournalWriter, Reassembler};
use crate::picture::Picture;
use crate::record::Record;

/// How often the allocator checks deadlines, rounds and retransmissions.
const TICK: Duration = Duration::from_millis(50);

/// Why the allocator stopped.
#[derive(Debug, Error)]
pub enum AllocatorRunError {
    #[error(transparent)]
    Setup(#[from] ChildSetupError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
}

/// Ports the allocator sends assignments through: each UAV's service and
/// wake-up.
struct Outbox {
    publishers: Vec<Publisher<Assignment>>,
    wakes: Vec<Notifier>,
    incarnation: u32,
    seq: u64,
    /// When the publishers last looked for new subscribers.
    connected: Instant,
    keys: Keyring,
}

/// How often the assignment publishers look for new subscribers: a
/// service's history (each UAV's current assignment) reaches a late
/// subscriber, a probe or the live map attached after the plan was sent,
/// only when its publisher does (iceoryx2 runs no background thread), and
/// an idle UAV's assignment may not be sent again for a round. A second
/// is about as soon as a person looking at the map notices; the look is a
/// scan of each service's subscriber list, once a second.
const CONNECT_EVERY: Duration = Duration::from_secs(1);

impl Outbox {
    fn send(&mut self, a: &Assignment, sim_time: f64) {
        self.seq += 1;
        let mut a = *a;
        a.header =
            Header { incarnation: self.incarnation, seq: self.seq, sim_time, mono_ns: mono_ns(), ..Header::default() };
        self.keys.seal(&mut a);
        let u = a.uav as usize;
        if let (Some(p), Some(w)) = (self.publishers.get(u), self.wakes.get(u)) {
            let _ = p.send_copy(a);
            let _ = w.notify();
        }
    }

    /// Let late subscribers have each UAV's current assignment (the
    /// history), at most every [`CONNECT_EVERY`].
    fn reach_late_subscribers(&mut self) {
        if self.connected.elapsed() >= CONNECT_EVERY {
            self.connected = Instant::now();
            for p in &self.publishers {
                let _ = p.update_connections();
            }
        }
    }
}

/// Run the allocator until SIGTERM. With `replay`, its inputs come from a
/// replayer's journal (`probe replay`) instead of the run's services and
/// its clock: it applies each record, sends what it decides and journals
/// its decisions back, and answers each step with the step itself.
pub fn run(dir: &RunDir, incarnation: u32, replay: bool) -> Result<(), AllocatorRunError> {
    let child = Child::open(dir, Member::ALLOCATOR, incarnation)?;
    let p = &child.scenario.problem;
    let node = child.node();
    let mut outbox = Outbox {
        publishers: (0..p.uavs.len()).map(|u| ipc::publisher(node, &topic::ASSIGNMENT, u)).collect::<Result<_, _>>()?,
        wakes: (0..p.uavs.len()).map(|u| ipc::notifier(node, &topic::WAKE_UAV, u)).collect::<Result<_, _>>()?,
        incarnation,
        seq: 0,
        connected: Instant::now(),
        keys: child.keys().clone(),
    };
    let mut journal = JournalWriter::open(node, &topic::JOURNAL, incarnation, false, child.keys().clone())?;
    let mut picture = Picture::new(p, child.info.round_minutes, &child.cfg);
    if replay {
        return run_replay(&child, &mut picture, &mut outbox, &mut journal);
    }
    let readiness = ipc::subscriber(node, &topic::READINESS, 0)?;
    let telemetry = ipc::subscriber(node, &topic::TELEMETRY, 0)?;
    let stats = dir.allocator_stats();
    let mut latencies = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&stats)
        .map_err(|source| RunDirError::Io { path: stats.clone(), source })?;
    let plans_path = dir.allocator_plans();
    let mut plans = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&plans_path)
        .map_err(|source| RunDirError::Io { path: plans_path.clone(), source })?;
    // Real-time before the start, so every re-plan runs under it; the
    // summary says which it got.
    let scheduling = datamule_wire::sched::request_fifo(child.cfg.allocator_rt_priority);
    tracing::info!("allocator scheduling: {scheduling}");
    let sched_path = dir.allocator_scheduling();
    std::fs::write(&sched_path, format!("{scheduling}\n"))
        .map_err(|source| RunDirError::Io { path: sched_path.clone(), source })?;
    let Some(start) = child.start() else { return Ok(()) };
    let clock = start.clock;
    picture.on_phase(start.phase);
    let per_proc = child.cfg.sinks_per_process;
    let mut malformed = Follow::new(MALFORMED, 0);
    child.serve_until(TICK, |_| -> Result<Option<Duration>, AllocatorRunError> {
        // Journal only while someone records; a new recorder first gets
        // the whole state.
        let (recorders, fresh) = journal.poll();
        if fresh {
            journal.send(&Record::Snapshot(Box::new(picture.snapshot())), clock.now());
        }
        let mut feed = |r: Record| {
            if recorders > 0 {
                journal.send(&r, clock.now());
            }
            picture.apply(&r)
        };
        for c in child.controls() {
            feed(Record::Control(c));
        }
        // Copied out of shared memory, then checked: from the process the
        // supervisor started for the sender it names, and in time.
        while let Ok(Some(s)) = readiness.receive() {
            let msg: Readiness = *s.payload();
            let k = msg.header.sender as usize;
            if !child.believe(&s.header().node_id(), Member::sink(k), &msg, Some(msg.header.incarnation)) {
                continue;
            }
            if !msg.from_its_host(per_proc) || !readiness_in_time(&msg, &clock) {
                child.refuse_because(MALFORMED, || {
                    format!("readiness of sink {} from sink process {k}: not its sink, or in the future", msg.sink)
                });
                continue;
            }
            feed(Record::Readiness { msg, recv_wall: mono_ns() });
        }
        while let Ok(Some(s)) = telemetry.receive() {
            let msg: Telemetry = *s.payload();
            if !child.believe(&s.header().node_id(), Member::uav(msg.uav as usize), &msg, Some(msg.header.incarnation))
            {
                continue;
            }
            if !msg.from_its_uav() || !telemetry_in_time(&msg, &clock) {
                child.refuse_because(MALFORMED, || {
                    format!("telemetry of UAV {}: another sender's, or in the future", msg.uav)
                });
                continue;
            }
            feed(Record::Telemetry { msg, recv_wall: mono_ns() });
        }
        let (now, wall) = (clock.now(), mono_ns());
        let out = feed(Record::Step { now, wall });
        for a in &out.sent {
            outbox.send(a, clock.now());
            if recorders > 0 {
                journal.send(&Record::Decision(Box::new(*a)), now);
            }
        }
        if let Some(t) = out.trigger {
            let us = mono_ns().saturating_sub(t.received) / 1_000;
            // And how long the event waited to be read (the summary's
            // `event_read_delay_by_trigger_us`).
            let read_us = t.received.saturating_sub(t.published) / 1_000;
            let _ = writeln!(latencies, "{} {us} {read_us}", t.kind.name());
        }
        if let Some(planned) = &out.planned {
            let _ = writeln!(
                plans,
                "{{\"round\":{},\"z\":{},\"unvisited\":{},\"background\":{},\"changed\":{}}}",
                planned.round, planned.z, planned.unvisited, planned.background, planned.changed
            );
        }
        outbox.reach_late_subscribers();
        malformed.sync(&mut child.refusals(), picture.dropped());
        // Wake for the clock's next event (a round's start, a silence
        // deadline) on time, not at the next tick.
        Ok(picture.next_due(now, wall).map(|due| Duration::from_nanos(due.saturating_sub(mono_ns()))))
    })?;
    Ok(())
}

/// How far ahead of the receiver's clock a message's times may be: one
/// wall second of scenario time (one host clock, so only the delay from
/// publish to read).
fn ahead_min(clock: &SimClock) -> f64 {
    clock.scale
}

/// Readiness that speaks of a hand-over or a reading in the future is a
/// lie (a fresh `last_collected_at` would keep the sink from being visited).
fn readiness_in_time(r: &Readiness, clock: &SimClock) -> bool {
    let at_most = clock.now() + ahead_min(clock);
    r.last_collected_at <= at_most && (r.oldest_pending_at.is_nan() || r.oldest_pending_at <= at_most)
}

/// Telemetry whose times or epoch are in the future is a lie.
fn telemetry_in_time(t: &Telemetry, clock: &SimClock) -> bool {
    t.at_time <= clock.now() + ahead_min(clock) && epoch_possible(t.epoch, mono_ns())
}

fn run_replay(
    child: &Child,
    picture: &mut Picture<'_>,
    outbox: &mut Outbox,
    journal: &mut JournalWriter,
) -> Result<(), AllocatorRunError> {
    let node = child.node();
    let input = ipc::subscriber(node, &topic::REPLAY, 0)?;
    let answered = ipc::notifier(node, &topic::WAKE_REPLAYER, 0)?;
    let mut reassembler = Reassembler::default();
    let mut pieces = Vec::new();
    let mut undecodable = 0u64;
    child.report_ready();
    child.serve(TICK, |_| -> Result<(), AllocatorRunError> {
        journal.poll();
        // The replayer stands in for the run's senders: its input is
        // believed under its seal.
        reassembler.receive_all(&input, &mut pieces, |c| match child.keys().check(Member::REPLAYER, c) {
            Ok(()) => true,
            Err(e) => {
                child.refuse_because(UNAUTHORISED, || format!("replay input: {e}"));
                false
            }
        });
        for piece in pieces.drain(..) {
            let Assembled::Record(bytes) = piece else { continue };
            let Ok(r) = codec::decode_record(&bytes) else {
                undecodable += 1;
                continue;
            };
            let out = picture.apply(&r);
            match &r {
                Record::Step { now, .. } => {
                    for a in &out.sent {
                        outbox.send(a, *now);
                        journal.send(&Record::Decision(Box::new(*a)), *now);
                    }
                    journal.send(&r, *now);
                    let _ = answered.notify();
                }
                Record::End => {
                    journal.send(&r, 0.0);
                    let _ = answered.notify();
                }
                Record::Snapshot(_) if out.refused => tracing::warn!("a snapshot does not fit the scenario"),
                _ => {}
            }
        }
        Ok(())
    })?;
    if undecodable > 0 {
        tracing::warn!("{undecodable} undecodable records dropped");
    }
    Ok(())
}
