//! The sink-cluster process (`datamule sink --index K`): hosts sinks
//! `K * per .. (K + 1) * per`, produces their readings into a bounded
//! buffer, publishes readiness, and hands readings to a visiting UAV
//! (request-response), keeping its own copy until the ledger's watermark
//! passes it.
//!
//! The buffer is durable (SQLite in the run directory), so a killed sink
//! process restarts with every reading it had: production is a function of
//! scenario time (reading n of a sink is produced at n / rate minutes), and
//! a restarted process first produces what came due while it was down. A
//! reading handed to a UAV and not in the ledger after the hand-over lease
//! is handed out again (the UAV may have died); the ledger's key makes the
//! repeat harmless. Overflow drops the oldest reading and counts it.

use std::collections::HashMap;
use std::path::Path;
use std::time::Duration;

use datamule_runtime::abi::ledger_to_sink::Watermarks;
use datamule_runtime::abi::sink_to_allocator::Readiness;
use datamule_runtime::abi::supervisor_to_all::{Control, Phase};
use datamule_runtime::abi::uav_to_sink::{CollectBatch, CollectRequest};
use datamule_runtime::abi::{Header, Reading, MAX_BATCH};
use datamule_runtime::clock::SimClock;
use datamule_runtime::ipc::{self, IpcError, MAX_COLLECT_BATCHES};
use datamule_runtime::rundir::{RunDir, RunDirError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use rusqlite::{params, Connection};
use thiserror::Error;

/// Production, watermarks and periodic readiness run at this tick.
const TICK: Duration = Duration::from_millis(100);
/// Readiness of every hosted sink is republished this often.
const READINESS_PERIOD_TICKS: u32 = 10;

#[derive(Debug, Error)]
pub enum SinkRunError {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("sink buffer {path}: {source}")]
    Db { path: String, source: rusqlite::Error },
}

/// One hosted sink's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counters {
    pub produced: u64,
    pub dropped: u64,
    pub last_collected_at: f64,
    pub last_collected_by: i32,
}

/// The durable buffer of one sink process.
#[derive(Debug)]
pub struct SinkStore {
    db: Connection,
    pub capacity: usize,
    pub counters: HashMap<u32, Counters>,
}

