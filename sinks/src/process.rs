//! The sink process's loop: production and watermarks at its tick,
//! readiness published, hand-overs answered (what to answer and free is
//! [`crate::handover`]'s; here are the ports and the loans).

use std::collections::HashSet;
use std::time::Duration;

use datamule_abi::ledger_to_sink::Watermarks;
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::supervisor_to_all::Phase;
use datamule_abi::topic;
use datamule_abi::uav_to_sink::{CollectBatch, CollectRequest, STAGED};
use datamule_abi::{Header, ReadingKey, MAX_BATCH, MAX_BATCH_BYTES};
use datamule_wire::authority::Member;
use datamule_wire::child::{Child, ChildSetupError};
use datamule_wire::clock::{SimClock, Stamper};
use datamule_wire::ipc::{self, CollectServer, IpcError, Notifier, Publisher, UavWakes, MAX_COLLECT_BATCHES};
use datamule_wire::refusals::MALFORMED;
use datamule_wire::rundir::RunDir;
use datamule_wire::seal::Keyring;
use iceoryx2::prelude::PayloadHeader;
use thiserror::Error;

use crate::handover::{self, Verdict};
use crate::stage::Stage;
use crate::store::{BatchLimits, Handed, Hosted, SinkStore};

/// How a hand-over is cut into messages.
pub const LIMITS: BatchLimits =
    BatchLimits { readings: MAX_BATCH, bytes: MAX_BATCH_BYTES as u64, batches: MAX_COLLECT_BATCHES };

/// Production, watermarks and periodic readiness run at this tick.
const TICK: Duration = Duration::from_millis(100);
/// Pages (64 KiB) of a sink buffer's file given back per tick at most.
const RECLAIM_PAGES: u32 = 64;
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
    stage: Stage,
    clock: SimClock,
    lease: f64,
    rate: f64,
    stamp: Stamper,
    /// Seals what it publishes (its readiness).
    keys: Keyring,
    phase: Phase,
    readiness: Publisher<Readiness>,
    wake_allocator: Notifier,
    uav_wakes: UavWakes,
}

impl Proc {
    fn header(&mut self) -> Header {
        self.stamp.stamp()
    }

    fn publish(&mut self, sink: u32) {
        let pending = self.store.pending(sink, self.clock.now(), self.lease);
        let c = self.store.counters.get(&sink).copied().unwrap_or_default();
        let r = handover::readiness(self.header(), sink, pending, c);
        let _ = self.readiness.send_copy(self.keys.sealed(r));
    }

    /// Produce what is due for `sinks`, staging what is staged.
    fn produce(&mut self, sinks: &[u32], now: f64) -> Result<(), rusqlite::Error> {
        let stage = &mut self.stage;
        let (_, loans) = self.store.produce_staged(sinks, now, self.rate, &mut |r, p| stage.write(r, p))?;
        self.stage.keep(loans);
        // A full buffer may have dropped staged readings.
        self.stage.prune(&self.store);
        Ok(())
    }

