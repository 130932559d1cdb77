//! `datamule bench`: transports measured side by side in one run.
//!
//! 1. One hop, event-driven, payloads 64 B to 64 KiB: the runtime's path
//!    (a slice payload behind the runtime's [`Header`] as iceoryx2 user
//!    header, stamped like every runtime message, woken through a paired
//!    event service), raw iceoryx2 pub-sub + event (no header), and a Unix
//!    domain socket. A ping-pong between two threads, each with its own
//!    node and ports; one hop is half the round trip.
//! 2. Bulk hand-over, 64 KiB to 16 MiB: the batch is written once into the
//!    loaned sample and read in place by the receiver (a checksum over it),
//!    against a Unix socket that copies it through the kernel; the receiver
//!    answers with an 8-byte ack. Reported: the round trip, twice: the
//!    hand-over (the batch is written before the clock starts, as a sink's
//!    readings are when a UAV arrives, and read after the ack) and with the
//!    data work inside (writing and reading it, which every transport
//!    pays; also measured alone, in one thread).
//!
//! 3. The busy-poll floor: the raw iceoryx2 hop with both sides spinning
//!    (no events), beside the event-driven one. And the answer wait on the
//!    runtime's request-response paths (collect, deliver) over the services
//!    a run creates: event-driven, adaptive (the client spins up to
//!    [`ipc::ANSWER_SPIN`] before it blocks; what the UAVs do) and both sides
//!    busy-polling; round trip and CPU time of both threads per round trip.
//! 4. Live re-plan latency: `datamule run` of the built-in network and of a
//!    1,000-sink, 50-UAV network with `probe latency` attached: readiness
//!    received -> assignments sent (the allocator's own figure) and
//!    readiness published -> assignment received by the UAV.
//! 5. Idle CPU: a `datamule run` of the built-in network at a time scale
//!    so slow that nothing happens (0.001 scenario minutes per second); each
//!    process kind's CPU share over 10 s, from /proc.
//!
//! The planner's own speed is a criterion bench
//! (`cargo bench -p datamule-planner --bench cooperative`).

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use serde::Serialize;

use crate::abi::uav_to_ledger::{Delivery, DeliveryAck};
use crate::abi::uav_to_sink::{CollectBatch, CollectRequest};
use crate::abi::{Header, Reading, MAX_BATCH};
use crate::clock::{SimClock, Stamper};
use crate::ipc::{self, Ipc, IpcError};
use crate::rundir::RunDir;
use crate::summary::Spread;

/// One measured case.
#[derive(Debug, Clone, Serialize)]
pub struct Case {
    pub transport: &'static str,
    pub bytes: usize,
    /// Microseconds: one hop (half the round trip) for `hop`, the round
    /// trip for `bulk`.
    pub us: Spread,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    pub machine: String,
    pub hop: Vec<Case>,
    pub bulk: Vec<Case>,
    /// One hop, raw iceoryx2 busy-polled vs event-driven.
    pub floor: Vec<Case>,
    /// Answer waits on the request-response paths.
    pub answer: Vec<AnswerCase>,
    /// Live re-plan latency.
    pub replan: Vec<ReplanCase>,
    pub ratios: std::collections::BTreeMap<String, f64>,
    /// Percent of one core, mean per process of each kind, while idle.
    pub idle_cpu_percent: std::collections::BTreeMap<String, f64>,
}

fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores")
}

/// Read every word of a payload (the receiver uses the data in place).
fn checksum(bytes: &[u8]) -> u64 {
    let words = bytes.chunks_exact(8);
    let tail: u64 = words.remainder().iter().map(|&b| b as u64).sum();
    words.fold(tail, |acc, w| acc.wrapping_add(u64::from_ne_bytes(w.try_into().expect("8 bytes"))))
}

/// Iterations for a payload size: enough samples, bounded time.
fn iterations(bytes: usize) -> usize {
    match bytes {
        0..=65_536 => 1_000,
        65_537..=1_048_576 => 100,
        _ => 20,
    }
}