impl SinkStore {
    /// Open the store and load the counters of `sinks`.
    pub fn open(path: &Path, sinks: &[u32], capacity: usize) -> Result<Self, rusqlite::Error> {
        let db = Connection::open(path)?;
        db.pragma_update(None, "journal_mode", "WAL")?;
        db.pragma_update(None, "synchronous", "NORMAL")?;
        db.execute_batch(
            "CREATE TABLE IF NOT EXISTS buffer (sink INTEGER NOT NULL, seq INTEGER NOT NULL,
                 produced_at REAL NOT NULL, bytes INTEGER NOT NULL, handed_at REAL,
                 PRIMARY KEY (sink, seq));
             CREATE TABLE IF NOT EXISTS counters (sink INTEGER PRIMARY KEY, produced INTEGER NOT NULL,
                 dropped INTEGER NOT NULL, last_collected_at REAL NOT NULL, last_collected_by INTEGER NOT NULL);
             CREATE TABLE IF NOT EXISTS dropped (sink INTEGER NOT NULL, seq INTEGER NOT NULL, PRIMARY KEY (sink, seq));",
        )?;
        let mut counters = HashMap::new();
        for &s in sinks {
            db.execute("INSERT OR IGNORE INTO counters VALUES (?1, 0, 0, -1.0, -1)", params![s])?;
            let c = db.query_row(
                "SELECT produced, dropped, last_collected_at, last_collected_by FROM counters WHERE sink = ?1",
                params![s],
                |r| {
                    Ok(Counters {
                        produced: r.get(0)?,
                        dropped: r.get(1)?,
                        last_collected_at: r.get(2)?,
                        last_collected_by: r.get(3)?,
                    })
                },
            )?;
            counters.insert(s, c);
        }
        Ok(SinkStore { db, capacity, counters })
    }

    /// Produce every reading of `sink` due by `now` (reading n at n / rate).
    /// Returns how many were produced.
    pub fn produce(&mut self, sink: u32, now: f64, rate: f64, bytes: u32) -> Result<u64, rusqlite::Error> {
        let c = self.counters.get(&sink).copied().unwrap_or_default();
        let due = (now * rate).floor().max(0.0) as u64;
        if due <= c.produced {
            return Ok(0);
        }
        let tx = self.db.unchecked_transaction()?;
        let mut dropped = c.dropped;
        {
            let mut ins = tx.prepare_cached("INSERT OR IGNORE INTO buffer VALUES (?1, ?2, ?3, ?4, NULL)")?;
            for seq in c.produced + 1..=due {
                ins.execute(params![sink, seq as i64, seq as f64 / rate, bytes])?;
            }
            let held: i64 = tx.query_row("SELECT COUNT(*) FROM buffer WHERE sink = ?1", params![sink], |r| r.get(0))?;
            let over = held - self.capacity as i64;
            if over > 0 {
                tx.execute(
                    "INSERT OR IGNORE INTO dropped SELECT sink, seq FROM buffer WHERE sink = ?1 ORDER BY seq LIMIT ?2",
                    params![sink, over],
                )?;
                tx.execute(
                    "DELETE FROM buffer WHERE sink = ?1 AND seq IN (SELECT seq FROM buffer WHERE sink = ?1 ORDER BY seq LIMIT ?2)",
                    params![sink, over],
                )?;
                dropped += over as u64;
            }
            tx.execute(
                "UPDATE counters SET produced = ?2, dropped = ?3 WHERE sink = ?1",
                params![sink, due as i64, dropped as i64],
            )?;
        }
        tx.commit()?;
        let entry = self.counters.entry(sink).or_default();
        entry.produced = due;
        entry.dropped = dropped;
        Ok(due - c.produced)
    }

    /// Free readings at or below the ledger's watermark.
    pub fn release(&mut self, sink: u32, upto: u64) -> Result<usize, rusqlite::Error> {
        self.db.execute("DELETE FROM buffer WHERE sink = ?1 AND seq <= ?2", params![sink, upto as i64])
    }

    /// Hand readings to a UAV: those never handed, or handed longer ago
    /// than the lease; at most `max_bytes` and `limit` of them.
    pub fn hand_over(
        &mut self,
        sink: u32,
        uav: u32,
        now: f64,
        lease: f64,
        max_bytes: u64,
        limit: usize,
    ) -> Result<Vec<Reading>, rusqlite::Error> {
        let tx = self.db.unchecked_transaction()?;
        let mut out = Vec::new();
        {
            let mut q = tx.prepare_cached(
                "SELECT seq, produced_at, bytes FROM buffer WHERE sink = ?1 AND (handed_at IS NULL OR handed_at < ?2)
                 ORDER BY seq LIMIT ?3",
            )?;
            let rows = q.query_map(params![sink, now - lease, limit as i64], |r| {
                Ok(Reading {
                    sink,
                    seq: r.get::<_, i64>(0)? as u64,
                    produced_at: r.get(1)?,
                    bytes: r.get(2)?,
                    _reserved: 0,
                })
            })?;
            let mut total = 0u64;
            for r in rows {
                let r = r?;
                if total + r.bytes as u64 > max_bytes {
                    break;
                }
                total += r.bytes as u64;
                out.push(r);
            }
            let mut upd = tx.prepare_cached("UPDATE buffer SET handed_at = ?3 WHERE sink = ?1 AND seq = ?2")?;
            for r in &out {
                upd.execute(params![sink, r.seq as i64, now])?;
            }
            tx.execute(
                "UPDATE counters SET last_collected_at = ?2, last_collected_by = ?3 WHERE sink = ?1",
                params![sink, now, uav],
            )?;
        }
        tx.commit()?;
        let c = self.counters.entry(sink).or_default();
        c.last_collected_at = now;
        c.last_collected_by = uav as i32;
        Ok(out)
    }

    /// (pending not yet handed out, their bytes, held in all, oldest pending time).
    pub fn pending(&self, sink: u32, now: f64, lease: f64) -> Result<(u32, u64, u64, f64), rusqlite::Error> {
        let (n, bytes, oldest): (i64, i64, Option<f64>) = self.db.query_row(
            "SELECT COUNT(*), COALESCE(SUM(bytes), 0), MIN(produced_at) FROM buffer
             WHERE sink = ?1 AND (handed_at IS NULL OR handed_at < ?2)",
            params![sink, now - lease],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
        )?;
        let held: i64 =
            self.db.query_row("SELECT COUNT(*) FROM buffer WHERE sink = ?1", params![sink], |r| r.get(0))?;
        Ok((n as u32, bytes as u64, held as u64, oldest.unwrap_or(f64::NAN)))
    }
}

