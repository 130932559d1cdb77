//! What the UAV takes on board in a hand-over: a batch's payloads copied
//! into its own memory (from a pool of reused buffers), a staged sample
//! kept as it is; each reading checked against the batch and the request
//! it answers.

use datamule_abi::uav_to_sink::{CollectBatch, CollectRequest, CollectStatus, Staged, STAGED};
use datamule_abi::{Header, Reading, MAX_BATCH};
use datamule_wire::ipc::{self, StagedSample};

use crate::agent::OnBoard;

/// A reading on board the UAV process.
pub type Carried = crate::agent::Carried<Payload>;

/// A payload on board: copied out of the sink's batch into the UAV's own
/// memory, or the sink's staged sample itself, held until it is delivered
/// (its bytes stay in the sink process's segment).
#[derive(Debug)]
pub enum Payload {
    Own(Box<[u8]>),
    Staged(StagedSample),
}

impl std::ops::Deref for Payload {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        match self {
            Payload::Own(b) => b,
            Payload::Staged(s) => s.payload(),
        }
    }
}

impl OnBoard for Payload {
    fn staged(&self) -> bool {
        matches!(self, Payload::Staged(_))
    }
}

impl From<Vec<u8>> for Payload {
    fn from(v: Vec<u8>) -> Self {
        Payload::Own(v.into())
    }
}

/// Payload buffers the UAV has delivered, kept for its next collections
/// (readings of a sink have one size): a fresh buffer costs a page fault
/// per 4 KiB and its release gives the pages back, which made a 4 MiB
/// hand-over 3x slower (`datamule bench --only handover`). Spare and
/// carried bytes together stay within the most the UAV has carried at
/// once (and its memory): the pool never takes it beyond a peak it had.
#[derive(Debug, Default)]
pub struct Pool {
    spare: std::collections::HashMap<usize, Vec<Box<[u8]>>>,
    bytes: u64,
    memory: Option<u64>,
    /// The most payload bytes carried at once so far.
    peak: u64,
}

impl Pool {
    pub fn new(memory: Option<u64>) -> Pool {
        Pool { memory, ..Pool::default() }
    }

    /// What spare and carried bytes stay within.
    fn cap(&self) -> u64 {
        self.memory.map_or(self.peak, |m| m.min(self.peak))
    }

    /// A copy of `src` in a spare buffer of its length if there is one;
    /// `carried`: payload bytes on board now.
    pub fn copy_of(&mut self, src: &[u8], carried: u64) -> Box<[u8]> {
        let len = src.len();
        self.peak = self.peak.max(carried + len as u64);
        if let Some(mut b) = self.spare.get_mut(&len).and_then(Vec::pop) {
            self.bytes -= len as u64;
            b.copy_from_slice(src);
            return b;
        }
        // A fresh one: spares of other sizes go first if it would not fit.
        while self.bytes + carried + len as u64 > self.cap() {
            let Some(k) = self.spare.iter().find(|(_, v)| !v.is_empty()).map(|(&k, _)| k) else { break };
            if self.spare.get_mut(&k).and_then(Vec::pop).is_some() {
                self.bytes -= k as u64;
            }
        }
        src.into()
    }

    /// Keep a delivered payload's buffer if it fits beside `carried`.
    pub fn give(&mut self, b: Box<[u8]>, carried: u64) {
        if self.bytes + carried + b.len() as u64 <= self.cap() {
            self.bytes += b.len() as u64;
            self.spare.entry(b.len()).or_default().push(b);
        }
    }

    /// Bytes held spare.
    pub fn bytes(&self) -> u64 {
        self.bytes
    }
}

/// [`take_batch`] of a batch received (its header copied out first), whose
/// pages the UAV then gives back ([`ipc::give_back_read_pages`]): what it
/// carries is its own copy, and the sinks' segments it has read stay out
/// of its RSS. Returns the header and the readings refused.
pub fn take_answer(
    answer: &ipc::CollectAnswer,
    b: CollectBatch,
    sink: usize,
    hold: &mut Hold,
    pool: &mut Pool,
    got: &mut Vec<Carried>,
    expect: &mut Vec<Reading>,
) -> (CollectBatch, u64) {
    let refused = take_batch(&b, answer.payload(), sink, hold, pool, got, expect);
    ipc::give_back_read_pages(answer);
    (b, refused)
}

/// What a UAV can still take in a hand-over, and what it holds already:
/// payload bytes. Each reading taken moves its bytes from one to the other.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hold {
    /// Bytes it can still carry (u64::MAX: no limit).
    pub room: u64,
    /// Bytes on board in its own memory (copies, not staged samples): what
    /// the payload pool counts its peak from.
    pub on_board: u64,
}

