//! The allocator's journal on the wire: every input it consumed and every
//! decision it took ([`Record`]s), in order, so a recording of it can be
//! replayed into a fresh allocator that must decide the same (`probe
//! record` / `probe replay`).
//!
//! A record is encoded by [`crate::codec`] and cut into
//! [`JournalChunk`]s. A live allocator journals only while someone
//! subscribes, and sends a [`Record::Snapshot`] of its state each time a
//! new subscriber appears and every [`SNAPSHOT_EVERY`], so a recording may
//! begin mid-run and a replay can pick up again after a gap.
//!

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::PortFactory;

use datamule_abi::allocator_journal::{JournalChunk, JOURNAL_CHUNK};
use datamule_abi::topic::{Msg, Topic};
use datamule_abi::Header;
use datamule_wire::clock::mono_ns;
use datamule_wire::ipc::{self, Ipc, IpcError, PubSub};
use datamule_wire::seal::Keyring;

use crate::codec;
use crate::record::Record;

/// A recorded allocator snapshots its state this often.
pub const SNAPSHOT_EVERY: std::time::Duration = std::time::Duration::from_secs(10);

/// Publishes records as chunks.
#[derive(Debug)]
pub struct JournalWriter {
    factory: PubSub<JournalChunk>,
    publisher: ipc::Publisher<JournalChunk>,
    incarnation: u32,
    seq: u64,
    subscribers: usize,
    last_snapshot: Option<std::time::Instant>,
    /// Seals each chunk as its sender (the allocator, or a replayer).
    keys: Keyring,
}

impl JournalWriter {
    /// Open the journal publisher of `topic` (the journal, or a replay's
    /// input). `lossless`: block while a subscriber's buffer is full (a
    /// replay's input) rather than drop.
    pub fn open(
        node: &iceoryx2::node::Node<Ipc>,
        topic: &Topic<Msg<JournalChunk>>,
        incarnation: u32,
        lossless: bool,
        keys: Keyring,
    ) -> Result<Self, IpcError> {
        let factory = ipc::open(node, topic, 0)?;
        let publisher =
            if lossless { ipc::lossless_publisher(node, topic, 0)? } else { ipc::publisher(node, topic, 0)? };
        Ok(JournalWriter { factory, publisher, incarnation, seq: 0, subscribers: 0, last_snapshot: None, keys })
    }

    /// How many subscribe now, and whether a snapshot is due: one arrived
    /// since the last call, or [`SNAPSHOT_EVERY`] passed while someone
    /// listens (so a recorder that joined unnoticed, or lost chunks, finds
    /// a state to start again from). Connects new subscribers.
    pub fn poll(&mut self) -> (usize, bool) {
        let n = self.factory.dynamic_config().number_of_subscribers();
        let periodic = n > 0 && self.last_snapshot.is_none_or(|t| t.elapsed() >= SNAPSHOT_EVERY);
        let due = n > self.subscribers || periodic;
        if due {
            let _ = self.publisher.update_connections();
            self.last_snapshot = Some(std::time::Instant::now());
        }
        self.subscribers = n;
        (n, due)
    }

    /// Publish one record (encoded, in as many chunks as it needs).
    pub fn send(&mut self, r: &Record, sim_time: f64) {
        let bytes = codec::encode_record(r);
        let mut parts = bytes.chunks(JOURNAL_CHUNK).peekable();
        if bytes.is_empty() {
            return;
        }
        while let Some(part) = parts.next() {
            self.seq += 1;
            let mut c = JournalChunk {
                header: Header {
                    incarnation: self.incarnation,
                    seq: self.seq,
                    sim_time,
                    mono_ns: mono_ns(),
                    ..Header::default()
                },
                len: part.len() as u32,
                last: u32::from(parts.peek().is_none()),
                ..JournalChunk::default()
            };
            c.bytes[..part.len()].copy_from_slice(part);
            let _ = self.publisher.send_copy(self.keys.sealed(c));
        }
    }
}

/// What reassembly yields.
#[derive(Debug, Clone, PartialEq)]
pub enum Assembled {
    /// A whole record's bytes.
    Record(Vec<u8>),
    /// Chunks were lost; the record they belonged to is dropped.
    Gap { lost_chunks: u64 },
    /// The sender restarted (a new incarnation).
    Restart,
}

