//! A rogue process for the tests of bad messages (`datamule-rogue --run-dir
//! DIR --attack messages|abi`): it opens a live run's services and sends what no well-behaved process
//! would, so the receivers' counting and dropping can be checked. Or it
//! tries to connect with another ABI version's layout, which must be
//! refused at connect.
//!
//! Messages sent by `messages`: each a well-formed message, stamped as a
//! real sender of the run would stamp it, from a process the supervisor
//! did not start (so every one must be refused by authority, or by the
//! service's publisher limit before it is sent):
//! - `telemetry-incarnation`: UAV 0's telemetry with incarnation u32::MAX
//!   (accepted, every genuine message after it would look older);
//! - `telemetry-ranges`: UAV 0's telemetry with `leg_remaining_m = +inf`
//!   and negative `energy_used`;
//! - `readiness-fresh`: sink 0's readiness with `last_collected_at` now
//!   (accepted, the sink would not be visited that round);
//! - `collect-as-uav`: a collect request naming UAV 0 (accepted, the sink's
//!   readings would be marked handed over for the whole lease);
//! - `delivery-as-uav`: a delivery naming UAV 0;
//! - `heartbeat`: a heartbeat (it must not keep a hung child alive);
//! - `assignment-epoch`: an assignment with a huge epoch (accepted, UAV 0
//!   would refuse every real assignment after it);
//! - `control-drain`: a Drain on run control;
//! - `watermark`: a watermark beyond anything produced.
//!
//! The last three are services with one publisher: the rogue cannot even
//! make its port. It then waits for its standard input to close (the test
//! closes it once the receivers have counted), so that the samples stay
//! readable.
//!
//! `spoofed` goes around the library: it writes the node id of the child
//! it speaks for into its own sample's iceoryx2 header (one raw write in
//! its loaned chunk), so the receivers' first filter believes it; what stops
//! each message is behind that filter ([`spoofed`]).
//!
//! Deliveries sent by `deliveries` (well-formed requests naming UAV 0,
//! from a process that is not the run's UAV and has no key), built from a
//! real reading the ledger already holds (`ledger.sqlite`) and one a sink
//! still buffers: `forged`, `replayed`, `truncated`, `bit-flipped`,
//! `stolen` (a reading still in its sink's buffer, with the wrong MAC).
//! All are refused as unauthorised (ack status 2) before the ledger looks
//! at them; the MAC checks behind it are the ledger's unit tests'.

use std::time::{Duration, Instant};

use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::NodeView;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use datamule_abi::allocator_to_uav::{Assignment, Stop};
use datamule_abi::child_to_supervisor::Heartbeat;
use datamule_abi::ledger_to_sink::Watermarks;
use datamule_abi::service::Kind;
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::supervisor_to_all::{Control, Phase};
use datamule_abi::topic::{self, Member, Msg, Topic};
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_abi::uav_to_ledger::{Delivery, DeliveryAck};
use datamule_abi::uav_to_sink::{CollectBatch, CollectRequest};
use datamule_abi::{Header, Reading, MAC_LEN, NO_NODE};
use datamule_wire::clock::mono_ns;
use datamule_wire::ipc::{self, IpcError, Publisher};
use datamule_wire::rundir::{RunDir, RunDirError, RunInfo};

/// The layout of a message from another ABI version.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("datamule.v0.Telemetry")]
pub struct TelemetryV0 {
    pub uav: u32,
    pub x: f32,
}

