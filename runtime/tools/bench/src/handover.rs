//! The run's own hand-over path with real payloads (`datamule bench --only
//! handover`): a UAV's collect request answered from a real sink buffer
//! (SQLite, four 1 MiB readings) by the sink's own code and taken by the
//! UAV's own code. Two ways, as the run does them:
//! - `runtime`: the readings staged (each payload written into a sample
//!   of the sink's payload service when produced, outside the hand-over),
//!   the samples sent and kept by the UAV: no payload byte copied;
//! - `runtime, batches`: the payloads read from the buffer straight into
//!   the loaned batch, copied by the UAV into its memory (readings under
//!   the staging size, and older ones than a sink keeps staged).
//!
//! Beside each, the same work through a Unix socket: `unix socket` writes
//! the payloads from the sink's memory (where it produced them), `unix
//! socket, from the buffer` reads them from the buffer first; the UAV reads
//! them into its memory. And the work the batched ways pay, timed alone
//! (the buffer read, the copy).

use std::io::{Read, Write};
use std::mem::MaybeUninit;
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::time::Instant;

use datamule_sinks::LIMITS;
use serde::Serialize;

use crate::answer::{answer_pingpong, make_store, open_store, AnswerWait, Load};
use crate::cpu::{on_core, pin, CROSS_CORE};
use crate::stats::{combine, spread_us, TRIALS};
use crate::BenchError;
use datamule_supervisor::Spread;

/// One hand-over case.
#[derive(Debug, Clone, Serialize)]
pub struct HandoverCase {
    /// `runtime` (iceoryx2, the run's path), `unix socket`, or the work
    /// both pay, in one thread: `buffer read alone`, `copy alone`.
    pub transport: &'static str,
    pub readings: u64,
    pub bytes_per_reading: u32,
    /// Request sent to every payload in the UAV's memory, microseconds.
    pub round_trip_us: Spread,
}

/// Readings and their size in the hand-over measured: 4 MiB in all.
pub(crate) const READINGS: u64 = 4;
pub(crate) const READING_BYTES: u32 = 1 << 20;
const ITERS: usize = 200;

