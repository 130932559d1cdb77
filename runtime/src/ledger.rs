//! The base stations' ledger process (`datamule ledger`).
//!
//! It answers deliveries (request-response): each batch is committed to
//! SQLite on disk in one transaction before the ack goes out, so an acked
//! reading survives the ledger's death. The key (sink, seq) makes a repeated
//! delivery harmless: it is counted as a duplicate, never stored twice.
//! Malformed readings (unknown sink, seq 0, non-finite time) are counted and
//! dropped. It publishes per-sink delivered watermarks (every reading up to
//! `upto` is in the ledger) after each commit and periodically, so sinks can
//! free their copies; a restarted ledger recomputes them from the table.
//!
//! SQLite runs in WAL mode with `synchronous = NORMAL`: a commit survives
//! the death of any process; a power failure may lose the last commits.

use std::collections::{BTreeSet, HashMap};
use std::time::Duration;

use iceoryx2::prelude::*;
use rusqlite::{params, Connection};
use thiserror::Error;

use crate::abi::ledger_to_sink::Watermarks;
use crate::abi::supervisor_to_all::Control;
use crate::abi::uav_to_ledger::{Delivery, DeliveryAck};
use crate::abi::{Header, WATERMARK_CHUNK};
use crate::ipc::{self, IpcError};
use crate::rundir::{RunDir, RunDirError};

/// Watermarks are republished this often even without deliveries.
const WATERMARK_PERIOD: Duration = Duration::from_millis(500);

#[derive(Debug, Error)]
pub enum LedgerRunError {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("ledger database {path}: {source}")]
    Db { path: String, source: rusqlite::Error },
}

/// Open (or create) the ledger database with its schema.
pub fn open_db(path: &std::path::Path) -> Result<Connection, rusqlite::Error> {
    let db = Connection::open(path)?;
    db.pragma_update(None, "journal_mode", "WAL")?;
    db.pragma_update(None, "synchronous", "NORMAL")?;
    db.execute_batch(
        "CREATE TABLE IF NOT EXISTS readings (
             sink TEXT NOT NULL, seq INTEGER NOT NULL, produced_at REAL NOT NULL,
             delivered_at REAL NOT NULL, uav TEXT NOT NULL, base TEXT NOT NULL,
             PRIMARY KEY (sink, seq));
         CREATE TABLE IF NOT EXISTS counters (name TEXT PRIMARY KEY, value INTEGER NOT NULL);",
    )?;
    Ok(db)
}

/// Per-sink contiguous delivered prefix.
#[derive(Debug, Default)]
struct Mark {
    upto: u64,
    above: BTreeSet<u64>,
}

impl Mark {
    fn add(&mut self, seq: u64) {
        if seq <= self.upto {
            return;
        }
        self.above.insert(seq);
        while self.above.remove(&(self.upto + 1)) {
            self.upto += 1;
        }
    }
}

/// Run the ledger until SIGTERM.
pub fn run(dir: &RunDir, incarnation: u32) -> Result<(), LedgerRunError> {
    let info = dir.read_info()?;
    let (scenario, _) = dir.scenario(&info)?;
    let p = &scenario.problem;
    let path = dir.ledger_db();
    let db_err = |source| LedgerRunError::Db { path: path.display().to_string(), source };
    let db = open_db(&path).map_err(db_err)?;
    let sink_index: HashMap<&str, usize> = p.sinks.iter().enumerate().map(|(i, s)| (s.id.as_str(), i)).collect();
    let mut marks: Vec<Mark> = (0..p.sinks.len()).map(|_| Mark::default()).collect();
    {
        let mut stmt = db.prepare("SELECT sink, seq FROM readings ORDER BY sink, seq").map_err(db_err)?;
        let rows = stmt.query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, u64>(1)?))).map_err(db_err)?;
        for row in rows {
            let (sink, seq) = row.map_err(db_err)?;
            if let Some(&i) = sink_index.get(sink.as_str()) {
                marks[i].add(seq);
            }
        }
    }

    let config = ipc::run_config(&info.prefix)?;
    let node = ipc::node(&config, &format!("ledger-{incarnation}"))?;
    let deliver = ipc::open_rr::<Delivery, DeliveryAck>(&node, ipc::DELIVER)?;
    let server = deliver.server_builder().create().map_err(|e| IpcError {
        action: "serve",
        service: ipc::DELIVER.into(),
        detail: format!("{e:?}"),
    })?;
    let wm = ipc::open_pubsub::<Watermarks>(&node, ipc::WATERMARK)?;
    let control = ipc::subscriber(&ipc::open_pubsub::<Control>(&node, ipc::CONTROL)?, ipc::CONTROL)?;
    let wake = ipc::listener(&node, ipc::WAKE_LEDGER)?;
    println!("{}", crate::READY_LINE);
    let Some(start) = ipc::await_start(&node, &control, &wake) else { return Ok(()) };
    let clock = crate::clock::SimClock { epoch_ns: start.epoch_ns, scale: start.scale };
    let mut ledger = Ledger {
        db,
        problem: p,
        marks,
        stamp: crate::clock::Stamper::new(0, incarnation, clock),
        clock,
        wm_pub: ipc::publisher(&wm, ipc::WATERMARK)?,
        uav_wakes: HashMap::new(),
    };
    let waitset = WaitSetBuilder::new().create::<ipc::Ipc>().map_err(|e| ipc::wait_error(&e))?;
    let wake_guard = waitset.attach_notification(&wake).map_err(|e| ipc::wait_error(&e))?;
    let tick = waitset.attach_interval(WATERMARK_PERIOD).map_err(|e| ipc::wait_error(&e))?;
    ledger.publish_marks();
    let on_event = |id: WaitSetAttachmentId<ipc::Ipc>| {
        if id.has_event_from(&wake_guard) {
            let _ = wake.try_wait(|_| {});
        }
        if id.has_event_from(&tick) {
            ledger.publish_marks();
        }
        ledger.serve(&node, &server);
        CallbackProgression::Continue
    };
    Ok(ipc::dispatch_until_stopped(&node, &waitset, on_event)?)
}

