//! `probe replay FILE`: a fresh run directory and iceoryx2 prefix, the
//! run's services created there, a real allocator process started in
//! replay mode and fed the recording's inputs in lockstep (each step is
//! answered before the next is sent). The allocator publishes its
//! assignments on the fresh prefix as it would live, and journals its
//! decisions back; the replayer compares them, in order, with the
//! decisions recorded live.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use datamule_abi::allocator_journal::JournalChunk;
use datamule_abi::allocator_to_uav::Assignment;
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::supervisor_to_all::Control;
use datamule_abi::topic;
use datamule_abi::topic::Member;
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_allocator::codec;
use datamule_allocator::journal::{Assembled, JournalWriter, Reassembler};
use datamule_allocator::record::Record;
use datamule_supervisor::{domain, ReadyMsg, Role, Supervised};
use datamule_wire::clock::wall_ns;
use datamule_wire::ipc::{self, Listener, Notifier, Publisher, RunSize, Subscriber};
use datamule_wire::rundir::{write_json, RunDir};
use datamule_wire::seal::{Key, Keyring};
use serde::Serialize;

use crate::record::{io, read, RecordingError};

/// How long the replayer waits for the allocator to answer one step.
const STEP_TIMEOUT: Duration = Duration::from_secs(20);

/// What a replay feeds and expects.
#[derive(Debug)]
pub struct Plan<'a> {
    /// Records to feed, in order.
    pub inputs: Vec<&'a Record>,
    /// Decisions to expect, in order.
    pub decisions: Vec<Assignment>,
    /// Record ranges left out: from a gap to the next snapshot (after a
    /// gap the allocator's state is unknown until then), or to the end.
    pub skipped: Vec<std::ops::Range<usize>>,
}

/// Split a recording into what to feed and what to expect. A gap is left
/// out from the last step before it (whose decisions may be cut) up to the
/// next snapshot, which restores the state the lost records would have
/// built.
pub fn split(records: &[Record]) -> Plan<'_> {
    let mut skipped: Vec<std::ops::Range<usize>> = Vec::new();
    let mut last_step = None;
    let mut i = 0;
    while i < records.len() {
        match &records[i] {
            Record::Step { .. } => last_step = Some(i),
            Record::Gap { .. } => {
                let start = last_step.unwrap_or(i);
                let end =
                    records[i..].iter().position(|r| matches!(r, Record::Snapshot(_))).map_or(records.len(), |k| i + k);
                skipped.push(start..end);
                last_step = None;
                i = end;
                continue;
            }
            _ => {}
        }
        i += 1;
    }
    let mut plan = Plan { inputs: Vec::new(), decisions: Vec::new(), skipped };
    for (i, r) in records.iter().enumerate() {
        if plan.skipped.iter().any(|s| s.contains(&i)) {
            continue;
        }
        match r {
            Record::Decision(a) => plan.decisions.push(**a),
            Record::End | Record::Gap { .. } => {}
            _ => plan.inputs.push(r),
        }
    }
    plan
}

/// The first difference between two decision sequences, in words.
pub fn first_difference(recorded: &[Assignment], replayed: &[Assignment]) -> Option<String> {
    for (k, (a, b)) in recorded.iter().zip(replayed).enumerate() {
        if a != b {
            fn route(x: &Assignment) -> Vec<i32> {
                x.collections().collect()
            }
            return Some(format!(
                "decision {k}: recorded epoch {} UAV {} route {:?} landing {:?}, replayed epoch {} UAV {} route {:?} landing {:?}",
                a.epoch,
                a.uav,
                route(a),
                a.land(),
                b.epoch,
                b.uav,
                route(b),
                b.land()
            ));
        }
    }
    (recorded.len() != replayed.len())
        .then(|| format!("{} decisions recorded, {} replayed", recorded.len(), replayed.len()))
}

/// What a replay found.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    pub recording: String,
    pub run_dir: String,
    pub inputs: usize,
    pub steps: usize,
    pub decisions_recorded: usize,
    pub decisions_replayed: usize,
    pub identical: bool,
    pub first_difference: Option<String>,
    /// Parts of the recording not replayed: each from a gap (the recorder
    /// lost chunks) to the allocator's next snapshot.
    pub skipped: Vec<String>,
    pub seconds: f64,
}

