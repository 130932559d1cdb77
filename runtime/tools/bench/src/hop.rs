//! Hop and bulk: iceoryx2 ping-pongs (the runtime's path with its header,
//! and raw) and a Unix socket pair, between two pinned threads; and the
//! data work every bulk transport pays.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use datamule_abi::Header;
use datamule_supervisor::domain;
use datamule_wire::clock::{mono_ns, wall_ns, SimClock, Stamper};
use datamule_wire::ipc::{self, Ipc, IpcError};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

use crate::cpu::{pin, CROSS_CORE};

/// Read every word of a payload (the receiver uses the data in place).
pub(crate) fn checksum(bytes: &[u8]) -> u64 {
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
struct Side<H> {
    name: &'static str,
    send_on: &'static str,
    recv_on: &'static str,
    /// Bytes this side sends each time.
    send_bytes: usize,
    /// The side that starts each round trip and times it.
    ping: bool,
    /// Stamp the user header like every runtime message (the runtime path).
    stamp: Option<fn(&mut H, &mut Stamper)>,
}

/// How both sides of a ping-pong run.
#[derive(Debug, Clone, Copy)]
struct Mode {
    iters: usize,
    /// Busy-poll instead of waiting on events (the floor).
    spin: bool,
    /// Time the hand-over only: the batch is written before the clock
    /// starts and read after the ack.
    handover: bool,
}

fn iox_side<H: std::fmt::Debug + ZeroCopySend + Default + Copy + 'static>(
    config: &iceoryx2::config::Config,
    side: Side<H>,
    mode: Mode,
    barrier: &Barrier,
) -> Result<Vec<f64>, IpcError> {
    let Side { name, send_on, recv_on, send_bytes, ping, stamp } = side;
    let Mode { iters, spin, handover } = mode;
    let node = ipc::node(config, name)?;
    fn e<'a>(action: &'static str, s: &'a str) -> impl Fn(&dyn std::fmt::Debug) -> IpcError + 'a {
        move |err| IpcError::described(action, s, err)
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
    let mut stamper = Stamper::new(0, 0, SimClock { epoch_ns: mono_ns(), scale: 1.0 });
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
    let mut s = publisher.loan_slice_uninit(bytes.max(1)).map_err(|x| IpcError::new("loan", "bench", x))?;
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
    s.send().map_err(|x| IpcError::new("send", "bench", x))?;
    Ok(())
}

fn stamp_header(h: &mut Header, s: &mut Stamper) {
    *h = s.stamp();
}

/// An iceoryx2 ping-pong: `fwd` bytes out, `back` bytes back; `spin`:
/// busy-poll instead of waiting on events (the floor).
pub(crate) fn iox_pingpong(
    runtime_path: bool,
    fwd: usize,
    back: usize,
    spin: bool,
    handover: bool,
) -> Result<Vec<f64>, IpcError> {
    let prefix = format!("dmbench{:x}_", wall_ns() & 0xffff_ffff);
    let config = ipc::run_config(&prefix)?;
    let mode = Mode { iters: iterations(fwd.max(back)), spin, handover };
    let barrier = Arc::new(Barrier::new(2));
    let (c2, b2) = (config.clone(), barrier.clone());
    let (ping_core, pong_core) = CROSS_CORE;
    let side = |name, send_on, recv_on, send_bytes, ping| (name, send_on, recv_on, send_bytes, ping);
    let (pong, ping) = (side("pong", "bench/b", "bench/a", back, false), side("ping", "bench/a", "bench/b", fwd, true));
    fn run_side(
        config: &iceoryx2::config::Config,
        (name, send_on, recv_on, send_bytes, ping): (&'static str, &'static str, &'static str, usize, bool),
        runtime_path: bool,
        mode: Mode,
        barrier: &Barrier,
    ) -> Result<Vec<f64>, IpcError> {
        if runtime_path {
            let s = Side::<Header> { name, send_on, recv_on, send_bytes, ping, stamp: Some(stamp_header) };
            iox_side(config, s, mode, barrier)
        } else {
            iox_side(config, Side::<()> { name, send_on, recv_on, send_bytes, ping, stamp: None }, mode, barrier)
        }
    }
    let rtts = std::thread::scope(|scope| {
        scope.spawn(|| {
            pin(pong_core);
            run_side(&c2, pong, runtime_path, mode, &b2)
        });
        scope
            .spawn(|| {
                pin(ping_core);
                run_side(&config, ping, runtime_path, mode, &barrier)
            })
            .join()
            .unwrap_or_else(|_| Err(IpcError::described("run", "bench", "the ping thread panicked")))
    });
    domain::remove_shm(&prefix);
    rtts
}

/// What every bulk transport pays besides moving the batch: writing it
/// once and one pass over it, in one thread (the lower bound of a round
/// trip, with no transport at all).
pub(crate) fn data_work(bytes: usize) -> Vec<f64> {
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
pub(crate) fn unix_pingpong(fwd: usize, back: usize, handover: bool) -> std::io::Result<Vec<f64>> {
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