type Server = iceoryx2::port::server::Server<ipc::Ipc, CollectRequest, (), CollectBatch, ()>;

struct Proc {
    sinks: Vec<u32>,
    store: SinkStore,
    clock: SimClock,
    lease: f64,
    rate: f64,
    bytes: u32,
    stamp: datamule_runtime::clock::Stamper,
    phase: Phase,
    readiness: iceoryx2::port::publisher::Publisher<ipc::Ipc, Readiness, ()>,
    wake_allocator: Notifier<ipc::Ipc>,
    uav_wakes: HashMap<u32, Notifier<ipc::Ipc>>,
    /// Malformed requests and watermarks, counted and dropped.
    dropped_messages: u64,
}

impl Proc {
    fn header(&mut self) -> Header {
        self.stamp.stamp()
    }

    fn publish(&mut self, sink: u32) -> Result<(), rusqlite::Error> {
        let now = self.clock.now();
        let (pending, pending_bytes, buffered, oldest) = self.store.pending(sink, now, self.lease)?;
        let c = self.store.counters.get(&sink).copied().unwrap_or_default();
        let r = Readiness {
            header: self.header(),
            sink,
            pending,
            pending_bytes,
            buffered,
            produced: c.produced,
            dropped: c.dropped,
            oldest_pending_at: oldest,
            last_collected_at: c.last_collected_at,
            last_collected_by: c.last_collected_by,
            _reserved: 0,
        };
        let _ = self.readiness.send_copy(r);
        Ok(())
    }

    fn tick(&mut self, marks: &[(u32, u64)], republish: bool) -> Result<(), rusqlite::Error> {
        let now = self.clock.now();
        for &(sink, upto) in marks {
            self.store.release(sink, upto)?;
        }
        for k in 0..self.sinks.len() {
            if self.phase == Phase::Run {
                self.store.produce(self.sinks[k], now, self.rate, self.bytes)?;
            }
        }
        // Production alone changes only the pending counts, which the
        // allocator uses for memory planning: they go out with the periodic
        // readiness, all sinks at once, with one wake-up. A hand-over goes
        // out at once (`serve`). Publishing on every production tick cost
        // 1,000 sinks ~10,000 messages a second (2 readings a scenario
        // minute at 10 minutes a second) and doubled the re-plan
        // latency (`datamule bench --only replan`).
        if republish {
            for k in 0..self.sinks.len() {
                self.publish(self.sinks[k])?;
            }
            let _ = self.wake_allocator.notify();
        }
        Ok(())
    }

