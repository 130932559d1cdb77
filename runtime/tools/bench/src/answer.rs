//! Answer waits on the runtime's request-response paths (collect,
//! deliver), over the services a run creates: the client blocking on its
//! wake-up at once, spinning briefly first (what the UAVs do), or both
//! sides busy-polling.

use std::sync::Barrier;
use std::time::{Duration, Instant};

use datamule_abi::topic::Member;
use datamule_abi::topic::{self, Topic, Wake};
use datamule_abi::uav_to_ledger::{Delivery, DeliveryAck};
use datamule_abi::uav_to_sink::{CollectBatch, CollectRequest, Staged};
use datamule_abi::{Header, Reading, MAC_LEN, MAX_BATCH};
use datamule_sinks::{Hosted, SinkStore};
use datamule_supervisor::domain;
use datamule_supervisor::Spread;
use datamule_wire::clock::wall_ns;
use datamule_wire::ipc::{self, IpcError};
use datamule_wire::seal::{Key, Keyring};
use serde::Serialize;

use crate::cpu::{pin, thread_cpu_ns};
use crate::stats::{combine, median, spread_us, TRIALS};

/// How a request-response client waits for its answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum AnswerWait {
    /// Block on the wake-up event at once (the runtime before #4).
    Event,
    /// Spin up to [`ipc::ANSWER_SPIN`], then block (the runtime now).
    Adaptive,
    /// Both sides busy-poll, no events: the floor.
    BusyPoll,
}

impl AnswerWait {
    fn name(self) -> &'static str {
        match self {
            AnswerWait::Event => "event",
            AnswerWait::Adaptive => "adaptive",
            AnswerWait::BusyPoll => "busy-poll",
        }
    }
}

/// One answer-wait case on a runtime request-response path.
#[derive(Debug, Clone, Serialize)]
pub struct AnswerCase {
    /// `collect` (CollectRequest -> 256 readings, 8 KiB of payload) or
    /// `deliver` (the same -> DeliveryAck).
    pub path: &'static str,
    /// `cross-core` or `same-core`: where client and server threads run.
    pub placement: &'static str,
    pub wait: &'static str,
    /// Request sent to answer received, microseconds.
    pub round_trip_us: Spread,
    /// CPU time of client and server together per round trip, microseconds.
    pub cpu_us_per_round_trip: f64,
}

/// What a round trip carries.
#[derive(Debug, Clone)]
pub(crate) enum Load {
    /// A hand-over of `readings` readings' metadata and `bytes` of payload
    /// (zeros), or a delivery of the same.
    Synthetic { readings: usize, bytes: usize },
    /// A hand-over from a real sink buffer (SQLite at `path`, sink 0
    /// hosted with readings of `reading_bytes` produced, [`make_store`]),
    /// through the sink's own answer ([`datamule_sinks::send_batches`],
    /// staged first if `staged`: [`datamule_sinks::Stage`]) and the UAV's
    /// own take ([`datamule_uavs::take_answer`],
    /// [`datamule_uavs::take_staged`]): the run's path. Staged samples are
    /// written again after each round trip, before the next request (as a
    /// sink writes them when it produces, not in a hand-over).
    Store { path: std::path::PathBuf, reading_bytes: u32, staged: bool },
}