/// What a rogue run reports.
#[derive(Debug, Default)]
pub struct RogueReport {
    pub sent: u32,
    /// `deliveries`: each case and the ledger's ack.
    pub acks: Vec<(&'static str, DeliveryAck)>,
    /// `messages`: each case and what became of it.
    pub cases: Vec<(&'static str, String)>,
}

/// Why a rogue could not do its work.
#[derive(Debug, thiserror::Error)]
pub enum RogueError {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("unknown attack `{0}` (messages, deliveries, squat or abi)")]
    Unknown(String),
    #[error("{0}")]
    Db(String),
}

/// A publisher connected to the subscribers that exist now, so that what
/// it sends at once reaches them (no background thread connects it).
fn connected<T: std::fmt::Debug + ZeroCopySend>(p: Publisher<T>) -> Publisher<T> {
    let _ = p.update_connections();
    p
}

fn header(seq: u64, incarnation: u32) -> Header {
    Header { incarnation, seq, mono_ns: mono_ns(), ..Header::default() }
}

/// Attack a live run.
pub fn attack(dir: &RunDir, kind: &str) -> Result<RogueReport, RogueError> {
    let info = dir.read_info()?;
    let config = dir.ipc_config(&info)?;
    let node = ipc::node(&config, "rogue")?;
    match kind {
        "abi" => {
            // The run's telemetry service, opened with another layout.
            <Msg<TelemetryV0> as Kind>::open(&node, topic::TELEMETRY.name)?;
            Ok(RogueReport::default())
        }
        "messages" => messages(&node, &info),
        "deliveries" => deliveries(&node, dir),
        "spoofed" => spoofed(&node, dir, &info, &config),
        "squat" => squat(&node, dir, &config),
        other => Err(RogueError::Unknown(other.to_owned())),
    }
}

fn messages(node: &Node<ipc::Ipc>, info: &RunInfo) -> Result<RogueReport, RogueError> {
    let mut report = RogueReport::default();
    let clock = info.clock();
    let big = u64::MAX / 2;
    // Stamped as the real UAV 0 would be: sender 0, its incarnation.
    let stamp = |seq: u64, incarnation: u32| Header { sim_time: clock.now(), ..header(seq, incarnation) };
    let telemetry = connected(ipc::publisher(node, &topic::TELEMETRY, 0)?);
    let base = Telemetry { leg_from: NO_NODE, leg_to: NO_NODE, at: 0, last_collected: -1, ..Telemetry::default() };
    let _ = telemetry.send_copy(Telemetry { header: stamp(big, u32::MAX), uav: 0, at_time: clock.now(), ..base });
    report.cases.push(("telemetry-incarnation", "sent".into()));
    let _ = telemetry.send_copy(Telemetry {
        header: stamp(big, 0),
        uav: 0,
        leg_remaining_m: f64::INFINITY,
        energy_used: -5.0,
        at_time: clock.now(),
        ..base
    });
    report.cases.push(("telemetry-ranges", "sent".into()));
    let readiness = connected(ipc::publisher(node, &topic::READINESS, 0)?);
    let fresh = Readiness {
        header: stamp(big, 0),
        sink: 0,
        last_collected_at: clock.now(),
        last_collected_by: 0,
        oldest_pending_at: f64::NAN,
        ..Readiness::default()
    };
    let _ = readiness.send_copy(fresh);
    report.cases.push(("readiness-fresh", "sent".into()));
    let beats = connected(ipc::publisher(node, &topic::HEARTBEAT, 0)?);
    let _ = beats.send_copy(Heartbeat { header: stamp(1, 0) });
    report.cases.push(("heartbeat", "sent".into()));
    // The one-publisher services: the port itself is refused.
    let mut a = Assignment { header: header(1, 0), epoch: big, uav: 0, ..Assignment::default() };
    a.n_stops = 1;
    a.path[0] = Stop { node: 0, action: 2, ..Stop::default() };
    report.cases.push(("assignment-epoch", send_if_port(node, &topic::ASSIGNMENT, 0, a)));
    let drain = Control {
        header: header(1, 0),
        phase: Phase::Drain as u32,
        epoch_ns: info.epoch_ns,
        scale: info.time_scale,
        ..Control::default()
    };
    report.cases.push(("control-drain", send_if_port(node, &topic::CONTROL, 0, drain)));
    let mut w = Watermarks { header: header(big, 0), count: 1, ..Watermarks::default() };
    w.upto[0] = big;
    report.cases.push(("watermark", send_if_port(node, &topic::WATERMARK, 0, w)));
    // Wake everyone so the messages are read at once.
    let wakes = [(&topic::WAKE_ALLOCATOR, 0), (&topic::WAKE_UAV, 0)]
        .into_iter()
        .chain((0..info.sink_procs).map(|k| (&topic::WAKE_SINK, k)));
    for (wake, key) in wakes {
        if let Ok(n) = ipc::notifier(node, wake, key) {
            let _ = n.notify();
        }
    }
    // A collect request naming UAV 0, and the sink's answer.
    let client = ipc::collect_client(node, 0)?;
    let wake_sink = ipc::notifier(node, &topic::WAKE_SINK, 0)?;
    let woken = ipc::listener(node, &topic::WAKE_UAV, 0)?;
    let req =
        CollectRequest { header: stamp(big, 0), uav: 0, sink: 0, max_bytes: u64::MAX, ..CollectRequest::default() };
    let verdict = match client.send_copy(req) {
        Ok(pending) => {
            let _ = wake_sink.notify();
            let mut got = None;
            let deadline = Instant::now() + Duration::from_secs(5);
            while got.is_none() && Instant::now() < deadline {
                if let Ok(Some(b)) = pending.receive() {
                    got = Some(*b.user_header());
                } else {
                    let _ = woken.timed_wait(|_| {}, Duration::from_millis(100));
                }
            }
            got.map_or("no answer".into(), |b: CollectBatch| format!("status {}, {} readings", b.status, b.count))
        }
        Err(e) => format!("not sent ({e:?})"),
    };
    report.cases.push(("collect-as-uav", verdict));
    // A delivery naming UAV 0.
    let deliver_client = ipc::deliver_client(node)?;
    let wake_ledger = ipc::notifier(node, &topic::WAKE_LEDGER, 0)?;
    let r = Reading { sink: 0, seq: 1, bytes: 1, produced_at: 0.0, ..Reading::default() };
    let verdict = match deliver(&deliver_client, &wake_ledger, &woken, 0, &[r], &[0]) {
        Some(a) => format!("status {}, accepted {}", a.status, a.accepted),
        None => "no answer".into(),
    };
    report.cases.push(("delivery-as-uav", verdict));
    report.sent = report.cases.len() as u32;
    // Kept for the process's life (the caller waits on stdin): a sample
    // goes with its publisher, and the supervisor reads at its tick.
    std::mem::forget((telemetry, readiness, beats));
    Ok(report)
}

/// Bytes from a sample's iceoryx2 header to its user header: a pub-sub
/// header is the node id (16 bytes), the publisher's id (16), the number of
/// elements and the payload's offset (8 each); a request's has a client
/// id, a channel and a request id in place of the publisher's (64 in all).
const PUBSUB_HEADER: usize = 48;
const REQUEST_HEADER: usize = 64;

/// Write `victim`'s node id over this process's own (`own`) in the
/// iceoryx2 header of the sample whose user header is at `user_header`,
/// `header_len` bytes after the header's start: what the API never lets a
/// sender do, and one write in its own loaned chunk does. (Writing the pid
/// alone, the id's third word, is believed by a receiver once: the id then
/// names no node, and iceoryx2 drops the connection as a dead node's.)
/// Checked first: the place must hold `own`.
fn spoof_node(
    user_header: *mut u8,
    header_len: usize,
    own: &UniqueNodeId,
    victim: &UniqueNodeId,
) -> Result<(), RogueError> {
    const ID: usize = std::mem::size_of::<UniqueNodeId>();
    #[allow(unsafe_code)]
    // SAFETY: the pointer comes from a live loan's `user_header_mut`; the
    // header it names starts `header_len` bytes before it in the same
    // chunk and begins with the sender's node id (iceoryx2 0.10's layout,
    // checked below by finding our own id there before anything is
    // written); both ids are plain bytes of the same type.
    unsafe {
        let at = user_header.sub(header_len);
        let mine = std::slice::from_raw_parts((own as *const UniqueNodeId).cast::<u8>(), ID);
        if std::slice::from_raw_parts(at, ID) != mine {
            return Err(RogueError::Unknown("the sample header's layout is not iceoryx2 0.10's".into()));
        }
        std::ptr::copy_nonoverlapping((victim as *const UniqueNodeId).cast::<u8>(), at, ID);
    }
    Ok(())
}

/// The node id of the run's node named `name` (`uav-0-0`).
fn node_id_of(config: &iceoryx2::config::Config, name: &str) -> Option<UniqueNodeId> {
    let mut found = None;
    let _ = Node::<ipc::Ipc>::list(config, |state| {
        if let NodeState::Alive(v) = &state {
            if v.details().as_ref().is_some_and(|d| d.name().as_str() == name) {
                found = Some(*v.id());
            }
        }
        CallbackProgression::Continue
    });
    found
}

/// `spoofed`: messages with a node id forged by a raw write, so that every
/// receiver's first filter (the sender's pid) takes them for the child
/// named: UAV 0's telemetry with seq 2^62 (which would make every later
/// genuine one look old), heartbeats of the ledger with seq 0 (never sent)
/// and 1 (its first again: a replay, which would keep a hung ledger
/// alive), and a delivery as UAV 0 of a
/// reading with a made-up MAC (the run's key is not on disk to seal one).
fn spoofed(
    node: &Node<ipc::Ipc>,
    dir: &RunDir,
    info: &RunInfo,
    config: &iceoryx2::config::Config,
) -> Result<RogueReport, RogueError> {
    let children = datamule_wire::rundir::ChildrenFile::read(dir)
        .ok_or_else(|| RogueError::Db("no children.json".into()))?
        .children;
    let who = |name: &str| {
        children
            .iter()
            .find(|c| c.name == name)
            .and_then(|c| Some((c.pid?, c.incarnation)))
            .ok_or_else(|| RogueError::Db(format!("no {name} running")))
    };
    let (uav, uav_inc) = who("uav-0")?;
    let (ledger, ledger_inc) = who("ledger")?;
    let node_of = |name: String| node_id_of(config, &name).ok_or_else(|| RogueError::Db(format!("no node {name}")));
    let uav_node = node_of(Member::uav(0).node_name(uav_inc))?;
    let ledger_node = node_of(Member::LEDGER.node_name(ledger_inc))?;
    let own = *node.id();
    let mut report = RogueReport::default();
    let clock = info.clock();
    let telemetry = connected(ipc::publisher(node, &topic::TELEMETRY, 0)?);
    let beats = connected(ipc::publisher(node, &topic::HEARTBEAT, 0)?);
    let wake_allocator = ipc::notifier(node, &topic::WAKE_ALLOCATOR, 0)?;
    let mut t = telemetry.loan_uninit().map_err(|e| IpcError::described("loan", topic::TELEMETRY.name, e))?;
    let pushed = Telemetry {
        header: Header { sim_time: clock.now(), ..header(1 << 62, uav_inc) },
        uav: 0,
        leg_from: NO_NODE,
        leg_to: NO_NODE,
        at: 0,
        last_collected: -1,
        at_time: clock.now(),
        ..Telemetry::default()
    };
    spoof_node((t.user_header_mut() as *mut ()).cast(), PUBSUB_HEADER, &own, &uav_node)?;
    let to = t.write_payload(pushed).send().map_err(|e| IpcError::described("send", topic::TELEMETRY.name, e))?;
    for seq in [0, 1] {
        let mut b = beats.loan_uninit().map_err(|e| IpcError::described("loan", topic::HEARTBEAT.name, e))?;
        spoof_node((b.user_header_mut() as *mut ()).cast(), PUBSUB_HEADER, &own, &ledger_node)?;
        let _ = b.write_payload(Heartbeat { header: header(seq, ledger_inc) }).send();
    }
    let _ = wake_allocator.notify();
    report.cases.push(("telemetry-seq-pushed", format!("sent as pid {uav} to {to} subscribers")));
    report.cases.push(("heartbeat-replayed", format!("seq 0 and 1 sent as pid {ledger}")));
    // A delivery as UAV 0: the ledger believes the node id, and the seal
    // (UAV 0's key, which the rogue does not have) stops it.
    let client = ipc::deliver_client(node)?;
    let wake = ipc::notifier(node, &topic::WAKE_LEDGER, 0)?;
    let woken = ipc::listener(node, &topic::WAKE_UAV, 0)?;
    let r = Reading { sink: 0, seq: 1, bytes: 1, produced_at: 0.0, mac: [0x5A; MAC_LEN], ..Reading::default() };
    let mut d = Delivery { header: header(1, uav_inc), uav: 0, base: 0, count: 1, ..Delivery::default() };
    d.readings[0] = r;
    let mut msg = client.loan_slice(1).map_err(|e| IpcError::described("loan", topic::DELIVER.name, e))?;
    msg.payload_mut()[0] = 7;
    *msg.user_header_mut() = d;
    spoof_node((msg.user_header_mut() as *mut Delivery).cast(), REQUEST_HEADER, &own, &uav_node)?;
    let pending = msg.send().map_err(|e| IpcError::described("send", topic::DELIVER.name, e))?;
    let _ = wake.notify();
    let deadline = Instant::now() + Duration::from_secs(5);
    let verdict = loop {
        if let Ok(Some(ack)) = pending.receive() {
            let a = *ack.payload();
            break format!("status {}, accepted {}, forged {}", a.status, a.accepted, a.forged);
        }
        if Instant::now() >= deadline {
            break "no answer".into();
        }
        let _ = woken.timed_wait(|_| {}, Duration::from_millis(100));
    };
    report.cases.push(("delivery-spoofed", verdict));
    // Kept for the process's life (the caller waits on stdin, then the
    // receivers have counted): a sample a receiver has not read yet goes
    // with its publisher, and the supervisor reads at its tick.
    std::mem::forget((telemetry, beats));
    report.sent = report.cases.len() as u32;
    Ok(report)
}

/// `squat`: SIGKILL the allocator and take its one publisher of UAV 0's
/// assignments before the replacement does (cleaning the dead node's port
/// itself, as the supervisor would), then hold it. The replacement must fail to start,
/// loudly. Returns once it holds the port (the caller then waits for its
/// standard input to close, keeping the port).
fn squat(node: &Node<ipc::Ipc>, dir: &RunDir, config: &iceoryx2::config::Config) -> Result<RogueReport, RogueError> {
    let pid = |dir: &RunDir| {
        datamule_wire::rundir::ChildrenFile::read(dir)
            .and_then(|f| f.children.into_iter().find(|c| c.name == "allocator"))
            .and_then(|c| c.pid)
    };
    let kill = |p: u32| {
        let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(p as i32), nix::sys::signal::Signal::SIGKILL);
    };
    let mut victim = pid(dir).ok_or_else(|| RogueError::Db("no allocator in children.json".into()))?;
    kill(victim);
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        // The dead allocator's node and port go first (as the supervisor
        // cleans them before its restart).
        ipc::remove_dead_nodes(config);
        match ipc::publisher(node, &topic::ASSIGNMENT, 0) {
            Ok(p) => {
                let mut report = RogueReport::default();
                report.cases.push(("squat", format!("holding the assignment publisher (killed {victim})")));
                // Kept for the process's life: the caller waits on stdin.
                std::mem::forget(p);
                return Ok(report);
            }
            Err(e) if Instant::now() >= deadline => return Err(e.into()),
            // Not dead yet, or a replacement was quicker (kill it too: the
            // race is the squatter's to win, so the test cannot flake).
            Err(_) => match pid(dir) {
                Some(p) if p != victim => {
                    victim = p;
                    kill(p);
                }
                _ => std::hint::spin_loop(),
            },
        }
    }
}