/// Both transports, trials interleaved.
pub(crate) fn handover(progress: &mut impl FnMut(&str)) -> Result<Vec<HandoverCase>, BenchError> {
    let dir = std::env::temp_dir().join(format!("datamule-bench-handover-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(BenchError::Io)?;
    let store = dir.join("sink.sqlite");
    make_store(&store, READINGS, READING_BYTES).map_err(|e| BenchError::Io(std::io::Error::other(e)))?;
    progress(&format!(
        "hand-over of {READINGS} x {} KiB, runtime, unix socket and the work alone",
        READING_BYTES >> 10
    ));
    let (mut rt, mut ux, mut read, mut copy) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut rt_batches, mut ux_buffer) = (Vec::new(), Vec::new());
    for _ in 0..TRIALS {
        for (staged, out) in [(true, &mut rt), (false, &mut rt_batches)] {
            let load = Load::Store { path: store.clone(), reading_bytes: READING_BYTES, staged };
            let (rtts, _) = answer_pingpong("collect", load, AnswerWait::Adaptive, CROSS_CORE, ITERS)?;
            out.push(spread_us(rtts, false));
        }
        // The caller's side of each on its core, in a thread of its own.
        let ux_memory = on_core(CROSS_CORE.0, || unix_handover(&store, true));
        ux.push(spread_us(ux_memory.map_err(BenchError::Io)?, false));
        let ux_from_buffer = on_core(CROSS_CORE.0, || unix_handover(&store, false));
        ux_buffer.push(spread_us(ux_from_buffer.map_err(BenchError::Io)?, false));
        let (r, c) = on_core(CROSS_CORE.0, || work_alone(&store)).map_err(BenchError::Io)?;
        read.push(spread_us(r, false));
        copy.push(spread_us(c, false));
    }
    let _ = std::fs::remove_dir_all(&dir);
    let case = |transport, trials| HandoverCase {
        transport,
        readings: READINGS,
        bytes_per_reading: READING_BYTES,
        round_trip_us: combine(trials),
    };
    Ok(vec![
        case("runtime", rt),
        case("unix socket", ux),
        case("runtime, batches", rt_batches),
        case("unix socket, from the buffer", ux_buffer),
        case("buffer read alone", read),
        case("copy alone", copy),
    ])
}

/// What both transports do besides moving the bytes, in one thread on one
/// core: the sink's reading of the payloads from its buffer (SQLite), and
/// the UAV's copy of them into its reused buffers (from a warm cache: in
/// a hand-over the bytes come from the other core). A fresh buffer is made
/// only at the first pass, which the warm-up leaves out.
fn work_alone(store: &Path) -> std::io::Result<(Vec<f64>, Vec<f64>)> {
    let mut st = open_store(store).map_err(std::io::Error::other)?;
    let warm = ITERS / 10 + 5;
    let (mut read, mut copy) = (Vec::with_capacity(ITERS), Vec::with_capacity(ITERS));
    let mut bufs: Vec<Vec<MaybeUninit<u8>>> = Vec::new();
    let mut carried: Vec<Box<[u8]>> = Vec::new();
    for i in 0..ITERS + warm {
        let handed =
            st.hand_over(0, 0, i as f64, f64::NEG_INFINITY, u64::MAX, LIMITS).map_err(std::io::Error::other)?.concat();
        bufs.resize_with(handed.len(), Vec::new);
        carried.resize_with(handed.len(), Box::default);
        let (mut read_ns, mut copy_ns) = (0u128, 0u128);
        for ((h, buf), dst) in handed.iter().zip(bufs.iter_mut()).zip(carried.iter_mut()) {
            buf.resize(h.reading.bytes as usize, MaybeUninit::new(0));
            let start = Instant::now();
            let src = st.read_payload(h, buf).map_err(std::io::Error::other)?;
            let mid = Instant::now();
            if dst.len() != src.len() {
                *dst = vec![0u8; src.len()].into_boxed_slice();
            }
            dst.copy_from_slice(src);
            read_ns += (mid - start).as_nanos();
            copy_ns += mid.elapsed().as_nanos();
        }
        std::hint::black_box(&carried);
        if i >= warm {
            read.push(read_ns as f64);
            copy.push(copy_ns as f64);
        }
    }
    Ok((read, copy))
}

/// The same hand-over through a Unix socket: for each reading, its seq
/// and length, then its payload, written to the socket from the sink's
/// memory (`from_memory`: read from the buffer once, as if kept from its
/// production) or read from the buffer into a buffer first; the UAV reads
/// each payload into its memory. Readings are chosen and marked in the
/// buffer as in the run.
fn unix_handover(store: &Path, from_memory: bool) -> std::io::Result<Vec<f64>> {
    let (mut uav, mut sink) = UnixStream::pair()?;
    let warm = ITERS / 10 + 5;
    let path = store.to_owned();
    // The sink says when it has marked the hand-over: the next request
    // waits for it, as in the runtime's case (`Load::Store`).
    let (ready_tx, ready_rx) = crossbeam_channel::unbounded::<()>();
    let server = std::thread::spawn(move || -> std::io::Result<()> {
        pin(CROSS_CORE.1);
        let mut st = open_store(&path).map_err(std::io::Error::other)?;
        let mut req = [0u8; 8];
        let mut buf: Vec<MaybeUninit<u8>> = Vec::new();
        let mut produced = std::collections::HashMap::new();
        if from_memory {
            let all = st.choose(0, -1.0, f64::NEG_INFINITY, u64::MAX, LIMITS).concat();
            for h in &all {
                buf.resize(h.reading.bytes as usize, MaybeUninit::new(0));
                let p = st.read_payload(h, &mut buf).map_err(std::io::Error::other)?;
                produced.insert(h.reading.seq, p.to_vec());
            }
        }
        for i in 0..ITERS + warm {
            sink.read_exact(&mut req)?;
            let handed = st.choose(0, i as f64, f64::NEG_INFINITY, u64::MAX, LIMITS).concat();
            sink.write_all(&(handed.len() as u32).to_le_bytes())?;
            for h in &handed {
                let payload = match produced.get(&h.reading.seq) {
                    Some(p) => &p[..],
                    None => {
                        buf.resize(h.reading.bytes as usize, MaybeUninit::new(0));
                        &*st.read_payload(h, &mut buf).map_err(std::io::Error::other)?
                    }
                };
                sink.write_all(&h.reading.seq.to_le_bytes())?;
                sink.write_all(&h.reading.bytes.to_le_bytes())?;
                sink.write_all(payload)?;
            }
            // Marked once the UAV has it, as the sink process does.
            st.mark_handed(0, 0, i as f64, handed.iter(), 0).map_err(std::io::Error::other)?;
            let _ = ready_tx.send(());
        }
        Ok(())
    });
    let mut rtts = Vec::with_capacity(ITERS);
    // The UAV's memory reused as in the run (`Pool`): buffers of the last
    // hand-over are read into again.
    let mut spare: Vec<Box<[u8]>> = Vec::new();
    for i in 0..ITERS + warm {
        let start = Instant::now();
        uav.write_all(&(i as u64).to_le_bytes())?;
        let mut n = [0u8; 4];
        uav.read_exact(&mut n)?;
        let mut carried: Vec<(u64, Box<[u8]>)> = Vec::new();
        for _ in 0..u32::from_le_bytes(n) {
            let (mut seq, mut len) = ([0u8; 8], [0u8; 4]);
            uav.read_exact(&mut seq)?;
            uav.read_exact(&mut len)?;
            let len = u32::from_le_bytes(len) as usize;
            let mut payload = match spare.pop() {
                Some(b) if b.len() == len => b,
                _ => vec![0u8; len].into_boxed_slice(),
            };
            uav.read_exact(&mut payload)?;
            carried.push((u64::from_le_bytes(seq), payload));
        }
        std::hint::black_box(&carried);
        spare.extend(carried.into_iter().map(|(_, b)| b));
        if i >= warm {
            rtts.push(start.elapsed().as_nanos() as f64);
        }
        let _ = ready_rx.recv();
    }
    server.join().map_err(|_| std::io::Error::other("sink thread panicked"))??;
    Ok(rtts)
}