/// Round trips on one of the runtime's request-response services
/// (`collect` or `deliver`), between two threads with their own nodes,
/// over the services and wake-ups a run creates. Returns the round trips
/// (ns) and the CPU ns per round trip.
pub(crate) fn answer_pingpong(
    path: &'static str,
    load: Load,
    wait: AnswerWait,
    cores: (usize, usize),
    iters: usize,
) -> Result<(Vec<f64>, f64), IpcError> {
    let (service, server_wake) = match path {
        "collect" => (topic::COLLECT.name_of(0), &topic::WAKE_SINK),
        _ => (topic::DELIVER.name_of(0), &topic::WAKE_LEDGER),
    };
    let prefix = format!("dmbench{:x}_", wall_ns() & 0xffff_ffff);
    let config = ipc::run_config(&prefix)?;
    let owner = ipc::node(&config, "bench")?;
    let size = ipc::RunSize { uavs: 1, sinks: 1, sink_procs: 1, sinks_per_proc: 1 };
    let services = ipc::create_all(&owner, &size)?;
    // Sealed and checked at both ends as in a run (the key is the bench's:
    // what is measured is the work).
    let master = Key::from_bytes([9; MAC_LEN]);
    let server = if path == "collect" { Member::sink(0) } else { Member::LEDGER };
    let keys =
        [Keyring::for_member(&master, server, &size, None), Keyring::for_member(&master, Member::uav(0), &size, None)];
    let trial =
        Trial { collect: path == "collect", load, wait, iters, warm: iters / 10 + 5, service, server_wake, keys };
    let barrier = Barrier::new(2);
    // A store's hand-over: the UAV says when it has dropped what it took,
    // the sink when it has written its next staged samples.
    let (done_tx, done_rx) = crossbeam_channel::unbounded::<()>();
    let (ready_tx, ready_rx) = crossbeam_channel::unbounded::<()>();
    let (client, server) = std::thread::scope(|scope| {
        let server = scope.spawn(|| {
            pin(cores.1);
            trial.serve(&config, &barrier, &done_rx, &ready_tx)
        });
        let client = scope.spawn(|| {
            pin(cores.0);
            trial.ask(&config, &barrier, &done_tx, &ready_rx)
        });
        (client.join(), server.join())
    });
    let (rtts, client_cpu) = client.map_err(|_| trial.fail("join")(&"client thread panicked"))??;
    let server_cpu = server.map_err(|_| trial.fail("join")(&"server thread panicked"))??;
    drop(services);
    drop(owner);
    domain::remove_shm(&prefix);
    Ok((rtts, (client_cpu + server_cpu) / iters as f64))
}

/// One answer-wait trial: what both its threads share.
struct Trial {
    /// The collect path (else deliver).
    collect: bool,
    load: Load,
    wait: AnswerWait,
    iters: usize,
    /// Round trips before the measured ones.
    warm: usize,
    /// The service asked, named in every error.
    service: String,
    /// The server's wake-up (instance 0).
    server_wake: &'static Topic<Wake>,
    /// The server's keys and the UAV's.
    keys: [Keyring; 2],
}

/// The server's ports: a sink's or the ledger's.
enum Port {
    Collect(ipc::CollectServer),
    Deliver(ipc::DeliverServer),
}

/// What a store-backed server keeps between hand-overs.
struct Sink {
    store: SinkStore,
    stage: datamule_sinks::Stage,
}