    fn tick(&mut self, marks: &[(u32, u64)], republish: bool) -> Result<(), rusqlite::Error> {
        let now = self.clock.now();
        // A long write-ahead log is finished here, between transactions,
        // so that it starts over ([`crate::checkpoint`]).
        self.store.finish_checkpoint();
        self.store.release_all(marks)?;
        // The pages freed (by watermarks, by overflow) go back to the file
        // system a few at a time (4 MiB a tick), between transactions.
        self.store.reclaim(RECLAIM_PAGES)?;
        self.stage.prune(&self.store);
        if self.phase == Phase::Run {
            let sinks = std::mem::take(&mut self.sinks);
            let made = self.produce(&sinks, now);
            self.sinks = sinks;
            made?;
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
                self.publish(self.sinks[k]);
            }
            let _ = self.wake_allocator.notify();
        }
        Ok(())
    }

    fn serve(&mut self, child: &Child, server: &CollectServer) -> Result<(), rusqlite::Error> {
        while let Ok(Some(req)) = server.receive() {
            let r: CollectRequest = *req.payload();
            let header = self.header();
            let from_its_uav =
                child.believe(&req.header().node_id(), Member::uav(r.uav as usize), &r, Some(r.header.incarnation));
            if let Verdict::Refuse { status, why } = handover::judge(&r, from_its_uav, &self.sinks) {
                if let Some(why) = why {
                    child.refuse_because(MALFORMED, || why);
                }
                let no = CollectBatch::answer(header, r.sink, status);
                if let Err(e) = send_batch(&self.store, &req, no, &[], &|_| false, &self.keys) {
                    tracing::warn!("{e}");
                }
                continue;
            }
            let now = self.clock.now();
            // Produce what came due since the last tick, so the UAV gets
            // every reading made before it asked.
            if self.phase == Phase::Run {
                self.produce(&[r.sink], now)?;
            }
            let handed = self.store.choose(r.sink, now, self.lease, r.max_bytes, LIMITS).concat();
            self.store.note_handed(r.sink, r.uav, now, handed.iter());
            // Staged samples go first: the UAV has them once it has the
            // batches that list them.
            let staged = self.stage.send(&handed, &r, self.stamp.stamp(), &self.keys);
            let stamp = &mut self.stamp;
            send_batches(&self.store, &req, r.sink, &handed, &staged, || stamp.stamp(), &self.keys);
            drop(req);
            // The readiness (the readings no longer pending) goes at once,
            // before the durable mark: a staged hand-over is done within
            // about 50 us, and with the readiness after the mark the
            // allocator planned from the UAV's telemetry (the readings on
            // board) beside the sink's old readiness (the same readings
            // still pending), counting them twice. A hand-over re-plans:
            // the allocator is woken at once.
            self.publish(r.sink);
            let _ = self.wake_allocator.notify();
            if let Err(e) = self.uav_wakes.notify(child.node(), r.uav as usize) {
                tracing::warn!("{e}");
            }
            // Marked once the UAV has its answer ([`SinkStore::mark_handed`]).
            self.store.mark_handed(r.sink, r.uav, now, handed.iter(), staged.len())?;
        }
        Ok(())
    }
}

/// Answer a hand-over of `handed` (of `sink`) in batches within
/// [`LIMITS`]: each a slice loaned from the sink's segment, the payloads
/// read into it straight from the buffer, the readings' metadata (with
/// their offsets) as its header; a reading in `staged` is listed at
/// [`STAGED`] and takes no room (its sample went before). The last batch
/// says so (`more` 0); an empty hand-over is one empty batch. A batch that
/// cannot be loaned, read or sent is not sent (logged): its readings stay
/// buffered and go out again after the lease.
pub fn send_batches(
    store: &SinkStore,
    req: &ipc::CollectIn,
    sink: u32,
    handed: &[Handed],
    staged: &HashSet<ReadingKey>,
    mut header: impl FnMut() -> Header,
    keys: &Keyring,
) {
    let is_staged = |h: &Handed| staged.contains(&h.reading.key());
    let parts = handover::cut(handed, staged, LIMITS);
    let last = parts.len() - 1;
    for (i, part) in parts.into_iter().enumerate() {
        let b = CollectBatch {
            header: header(),
            sink,
            count: part.len() as u32,
            more: u32::from(i < last),
            ..CollectBatch::default()
        };
        if let Err(e) = send_batch(store, req, b, part, &is_staged, keys) {
            tracing::warn!("{e}");
        }
    }
}