    fn serve(&mut self, node: &Node<ipc::Ipc>, server: &Server) -> Result<(), rusqlite::Error> {
        while let Ok(Some(req)) = server.receive() {
            let r: CollectRequest = *req.payload();
            let header = self.header();
            if !self.sinks.contains(&r.sink) {
                self.dropped_messages += 1;
                let _ = req.send_copy(CollectBatch { header, sink: r.sink, status: 1, ..CollectBatch::default() });
                continue;
            }
            let now = self.clock.now();
            // Produce what came due since the last tick, so the UAV gets
            // every reading made before it asked.
            if self.phase == Phase::Run {
                self.store.produce(r.sink, now, self.rate, self.bytes)?;
            }
            let readings =
                self.store.hand_over(r.sink, r.uav, now, self.lease, r.max_bytes, MAX_BATCH * MAX_COLLECT_BATCHES)?;
            let chunks: Vec<&[Reading]> =
                if readings.is_empty() { vec![&[]] } else { readings.chunks(MAX_BATCH).collect() };
            let last = chunks.len() - 1;
            for (i, chunk) in chunks.into_iter().enumerate() {
                let mut b = CollectBatch {
                    header: self.header(),
                    sink: r.sink,
                    count: chunk.len() as u32,
                    more: u32::from(i < last),
                    ..CollectBatch::default()
                };
                b.readings[..chunk.len()].copy_from_slice(chunk);
                let _ = req.send_copy(b);
            }
            drop(req);
            if let std::collections::hash_map::Entry::Vacant(e) = self.uav_wakes.entry(r.uav) {
                if let Ok(n) = ipc::notifier(node, &ipc::wake_uav(r.uav as usize)) {
                    e.insert(n);
                }
            }
            if let Some(n) = self.uav_wakes.get(&r.uav) {
                let _ = n.notify();
            }
            self.publish(r.sink)?;
            // A hand-over re-plans: wake the allocator at once.
            let _ = self.wake_allocator.notify();
        }
        Ok(())
    }
}