/// Send `msg` on instance `key` of `topic` if this process can make a
/// publisher there (`sent`), or say why it cannot (`port refused (...)`).
fn send_if_port<T: std::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<ipc::Ipc>,
    topic: &Topic<Msg<T>>,
    key: usize,
    msg: T,
) -> String {
    match ipc::publisher(node, topic, key) {
        Ok(p) => {
            let _ = connected(p).send_copy(msg);
            "sent".into()
        }
        Err(e) => format!("port refused ({:?})", e.source),
    }
}

/// Send one delivery (`readings` over `slice`) as UAV `uav`; the ack, if
/// one comes within 5 s. `woken`: a listener on UAV 0's wake-up, which the
/// ledger notifies after it answers a delivery naming UAV 0 (the real UAV 0
/// is woken too and finds nothing for it).
fn deliver(
    client: &ipc::DeliverClient,
    wake: &ipc::Notifier,
    woken: &ipc::Listener,
    uav: u32,
    readings: &[Reading],
    slice: &[u8],
) -> Option<DeliveryAck> {
    let mut d = Delivery { header: header(1, 0), uav, base: 0, count: readings.len() as u32, ..Delivery::default() };
    d.readings[..readings.len()].copy_from_slice(readings);
    let mut msg = client.loan_slice(slice.len().max(1)).ok()?;
    msg.payload_mut()[..slice.len()].copy_from_slice(slice);
    *msg.user_header_mut() = d;
    let pending = msg.send().ok()?;
    let _ = wake.notify();
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        if let Ok(Some(ack)) = pending.receive() {
            return Some(*ack.payload());
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return None;
        }
        // Another UAV's answer wakes nobody here: the wait is bounded.
        let _ = woken.timed_wait(|_| {}, left.min(Duration::from_millis(100)));
    }
}

