//! A rogue process for the tests of bad messages (`datamule-rogue --run-dir
//! DIR --attack messages|abi`): it opens a live run's services and sends what no well-behaved process
//! would, so the receivers' counting and dropping can be checked. Or it
//! tries to connect with another ABI version's layout, which must be
//! refused at connect.
//!
//! Messages sent by `messages`:
//! - telemetry for an unknown UAV, with NaN positions, and a replay
//!   (incarnation 0, sequence 1) of UAV 0;
//! - readiness of an unknown sink;
//! - assignments from a past epoch and with unknown sinks, to UAV 0;
//! - a delivery with an unknown sink, seq 0, NaN and future production
//!   times, and one from an unknown UAV;
//! - a watermark beyond anything produced.
//!
//! Deliveries sent by `deliveries` (well-formed requests, from a process
//! that is not the run's UAV and has no key), built from a real reading the
//! ledger already holds (`ledger.sqlite`) and one a sink still buffers:
//! - `forged`: a reading of a real sink, far ahead of its production, with
//!   a made-up payload and MAC;
//! - `replayed`: the delivered reading, sent again byte for byte;
//! - `truncated`: the delivered reading with its payload cut short;
//! - `bit-flipped`: the delivered reading with one payload bit flipped;
//! - `stolen`: a reading still in its sink's buffer, with the wrong MAC
//!   (a delivery the ledger would let free the sink's copy).

use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use datamule_wire::abi::allocator_to_uav::{Assignment, Stop};
use datamule_wire::abi::ledger_to_sink::Watermarks;
use datamule_wire::abi::sink_to_allocator::Readiness;
use datamule_wire::abi::uav_to_allocator::Telemetry;
use datamule_wire::abi::uav_to_ledger::{Delivery, DeliveryAck};
use datamule_wire::abi::{Header, Reading, MAC_LEN, NO_NODE};
use datamule_wire::clock::wall_ns;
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
    /// The ledger's answer to the bad deliveries: (accepted, rejected).
    pub ledger_ack: Option<(u32, u32)>,
    /// `deliveries`: each case and the ledger's ack.
    pub acks: Vec<(&'static str, DeliveryAck)>,
}

/// Why a rogue could not do its work.
#[derive(Debug, thiserror::Error)]
pub enum RogueError {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("unknown attack `{0}` (messages, deliveries or abi)")]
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
    Header { sender: 0, incarnation, seq, sim_time: 0.0, wall_ns: wall_ns() }
}

/// Attack a live run.
pub fn attack(dir: &RunDir, kind: &str) -> Result<RogueReport, RogueError> {
    let info = dir.read_info()?;
    let config = ipc::run_config(&info.prefix)?;
    let node = ipc::node(&config, "rogue")?;
    match kind {
        "abi" => {
            ipc::open_pubsub::<TelemetryV0>(&node, ipc::TELEMETRY)?;
            Ok(RogueReport::default())
        }
        "messages" => messages(&node, &info),
        "deliveries" => deliveries(&node, dir),
        other => Err(RogueError::Unknown(other.to_owned())),
    }
}

fn messages(node: &Node<ipc::Ipc>, info: &RunInfo) -> Result<RogueReport, RogueError> {
    let mut report = RogueReport::default();
    let big = u64::MAX / 2;
    let telemetry = connected(ipc::publisher(&ipc::open_pubsub::<Telemetry>(node, ipc::TELEMETRY)?, ipc::TELEMETRY)?);
    let base = Telemetry { leg_from: NO_NODE, leg_to: NO_NODE, at: 0, last_collected: -1, ..Telemetry::default() };
    for t in [
        Telemetry { header: header(big, u32::MAX), uav: 99, ..base },
        Telemetry { header: header(big, u32::MAX), uav: 0, pos: [f64::NAN, 0.0, 0.0], ..base },
        Telemetry { header: header(1, 0), uav: 0, ..base },
    ] {
        let _ = telemetry.send_copy(t);
        report.sent += 1;
    }
    let readiness = connected(ipc::publisher(&ipc::open_pubsub::<Readiness>(node, ipc::READINESS)?, ipc::READINESS)?);
    let _ = readiness.send_copy(Readiness { header: header(big, u32::MAX), sink: 9_999, ..Readiness::default() });
    report.sent += 1;
    let assignment =
        connected(ipc::publisher(&ipc::open_pubsub::<Assignment>(node, ipc::ASSIGNMENT)?, ipc::ASSIGNMENT)?);
    let mut past = Assignment { header: header(1, 0), epoch: 1, uav: 0, ..Assignment::default() };
    let _ = assignment.send_copy(past);
    past.epoch = big;
    past.n_stops = 1;
    past.n_collect = 1;
    past.path[0] = Stop { node: 9_999, action: 1, ..Stop::default() };
    let _ = assignment.send_copy(past);
    report.sent += 2;
    let watermark = connected(ipc::publisher(&ipc::open_pubsub::<Watermarks>(node, ipc::WATERMARK)?, ipc::WATERMARK)?);
    let mut w = Watermarks { header: header(big, u32::MAX), count: 1, ..Watermarks::default() };
    w.upto[0] = big;
    let _ = watermark.send_copy(w);
    report.sent += 1;
    // Wake everyone so the bad messages are read at once.
    for name in
        [ipc::WAKE_ALLOCATOR.to_owned(), ipc::wake_uav(0)].into_iter().chain((0..info.sink_procs).map(ipc::wake_sinks))
    {
        if let Ok(n) = ipc::notifier(node, &name) {
            let _ = n.notify();
        }
    }
    // Bad deliveries, and the ledger's verdict.
    let client = ipc::deliver_client(node)?;
    let wake_ledger = ipc::notifier(node, ipc::WAKE_LEDGER)?;
    let woken = ipc::listener(node, &ipc::wake_uav(0))?;
    let bad = [
        Reading { sink: 9_999, seq: 1, bytes: 1, ..Reading::default() },
        Reading { sink: 0, seq: 0, bytes: 1, ..Reading::default() },
        Reading { sink: 0, seq: big, produced_at: f64::NAN, bytes: 1, ..Reading::default() },
        Reading { sink: 0, seq: big, produced_at: 1e12, bytes: 1, ..Reading::default() },
    ];
    let mut totals = (0, 0);
    for (uav, n) in [(0u32, bad.len()), (99, 1)] {
        if let Some(ack) = deliver(&client, &wake_ledger, &woken, uav, &bad[..n], &[0]) {
            totals.0 += ack.accepted;
            totals.1 += ack.rejected;
        }
        report.sent += 1;
    }
    report.ledger_ack = Some(totals);
    // Stay a moment: receivers that read on their next tick (the sinks read
    // watermarks every 100 ms) find the samples while the publisher lives.
    std::thread::sleep(Duration::from_millis(500));
    Ok(report)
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
    let wake = ipc::notifier(node, ipc::WAKE_LEDGER)?;
    let woken = ipc::listener(node, &ipc::wake_uav(0))?;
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