/// Run sink process `index` until SIGTERM.
pub fn run(dir: &RunDir, index: usize, incarnation: u32) -> Result<(), SinkRunError> {
    let info = dir.read_info()?;
    let (scenario, cfg) = dir.scenario(&info)?;
    let p = &scenario.problem;
    let per = cfg.sinks_per_process;
    let sinks: Vec<u32> = (index * per..((index + 1) * per).min(p.sinks.len())).map(|s| s as u32).collect();
    let path = dir.sink_db(index);
    let db_err = |source| SinkRunError::Db { path: path.display().to_string(), source };
    let store = SinkStore::open(&path, &sinks, cfg.buffer_capacity).map_err(db_err)?;
    let config = ipc::run_config(&info.prefix)?;
    let node = ipc::node(&config, &format!("sinks-{index}-{incarnation}"))?;
    let collect = ipc::open_rr::<CollectRequest, CollectBatch>(&node, &ipc::collect_service(index))?;
    let server = collect.server_builder().create().map_err(|e| IpcError {
        action: "serve",
        service: ipc::collect_service(index),
        detail: format!("{e:?}"),
    })?;
    let watermarks = ipc::subscriber(&ipc::open_pubsub::<Watermarks>(&node, ipc::WATERMARK)?, ipc::WATERMARK)?;
    let control = ipc::subscriber(&ipc::open_pubsub::<Control>(&node, ipc::CONTROL)?, ipc::CONTROL)?;
    let readiness = ipc::publisher(&ipc::open_pubsub::<Readiness>(&node, ipc::READINESS)?, ipc::READINESS)?;
    let wake = ipc::listener(&node, &ipc::wake_sinks(index))?;
    println!("{}", datamule_runtime::READY_LINE);
    let Some(start) = ipc::await_start(&node, &control, &wake) else { return Ok(()) };
    let mut proc = Proc {
        sinks,
        store,
        clock: SimClock { epoch_ns: start.epoch_ns, scale: start.scale },
        lease: info.handover_lease_min,
        rate: cfg.readings_per_min,
        bytes: cfg.reading_bytes,
        stamp: datamule_runtime::clock::Stamper::new(
            index as u32,
            incarnation,
            SimClock { epoch_ns: start.epoch_ns, scale: start.scale },
        ),
        phase: if start.phase == Phase::Drain as u32 { Phase::Drain } else { Phase::Run },
        readiness,
        wake_allocator: ipc::notifier(&node, ipc::WAKE_ALLOCATOR)?,
        uav_wakes: HashMap::new(),
        dropped_messages: 0,
    };
    let waitset = WaitSetBuilder::new().create::<ipc::Ipc>().map_err(|e| ipc::wait_error(&e))?;
    let wake_guard = waitset.attach_notification(&wake).map_err(|e| ipc::wait_error(&e))?;
    let tick = waitset.attach_interval(TICK).map_err(|e| ipc::wait_error(&e))?;
    proc.tick(&[], true).map_err(db_err)?;
    let mut ticks = 0u32;
    let mut failure: Option<rusqlite::Error> = None;
    let mut on_event = |id: WaitSetAttachmentId<ipc::Ipc>| {
        if id.has_event_from(&wake_guard) {
            let _ = wake.try_wait(|_| {});
        }
        let result = (|| {
            proc.serve(&node, &server)?;
            if id.has_event_from(&tick) {
                while let Ok(Some(c)) = control.receive() {
                    proc.phase = if c.payload().phase == Phase::Drain as u32 { Phase::Drain } else { Phase::Run };
                }
                let mut marks = Vec::new();
                while let Ok(Some(w)) = watermarks.receive() {
                    let w: &Watermarks = w.payload();
                    let n = (w.count as usize).min(w.sink.len());
                    for k in 0..n {
                        let produced = proc.store.counters.get(&w.sink[k]).map(|c| c.produced);
                        match produced {
                            // A watermark past what was ever produced is a lie.
                            Some(p) if w.upto[k] > p => proc.dropped_messages += 1,
                            Some(_) => marks.push((w.sink[k], w.upto[k])),
                            None if w.sink[k] as usize >= p.sinks.len() => proc.dropped_messages += 1,
                            None => {}
                        }
                    }
                }
                ticks += 1;
                proc.tick(&marks, ticks % READINESS_PERIOD_TICKS == 0)?;
            }
            Ok::<(), rusqlite::Error>(())
        })();
        match result {
            Ok(()) => CallbackProgression::Continue,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        }
    };
    ipc::dispatch_until_stopped(&node, &waitset, &mut on_event)?;
    let _ = std::fs::write(dir.dropped_counter(&format!("sink-{index}")), proc.dropped_messages.to_string());
    match failure {
        Some(e) => Err(db_err(e)),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffer_produces_hands_over_releases_and_drops_oldest() {
        let dir = std::env::temp_dir().join(format!("datamule-sink-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.sqlite");
        let _ = std::fs::remove_file(&path);
        let mut st = SinkStore::open(&path, &[3], 5).unwrap();
        assert_eq!(st.produce(3, 2.0, 2.0, 10).unwrap(), 4);
        let got = st.hand_over(3, 1, 2.0, 1.0, u64::MAX, 100).unwrap();
        assert_eq!(got.iter().map(|r| r.seq).collect::<Vec<_>>(), vec![1, 2, 3, 4]);
        // Handed and within the lease: not handed again.
        assert!(st.hand_over(3, 2, 2.5, 1.0, u64::MAX, 100).unwrap().is_empty());
        // Past the lease: handed again (the first UAV may be dead).
        assert_eq!(st.hand_over(3, 2, 3.5, 1.0, u64::MAX, 100).unwrap().len(), 4);
        st.release(3, 2).unwrap();
        // 4 more due: 6 held > 5, the oldest (3) is dropped and counted.
        assert_eq!(st.produce(3, 4.0, 2.0, 10).unwrap(), 4);
        assert_eq!(st.counters[&3].dropped, 1);
        let (_, _, held, _) = st.pending(3, 4.0, 1.0).unwrap();
        assert_eq!(held, 5);
        // Durable: a reopened store has the same counters.
        drop(st);
        let st = SinkStore::open(&path, &[3], 5).unwrap();
        assert_eq!((st.counters[&3].produced, st.counters[&3].dropped), (8, 1));
    }
}
