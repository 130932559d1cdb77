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
//!    answers with an 8-byte ack. Reported: the round trip.
//!
//! 3. Idle CPU: a `datamule run` of the built-in network at a time scale
//!    so slow that nothing happens (0.001 scenario minutes per second); each
//!    process kind's CPU share over 10 s, from /proc.
//!
//! Not here yet (issue #4): the busy-poll floor and adaptive wait, live
//! re-plan latency at scale.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use serde::Serialize;

use crate::abi::Header;
use crate::clock::{SimClock, Stamper};
use crate::ipc::{self, Ipc, IpcError};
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
        let start = Instant::now();
        if ping {
            send(&publisher, send_bytes, &mut stamper, stamp, i)?;
            let _ = notifier.notify();
        }
        let sample = loop {
            if let Ok(Some(s)) = subscriber.receive() {
                break s;
            }
            let _ = listener.timed_wait(|_| {}, Duration::from_millis(100));
        };
        sink = sink.wrapping_add(checksum(sample.payload()));
        drop(sample);
        if !ping {
            send(&publisher, send_bytes, &mut stamper, stamp, i)?;
            let _ = notifier.notify();
        } else if i >= warm {
            rtts.push(start.elapsed().as_nanos() as f64);
        }
    }
    std::hint::black_box(sink);
    Ok(rtts)
}

fn send<H: std::fmt::Debug + ZeroCopySend + Default + Copy>(
    publisher: &iceoryx2::port::publisher::Publisher<Ipc, [u8], H>,
    bytes: usize,
    stamper: &mut Stamper,
    stamp: Option<fn(&mut H, &mut Stamper)>,
    i: usize,
) -> Result<(), IpcError> {
    let mut s = publisher.loan_slice_uninit(bytes.max(1)).map_err(|x| IpcError {
        action: "loan",
        service: "bench".into(),
        detail: format!("{x:?}"),
    })?;
    if let Some(f) = stamp {
        f(s.user_header_mut(), stamper);
    }
    // Written once, in place, in the shared segment.
    for b in s.payload_mut() {
        b.write(i as u8);
    }
    // SAFETY: every element of the payload was written just above.
    #[allow(unsafe_code)]
    let s = unsafe { s.assume_init() };
    s.send().map_err(|x| IpcError { action: "send", service: "bench".into(), detail: format!("{x:?}") })?;
    Ok(())
}

fn stamp_header(h: &mut Header, s: &mut Stamper) {
    *h = s.stamp();
}

/// An iceoryx2 ping-pong: `fwd` bytes out, `back` bytes back.
fn iox_pingpong(runtime_path: bool, fwd: usize, back: usize) -> Result<Vec<f64>, IpcError> {
    let prefix = format!("dmbench{:x}_", crate::clock::wall_ns() & 0xffff_ffff);
    let config = ipc::run_config(&prefix)?;
    let iters = iterations(fwd.max(back));
    let barrier = Arc::new(Barrier::new(2));
    let (c2, b2) = (config.clone(), barrier.clone());
    let pong = std::thread::spawn(move || {
        if runtime_path {
            iox_side::<Header>(&c2, "pong", "bench/b", "bench/a", back, iters, &b2, false, Some(stamp_header))
        } else {
            iox_side::<()>(&c2, "pong", "bench/b", "bench/a", back, iters, &b2, false, None)
        }
    });
    let rtts = if runtime_path {
        iox_side::<Header>(&config, "ping", "bench/a", "bench/b", fwd, iters, &barrier, true, Some(stamp_header))
    } else {
        iox_side::<()>(&config, "ping", "bench/a", "bench/b", fwd, iters, &barrier, true, None)
    };
    let _ = pong.join();
    for e in crate::supervisor::shm_entries(&prefix) {
        let _ = std::fs::remove_file(e);
    }
    rtts
}

/// A Unix socket ping-pong between two threads, blocking reads.
fn unix_pingpong(fwd: usize, back: usize) -> std::io::Result<Vec<f64>> {
    let (mut a, mut b) = UnixStream::pair()?;
    let iters = iterations(fwd.max(back));
    let warm = iters / 10 + 5;
    let pong = std::thread::spawn(move || -> std::io::Result<()> {
        let mut buf = vec![0u8; fwd];
        let reply = vec![7u8; back];
        for _ in 0..iters + warm {
            b.read_exact(&mut buf)?;
            std::hint::black_box(checksum(&buf));
            b.write_all(&reply)?;
        }
        Ok(())
    });
    let mut out = vec![0u8; fwd];
    let mut buf = vec![0u8; back];
    let mut rtts = Vec::new();
    for i in 0..iters + warm {
        let start = Instant::now();
        // Written once into the sender's buffer, then copied by the kernel.
        out.fill(i as u8);
        a.write_all(&out)?;
        a.read_exact(&mut buf)?;
        std::hint::black_box(checksum(&buf));
        if i >= warm {
            rtts.push(start.elapsed().as_nanos() as f64);
        }
    }
    let _ = pong.join();
    Ok(rtts)
}