/// Turns a stream of chunks back into records, noticing gaps.
#[derive(Debug, Default)]
pub struct Reassembler {
    buf: Vec<u8>,
    /// (incarnation, next seq) expected.
    expect: Option<(u32, u64)>,
    /// Discard until the end of the record in progress.
    skipping: bool,
    /// Chunks that claimed more than a chunk's bytes.
    pub malformed: u64,
}

impl Reassembler {
    /// Reassemble everything `sub` holds now that `believe` believes (a
    /// receiver with the sender's key checks its seal; an observer, which
    /// has none, takes what it sees). Each chunk is copied out of shared
    /// memory before it is looked at.
    pub fn receive_all(
        &mut self,
        sub: &ipc::Subscriber<JournalChunk>,
        out: &mut Vec<Assembled>,
        mut believe: impl FnMut(&JournalChunk) -> bool,
    ) {
        while let Ok(Some(c)) = sub.receive() {
            let chunk: JournalChunk = *c.payload();
            if believe(&chunk) {
                self.push(&chunk, out);
            }
        }
    }

    pub fn push(&mut self, c: &JournalChunk, out: &mut Vec<Assembled>) {
        let (inc, seq) = (c.header.incarnation, c.header.seq);
        match self.expect {
            Some((i, next)) if i == inc => {
                if seq != next {
                    out.push(Assembled::Gap { lost_chunks: seq.saturating_sub(next) });
                    self.buf.clear();
                    self.skipping = true;
                }
            }
            prev => {
                if prev.is_some() {
                    out.push(Assembled::Restart);
                }
                self.buf.clear();
                // Joined mid-stream: the record in progress is not whole.
                self.skipping = seq != 1;
            }
        }
        self.expect = Some((inc, seq + 1));
        let len = c.len as usize;
        if len > JOURNAL_CHUNK {
            self.malformed += 1;
            self.buf.clear();
            self.skipping = c.last == 0;
            return;
        }
        if !self.skipping {
            self.buf.extend_from_slice(&c.bytes[..len]);
        }
        if c.last != 0 {
            if !self.skipping {
                out.push(Assembled::Record(std::mem::take(&mut self.buf)));
            }
            self.skipping = false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn chunks(inc: u32, first_seq: u64, bytes: &[u8]) -> Vec<JournalChunk> {
        let parts: Vec<&[u8]> = bytes.chunks(JOURNAL_CHUNK).collect();
        parts
            .iter()
            .enumerate()
            .map(|(k, p)| {
                let mut c = JournalChunk {
                    header: Header { incarnation: inc, seq: first_seq + k as u64, ..Header::default() },
                    len: p.len() as u32,
                    last: u32::from(k + 1 == parts.len()),
                    ..JournalChunk::default()
                };
                c.bytes[..p.len()].copy_from_slice(p);
                c
            })
            .collect()
    }

    #[test]
    fn reassembles_multi_chunk_records_and_reports_gaps_and_restarts() {
        let big: Vec<u8> = (0..10_000u32).map(|i| i as u8).collect();
        let mut stream = chunks(0, 1, &big); // seq 1..=3
        stream.extend(chunks(0, 4, b"small")); // seq 4
        let lost = chunks(0, 5, &big); // seq 5..=7: drop the middle one
        stream.push(lost[0]);
        stream.push(lost[2]);
        stream.extend(chunks(0, 8, b"after")); // seq 8
        stream.extend(chunks(1, 1, b"restarted"));
        let mut r = Reassembler::default();
        let mut out = Vec::new();
        for c in &stream {
            r.push(c, &mut out);
        }
        assert_eq!(
            out,
            vec![
                Assembled::Record(big.clone()),
                Assembled::Record(b"small".to_vec()),
                Assembled::Gap { lost_chunks: 1 },
                Assembled::Record(b"after".to_vec()),
                Assembled::Restart,
                Assembled::Record(b"restarted".to_vec()),
            ]
        );
    }

    #[test]
    fn joining_mid_record_skips_the_partial_record() {
        let big = vec![7u8; 9000];
        let mut stream = chunks(0, 10, &big);
        stream.remove(0);
        stream.extend(chunks(0, 13, b"whole"));
        let mut r = Reassembler::default();
        let mut out = Vec::new();
        for c in &stream {
            r.push(c, &mut out);
        }
        assert_eq!(out, vec![Assembled::Record(b"whole".to_vec())]);
    }
}