type Server = iceoryx2::port::server::Server<ipc::Ipc, Delivery, (), DeliveryAck, ()>;

struct Ledger<'a> {
    db: Connection,
    problem: &'a datamule_planner::Problem,
    marks: Vec<Mark>,
    stamp: crate::clock::Stamper,
    clock: crate::clock::SimClock,
    wm_pub: iceoryx2::port::publisher::Publisher<ipc::Ipc, Watermarks, ()>,
    uav_wakes: HashMap<usize, iceoryx2::port::notifier::Notifier<ipc::Ipc>>,
}

impl Ledger<'_> {
    fn header(&mut self) -> Header {
        self.stamp.stamp()
    }

    fn publish_marks(&mut self) {
        let n = self.marks.len();
        for start in (0..n.max(1)).step_by(WATERMARK_CHUNK) {
            let end = (start + WATERMARK_CHUNK).min(n);
            let mut w = Watermarks { header: self.header(), count: (end - start) as u32, ..Watermarks::default() };
            for (k, i) in (start..end).enumerate() {
                w.sink[k] = i as u32;
                w.upto[k] = self.marks[i].upto;
            }
            let _ = self.wm_pub.send_copy(w);
        }
    }

    fn serve(&mut self, node: &Node<ipc::Ipc>, server: &Server) {
        let mut committed_any = false;
        while let Ok(Some(req)) = server.receive() {
            let d: &Delivery = req.payload();
            let ack = match commit(&self.db, self.problem, d, self.clock.now()) {
                Ok((ack, stored)) => {
                    for (sink, s) in stored {
                        self.marks[sink].add(s);
                    }
                    committed_any = true;
                    ack
                }
                Err(e) => {
                    eprintln!("ledger: commit failed, delivery not acked: {e}");
                    DeliveryAck { status: 1, ..DeliveryAck::default() }
                }
            };
            let ack = DeliveryAck { header: self.header(), ..ack };
            let _ = req.send_copy(ack);
            let uav = d.uav as usize;
            if uav < self.problem.uavs.len() {
                if let std::collections::hash_map::Entry::Vacant(e) = self.uav_wakes.entry(uav) {
                    match ipc::notifier(node, &ipc::wake_uav(uav)) {
                        Ok(n) => {
                            e.insert(n);
                        }
                        Err(err) => eprintln!("ledger: {err}"),
                    }
                }
                if let Some(n) = self.uav_wakes.get(&uav) {
                    let _ = n.notify();
                }
            }
        }
        if committed_any {
            self.publish_marks();
        }
    }
}

/// Commit one delivery; returns the ack and the (sink, seq) newly stored.
fn commit(
    db: &Connection,
    p: &datamule_planner::Problem,
    d: &Delivery,
    now: f64,
) -> Result<(DeliveryAck, Vec<(usize, u64)>), rusqlite::Error> {
    let uav = p.uavs.get(d.uav as usize).map_or("?", |u| u.id.as_str());
    let base = p.bases.get(d.base as usize).map_or("?", |b| b.id.as_str());
    let mut ack = DeliveryAck::default();
    let mut stored = Vec::new();
    let tx = db.unchecked_transaction()?;
    {
        let mut ins = tx.prepare_cached(
            "INSERT OR IGNORE INTO readings (sink, seq, produced_at, delivered_at, uav, base) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
        )?;
        let n = (d.count as usize).min(d.readings.len());
        for r in &d.readings[..n] {
            let Some(sink) = p.sinks.get(r.sink as usize) else {
                ack.rejected += 1;
                continue;
            };
            // Nothing is produced in the future: sinks and ledger share the
            // run's clock.
            let from_the_future = r.produced_at > now + 1e-6;
            if r.seq == 0 || !r.produced_at.is_finite() || from_the_future || d.uav as usize >= p.uavs.len() {
                ack.rejected += 1;
                continue;
            }
            if ins.execute(params![sink.id, r.seq as i64, r.produced_at, now, uav, base])? == 1 {
                ack.accepted += 1;
                stored.push((r.sink as usize, r.seq));
            } else {
                ack.duplicates += 1;
            }
        }
        for (name, v) in [("duplicates", ack.duplicates), ("rejected", ack.rejected)] {
            if v > 0 {
                tx.execute(
                    "INSERT INTO counters (name, value) VALUES (?1, ?2) ON CONFLICT(name) DO UPDATE SET value = value + ?2",
                    params![name, v],
                )?;
            }
        }
    }
    tx.commit()?;
    Ok((ack, stored))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watermark_is_the_contiguous_prefix() {
        let mut m = Mark::default();
        for s in [2, 3, 5] {
            m.add(s);
        }
        assert_eq!(m.upto, 0);
        m.add(1);
        assert_eq!(m.upto, 3);
        m.add(4);
        assert_eq!(m.upto, 5);
        m.add(2);
        assert_eq!(m.upto, 5);
    }
}