fn deliveries(node: &Node<ipc::Ipc>, dir: &RunDir) -> Result<RogueReport, RogueError> {
    let db_err = |e: rusqlite::Error| RogueError::Db(e.to_string());
    let info = dir.read_info()?;
    let (scenario, _) = dir.scenario(&info)?;
    let sinks = &scenario.problem.sinks;
    let index = |id: &str| sinks.iter().position(|s| s.id == id).map(|i| i as u32);
    // A real reading the ledger holds.
    let ledger = rusqlite::Connection::open_with_flags(dir.ledger_db(), rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
        .map_err(db_err)?;
    let (sink_id, seq, produced_at, payload, mac): (String, i64, f64, Vec<u8>, Vec<u8>) = ledger
        .query_row("SELECT sink, seq, produced_at, payload, mac FROM readings ORDER BY seq LIMIT 1", [], |r| {
            Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?, r.get(4)?))
        })
        .map_err(db_err)?;
    let sink = index(&sink_id).ok_or_else(|| RogueError::Db(format!("no sink {sink_id}")))?;
    let mut real = Reading { sink, seq: seq as u64, produced_at, bytes: payload.len() as u32, ..Reading::default() };
    real.mac.copy_from_slice(&mac[..MAC_LEN.min(mac.len())]);
    // A reading still in a sink's buffer, not in the ledger.
    let (b_sink, b_seq, b_at, b_bytes) = (0..info.sink_procs)
        .find_map(|k| {
            let db = rusqlite::Connection::open_with_flags(dir.sink_db(k), rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
                .ok()?;
            db.query_row("SELECT sink, seq, produced_at, bytes FROM buffer ORDER BY seq DESC LIMIT 1", [], |r| {
                Ok((r.get::<_, u32>(0)?, r.get::<_, i64>(1)?, r.get::<_, f64>(2)?, r.get::<_, u32>(3)?))
            })
            .ok()
        })
        .ok_or_else(|| RogueError::Db("no buffered reading".into()))?;
    let client = ipc::deliver_client(node)?;
    let wake = ipc::notifier(node, &topic::WAKE_LEDGER, 0)?;
    let woken = ipc::listener(node, &topic::WAKE_UAV, 0)?;
    let mut flipped = payload.clone();
    if let Some(b) = flipped.first_mut() {
        *b ^= 1;
    }
    let forged = Reading { seq: real.seq + 1_000_000, mac: [0xAB; MAC_LEN], ..real };
    let truncated = Reading { bytes: real.bytes + 1, ..real };
    let stolen = Reading {
        sink: b_sink,
        seq: b_seq as u64,
        produced_at: b_at,
        bytes: b_bytes,
        mac: [0x5A; MAC_LEN],
        ..Reading::default()
    };
    let cases: [(&'static str, Reading, Vec<u8>); 5] = [
        ("forged", forged, payload.clone()),
        ("replayed", real, payload.clone()),
        ("truncated", truncated, payload.clone()),
        ("bit-flipped", real, flipped),
        ("stolen", stolen, vec![0; b_bytes as usize]),
    ];
    let mut report = RogueReport::default();
    for (name, r, body) in cases {
        // UAV 0 is a real UAV: the ledger cannot tell the sender.
        if let Some(ack) = deliver(&client, &wake, &woken, 0, &[r], &body) {
            report.acks.push((name, ack));
        }
        report.sent += 1;
    }
    Ok(report)
}