/// One side of an iceoryx2 ping-pong with user header `H`.
#[allow(clippy::too_many_arguments)]
fn iox_side<H: std::fmt::Debug + ZeroCopySend + Default + Copy + 'static>(
    config: &iceoryx2::config::Config,
    name: &str,
    send_on: &str,
    recv_on: &str,
    send_bytes: usize,
    iters: usize,
    barrier: &Barrier,
    ping: bool,
    stamp: Option<fn(&mut H, &mut Stamper)>,
    spin: bool,
    handover: bool,
) -> Result<Vec<f64>, IpcError> {
    let node = ipc::node(config, name)?;
    fn e<'a>(action: &'static str, s: &'a str) -> impl Fn(&dyn std::fmt::Debug) -> IpcError + 'a {
        move |err| IpcError { action, service: s.to_owned(), detail: format!("{err:?}") }
    }
    let open = |s: &str| {
        node.service_builder(&ServiceName::new(s).map_err(|x| e("name", s)(&x))?)
            .publish_subscribe::<[u8]>()
            .user_header::<H>()
            .subscriber_max_buffer_size(2)
            .history_size(0)
            .open_or_create()
            .map_err(|x| e("open", s)(&x))
    };
    let out_svc = open(send_on)?;
    let in_svc = open(recv_on)?;
    let publisher = out_svc
        .publisher_builder()
        .initial_max_slice_len(send_bytes.max(1))
        .create()
        .map_err(|x| e("publish", send_on)(&x))?;
    let subscriber = in_svc.subscriber_builder().create().map_err(|x| e("subscribe", recv_on)(&x))?;
    let ev = |s: &str| {
        node.service_builder(&ServiceName::new(&format!("{s}/ev")).map_err(|x| e("name", s)(&x))?)
            .event()
            .open_or_create()
            .map_err(|x| e("open", s)(&x))
    };
    let notifier = ev(send_on)?.notifier_builder().create().map_err(|x| e("notify", send_on)(&x))?;
    let listener = ev(recv_on)?.listener_builder().create().map_err(|x| e("listen", recv_on)(&x))?;
    barrier.wait();
    let _ = publisher.update_connections();
    barrier.wait();
    let mut stamper = Stamper::new(0, 0, SimClock { epoch_ns: crate::clock::wall_ns(), scale: 1.0 });
    let mut rtts = Vec::with_capacity(iters);
    let mut sink = 0u64;
    let warm = iters / 10 + 5;
    for i in 0..iters + warm {
        // Hand-over only: the batch is written before the clock starts.
        let ready =
            if ping && handover { Some(prepare(&publisher, send_bytes, &mut stamper, stamp, i)?) } else { None };
        let start = Instant::now();
        if ping {
            match ready {
                Some(s) => send_prepared(s)?,
                None => send(&publisher, send_bytes, &mut stamper, stamp, i)?,
            }
            if !spin {
                let _ = notifier.notify();
            }
        }
        let sample = loop {
            if let Ok(Some(s)) = subscriber.receive() {
                break s;
            }
            if spin {
                std::hint::spin_loop();
            } else {
                let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
            }
        };
        if !ping {
            if handover {
                // Ack first; the pass over the batch, in place, follows.
                send(&publisher, send_bytes, &mut stamper, stamp, i)?;
                if !spin {
                    let _ = notifier.notify();
                }
                sink = sink.wrapping_add(checksum(sample.payload()));
                drop(sample);
            } else {
                sink = sink.wrapping_add(checksum(sample.payload()));
                drop(sample);
                send(&publisher, send_bytes, &mut stamper, stamp, i)?;
                if !spin {
                    let _ = notifier.notify();
                }
            }
        } else {
            sink = sink.wrapping_add(checksum(sample.payload()));
            drop(sample);
            if i >= warm {
                rtts.push(start.elapsed().as_nanos() as f64);
            }
        }
    }
    std::hint::black_box(sink);
    Ok(rtts)
}

/// A sample of `bytes`, stamped and written once, in place, in the shared
/// segment; ready to send.
fn prepare<H: std::fmt::Debug + ZeroCopySend + Default + Copy>(
    publisher: &iceoryx2::port::publisher::Publisher<Ipc, [u8], H>,
    bytes: usize,
    stamper: &mut Stamper,
    stamp: Option<fn(&mut H, &mut Stamper)>,
    i: usize,
) -> Result<iceoryx2::sample_mut::SampleMut<Ipc, [u8], H>, IpcError> {
    let mut s = publisher.loan_slice_uninit(bytes.max(1)).map_err(|x| IpcError {
        action: "loan",
        service: "bench".into(),
        detail: format!("{x:?}"),
    })?;
    if let Some(f) = stamp {
        f(s.user_header_mut(), stamper);
    }
    s.payload_mut().fill(std::mem::MaybeUninit::new(i as u8));
    // SAFETY: every element of the payload was written just above.
    #[allow(unsafe_code)]
    Ok(unsafe { s.assume_init() })
}

fn send<H: std::fmt::Debug + ZeroCopySend + Default + Copy>(
    publisher: &iceoryx2::port::publisher::Publisher<Ipc, [u8], H>,
    bytes: usize,
    stamper: &mut Stamper,
    stamp: Option<fn(&mut H, &mut Stamper)>,
    i: usize,
) -> Result<(), IpcError> {
    send_prepared(prepare(publisher, bytes, stamper, stamp, i)?)
}

fn send_prepared<H: std::fmt::Debug + ZeroCopySend + Default + Copy>(
    s: iceoryx2::sample_mut::SampleMut<Ipc, [u8], H>,
) -> Result<(), IpcError> {
    s.send().map_err(|x| IpcError { action: "send", service: "bench".into(), detail: format!("{x:?}") })?;
    Ok(())
}

