//! Answer waits on the runtime's request-response paths (collect,
//! deliver), over the services a run creates: the client blocking on its
//! wake-up at once, spinning briefly first (what the UAVs do), or both
//! sides busy-polling.

use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use datamule_supervisor::domain;
use datamule_supervisor::Spread;
use datamule_wire::abi::uav_to_ledger::{Delivery, DeliveryAck};
use datamule_wire::abi::uav_to_sink::{CollectBatch, CollectRequest};
use datamule_wire::abi::{Header, Reading, MAX_BATCH};
use datamule_wire::clock::wall_ns;
use datamule_wire::ipc::{self, IpcError};
use iceoryx2::prelude::*;
use serde::Serialize;

use crate::cpu::{pin, thread_cpu_ns};
use crate::stats::{combine, median, spread_us, TRIALS};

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
    let prefix = format!("dmbench{:x}_", wall_ns() & 0xffff_ffff);
    let config = ipc::run_config(&prefix)?;
    let owner = ipc::node(&config, "bench")?;
    let services = ipc::create_all(&owner, &ipc::Limits { uavs: 1, sinks: 1, sink_procs: 1, sinks_per_proc: 1 })?;
    let iters = 1_000;
    let warm = iters / 10 + 5;
    let barrier = Arc::new(Barrier::new(2));
    let fail = move |action: &'static str| move |e: &dyn std::fmt::Debug| IpcError::new(action, service, e);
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
    domain::remove_shm(&prefix);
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