/// `probe replay FILE`: feed a recording to a fresh allocator process and
/// compare its decisions with the recorded ones. The run directory is
/// `run_dir`, or a temporary one removed afterwards. The recorded inputs
/// are also published on the fresh prefix's control, readiness and
/// telemetry services, so probes attached to the replay see them beside the
/// allocator's assignments; `realtime` paces the steps as recorded (so
/// there is time to watch), otherwise they go as fast as the allocator
/// answers.
pub fn replay(path: &Path, run_dir: Option<&Path>, realtime: bool) -> Result<ReplayReport, RecordingError> {
    let started = Instant::now();
    let rec = read(path)?;
    let Plan { inputs, decisions: expected, skipped } = split(&rec.records);
    let keep = run_dir.is_some();
    let root = run_dir.map_or_else(
        || std::env::temp_dir().join(format!("datamule-replay-{}-{}", std::process::id(), wall_ns())),
        Path::to_path_buf,
    );
    let dir = RunDir::new(&root);
    if dir.info_path().exists() {
        return Err(RecordingError::Allocator(format!("{} is already a run directory", root.display())));
    }
    dir.create()?;
    let mut info = rec.info.clone();
    info.prefix = domain::fresh_prefix();
    info.supervisor_pid = std::process::id();
    let scenario_path = dir.root.join(&info.scenario_file);
    std::fs::write(&scenario_path, &rec.header.scenario_text).map_err(io(&scenario_path))?;
    let (scenario, _) = dir.scenario(&info)?;
    let p = &scenario.problem;
    info.uavs = p.uavs.len();
    write_json(&dir.info_path(), &info)?;
    let config = dir.ipc_config(&info)?;
    let result = (|| {
        let node = ipc::node(&config, "replayer")?;
        let size = RunSize {
            uavs: p.uavs.len(),
            sinks: p.sinks.len(),
            sink_procs: info.sink_procs,
            sinks_per_proc: p.sinks.len().div_ceil(info.sink_procs.max(1)),
        };
        let services = ipc::create_all(&node, &size)?;
        let _input = ipc::create_replay(&node)?;
        // The replay's own keys: the replayer seals what it feeds, the
        // allocator what it answers, each checks the other's.
        let master = Key::generate().map_err(|e| RecordingError::Allocator(format!("no key: {e}")))?;
        let keys = Keyring::everyone(&master, Member::REPLAYER, &size);
        let allocator_keys =
            Keyring::for_member(&master, Member::ALLOCATOR, &size, None).with_peer(&master, Member::REPLAYER);
        let mut replayer = Replayer {
            feed: JournalWriter::open(&node, &topic::REPLAY, 0, true, keys.clone())?,
            wake: ipc::notifier(&node, &topic::WAKE_ALLOCATOR, 0)?,
            answers: ipc::subscriber(&node, &topic::JOURNAL, 0)?,
            answered: ipc::listener(&node, &topic::WAKE_REPLAYER, 0)?,
            topics: Topics {
                control: ipc::publisher(&node, &topic::CONTROL, 0)?,
                readiness: ipc::publisher(&node, &topic::READINESS, 0)?,
                telemetry: ipc::publisher(&node, &topic::TELEMETRY, 0)?,
            },
            allocator: spawn_allocator(&dir, allocator_keys)?,
            keys,
        };
        let fed = replayer.feed_all(&inputs, realtime);
        replayer.allocator.stop();
        drop(replayer);
        drop(services);
        fed
    })();
    domain::clean(&config, &info.prefix);
    if !keep {
        let _ = std::fs::remove_dir_all(&root);
    }
    let replayed = result?;
    let first_difference = first_difference(&expected, &replayed);
    Ok(ReplayReport {
        recording: path.display().to_string(),
        run_dir: if keep { root.display().to_string() } else { String::new() },
        inputs: inputs.iter().filter(|r| !matches!(r, Record::Step { .. } | Record::Snapshot(_))).count(),
        steps: inputs.iter().filter(|r| matches!(r, Record::Step { .. })).count(),
        decisions_recorded: expected.len(),
        decisions_replayed: replayed.len(),
        identical: first_difference.is_none(),
        first_difference,
        skipped: skipped
            .iter()
            .map(|r| {
                let end = if r.end == rec.records.len() {
                    "the end".to_owned()
                } else {
                    format!("the snapshot at {}", r.end)
                };
                format!(
                    "records {}..{} of {}: chunks lost, replayed again from {end}",
                    r.start,
                    r.end,
                    rec.records.len()
                )
            })
            .collect(),
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// The replay's allocator: a supervised child like a run's (own process
/// group, killed with the replayer, output to `logs/allocator.log`), with
/// `--replay`.
struct Spawned {
    child: Supervised,
    log: PathBuf,
}

impl Spawned {
    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// SIGTERM, then reap.
    fn stop(&mut self) {
        if let Some(mut p) = self.child.process.take() {
            let _ =
                nix::sys::signal::kill(nix::unistd::Pid::from_raw(p.id() as i32), nix::sys::signal::Signal::SIGTERM);
            let _ = p.wait();
        }
    }
}

fn spawn_allocator(dir: &RunDir, keys: Keyring) -> Result<Spawned, RecordingError> {
    let exe = std::env::current_exe().map_err(|e| RecordingError::Allocator(e.to_string()))?;
    let mut child = Supervised::new(Role::Allocator, 0);
    child.keys = Some(keys);
    child.extra_args.push("--replay".into());
    let (tx, rx) = crossbeam_channel::unbounded::<ReadyMsg>();
    child.spawn(0, &exe, &dir.root, None, &tx).map_err(|e| RecordingError::Allocator(format!("cannot start: {e}")))?;
    // The allocator starts only once children.json lists it (the replayer
    // stands in the supervisor's place).
    let file = datamule_wire::rundir::ChildrenFile { children: vec![child.record()] };
    datamule_wire::rundir::write_json(&dir.children(), &file).map_err(|e| RecordingError::Allocator(e.to_string()))?;
    let mut spawned = Spawned { log: dir.logs().join(format!("{}.log", child.name)), child };
    let timeout = Duration::from_secs(30);
    loop {
        if rx.recv_timeout(Duration::from_millis(20)).is_ok() {
            return Ok(spawned);
        }
        if let Some(why) = spawned.child.start_failure(timeout) {
            return Err(RecordingError::Allocator(format!("{why}; its log:\n{}", spawned.log_text())));
        }
    }
}

/// The replay's publishers of the recorded inputs, for probes.
struct Topics {
    control: Publisher<Control>,
    readiness: Publisher<Readiness>,
    telemetry: Publisher<Telemetry>,
}

impl Topics {
    fn publish(&self, r: &Record) {
        let _ = match r {
            Record::Control(m) => self.control.send_copy(*m).map(drop),
            Record::Readiness { msg, .. } => self.readiness.send_copy(*msg).map(drop),
            Record::Telemetry { msg, .. } => self.telemetry.send_copy(*msg).map(drop),
            _ => Ok(()),
        };
    }
}

/// The replayer's side of a replay: the allocator's input and answers,
/// the recorded inputs republished for probes, the allocator process.
struct Replayer {
    feed: JournalWriter,
    wake: Notifier,
    answers: Subscriber<JournalChunk>,
    answered: Listener,
    topics: Topics,
    allocator: Spawned,
    keys: Keyring,
}

impl Replayer {
    /// Feed every input; after each step (and the end) wait for the
    /// allocator's answer. Returns the decisions it journaled.
    fn feed_all(&mut self, inputs: &[&Record], realtime: bool) -> Result<Vec<Assignment>, RecordingError> {
        let Replayer { feed, wake, answers, answered, topics, allocator, keys } = self;
        let connecting = Instant::now();
        while feed.poll().0 == 0 {
            if connecting.elapsed() > STEP_TIMEOUT {
                return Err(RecordingError::Allocator(format!(
                    "never subscribed to its input; its log:\n{}",
                    allocator.log_text()
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let started = Instant::now();
        let first_wall = inputs.iter().find_map(|r| match r {
            Record::Step { wall, .. } => Some(*wall),
            _ => None,
        });
        let mut decisions = Vec::new();
        let mut reassembler = Reassembler::default();
        let mut pieces = Vec::new();
        let (mut asked, mut answered_steps, mut ended) = (0usize, 0usize, false);
        let end = Record::End;
        for r in inputs.iter().copied().chain(std::iter::once(&end)) {
            if let (true, Some(first), Record::Step { wall, .. }) = (realtime, first_wall, r) {
                let due = Duration::from_nanos(wall.saturating_sub(first));
                if let Some(wait) = due.checked_sub(started.elapsed()) {
                    std::thread::sleep(wait);
                }
            }
            topics.publish(r);
            feed.send(r, 0.0);
            let _ = wake.notify();
            let is_end = matches!(r, Record::End);
            if !matches!(r, Record::Step { .. }) && !is_end {
                continue;
            }
            asked += usize::from(!is_end);
            let since = Instant::now();
            while answered_steps < asked || (is_end && !ended) {
                let _ = answered.timed_wait(|_| {}, Duration::from_millis(50));
                reassembler.receive_all(answers, &mut pieces, |c| keys.check(Member::ALLOCATOR, c).is_ok());
                for piece in pieces.drain(..) {
                    match piece {
                        Assembled::Record(bytes) => match codec::decode_record(&bytes) {
                            Ok(Record::Decision(a)) => decisions.push(*a),
                            Ok(Record::Step { .. }) => answered_steps += 1,
                            Ok(Record::End) => ended = true,
                            Ok(_) => {}
                            Err(e) => return Err(RecordingError::Allocator(format!("undecodable answer: {e}"))),
                        },
                        Assembled::Gap { lost_chunks } => {
                            return Err(RecordingError::Allocator(format!("{lost_chunks} answer chunks lost")))
                        }
                        Assembled::Restart => return Err(RecordingError::Allocator("restarted".into())),
                    }
                }
                let exited = allocator.child.process.as_mut().and_then(|p| p.try_wait().ok().flatten()).is_some();
                if since.elapsed() > STEP_TIMEOUT || exited {
                    return Err(RecordingError::Allocator(format!(
                        "no answer to step {asked} within {STEP_TIMEOUT:?}; its log ({}):\n{}",
                        allocator.log.display(),
                        allocator.log_text()
                    )));
                }
            }
        }
        Ok(decisions)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use datamule_abi::{Header, NO_NODE};
    use datamule_allocator::Picture;
    use datamule_planner::{Problem, Scenario};

    fn telemetry(u: usize, seq: u64, at: i32, recv_wall: u64) -> Record {
        let msg = Telemetry {
            header: Header { sender: u as u32, seq, ..Header::default() },
            uav: u as u32,
            at,
            leg_from: NO_NODE,
            leg_to: NO_NODE,
            last_collected: -1,
            ..Telemetry::default()
        };
        Record::Telemetry { msg, recv_wall }
    }

    /// A live allocator's journal: inputs, steps, and what it decided.
    fn live(p: &Problem) -> Vec<Record> {
        let mut pic = Picture::new(
            p,
            10.0,
            &datamule_wire::config::RuntimeConfig { uav_silence_ms: 1_000, ..Default::default() },
        );
        let mut journal = vec![Record::Snapshot(Box::new(pic.snapshot()))];
        let mut inputs: Vec<Record> =
            (0..p.uavs.len()).map(|u| telemetry(u, 1, p.uavs[u].base as i32, 1_000_000)).collect();
        inputs.push(Record::Step { now: 0.0, wall: 2_000_000 });
        // UAV 0 goes silent; the others report again; time passes.
        inputs.extend((1..p.uavs.len()).map(|u| telemetry(u, 2, p.uavs[u].base as i32, 1_400_000_000)));
        inputs.push(Record::Step { now: 0.5, wall: 1_500_000_000 });
        inputs.push(Record::Step { now: 10.0, wall: 1_600_000_000 });
        for r in inputs {
            let out = pic.apply(&r);
            journal.push(r);
            journal.extend(out.sent.into_iter().map(|a| Record::Decision(Box::new(a))));
        }
        journal
    }

    fn replay_in_process(p: &Problem, records: &[Record]) -> (Vec<Assignment>, Vec<Assignment>) {
        let plan = split(records);
        let mut pic = Picture::new(
            p,
            10.0,
            &datamule_wire::config::RuntimeConfig { uav_silence_ms: 1_000, ..Default::default() },
        );
        let replayed = plan.inputs.into_iter().flat_map(|r| pic.apply(r).sent).collect();
        (plan.decisions, replayed)
    }

    #[test]
    fn a_faithful_journal_replays_identically_and_a_changed_input_is_caught() {
        let s = Scenario::default_scenario();
        let p = &s.problem;
        let journal = live(p);
        let (expected, replayed) = replay_in_process(p, &journal);
        assert!(expected.len() > p.uavs.len(), "several plans: {}", expected.len());
        assert_eq!(first_difference(&expected, &replayed), None);

        // UAV 1 reported from another base: the replay plans differently.
        let mut changed = journal.clone();
        let k = changed.iter().position(|r| matches!(r, Record::Telemetry { msg, .. } if msg.uav == 1)).unwrap();
        changed[k] = telemetry(1, 1, ((p.uavs[1].base + 1) % p.bases.len()) as i32, 1_000_000);
        let (expected, replayed) = replay_in_process(p, &changed);
        let diff = first_difference(&expected, &replayed).expect("a changed input changes a decision");
        assert!(diff.starts_with("decision "), "{diff}");

        // A lost step (wall time) changes the silence decision.
        let mut dropped = journal.clone();
        let k = dropped.iter().rposition(|r| matches!(r, Record::Step { .. })).unwrap();
        dropped.remove(k);
        let (expected, replayed) = replay_in_process(p, &dropped);
        assert!(first_difference(&expected, &replayed).is_some());
    }

    #[test]
    fn a_gap_is_skipped_up_to_the_next_snapshot() {
        let s = Scenario::default_scenario();
        let p = &s.problem;
        let mut journal = live(p);
        let first_step = journal.iter().position(|r| matches!(r, Record::Step { .. })).unwrap();
        let second_step = journal.iter().skip(first_step + 1).position(|r| matches!(r, Record::Step { .. })).unwrap()
            + first_step
            + 1;
        // Lost: everything between the first step's decisions and the
        // second step, where the allocator then snapshots its state.
        let mut pic = Picture::new(
            p,
            10.0,
            &datamule_wire::config::RuntimeConfig { uav_silence_ms: 1_000, ..Default::default() },
        );
        for r in split(&journal[..second_step]).inputs {
            pic.apply(r);
        }
        let mut damaged: Vec<Record> = journal[..first_step + 1].to_vec();
        damaged.push(Record::Gap { lost_chunks: 3 });
        damaged.push(Record::Snapshot(Box::new(pic.snapshot())));
        damaged.extend(journal.drain(second_step..));
        let plan = split(&damaged);
        assert_eq!(plan.skipped, vec![first_step..first_step + 2], "from the step before the gap to the snapshot");
        let (expected, replayed) = replay_in_process(p, &damaged);
        assert!(!expected.is_empty());
        assert_eq!(first_difference(&expected, &replayed), None, "replay resumes at the snapshot");

        // A gap with no snapshot after it: the rest is left out.
        let mut tail = live(p);
        let k = tail.iter().rposition(|r| matches!(r, Record::Step { .. })).unwrap();
        tail.insert(k + 1, Record::Gap { lost_chunks: 1 });
        let plan = split(&tail);
        assert_eq!(plan.skipped, vec![k..tail.len()]);
        let (expected, replayed) = replay_in_process(p, &tail);
        assert_eq!(first_difference(&expected, &replayed), None);
    }
}