fn stamp_header(h: &mut Header, s: &mut Stamper) {
    *h = s.stamp();
}

/// An iceoryx2 ping-pong: `fwd` bytes out, `back` bytes back; `spin`:
/// busy-poll instead of waiting on events (the floor).
fn iox_pingpong(runtime_path: bool, fwd: usize, back: usize, spin: bool, handover: bool) -> Result<Vec<f64>, IpcError> {
    let prefix = format!("dmbench{:x}_", crate::clock::wall_ns() & 0xffff_ffff);
    let config = ipc::run_config(&prefix)?;
    let iters = iterations(fwd.max(back));
    let barrier = Arc::new(Barrier::new(2));
    let (c2, b2) = (config.clone(), barrier.clone());
    let (ping_core, pong_core) = CROSS_CORE;
    let rtts = std::thread::scope(|scope| {
        scope.spawn(|| {
            pin(pong_core);
            if runtime_path {
                iox_side::<Header>(
                    &c2,
                    "pong",
                    "bench/b",
                    "bench/a",
                    back,
                    iters,
                    &b2,
                    false,
                    Some(stamp_header),
                    spin,
                    handover,
                )
            } else {
                iox_side::<()>(&c2, "pong", "bench/b", "bench/a", back, iters, &b2, false, None, spin, handover)
            }
        });
        scope
            .spawn(|| {
                pin(ping_core);
                if runtime_path {
                    iox_side::<Header>(
                        &config,
                        "ping",
                        "bench/a",
                        "bench/b",
                        fwd,
                        iters,
                        &barrier,
                        true,
                        Some(stamp_header),
                        spin,
                        handover,
                    )
                } else {
                    iox_side::<()>(
                        &config, "ping", "bench/a", "bench/b", fwd, iters, &barrier, true, None, spin, handover,
                    )
                }
            })
            .join()
            .unwrap_or_else(|_| {
                Err(IpcError { action: "run", service: "bench".into(), detail: "ping panicked".into() })
            })
    });
    for e in crate::supervisor::shm_entries(&prefix) {
        let _ = std::fs::remove_file(e);
    }
    rtts
}

/// What every bulk transport pays besides moving the batch: writing it
/// once and one pass over it, in one thread (the lower bound of a round
/// trip, with no transport at all).
fn data_work(bytes: usize) -> Vec<f64> {
    // In its own thread: pinning must not stick to the caller.
    std::thread::spawn(move || data_work_pinned(bytes)).join().unwrap_or_default()
}

fn data_work_pinned(bytes: usize) -> Vec<f64> {
    pin(CROSS_CORE.0);
    let mut buf = vec![0u8; bytes];
    let iters = iterations(bytes);
    let warm = iters / 10 + 5;
    let mut out = Vec::with_capacity(iters);
    for i in 0..iters + warm {
        let start = Instant::now();
        buf.fill(i as u8);
        std::hint::black_box(checksum(std::hint::black_box(&buf)));
        if i >= warm {
            out.push(start.elapsed().as_nanos() as f64);
        }
    }
    out
}

/// A Unix socket ping-pong between two threads, blocking reads.
fn unix_pingpong(fwd: usize, back: usize, handover: bool) -> std::io::Result<Vec<f64>> {
    let (mut a, mut b) = UnixStream::pair()?;
    let iters = iterations(fwd.max(back));
    let warm = iters / 10 + 5;
    let pong = std::thread::spawn(move || -> std::io::Result<()> {
        pin(CROSS_CORE.1);
        let mut buf = vec![0u8; fwd];
        let reply = vec![7u8; back];
        for _ in 0..iters + warm {
            b.read_exact(&mut buf)?;
            if handover {
                b.write_all(&reply)?;
                std::hint::black_box(checksum(&buf));
            } else {
                std::hint::black_box(checksum(&buf));
                b.write_all(&reply)?;
            }
        }
        Ok(())
    });
    let ping = std::thread::spawn(move || -> std::io::Result<Vec<f64>> {
        pin(CROSS_CORE.0);
        let mut out = vec![0u8; fwd];
        let mut buf = vec![0u8; back];
        let mut rtts = Vec::new();
        for i in 0..iters + warm {
            // Written once into the sender's buffer (before the clock starts
            // for a hand-over), then copied by the kernel.
            if handover {
                out.fill(i as u8);
            }
            let start = Instant::now();
            if !handover {
                out.fill(i as u8);
            }
            a.write_all(&out)?;
            a.read_exact(&mut buf)?;
            std::hint::black_box(checksum(&buf));
            if i >= warm {
                rtts.push(start.elapsed().as_nanos() as f64);
            }
        }
        Ok(rtts)
    });
    let rtts = ping.join().map_err(|_| std::io::Error::other("ping thread panicked"))?;
    let _ = pong.join();
    rtts
}

fn spread_us(v: Vec<f64>, halve: bool) -> Spread {
    Spread::of(v.into_iter().map(|ns| ns / 1e3 / if halve { 2.0 } else { 1.0 }).collect())
}

