//! Hop and bulk: iceoryx2 ping-pongs (the runtime's path with its header,
//! and raw) and a Unix socket pair, between two pinned threads; and the
//! data work every bulk transport pays.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use datamule_abi::{Header, MAC_LEN, TAG_LEN};
use datamule_supervisor::domain;
use datamule_wire::clock::{mono_ns, wall_ns, SimClock, Stamper};
use datamule_wire::ipc::{self, Ipc, IpcError};
use datamule_wire::seal::Key;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use zerocopy::IntoBytes;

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
    /// Seal what it sends over its bytes, and check the seal of what it
    /// receives (copied out first), as every runtime message is.
    seal: Option<Sealing<H>>,
}

/// Sealing a sample with user header `H`: write the tag of the payload
/// into the header, and tell whether a received header and payload agree.
struct Sealing<H> {
    write: fn(&mut H, &[u8]),
    check: fn(&H, &[u8]) -> bool,
}

/// The bench's key: what is measured is the work, not the secret.
const BENCH_KEY: Key = Key::from_bytes([7; MAC_LEN]);

fn seal_header(h: &mut Header, payload: &[u8]) {
    h.tag = [0; TAG_LEN];
    h.tag = BENCH_KEY.tag_parts("bench", &[h.as_bytes(), payload]);
}

fn check_header(h: &Header, payload: &[u8]) -> bool {
    let mut copy = *h;
    copy.tag = [0; TAG_LEN];
    BENCH_KEY.tag_parts("bench", &[copy.as_bytes(), payload]) == h.tag
}

/// What a ping-pong sends: bare samples, samples with the runtime's
/// stamped header, or stamped and sealed as every runtime message is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum HopPath {
    Raw,
    Stamped,
    Sealed,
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
    let Side { name, send_on, recv_on, send_bytes, ping, stamp, seal } = side;
    let seal = seal.as_ref();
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
            if ping && handover { Some(prepare(&publisher, send_bytes, &mut stamper, stamp, seal, i)?) } else { None };
        let start = Instant::now();
        if ping {
            match ready {
                Some(s) => send_prepared(s)?,
                None => send(&publisher, send_bytes, &mut stamper, stamp, seal, i)?,
            }
            if !spin {
                let _ = notifier.notify();
            }
        }
        let sample = loop {
            if let Ok(Some(s)) = subscriber.receive() {
                if let Some(Sealing { check, .. }) = seal {
                    let h: H = *s.user_header();
                    if !check(&h, s.payload()) {
                        return Err(IpcError::described("check the seal of", recv_on, "a sample sealed wrong"));
                    }
                }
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
                send(&publisher, send_bytes, &mut stamper, stamp, seal, i)?;
                if !spin {
                    let _ = notifier.notify();
                }
                sink = sink.wrapping_add(checksum(sample.payload()));
                drop(sample);
            } else {
                sink = sink.wrapping_add(checksum(sample.payload()));
                drop(sample);
                send(&publisher, send_bytes, &mut stamper, stamp, seal, i)?;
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
    seal: Option<&Sealing<H>>,
    i: usize,
) -> Result<iceoryx2::sample_mut::SampleMut<Ipc, [u8], H>, IpcError> {
    let mut s = publisher.loan_slice_uninit(bytes.max(1)).map_err(|x| IpcError::new("loan", "bench", x))?;
    if let Some(f) = stamp {
        f(s.user_header_mut(), stamper);
    }
    s.payload_mut().fill(std::mem::MaybeUninit::new(i as u8));
    // SAFETY: every element of the payload was written just above.
    #[allow(unsafe_code)]
    let mut s = unsafe { s.assume_init() };
    if let Some(Sealing { write, .. }) = seal {
        let mut h = *s.user_header();
        write(&mut h, s.payload());
        *s.user_header_mut() = h;
    }
    Ok(s)
}

fn send<H: std::fmt::Debug + ZeroCopySend + Default + Copy>(
    publisher: &iceoryx2::port::publisher::Publisher<Ipc, [u8], H>,
    bytes: usize,
    stamper: &mut Stamper,
    stamp: Option<fn(&mut H, &mut Stamper)>,
    seal: Option<&Sealing<H>>,
    i: usize,
) -> Result<(), IpcError> {
    send_prepared(prepare(publisher, bytes, stamper, stamp, seal, i)?)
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
    path: HopPath,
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
        path: HopPath,
        mode: Mode,
        barrier: &Barrier,
    ) -> Result<Vec<f64>, IpcError> {
        let stamp = Some(stamp_header as fn(&mut Header, &mut Stamper));
        match path {
            HopPath::Stamped => {
                let s = Side::<Header> { name, send_on, recv_on, send_bytes, ping, stamp, seal: None };
                iox_side(config, s, mode, barrier)
            }
            HopPath::Sealed => {
                let seal = Some(Sealing { write: seal_header, check: check_header });
                iox_side(
                    config,
                    Side::<Header> { name, send_on, recv_on, send_bytes, ping, stamp, seal },
                    mode,
                    barrier,
                )
            }
            HopPath::Raw => {
                let s = Side::<()> { name, send_on, recv_on, send_bytes, ping, stamp: None, seal: None };
                iox_side(config, s, mode, barrier)
            }
        }
    }
    let rtts = std::thread::scope(|scope| {
        scope.spawn(|| {
            pin(pong_core);
            run_side(&c2, pong, path, mode, &b2)
        });
        scope
            .spawn(|| {
                pin(ping_core);
                run_side(&config, ping, path, mode, &barrier)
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
