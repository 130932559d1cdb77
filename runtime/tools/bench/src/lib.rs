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
//! 4. The run's hand-over path with real payloads: four 1 MiB readings
//!    from a real sink buffer through the sink's and the UAV's own code,
//!    against the same work through a Unix socket ([`handover`]).
//! 5. A whole run with 1 MiB readings: bytes delivered per wall second and
//!    CPU seconds (all processes) per GiB ([`live::payload_run`]).
//! 6. Live re-plan latency: `datamule run` of the built-in network and of a
//!    1,000-sink, 50-UAV network with `probe latency` attached: readiness
//!    received -> assignments sent (the allocator's own figure) and
//!    readiness published -> assignment received by the UAV.
//! 7. Idle CPU: a `datamule run` of the built-in network at a time scale
//!    so slow that nothing happens (0.001 scenario minutes per second); each
//!    process kind's CPU share over 10 s, from /proc.
//!
//! The planner's own speed is a criterion bench
//! (`cargo bench -p datamule-planner --bench cooperative`).

mod answer;
mod cpu;
mod handover;
mod hop;
mod live;
mod render;
mod stats;

use serde::Serialize;

use datamule_wire::ipc::IpcError;
use thiserror::Error;

pub use answer::AnswerCase;
pub use handover::HandoverCase;
pub use live::{PayloadRun, ReplanCase};
pub use render::render;
pub use stats::Case;

use answer::{answer_waits, PLACEMENTS};
use hop::{data_work, iox_pingpong, unix_pingpong, HopPath};
use live::{big_network, idle_cpu, payload_run, replan_live, BIG_REPLAN_TIME_SCALE};
use stats::{combine, spread_us, TRIALS};

/// Why a benchmark could not be run.
#[derive(Debug, Error)]
pub enum BenchError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A Unix socket, a child run or its files.
    #[error("{0}")]
    Io(std::io::Error),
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
    /// The run's hand-over path with real payloads, against a Unix socket.
    pub handover: Vec<HandoverCase>,
    /// A whole run with 1 MiB readings.
    pub payload: Option<PayloadRun>,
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

/// Which parts to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Part {
    Hop,
    Bulk,
    Floor,
    Answer,
    Replan,
    Idle,
    Handover,
    Payload,
}

impl Part {
    pub const ALL: [Part; 8] =
        [Part::Hop, Part::Bulk, Part::Floor, Part::Answer, Part::Handover, Part::Payload, Part::Replan, Part::Idle];
    pub fn name(self) -> &'static str {
        match self {
            Part::Hop => "hop",
            Part::Bulk => "bulk",
            Part::Floor => "floor",
            Part::Answer => "answer",
            Part::Replan => "replan",
            Part::Idle => "idle",
            Part::Handover => "handover",
            Part::Payload => "payload",
        }
    }
    pub fn parse(s: &str) -> Option<Part> {
        Part::ALL.into_iter().find(|p| p.name() == s)
    }
}

/// Run the cases of `parts`; `progress` is told each case as it starts.
pub fn run(parts: &[Part], mut progress: impl FnMut(&str)) -> Result<BenchReport, BenchError> {
    let io = BenchError::Io;
    // Before any part runs (a part pins its own threads only).
    let machine = machine();
    let has = |p: Part| parts.contains(&p);
    let mut hop = Vec::new();
    for bytes in [64, 256, 4_096, 65_536].into_iter().filter(|_| has(Part::Hop)) {
        progress(&format!("hop {bytes} B"));
        let (mut rt, mut sealed, mut raw, mut ux) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..TRIALS {
            rt.push(spread_us(iox_pingpong(HopPath::Stamped, bytes, bytes, false, false)?, true));
            sealed.push(spread_us(iox_pingpong(HopPath::Sealed, bytes, bytes, false, false)?, true));
            raw.push(spread_us(iox_pingpong(HopPath::Raw, bytes, bytes, false, false)?, true));
            ux.push(spread_us(unix_pingpong(bytes, bytes, false).map_err(io)?, true));
        }
        hop.push(Case { transport: "runtime", bytes, us: combine(rt) });
        hop.push(Case { transport: "runtime, sealed", bytes, us: combine(sealed) });
        hop.push(Case { transport: "raw iceoryx2", bytes, us: combine(raw) });
        hop.push(Case { transport: "unix socket", bytes, us: combine(ux) });
    }
    let mut bulk = Vec::new();
    for bytes in [65_536, 1 << 20, 4 << 20, 16 << 20].into_iter().filter(|_| has(Part::Bulk)) {
        progress(&format!("bulk {} KiB", bytes >> 10));
        let (mut rt, mut ux, mut rt_all, mut ux_all, mut work) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..TRIALS {
            rt.push(spread_us(iox_pingpong(HopPath::Stamped, bytes, 8, false, true)?, false));
            ux.push(spread_us(unix_pingpong(bytes, 8, true).map_err(io)?, false));
            rt_all.push(spread_us(iox_pingpong(HopPath::Stamped, bytes, 8, false, false)?, false));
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
    ratios.insert("sealed_over_runtime".into(), p50(&hop, "runtime, sealed", 256) / p50(&hop, "runtime", 256));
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
            raw.push(spread_us(iox_pingpong(HopPath::Raw, bytes, bytes, true, false)?, true));
            ev.push(spread_us(iox_pingpong(HopPath::Raw, bytes, bytes, false, false)?, true));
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
    let handover = if has(Part::Handover) { handover::handover(&mut progress)? } else { Vec::new() };
    let find = |t: &str| handover.iter().find(|c| c.transport == t).map_or(f64::NAN, |c| c.round_trip_us.p50);
    ratios.insert("unix_socket_over_runtime_handover_4mib".into(), find("unix socket") / find("runtime"));
    ratios.insert(
        "unix_socket_from_buffer_over_runtime_batches_4mib".into(),
        find("unix socket, from the buffer") / find("runtime, batches"),
    );
    let payload = if has(Part::Payload) {
        progress("a run with 1 MiB readings (scenarios/payload-1mib.toml, 3 rounds)");
        Some(payload_run(3).map_err(io)?)
    } else {
        None
    };
    let mut replan = Vec::new();
    if has(Part::Replan) {
        // Longer, for more chances of an end-to-end sample: only a re-plan
        // that changes a route has one, and most collections go as planned
        // (1 sample in 45 s in the last run; 0 to 7 in 15 s before).
        progress("live re-plan, built-in network (45 s)");
        replan.push(replan_live("paper", None, 45, None).map_err(io)?);
        progress("live re-plan, 1000 sinks / 50 UAVs (30 s, time scale 10)");
        replan.push(replan_live("big", Some(&big_network()), 30, Some(BIG_REPLAN_TIME_SCALE)).map_err(io)?);
    }
    let idle_cpu_percent = if has(Part::Idle) {
        progress("idle CPU (10 s)");
        idle_cpu().map_err(io)?
    } else {
        Default::default()
    };
    ratios.retain(|_, v| v.is_finite());
    Ok(BenchReport { machine, hop, bulk, floor, answer, handover, payload, replan, ratios, idle_cpu_percent })
}