/// Trials per case, interleaved across transports: the machine is shared
/// and noisy, so one trial's p50 can be off. The median over trials is
/// reported, with the spread of the trials' p50s.
const TRIALS: usize = 5;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Per transport, the median over trials of each statistic.
fn combine(trials: Vec<Spread>) -> Spread {
    let pick = |f: fn(&Spread) -> f64| median(trials.iter().map(f).collect());
    Spread {
        count: trials.iter().map(|t| t.count).sum(),
        mean: pick(|t| t.mean),
        p50: pick(|t| t.p50),
        p95: pick(|t| t.p95),
        p99: pick(|t| t.p99),
        p999: pick(|t| t.p999),
        max: trials.iter().map(|t| t.max).fold(0.0, f64::max),
    }
}

/// How a request-response client waits for its answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum AnswerWait {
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
    /// `collect` (CollectRequest -> 8 KiB CollectBatch) or `deliver`
    /// (8 KiB Delivery -> DeliveryAck).
    pub path: &'static str,
    /// `cross-core` or `same-core`: where client and server threads run.
    pub placement: &'static str,
    pub wait: &'static str,
    /// Request sent to answer received, microseconds.
    pub round_trip_us: Spread,
    /// CPU time of client and server together per round trip, microseconds.
    pub cpu_us_per_round_trip: f64,
}

/// Cores of the two sides of a hop or bulk ping-pong: apart, as a run's
/// processes mostly are (an idle core must be woken, ~40 us here), pinned so
/// that every trial measures the same thing.
const CROSS_CORE: (usize, usize) = (0, 1);

/// Run the calling thread on `core` only (if it exists).
fn pin(core: usize) {
    let mut set = nix::sched::CpuSet::new();
    if set.set(core).is_ok() {
        let _ = nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(0), &set);
    }
}

fn thread_cpu_ns() -> f64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_THREAD_CPUTIME_ID)
        .map_or(0.0, |t| t.tv_sec() as f64 * 1e9 + t.tv_nsec() as f64)
}

/// Round trips on one of the runtime's request-response services, between
/// two threads with their own nodes, over the services and wake-ups a run
/// creates. Returns the round trips (ns) and the CPU ns per round trip.
fn answer_pingpong<Q, R>(
    service: &'static str,
    server_wake: &'static str,
    request: fn(usize) -> Q,
    answer: fn(usize) -> R,
    wait: AnswerWait,
    cores: (usize, usize),
) -> Result<(Vec<f64>, f64), IpcError>
where
    Q: std::fmt::Debug + ZeroCopySend + Copy + 'static,
    R: std::fmt::Debug + ZeroCopySend + Copy + 'static,
{
    let prefix = format!("dmbench{:x}_", crate::clock::wall_ns() & 0xffff_ffff);
    let config = ipc::run_config(&prefix)?;
    let owner = ipc::node(&config, "bench")?;
    let services = ipc::create_all(&owner, &ipc::Limits { uavs: 1, sinks: 1, sink_procs: 1, sinks_per_proc: 1 })?;
    let iters = 1_000;
    let warm = iters / 10 + 5;
    let barrier = Arc::new(Barrier::new(2));
    let fail = move |action: &'static str| {
        move |e: &dyn std::fmt::Debug| IpcError { action, service: service.into(), detail: format!("{e:?}") }
    };
    let (c2, b2) = (config.clone(), barrier.clone());
    let server = std::thread::spawn(move || -> Result<f64, IpcError> {
        pin(cores.1);
        let node = ipc::node(&c2, "server")?;
        let port = ipc::open_rr::<Q, R>(&node, service)?.server_builder().create().map_err(|e| fail("serve")(&e))?;
        let listener = ipc::listener(&node, server_wake)?;
        let notifier = ipc::notifier(&node, &ipc::wake_uav(0))?;
        b2.wait();
        let mut cpu = 0.0;
        for i in 0..iters + warm {
            let req = loop {
                if let Ok(Some(r)) = port.receive() {
                    break r;
                }
                if wait == AnswerWait::BusyPoll {
                    std::hint::spin_loop();
                } else {
                    let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
                }
            };
            if i == warm {
                cpu = thread_cpu_ns();
            }
            std::hint::black_box(req.payload());
            let _ = req.send_copy(answer(i));
            drop(req);
            if wait != AnswerWait::BusyPoll {
                let _ = notifier.notify();
            }
        }
        Ok(thread_cpu_ns() - cpu)
    });
    let client = std::thread::spawn(move || -> Result<(Vec<f64>, f64), IpcError> {
        pin(cores.0);
        let node = ipc::node(&config, "client")?;
        let client =
            ipc::open_rr::<Q, R>(&node, service)?.client_builder().create().map_err(|e| fail("request")(&e))?;
        let listener = ipc::listener(&node, &ipc::wake_uav(0))?;
        let notifier = ipc::notifier(&node, server_wake)?;
        barrier.wait();
        std::thread::sleep(Duration::from_millis(10));
        let mut rtts = Vec::with_capacity(iters);
        let mut cpu = 0.0;
        for i in 0..iters + warm {
            if i == warm {
                cpu = thread_cpu_ns();
            }
            let start = Instant::now();
            let pending = client.send_copy(request(i)).map_err(|e| fail("send")(&e))?;
            if wait != AnswerWait::BusyPoll {
                let _ = notifier.notify();
            }
            let mut got = None;
            let mut poll = || {
                if got.is_none() {
                    if let Ok(Some(r)) = pending.receive() {
                        got = Some(*r.payload());
                    }
                }
                got.is_some()
            };
            let answered = match wait {
                AnswerWait::Event => poll(),
                AnswerWait::Adaptive => ipc::spin_for(ipc::ANSWER_SPIN, &mut poll),
                AnswerWait::BusyPoll => ipc::spin_for(Duration::from_secs(10), &mut poll),
            };
            if !answered {
                while !poll() {
                    let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
                }
            }
            std::hint::black_box(got);
            if i >= warm {
                rtts.push(start.elapsed().as_nanos() as f64);
            }
        }
        let client_cpu = thread_cpu_ns() - cpu;
        Ok((rtts, client_cpu))
    });
    let (rtts, client_cpu) = client.join().map_err(|_| fail("join")(&"client thread panicked"))??;
    let server_cpu = server.join().map_err(|_| fail("join")(&"server thread panicked"))??;
    drop(services);
    drop(owner);
    for e in crate::supervisor::shm_entries(&prefix) {
        let _ = std::fs::remove_file(e);
    }
    Ok((rtts, (client_cpu + server_cpu) / iters as f64))
}