/// Take the readings of one hand-over batch of `sink` (its header `b`,
/// copied out; its payload slice `slice`) into `got`, copying each payload
/// out, as far as `hold.room` allows; a staged reading (at [`STAGED`])
/// goes into `expect`, its room kept for its sample ([`take_staged`]).
/// Returns how many readings were refused as malformed (not this sink's,
/// seq 0, a time that is not finite, a payload outside the slice).
pub fn take_batch(
    b: &CollectBatch,
    slice: &[u8],
    sink: usize,
    hold: &mut Hold,
    pool: &mut Pool,
    got: &mut Vec<Carried>,
    expect: &mut Vec<Reading>,
) -> u64 {
    let ok = b.status() == Some(CollectStatus::Ok);
    if !ok || b.sink as usize != sink {
        return u64::from(ok);
    }
    let n = (b.count as usize).min(MAX_BATCH);
    let mut refused = (b.count as usize).saturating_sub(MAX_BATCH) as u64;
    for r in &b.readings[..n] {
        let staged = r.offset == STAGED;
        let payload = if staged { None } else { r.payload_in(slice) };
        let ok = r.sink as usize == sink && r.seq > 0 && r.produced_at.is_finite();
        if !ok || !(staged || payload.is_some()) {
            refused += 1;
            continue;
        }
        let len = r.bytes as u64;
        if len > hold.room {
            // More than asked for: left at the sink, which hands it again.
            continue;
        }
        match payload {
            Some(p) => {
                let own = Payload::Own(pool.copy_of(p, hold.on_board));
                got.push(Carried { reading: Reading { offset: 0, ..*r }, payload: own });
                hold.on_board += len;
            }
            None => expect.push(*r),
        }
        hold.room -= len;
    }
    refused
}

/// Drop every staged sample waiting on `sub`, and the pages reading it
/// mapped ([`ipc::give_back_read_pages`]).
pub(crate) fn drop_all(sub: &ipc::PayloadSubscriber) {
    while let Ok(Some(s)) = sub.receive() {
        ipc::give_back_read_pages(&s);
    }
}