impl Trial {
    fn fail(&self, action: &'static str) -> impl Fn(&dyn std::fmt::Debug) -> IpcError + '_ {
        move |e| IpcError::described(action, &self.service, e)
    }

    /// The server thread: answer every request as the sink process (or
    /// the ledger) does. Its CPU ns over the measured round trips.
    fn serve(
        &self,
        config: &iceoryx2::config::Config,
        barrier: &Barrier,
        done: &crossbeam_channel::Receiver<()>,
        ready: &crossbeam_channel::Sender<()>,
    ) -> Result<f64, IpcError> {
        let node = ipc::node(config, "server")?;
        let listener = ipc::listener(&node, self.server_wake, 0)?;
        let notifier = ipc::notifier(&node, &topic::WAKE_UAV, 0)?;
        let mut sink = match &self.load {
            Load::Store { path, reading_bytes, staged } => {
                let store = open_store(path).map_err(|e| self.fail("open the sink buffer")(&e))?;
                let stage = if *staged {
                    let hosted = [Hosted { index: 0, id: "0".into(), reading_bytes: *reading_bytes }];
                    datamule_sinks::Stage::open(&node, 0, &hosted)?
                } else {
                    datamule_sinks::Stage::off()
                };
                let mut sink = Sink { store, stage };
                stage_all(&mut sink.store, &mut sink.stage, -1.0).map_err(|e| self.fail("stage")(&e))?;
                Some(sink)
            }
            Load::Synthetic { .. } => None,
        };
        let port = if self.collect {
            Port::Collect(ipc::collect_server(&node, 0)?)
        } else {
            Port::Deliver(ipc::deliver_server(&node)?)
        };
        barrier.wait();
        let mut cpu = 0.0;
        for i in 0..self.iters + self.warm {
            if i == self.warm {
                cpu = thread_cpu_ns();
            }
            while !self.serve_one(&port, sink.as_mut(), i, &notifier, done, ready)? {
                if self.wait == AnswerWait::BusyPoll {
                    std::hint::spin_loop();
                } else {
                    let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
                }
            }
            // (A store's answer has woken the UAV already.)
            if self.wait != AnswerWait::BusyPoll && sink.is_none() {
                let _ = notifier.notify();
            }
        }
        Ok(thread_cpu_ns() - cpu)
    }

    /// Answer the request waiting, if one is; whether one was.
    fn serve_one(
        &self,
        port: &Port,
        sink: Option<&mut Sink>,
        i: usize,
        notifier: &ipc::Notifier,
        done: &crossbeam_channel::Receiver<()>,
        ready: &crossbeam_channel::Sender<()>,
    ) -> Result<bool, IpcError> {
        match port {
            Port::Collect(port) => {
                let Ok(Some(req)) = port.receive() else { return Ok(false) };
                match (sink, &self.load) {
                    (Some(Sink { store: st, stage }), _) => {
                        // The sink's hand-over: rows chosen and marked (an
                        // infinitely negative lease hands them every
                        // time), staged samples sent, payloads read into
                        // the batches.
                        let r: CollectRequest = *req.payload();
                        self.keys[0].check(Member::uav(0), &r).map_err(|e| self.fail("check")(&e))?;
                        let now = i as f64;
                        let handed = st.choose(0, now, f64::NEG_INFINITY, u64::MAX, datamule_sinks::LIMITS).concat();
                        if handed.is_empty() {
                            return Err(self.fail("hand over")(&"nothing to hand over"));
                        }
                        let staged = stage.send(&handed, &r, Header::default(), &self.keys[0]);
                        datamule_sinks::send_batches(st, &req, 0, &handed, &staged, Header::default, &self.keys[0]);
                        drop(req);
                        if self.wait != AnswerWait::BusyPoll {
                            let _ = notifier.notify();
                        }
                        st.mark_handed(0, 0, now, handed.iter(), staged.len()).map_err(|e| self.fail("mark")(&e))?;
                        // Once the UAV has dropped them, the next staged
                        // samples are written.
                        let _ = done.recv();
                        stage_all(st, stage, i as f64 + 0.5).map_err(|e| self.fail("stage")(&e))?;
                        let _ = ready.send(());
                    }
                    (None, Load::Synthetic { readings, bytes }) => {
                        let r: CollectRequest = *req.payload();
                        self.keys[0].check(Member::uav(0), &r).map_err(|e| self.fail("check")(&e))?;
                        synthetic_answer(&req, *readings, *bytes, &self.keys[0]).map_err(|e| self.fail("answer")(&e))?
                    }
                    (None, Load::Store { .. }) => unreachable!("a store load has a store"),
                }
            }
            Port::Deliver(port) => {
                let Ok(Some(req)) = port.receive() else { return Ok(false) };
                // As the ledger does: copied out first.
                let d: Delivery = *req.user_header();
                self.keys[0].check(Member::uav(0), &d).map_err(|e| self.fail("check")(&e))?;
                let body = req.payload().to_vec();
                ipc::give_back_read_pages(&req);
                std::hint::black_box((&d, &body));
                let _ = req.send_copy(self.keys[0].sealed(DeliveryAck { accepted: d.count, ..DeliveryAck::default() }));
            }
        }
        Ok(true)
    }

    /// The client thread: ask as the UAV does and time each round trip.
    /// The round trips (ns) and its CPU ns over them.
    fn ask(
        &self,
        config: &iceoryx2::config::Config,
        barrier: &Barrier,
        done: &crossbeam_channel::Sender<()>,
        ready: &crossbeam_channel::Receiver<()>,
    ) -> Result<(Vec<f64>, f64), IpcError> {
        let node = ipc::node(config, "client")?;
        let listener = ipc::listener(&node, &topic::WAKE_UAV, 0)?;
        let notifier = ipc::notifier(&node, self.server_wake, 0)?;
        let (collect, deliver, staged_in) = if self.collect {
            (Some(ipc::collect_client(&node, 0)?), None, Some(ipc::payload_subscriber(&node, 0)?))
        } else {
            (None, Some(ipc::deliver_client(&node)?), None)
        };
        barrier.wait();
        std::thread::sleep(Duration::from_millis(10));
        let mut rtts = Vec::with_capacity(self.iters);
        let mut cpu = 0.0;
        let mut pool = datamule_uavs::onboard::Pool::new(None);
        let mut carried = Vec::new();
        for i in 0..self.iters + self.warm {
            if i == self.warm {
                cpu = thread_cpu_ns();
            }
            let start = Instant::now();
            let wake = || {
                if self.wait != AnswerWait::BusyPoll {
                    let _ = notifier.notify();
                }
            };
            match (&collect, &deliver) {
                (Some(port), _) => {
                    self.collect_once(port, staged_in.as_ref(), i, (&mut pool, &mut carried), wake, &listener)?;
                    if i >= self.warm {
                        rtts.push(start.elapsed().as_nanos() as f64);
                    }
                    // Delivered at once (after the clock): the buffers go
                    // back to the pool, the staged samples to the sink.
                    std::hint::black_box(&carried);
                    for c in carried.drain(..) {
                        if let datamule_uavs::Payload::Own(b) = c.payload {
                            pool.give(b, 0);
                        }
                    }
                    if matches!(self.load, Load::Store { .. }) {
                        let _ = done.send(());
                        let _ = ready.recv();
                    }
                }
                (None, Some(port)) => {
                    let Load::Synthetic { readings, bytes } = self.load else {
                        unreachable!("deliveries are synthetic")
                    };
                    let pending =
                        synthetic_delivery(port, readings, bytes, &self.keys[1]).map_err(|e| self.fail("send")(&e))?;
                    wake();
                    let mut answered = false;
                    let mut poll = || {
                        if let Ok(Some(a)) = pending.receive() {
                            let ack: DeliveryAck = *a.payload();
                            answered = self.keys[1].check(Member::LEDGER, &ack).is_ok();
                            std::hint::black_box(ack);
                        }
                        answered
                    };
                    wait_for(self.wait, &mut poll, &listener);
                    if i >= self.warm {
                        rtts.push(start.elapsed().as_nanos() as f64);
                    }
                }
                (None, None) => unreachable!("one path is asked"),
            }
        }
        Ok((rtts, thread_cpu_ns() - cpu))
    }

    /// One hand-over asked and taken into `carried` as the UAV takes it
    /// (the header copied out, each payload checked and copied into its
    /// own memory, staged samples once their batches are in).
    fn collect_once(
        &self,
        port: &ipc::CollectClient,
        staged_in: Option<&ipc::PayloadSubscriber>,
        i: usize,
        (pool, carried): (&mut datamule_uavs::onboard::Pool, &mut Vec<datamule_uavs::Carried>),
        wake: impl Fn(),
        listener: &ipc::Listener,
    ) -> Result<(), IpcError> {
        let req = CollectRequest {
            uav: 0,
            sink: 0,
            max_bytes: u64::MAX,
            max_staged: ipc::MAX_HELD_STAGED as u32,
            header: Header { seq: i as u64, ..Header::default() },
            _reserved: 0,
        };
        let req = self.keys[1].sealed(req);
        let pending = port.send_copy(req).map_err(|e| self.fail("send")(&e))?;
        wake();
        let mut hold = datamule_uavs::Hold { room: u64::MAX, on_board: 0 };
        let mut expect = Vec::new();
        let mut done = false;
        let mut poll = || {
            while let Ok(Some(r)) = pending.receive() {
                let b: CollectBatch = *r.user_header();
                if self.keys[1].check(Member::sink(0), &b).is_err() {
                    continue;
                }
                let (b, _) = datamule_uavs::take_answer(&r, b, 0, &mut hold, pool, carried, &mut expect);
                if b.more == 0 {
                    done = true;
                }
            }
            done
        };
        wait_for(self.wait, &mut poll, listener);
        let listed = carried.len() + expect.len();
        if let (Some(sub), false) = (staged_in, expect.is_empty()) {
            let from_sink = |_: &ipc::StagedSample, h: &Staged| self.keys[1].check(Member::sink(0), h).is_ok();
            datamule_uavs::take_staged(sub, &req, &from_sink, &mut expect, carried);
        }
        if carried.len() < listed {
            return Err(self.fail("take")(&"a reading listed was not taken"));
        }
        Ok(())
    }
}

/// Stage every reading of sink 0 in `st` (read from the buffer, as the
/// sink writes them at production), if `stage` stages.
fn stage_all(st: &mut SinkStore, stage: &mut datamule_sinks::Stage, now: f64) -> Result<(), String> {
    if !stage.on() {
        return Ok(());
    }
    let handed = st.choose(0, now, f64::NEG_INFINITY, u64::MAX, datamule_sinks::LIMITS).concat();
    let mut buf = Vec::new();
    let mut loans = Vec::new();
    for h in &handed {
        buf.resize(h.reading.bytes as usize, std::mem::MaybeUninit::new(0));
        let payload = st.read_payload(h, &mut buf).map_err(|e| e.to_string())?;
        loans.extend(stage.write(&h.reading, payload));
    }
    if loans.len() < handed.len() {
        return Err(format!("{} of {} readings staged", loans.len(), handed.len()));
    }
    stage.keep(loans);
    Ok(())
}

/// Wait for an answer as `wait` says.
fn wait_for(wait: AnswerWait, poll: &mut impl FnMut() -> bool, listener: &ipc::Listener) {
    let answered = match wait {
        AnswerWait::Event => poll(),
        AnswerWait::Adaptive => ipc::spin_for(ipc::ANSWER_SPIN, &mut *poll),
        AnswerWait::BusyPoll => ipc::spin_for(Duration::from_secs(10), &mut *poll),
    };
    if !answered {
        while !poll() {
            let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
        }
    }
}

/// The metadata of `readings` readings over `bytes` of payload.
fn synthetic_readings(readings: usize, bytes: usize) -> [Reading; MAX_BATCH] {
    let mut out = [Reading::default(); MAX_BATCH];
    let each = bytes / readings.max(1);
    for (k, r) in out.iter_mut().enumerate().take(readings.min(MAX_BATCH)) {
        *r =
            Reading { sink: 0, seq: k as u64 + 1, bytes: each as u32, offset: (k * each) as u64, ..Reading::default() };
    }
    out
}

fn synthetic_answer(req: &ipc::CollectIn, readings: usize, bytes: usize, keys: &Keyring) -> Result<(), String> {
    let msg = req.loan_slice_uninit(bytes.max(1)).map_err(|e| format!("{e:?}"))?;
    let mut msg = msg.write_from_fn(|_| 0u8);
    *msg.user_header_mut() = keys.sealed(CollectBatch {
        count: readings as u32,
        readings: synthetic_readings(readings, bytes),
        ..CollectBatch::default()
    });
    msg.send().map_err(|e| format!("{e:?}"))
}

fn synthetic_delivery(
    port: &ipc::DeliverClient,
    readings: usize,
    bytes: usize,
    keys: &Keyring,
) -> Result<iceoryx2::pending_response::PendingResponse<ipc::Ipc, [u8], Delivery, DeliveryAck, ()>, String> {
    let msg = port.loan_slice_uninit(bytes.max(1)).map_err(|e| format!("{e:?}"))?;
    let mut msg = msg.write_from_fn(|_| 0u8);
    *msg.user_header_mut() = keys.sealed(Delivery {
        count: readings as u32,
        readings: synthetic_readings(readings, bytes),
        ..Delivery::default()
    });
    msg.send().map_err(|e| format!("{e:?}"))
}

/// A sink buffer made for a hand-over bench at `path`: sink 0 hosted,
/// holding `readings` readings of `bytes` each.
pub(crate) fn make_store(path: &std::path::Path, readings: u64, bytes: u32) -> Result<(), rusqlite::Error> {
    let _ = std::fs::remove_file(path);
    let hosted = [Hosted { index: 0, id: "0".into(), reading_bytes: bytes }];
    let mut st = SinkStore::open(path, &hosted, readings as usize + 1, Key::from_bytes([1; MAC_LEN]))?;
    // One reading a minute: `readings` are due at minute `readings`.
    st.produce(0, readings as f64, 1.0)?;
    Ok(())
}

pub(crate) fn open_store(path: &std::path::Path) -> Result<SinkStore, rusqlite::Error> {
    let hosted = [Hosted { index: 0, id: "0".into(), reading_bytes: 0 }];
    SinkStore::open(path, &hosted, usize::MAX, Key::from_bytes([1; MAC_LEN]))
}

/// Payload of an answer-wait round trip: 256 readings of 32 bytes.
const ANSWER_BYTES: usize = MAX_BATCH * 32;

/// Where the two threads of an answer-wait case run.
pub(crate) const PLACEMENTS: [(&str, (usize, usize)); 2] = [("cross-core", (0, 1)), ("same-core", (0, 0))];

/// Every answer-wait case, trials interleaved. Both threads are pinned:
/// a wake-up costs ~5 us when the woken thread shares the waker's core and
/// ~40 us when another (idle) core must be woken, and left to the scheduler
/// a trial lands in either mode. Busy-polling is measured cross-core only
/// (two spinners on one core just take turns).
pub(crate) fn answer_waits(progress: &mut impl FnMut(&str)) -> Result<Vec<AnswerCase>, IpcError> {
    let mut out = Vec::new();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    for (placement, pair) in PLACEMENTS.into_iter().filter(|(_, (a, b))| *a.max(b) < cores) {
        for path in ["collect", "deliver"] {
            progress(&format!("answer wait, {path}, {placement}"));
            let waits: &[AnswerWait] = if pair.0 == pair.1 {
                &[AnswerWait::Event, AnswerWait::Adaptive]
            } else {
                &[AnswerWait::Event, AnswerWait::Adaptive, AnswerWait::BusyPoll]
            };
            let mut trials: Vec<(Vec<Spread>, Vec<f64>)> = vec![(Vec::new(), Vec::new()); waits.len()];
            for _ in 0..TRIALS {
                for (k, &w) in waits.iter().enumerate() {
                    let load = Load::Synthetic { readings: MAX_BATCH, bytes: ANSWER_BYTES };
                    let (rtts, cpu) = answer_pingpong(path, load, w, pair, 1_000)?;
                    trials[k].0.push(spread_us(rtts, false));
                    trials[k].1.push(cpu / 1e3);
                }
            }
            for (k, (spreads, cpu)) in trials.into_iter().enumerate() {
                out.push(AnswerCase {
                    path,
                    placement,
                    wait: waits[k].name(),
                    round_trip_us: combine(spreads),
                    cpu_us_per_round_trip: median(cpu),
                });
            }
        }
    }
    Ok(out)
}