fn collect_request(i: usize) -> CollectRequest {
    CollectRequest { uav: 0, sink: 0, max_bytes: u64::MAX, header: Header { seq: i as u64, ..Header::default() } }
}

fn collect_answer(i: usize) -> CollectBatch {
    let r = Reading { sink: 0, bytes: 1024, seq: i as u64 + 1, produced_at: 0.0, _reserved: 0 };
    CollectBatch { count: MAX_BATCH as u32, readings: [r; MAX_BATCH], ..CollectBatch::default() }
}

fn delivery(i: usize) -> Delivery {
    let r = Reading { sink: 0, bytes: 1024, seq: i as u64 + 1, produced_at: 0.0, _reserved: 0 };
    Delivery { count: MAX_BATCH as u32, readings: [r; MAX_BATCH], ..Delivery::default() }
}

fn delivery_ack(_: usize) -> DeliveryAck {
    DeliveryAck { accepted: MAX_BATCH as u32, ..DeliveryAck::default() }
}

/// Where the two threads of an answer-wait case run.
const PLACEMENTS: [(&str, (usize, usize)); 2] = [("cross-core", (0, 1)), ("same-core", (0, 0))];

/// Every answer-wait case, trials interleaved. Both threads are pinned:
/// a wake-up costs ~5 us when the woken thread shares the waker's core and
/// ~40 us when another (idle) core must be woken, and left to the scheduler
/// a trial lands in either mode. Busy-polling is measured cross-core only
/// (two spinners on one core just take turns).
fn answer_waits(progress: &mut impl FnMut(&str)) -> Result<Vec<AnswerCase>, IpcError> {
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
                    let (rtts, cpu) = match path {
                        "collect" => answer_pingpong(
                            "datamule/collect/0",
                            "datamule/wake/sinks/0",
                            collect_request,
                            collect_answer,
                            w,
                            pair,
                        )?,
                        _ => answer_pingpong(ipc::DELIVER, ipc::WAKE_LEDGER, delivery, delivery_ack, w, pair)?,
                    };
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

/// Live re-plan latency of one network.
#[derive(Debug, Clone, Serialize)]
pub struct ReplanCase {
    pub network: String,
    pub sinks: usize,
    pub uavs: usize,
    pub processes: usize,
    pub seconds: f64,
    /// In the allocator: readiness received -> assignments sent (the run's
    /// summary), microseconds.
    pub allocator_us: Spread,
    /// End to end: readiness published -> assignment received by the UAV
    /// (`probe latency`), microseconds.
    pub end_to_end_us: Spread,
    /// The last leg: assignment published -> received by the UAV.
    pub assignment_to_uav_us: Spread,
}

/// The 1,000-sink, 50-UAV network of the live re-plan case.
fn big_network() -> String {
    let mut t = String::from(
        "name = \"bench-1000x50\"\n[cost]\nalpha = 0.5\nbeta = 0.5\ngamma = 1.0\n\
         [links]\nsink_sink = \"complete\"\nbase_sink = { nearest = 3 }\n\
         [generate]\nseed = 7\nsinks = 1000\nbases = 20\narea = [10000.0, 10000.0]\n\
         energy = [1.0, 20.0]\nrevisit = [0.0, 5.0]\n[runtime]\nsinks_per_process = 50\n",
    );
    for u in 0..50 {
        t.push_str(&format!("[[uav]]\nid = \"U{}\"\nbase = \"B{}\"\nspeed = 500.0\n", u + 1, u % 20 + 1));
    }
    t
}

/// Fly `scenario` (None: the built-in network) for `seconds` and measure
/// its re-plans with a latency probe attached.
fn replan_live(label: &str, scenario: Option<&str>, seconds: u64) -> std::io::Result<ReplanCase> {
    let root = std::env::temp_dir().join(format!("datamule-bench-replan-{}-{label}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    std::fs::create_dir_all(&root)?;
    let dir = RunDir::new(root.join("run"));
    let mut cmd = std::process::Command::new(std::env::current_exe()?);
    cmd.arg("run");
    if let Some(text) = scenario {
        let path = root.join("scenario.toml");
        std::fs::write(&path, text)?;
        cmd.arg(path);
    }
    let mut run = cmd
        .args(["--duration", &format!("{seconds}s"), "--quiet", "--run-dir"])
        .arg(&dir.root)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let started = Instant::now();
    let info = loop {
        match dir.read_info() {
            Ok(i) if i.epoch_ns > 0 => break i,
            _ if started.elapsed() > Duration::from_secs(120) => {
                let _ = run.kill();
                return Err(std::io::Error::other(format!("{label}: the run did not start")));
            }
            _ => std::thread::sleep(Duration::from_millis(100)),
        }
    };
    let left = (seconds as f64 - started.elapsed().as_secs_f64() - 1.0).max(1.0);
    let mut paths = crate::probe::latency(&dir, left).map_err(|e| std::io::Error::other(e.to_string()))?;
    let status = run.wait()?;
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.summary())?)
        .map_err(|e| std::io::Error::other(format!("{label}: summary: {e} (run exited {status})")))?;
    let allocator_us = serde_json::from_value(summary["replan_latency_us"].clone()).unwrap_or_default();
    let (scenario, _) = dir.scenario(&info).map_err(|e| std::io::Error::other(e.to_string()))?;
    let p = &scenario.problem;
    let _ = std::fs::remove_dir_all(&root);
    Ok(ReplanCase {
        network: p.name.clone(),
        sinks: p.sinks.len(),
        uavs: p.uavs.len(),
        processes: 2 + info.sink_procs + p.uavs.len(),
        seconds: seconds as f64,
        allocator_us,
        end_to_end_us: paths.remove(crate::probe::REPLAN_PATH).unwrap_or_default(),
        assignment_to_uav_us: paths.remove(crate::probe::ASSIGNMENT_PATH).unwrap_or_default(),
    })
}

/// Which parts to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Hop,
    Bulk,
    Floor,
    Answer,
    Replan,
    Idle,
}