/// Take the staged samples of request `req` waiting on `sub` into `got`:
/// each must come from the sink process (`from_sink`, on its header), be
/// addressed to this request, and match a reading its batches listed
/// (`expect`: sink, seq, size, time and MAC), its payload that size.
/// Samples addressed elsewhere are dropped (every UAV hears them); a
/// listed reading whose sample is missing stays with the sink. Returns
/// how many were refused as malformed.
pub fn take_staged(
    sub: &ipc::PayloadSubscriber,
    req: &CollectRequest,
    from_sink: &impl Fn(&StagedSample, &Staged) -> bool,
    expect: &mut Vec<Reading>,
    got: &mut Vec<Carried>,
) -> u64 {
    let mut refused = 0;
    let Header { incarnation, seq, .. } = req.header;
    while let Ok(Some(s)) = sub.receive() {
        // Copied out of shared memory before it is checked.
        let tag: Staged = *s.user_header();
        let r = Reading { offset: STAGED, ..tag.reading };
        let listed = expect.iter().position(|e| *e == r).filter(|_| s.payload().len() == r.bytes as usize);
        match listed {
            _ if (tag.to_uav, tag.to_incarnation, tag.to_request) != (req.uav, incarnation, seq) => {}
            Some(i) if from_sink(&s, &tag) => {
                expect.swap_remove(i);
                got.push(Carried { reading: Reading { offset: 0, ..r }, payload: Payload::Staged(s) });
                continue;
            }
            _ => refused += 1,
        }
        // Not kept: another's, or malformed.
        ipc::give_back_read_pages(&s);
    }
    if !expect.is_empty() {
        tracing::debug!("{} staged readings listed but not received (left to the lease)", expect.len());
        expect.clear();
    }
    refused
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reading(seq: u64, offset: u64, bytes: u32) -> Reading {
        Reading { sink: 3, seq, produced_at: 1.0, offset, bytes, ..Reading::default() }
    }

    #[test]
    fn a_batch_is_taken_only_where_it_is_well_formed_and_fits() {
        let slice: Vec<u8> = (0..100).collect();
        let mut b = CollectBatch { sink: 3, count: 7, ..CollectBatch::default() };
        b.readings[0] = reading(1, 0, 10);
        b.readings[1] = reading(2, 95, 10); // past the slice's end
        b.readings[2] = Reading { sink: 4, ..reading(3, 10, 10) }; // another sink's
        b.readings[3] = reading(4, 10, 30);
        b.readings[4] = reading(6, STAGED, 3); // staged: its sample follows
        b.readings[5] = reading(5, 40, 30); // does not fit the room left
        b.readings[6] = reading(7, STAGED, 30); // staged, does not fit either
        let mut got = Vec::new();
        let mut expect = Vec::new();
        let mut pool = Pool::new(Some(45));
        let mut hold = Hold { room: 45, on_board: 0 };
        assert_eq!(take_batch(&b, &slice, 3, &mut hold, &mut pool, &mut got, &mut expect), 2);
        assert_eq!(hold, Hold { room: 2, on_board: 40 }, "the three taken left the room, the two copied are on board");
        assert_eq!(got.iter().map(|c| c.reading.seq).collect::<Vec<_>>(), vec![1, 4]);
        assert_eq!(expect, vec![reading(6, STAGED, 3)], "the staged one is expected, its room kept");
        assert_eq!(&got[1].payload[..], &slice[10..40]);
        // A count beyond the batch's capacity: the excess is refused.
        b.count = u32::MAX;
        let free = || Hold { room: u64::MAX, on_board: 0 };
        assert!(
            take_batch(&b, &slice, 3, &mut free(), &mut pool, &mut Vec::new(), &mut Vec::new())
                >= u32::MAX as u64 - MAX_BATCH as u64
        );
        // Another sink's answer is not ours.
        let other = CollectBatch { sink: 9, ..b };
        assert_eq!(take_batch(&other, &slice, 3, &mut free(), &mut pool, &mut got, &mut expect), 1);
    }

    #[test]
    fn a_uav_without_a_memory_limit_keeps_a_buffer_for_every_reading_it_carried() {
        // Four readings of 10 bytes in one batch, taken by a UAV with no
        // limit: the pool's peak is the 40 bytes carried, so all four
        // buffers are kept for the next hand-over (before, its peak counted
        // only the reading being copied, and three of four were freed).
        let slice = vec![7u8; 40];
        let mut b = CollectBatch { sink: 3, count: 4, ..CollectBatch::default() };
        for k in 0..4 {
            b.readings[k] = reading(k as u64 + 1, 10 * k as u64, 10);
        }
        let mut pool = Pool::new(None);
        let mut got = Vec::new();
        let mut hold = Hold { room: u64::MAX, on_board: 0 };
        assert_eq!(take_batch(&b, &slice, 3, &mut hold, &mut pool, &mut got, &mut Vec::new()), 0);
        assert_eq!(hold.on_board, 40);
        for c in got.drain(..) {
            let Payload::Own(b) = c.payload else { panic!("a batch's payload is copied") };
            pool.give(b, 0);
        }
        assert_eq!(pool.bytes(), 40);
    }

    #[test]
    fn the_pool_reuses_buffers_and_keeps_within_its_peak_and_the_memory() {
        let mut pool = Pool::new(Some(100));
        let a = pool.copy_of(&[1; 30], 0);
        let ptr = a.as_ptr();
        pool.give(a, 0);
        assert_eq!(pool.bytes(), 30);
        // The same size again: the same buffer, with the new bytes.
        let b = pool.copy_of(&[2; 30], 0);
        assert_eq!((b.as_ptr(), &b[..]), (ptr, &[2u8; 30][..]));
        assert_eq!(pool.bytes(), 0);
        // Kept only while spare + carried stay within the peak (30 so far).
        pool.give(b, 10);
        assert_eq!(pool.bytes(), 0, "30 spare beside 10 carried is over the peak of 30");
        // A peak of 150 carried (beyond the memory: the cap is 100).
        let big = [pool.copy_of(&[0; 40], 0), pool.copy_of(&[0; 50], 40), pool.copy_of(&[0; 60], 90)];
        let [x, y, z] = big;
        pool.give(x, 110);
        assert_eq!(pool.bytes(), 0, "40 beside 110 carried is over the memory");
        pool.give(y, 0);
        pool.give(z, 0);
        assert_eq!(pool.bytes(), 50, "60 more beside 50 spare is over the memory");
        // A fresh 70 beside 0 carried: spares go until it fits.
        let _ = pool.copy_of(&[3; 70], 0);
        assert!(pool.bytes() + 70 <= 100, "spare {}", pool.bytes());
        // Without a memory limit, the peak alone bounds it.
        let mut free = Pool::new(None);
        let one = free.copy_of(&[0; 10], 0);
        free.give(one, 0);
        free.give(vec![0; 10].into(), 0);
        assert_eq!(free.bytes(), 10);
    }
}