/// Answer with one batch of `part` (see [`send_batches`]).
fn send_batch(
    store: &SinkStore,
    req: &ipc::CollectIn,
    mut b: CollectBatch,
    part: &[Handed],
    is_staged: &impl Fn(&Handed) -> bool,
    keys: &Keyring,
) -> Result<(), String> {
    let total: usize = part.iter().filter(|h| !is_staged(h)).map(|h| h.reading.bytes as usize).sum();
    // A slice of at least one byte: an empty answer still has a body.
    let mut msg = req
        .loan_slice_uninit(total.max(1))
        .map_err(|e| format!("cannot loan {total} bytes for a hand-over of sink {}: {e:?}", b.sink))?;
    let buf = msg.payload_mut();
    let mut at = 0usize;
    for (k, h) in part.iter().enumerate() {
        if is_staged(h) {
            b.readings[k] = datamule_abi::Reading { offset: STAGED, ..h.reading };
            continue;
        }
        let n = h.reading.bytes as usize;
        store.read_payload(h, &mut buf[at..at + n]).map_err(|e| {
            format!("hand-over of sink {}: payload of reading {} unreadable: {e}", b.sink, h.reading.seq)
        })?;
        b.readings[k] = datamule_abi::Reading { offset: at as u64, ..h.reading };
        at += n;
    }
    for byte in &mut buf[at..] {
        byte.write(0);
    }
    *msg.user_header_mut() = keys.sealed(b);
    // SAFETY: every byte of the payload was written above: each batched
    // reading's range by `read_payload` (which fails unless it fills its
    // range exactly), and the rest (the one byte of an empty answer) with 0.
    #[allow(unsafe_code)]
    let msg = unsafe { msg.assume_init() };
    msg.send().map(|_| ()).map_err(|e| format!("hand-over of sink {} not sent: {e:?}", b.sink))
}

/// Run sink process `index` until SIGTERM.
pub fn run(dir: &RunDir, index: usize, incarnation: u32) -> Result<(), SinkRunError> {
    let child = Child::open(dir, Member::sink(index), incarnation)?;
    let p = &child.scenario.problem;
    let cfg = &child.cfg;
    let sinks: Vec<u32> = cfg.sinks_of_process(index, p.sinks.len()).map(|s| s as u32).collect();
    let hosted: Vec<Hosted> = sinks
        .iter()
        .map(|&s| {
            let id = p.sinks[s as usize].id.clone();
            Hosted { index: s, reading_bytes: cfg.reading_bytes_of(&id), id }
        })
        .collect();
    let key = child.keys().readings_key().map_err(ChildSetupError::from)?;
    let path = dir.sink_db(index);
    let db_err = |source| SinkRunError::Db { path: path.display().to_string(), source };
    let store =
        SinkStore::open(&path, &hosted, cfg.buffer_capacity, key).map_err(db_err)?.with_max_bytes(cfg.buffer_bytes);
    let node = child.node();
    let server = ipc::collect_server(node, index)?;
    let stage = Stage::open(node, index, &hosted)?;
    let watermarks = ipc::subscriber(node, &topic::WATERMARK, 0)?;
    let readiness = ipc::publisher(node, &topic::READINESS, 0)?;
    let wake_allocator = ipc::notifier(node, &topic::WAKE_ALLOCATOR, 0)?;
    let Some(start) = child.start() else { return Ok(()) };
    let mut proc = Proc {
        sinks,
        store,
        stage,
        clock: start.clock,
        lease: child.info.handover_lease_min,
        rate: cfg.readings_per_min,
        stamp: Stamper::new(index as u32, incarnation, start.clock),
        keys: child.keys().clone(),
        phase: start.phase,
        readiness,
        wake_allocator,
        uav_wakes: UavWakes::default(),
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
            while let Ok(Some(sample)) = watermarks.receive() {
                // Copied out before it is checked: what is checked is what
                // is used. Only the ledger frees readings.
                let w: Watermarks = *sample.payload();
                if !child.believe(&sample.header().node_id(), Member::LEDGER, &w, Some(w.header.incarnation)) {
                    continue;
                }
                let counters = &proc.store.counters;
                let m = handover::marks(&w, |s| counters.get(&s).map(|c| c.produced), p.sinks.len());
                for why in m.refused {
                    child.refuse_because(MALFORMED, || why);
                }
                marks.extend(m.free);
            }
            ticks += 1;
            proc.tick(&marks, ticks % READINESS_PERIOD_TICKS == 0).map_err(db_err)?;
        }
        Ok(())
    });
    served
}