impl Part {
    pub const ALL: [Part; 6] = [Part::Hop, Part::Bulk, Part::Floor, Part::Answer, Part::Replan, Part::Idle];
    pub fn name(self) -> &'static str {
        match self {
            Part::Hop => "hop",
            Part::Bulk => "bulk",
            Part::Floor => "floor",
            Part::Answer => "answer",
            Part::Replan => "replan",
            Part::Idle => "idle",
        }
    }
    pub fn parse(s: &str) -> Option<Part> {
        Part::ALL.into_iter().find(|p| p.name() == s)
    }
}

/// Run the cases of `parts`; `progress` is told each case as it starts.
pub fn run(parts: &[Part], mut progress: impl FnMut(&str)) -> Result<BenchReport, IpcError> {
    let io = |e: std::io::Error| IpcError { action: "use", service: "unix socket".into(), detail: e.to_string() };
    let has = |p: Part| parts.contains(&p);
    let mut hop = Vec::new();
    for bytes in [64, 256, 4_096, 65_536].into_iter().filter(|_| has(Part::Hop)) {
        progress(&format!("hop {bytes} B"));
        let (mut rt, mut raw, mut ux) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..TRIALS {
            rt.push(spread_us(iox_pingpong(true, bytes, bytes, false, false)?, true));
            raw.push(spread_us(iox_pingpong(false, bytes, bytes, false, false)?, true));
            ux.push(spread_us(unix_pingpong(bytes, bytes, false).map_err(io)?, true));
        }
        hop.push(Case { transport: "runtime", bytes, us: combine(rt) });
        hop.push(Case { transport: "raw iceoryx2", bytes, us: combine(raw) });
        hop.push(Case { transport: "unix socket", bytes, us: combine(ux) });
    }
    let mut bulk = Vec::new();
    for bytes in [65_536, 1 << 20, 4 << 20, 16 << 20].into_iter().filter(|_| has(Part::Bulk)) {
        progress(&format!("bulk {} KiB", bytes >> 10));
        let (mut rt, mut ux, mut rt_all, mut ux_all, mut work) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..TRIALS {
            rt.push(spread_us(iox_pingpong(true, bytes, 8, false, true)?, false));
            ux.push(spread_us(unix_pingpong(bytes, 8, true).map_err(io)?, false));
            rt_all.push(spread_us(iox_pingpong(true, bytes, 8, false, false)?, false));
            ux_all.push(spread_us(unix_pingpong(bytes, 8, false).map_err(io)?, false));
            work.push(spread_us(data_work(bytes), false));
        }
        bulk.push(Case { transport: "runtime", bytes, us: combine(rt) });
        bulk.push(Case { transport: "unix socket", bytes, us: combine(ux) });
        bulk.push(Case { transport: "runtime, +data work", bytes, us: combine(rt_all) });
        bulk.push(Case { transport: "unix socket, +data work", bytes, us: combine(ux_all) });
        bulk.push(Case { transport: "data work alone", bytes, us: combine(work) });
    }
    let p50 = |cases: &[Case], t: &str, b: usize| {
        cases.iter().find(|c| c.transport == t && c.bytes == b).map_or(f64::NAN, |c| c.us.p50)
    };
    let mut ratios = std::collections::BTreeMap::new();
    ratios.insert("runtime_over_raw_iceoryx2".into(), p50(&hop, "runtime", 256) / p50(&hop, "raw iceoryx2", 256));
    ratios.insert(
        "unix_socket_over_raw_iceoryx2_hop".into(),
        p50(&hop, "unix socket", 256) / p50(&hop, "raw iceoryx2", 256),
    );
    ratios
        .insert("unix_socket_over_runtime".into(), p50(&bulk, "unix socket", 4 << 20) / p50(&bulk, "runtime", 4 << 20));
    ratios.insert(
        "unix_socket_over_runtime_with_data_work".into(),
        p50(&bulk, "unix socket, +data work", 4 << 20) / p50(&bulk, "runtime, +data work", 4 << 20),
    );
    let mut floor = Vec::new();
    for bytes in [64, 256].into_iter().filter(|_| has(Part::Floor)) {
        progress(&format!("busy-poll floor {bytes} B"));
        let (mut raw, mut ev) = (Vec::new(), Vec::new());
        for _ in 0..TRIALS {
            raw.push(spread_us(iox_pingpong(false, bytes, bytes, true, false)?, true));
            ev.push(spread_us(iox_pingpong(false, bytes, bytes, false, false)?, true));
        }
        floor.push(Case { transport: "raw iceoryx2, busy-poll", bytes, us: combine(raw) });
        floor.push(Case { transport: "raw iceoryx2, event", bytes, us: combine(ev) });
    }
    if has(Part::Floor) {
        ratios.insert(
            "event_over_busy_poll_hop".into(),
            p50(&floor, "raw iceoryx2, event", 256) / p50(&floor, "raw iceoryx2, busy-poll", 256),
        );
    }
    let answer = if has(Part::Answer) { answer_waits(&mut progress)? } else { Vec::new() };
    for (placement, _) in PLACEMENTS {
        for path in ["collect", "deliver"] {
            let find = |w: &str| {
                answer
                    .iter()
                    .find(|c| c.path == path && c.placement == placement && c.wait == w)
                    .map(|c| c.round_trip_us.p50)
            };
            if let (Some(e), Some(a)) = (find("event"), find("adaptive")) {
                ratios.insert(format!("event_over_adaptive_{path}_{placement}"), e / a);
            }
        }
    }
    let mut replan = Vec::new();
    if has(Part::Replan) {
        progress("live re-plan, built-in network (15 s)");
        replan.push(replan_live("paper", None, 15).map_err(io)?);
        progress("live re-plan, 1000 sinks / 50 UAVs (30 s)");
        replan.push(replan_live("big", Some(&big_network()), 30).map_err(io)?);
    }
    let idle_cpu_percent = if has(Part::Idle) {
        progress("idle CPU (10 s)");
        idle_cpu().map_err(io)?
    } else {
        Default::default()
    };
    ratios.retain(|_, v| v.is_finite());
    Ok(BenchReport { machine: machine(), hop, bulk, floor, answer, replan, ratios, idle_cpu_percent })
}