fn spread_us(v: Vec<f64>, halve: bool) -> Spread {
    Spread::of(v.into_iter().map(|ns| ns / 1e3 / if halve { 2.0 } else { 1.0 }).collect())
}

/// Trials per case, interleaved across transports: wake-up latency on a
/// shared 2-core machine is bimodal (the woken thread's core idle or busy),
/// so one trial's p50 can land in either mode. The median over trials is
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

/// Run every case; `progress` is told each case as it starts.
pub fn run(mut progress: impl FnMut(&str)) -> Result<BenchReport, IpcError> {
    let io = |e: std::io::Error| IpcError { action: "use", service: "unix socket".into(), detail: e.to_string() };
    let mut hop = Vec::new();
    for bytes in [64, 256, 4_096, 65_536] {
        progress(&format!("hop {bytes} B"));
        let (mut rt, mut raw, mut ux) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..TRIALS {
            rt.push(spread_us(iox_pingpong(true, bytes, bytes)?, true));
            raw.push(spread_us(iox_pingpong(false, bytes, bytes)?, true));
            ux.push(spread_us(unix_pingpong(bytes, bytes).map_err(io)?, true));
        }
        hop.push(Case { transport: "runtime", bytes, us: combine(rt) });
        hop.push(Case { transport: "raw iceoryx2", bytes, us: combine(raw) });
        hop.push(Case { transport: "unix socket", bytes, us: combine(ux) });
    }
    let mut bulk = Vec::new();
    for bytes in [65_536, 1 << 20, 4 << 20, 16 << 20] {
        progress(&format!("bulk {} KiB", bytes >> 10));
        let (mut rt, mut ux) = (Vec::new(), Vec::new());
        for _ in 0..TRIALS {
            rt.push(spread_us(iox_pingpong(true, bytes, 8)?, false));
            ux.push(spread_us(unix_pingpong(bytes, 8).map_err(io)?, false));
        }
        bulk.push(Case { transport: "runtime", bytes, us: combine(rt) });
        bulk.push(Case { transport: "unix socket", bytes, us: combine(ux) });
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
    progress("idle CPU (10 s)");
    let idle_cpu_percent = idle_cpu().map_err(io)?;
    Ok(BenchReport { machine: machine(), hop, bulk, ratios, idle_cpu_percent })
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
    let mut s = format!("machine: {}\n\none hop, event-driven (us, half the round trip)\n", r.machine);
    s.push_str(&format!("{:<14} {:>9} {:>9} {:>9} {:>9}\n", "transport", "bytes", "p50", "p99", "max"));
    for c in &r.hop {
        s.push_str(&format!(
            "{:<14} {:>9} {:>9.1} {:>9.1} {:>9.1}\n",
            c.transport, c.bytes, c.us.p50, c.us.p99, c.us.max
        ));
    }
    s.push_str("\nbulk hand-over, written once and read in place, 8-byte ack (us, round trip)\n");
    s.push_str(&format!("{:<14} {:>9} {:>9} {:>9} {:>9}\n", "transport", "bytes", "p50", "p99", "max"));
    for c in &r.bulk {
        s.push_str(&format!(
            "{:<14} {:>9} {:>9.1} {:>9.1} {:>9.1}\n",
            c.transport, c.bytes, c.us.p50, c.us.p99, c.us.max
        ));
    }
    s.push_str(&format!("\n(each figure: the median over {TRIALS} interleaved trials; max over all)\nratios\n"));
    for (k, v) in &r.ratios {
        s.push_str(&format!("  {k}: {v:.2}\n"));
    }
    s.push_str("\nidle CPU over 10 s, % of one core per process (nothing to do: time scale 0.001)\n");
    for (k, v) in &r.idle_cpu_percent {
        s.push_str(&format!("  {k:<10} {v:.2}%\n"));
    }
    s
}
