//! The sink process's loop: production and watermarks at its tick,
//! readiness published, hand-overs answered.

use std::time::Duration;

use datamule_wire::abi::ledger_to_sink::Watermarks;
use datamule_wire::abi::sink_to_allocator::Readiness;
use datamule_wire::abi::supervisor_to_all::Phase;
use datamule_wire::abi::uav_to_sink::{CollectBatch, CollectRequest};
use datamule_wire::abi::{Header, Reading, MAX_BATCH};
use datamule_wire::child::{Child, ChildSetupError};
use datamule_wire::clock::{SimClock, Stamper};
use datamule_wire::ipc::{self, IpcError, Notifier, Publisher, Server, UavWakes, MAX_COLLECT_BATCHES};
use datamule_wire::rundir::RunDir;
use thiserror::Error;

use crate::store::SinkStore;

/// Production, watermarks and periodic readiness run at this tick.
const TICK: Duration = Duration::from_millis(100);
/// Readiness of every hosted sink is republished this often.
const READINESS_PERIOD_TICKS: u32 = 10;

/// Why a sink process stopped.
#[derive(Debug, Error)]
pub enum SinkRunError {
    #[error(transparent)]
    Setup(#[from] ChildSetupError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("sink buffer {path}: {source}")]
    Db { path: String, source: rusqlite::Error },
}

struct Proc {
    sinks: Vec<u32>,
    store: SinkStore,
    clock: SimClock,
    lease: f64,
    rate: f64,
    bytes: u32,
    stamp: Stamper,
    phase: Phase,
    readiness: Publisher<Readiness>,
    wake_allocator: Notifier,
    uav_wakes: UavWakes,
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
        self.store.release_all(marks)?;
        if self.phase == Phase::Run {
            self.store.produce_all(&self.sinks, now, self.rate, self.bytes)?;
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

    fn serve(&mut self, child: &Child, server: &Server<CollectRequest, CollectBatch>) -> Result<(), rusqlite::Error> {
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
            if let Err(e) = self.uav_wakes.notify(child.node(), r.uav as usize) {
                tracing::warn!("{e}");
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
    let child = Child::open(dir, &format!("sinks-{index}-{incarnation}"), &ipc::wake_sinks(index), incarnation)?;
    let p = &child.scenario.problem;
    let cfg = &child.cfg;
    let per = cfg.sinks_per_process;
    let sinks: Vec<u32> = (index * per..((index + 1) * per).min(p.sinks.len())).map(|s| s as u32).collect();
    let path = dir.sink_db(index);
    let db_err = |source| SinkRunError::Db { path: path.display().to_string(), source };
    let store = SinkStore::open(&path, &sinks, cfg.buffer_capacity).map_err(db_err)?;
    let node = child.node();
    let server = ipc::server::<CollectRequest, CollectBatch>(node, &ipc::collect_service(index))?;
    let watermarks = ipc::subscriber(&ipc::open_pubsub::<Watermarks>(node, ipc::WATERMARK)?, ipc::WATERMARK)?;
    let readiness = ipc::publisher(&ipc::open_pubsub::<Readiness>(node, ipc::READINESS)?, ipc::READINESS)?;
    let wake_allocator = ipc::notifier(node, ipc::WAKE_ALLOCATOR)?;
    let Some(start) = child.start() else { return Ok(()) };
    let mut proc = Proc {
        sinks,
        store,
        clock: start.clock,
        lease: child.info.handover_lease_min,
        rate: cfg.readings_per_min,
        bytes: cfg.reading_bytes,
        stamp: Stamper::new(index as u32, incarnation, start.clock),
        phase: start.phase,
        readiness,
        wake_allocator,
        uav_wakes: UavWakes::default(),
        dropped_messages: 0,
    };
    proc.tick(&[], true).map_err(db_err)?;
    let mut ticks = 0u32;
    let served = child.serve(TICK, |wake| -> Result<(), SinkRunError> {
        proc.serve(&child, &server).map_err(db_err)?;
        if wake.ticked {
            if let Some(phase) = child.phase_change() {
                proc.phase = phase;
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
            proc.tick(&marks, ticks % READINESS_PERIOD_TICKS == 0).map_err(db_err)?;
        }
        Ok(())
    });
    let _ = std::fs::write(dir.dropped_counter(&format!("sink-{index}")), proc.dropped_messages.to_string());
    served
}