/// CPU time (utime + stime, clock ticks) of a process.
fn cpu_ticks(pid: u64) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    Some(f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?)
}

/// Run the process set with nothing to do and measure each kind's CPU.
fn idle_cpu() -> std::io::Result<std::collections::BTreeMap<String, f64>> {
    let dir = std::env::temp_dir().join(format!("datamule-bench-idle-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut run = std::process::Command::new(std::env::current_exe()?)
        .args(["run", "--duration", "1h", "--time-scale", "0.001", "--quiet", "--run-dir"])
        .arg(&dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let children = || -> Vec<(String, u64)> {
        let text = std::fs::read_to_string(dir.join("children.json")).unwrap_or_default();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
        v["children"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|c| Some((c["role"].as_str()?.to_owned(), c["pid"].as_u64()?)))
            .collect()
    };
    let start = Instant::now();
    while dir
        .join("run.json")
        .exists()
        .then(|| std::fs::read_to_string(dir.join("run.json")).unwrap_or_default())
        .is_none_or(|t| t.contains("\"epoch_ns\": 0"))
    {
        if start.elapsed() > Duration::from_secs(60) {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    std::thread::sleep(Duration::from_secs(2));
    let before: Vec<(String, u64, u64)> =
        children().into_iter().filter_map(|(r, p)| Some((r, p, cpu_ticks(p)?))).collect();
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs(10));
    let secs = t0.elapsed().as_secs_f64();
    let hz = 100.0; // USER_HZ on Linux
    let mut by_kind: std::collections::BTreeMap<String, (f64, f64)> = std::collections::BTreeMap::new();
    for (role, pid, t) in before {
        if let Some(t1) = cpu_ticks(pid) {
            let e = by_kind.entry(role).or_default();
            e.0 += (t1.saturating_sub(t)) as f64 / hz / secs * 100.0;
            e.1 += 1.0;
        }
    }
    // Nothing would ever drain at this time scale: stop the run (SIGTERM to
    // the supervisor stops its children in order and cleans up).
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(run.id() as i32), nix::sys::signal::Signal::SIGTERM);
    let _ = run.wait();
    let _ = std::fs::remove_dir_all(&dir);
    Ok(by_kind.into_iter().map(|(k, (sum, n))| (k, sum / n)).collect())
}

/// The printed table.
pub fn render(r: &BenchReport) -> String {
    let mut s = format!("machine: {}\n", r.machine);
    let table = |s: &mut String, title: &str, cases: &[Case]| {
        if cases.is_empty() {
            return;
        }
        s.push_str(&format!("\n{title}\n{:<24} {:>9} {:>9} {:>9} {:>9}\n", "transport", "bytes", "p50", "p99", "max"));
        for c in cases {
            s.push_str(&format!(
                "{:<24} {:>9} {:>9.1} {:>9.1} {:>9.1}\n",
                c.transport, c.bytes, c.us.p50, c.us.p99, c.us.max
            ));
        }
    };
    table(&mut s, "one hop, event-driven (us, half the round trip)", &r.hop);
    table(&mut s, "bulk hand-over, written once and read in place, 8-byte ack (us, round trip)", &r.bulk);
    table(&mut s, "busy-poll floor: one hop, raw iceoryx2 (us, half the round trip)", &r.floor);
    if !r.answer.is_empty() {
        s.push_str(&format!(
            "\nanswer wait on the request-response paths (us, round trip; CPU us of both sides per round trip)\n\
             {:<9} {:<11} {:<10} {:>9} {:>9} {:>9} {:>9}\n",
            "path", "threads", "wait", "p50", "p99", "max", "CPU"
        ));
        for c in &r.answer {
            s.push_str(&format!(
                "{:<9} {:<11} {:<10} {:>9.1} {:>9.1} {:>9.1} {:>9.1}\n",
                c.path,
                c.placement,
                c.wait,
                c.round_trip_us.p50,
                c.round_trip_us.p99,
                c.round_trip_us.max,
                c.cpu_us_per_round_trip
            ));
        }
    }
    if !r.replan.is_empty() {
        s.push_str(&format!(
            "\nlive re-plan latency (us)\n{:<16} {:>6} {:>5} {:>6}  {:<36} {:>6} {:>8} {:>8} {:>8}\n",
            "network", "sinks", "UAVs", "procs", "path", "count", "p50", "p99", "p99.9"
        ));
        for c in &r.replan {
            for (path, x) in [
                ("allocator: readiness in -> sent", &c.allocator_us),
                ("readiness published -> at the UAV", &c.end_to_end_us),
                ("  of which assignment -> at the UAV", &c.assignment_to_uav_us),
            ] {
                s.push_str(&format!(
                    "{:<16} {:>6} {:>5} {:>6}  {:<36} {:>6} {:>8.0} {:>8.0} {:>8.0}\n",
                    c.network, c.sinks, c.uavs, c.processes, path, x.count, x.p50, x.p99, x.p999
                ));
            }
        }
    }
    s.push_str(&format!(
        "\n(each transport figure: the median over {TRIALS} interleaved trials; max over all)\nratios\n"
    ));
    for (k, v) in &r.ratios {
        s.push_str(&format!("  {k}: {v:.2}\n"));
    }
    if !r.idle_cpu_percent.is_empty() {
        s.push_str("\nidle CPU over 10 s, % of one core per process (nothing to do: time scale 0.001)\n");
        for (k, v) in &r.idle_cpu_percent {
            s.push_str(&format!("  {k:<10} {v:.2}%\n"));
        }
    }
    s
}
