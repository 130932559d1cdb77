//! The UAV's requests: collect at a sink process, deliver to the ledger,
//! each answered by request-response, and its telemetry. Waiting for an
//! answer spins briefly, then blocks on the UAV's wake-up while telemetry
//! keeps going.
//!
//! Payloads move without serialization: a sink writes a hand-over's
//! payloads in place in its loaned message; the UAV copies the message's
//! header out, checks it, and copies each payload into its own memory
//! (what it carries, what its memory limit counts). A staged reading
//! (large, [`datamule_abi::uav_to_sink::Staged`]) comes as a sample
//! of its own, written by the sink when it produced it; the UAV checks
//! its header against the batch that lists it and keeps the sample
//! itself, copying nothing. A delivery is loaned from the UAV's segment
//! and written in place, and the ledger reads it there. The UAV keeps what
//! it carries until the ledger's ack, so a lost delivery is sent again.

use std::time::{Duration, Instant};

use datamule_abi::allocator_to_uav::Assignment;
use datamule_abi::topic;
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_abi::uav_to_ledger::{Delivery, DeliveryStatus};
use datamule_abi::uav_to_sink::{CollectBatch, CollectRequest, CollectStatus, Staged, STAGED};
use datamule_abi::{starts_new_message, Header, Reading, MAX_BATCH, MAX_BATCH_BYTES};
use datamule_wire::authority::Member;
use datamule_wire::child::Child;
use datamule_wire::ipc::{
    self, CollectClient, DeliverClient, IpcError, Notifier, PayloadSubscriber, Publisher, StagedSample, Subscriber,
    MAX_HELD_STAGED,
};
use iceoryx2::prelude::PayloadHeader;

use crate::agent::{Agent, Carried, Payload};

/// How long to wait for a sink's or the ledger's answer before retrying.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);
/// Telemetry goes on at this period while the UAV waits for an answer.
const TELEMETRY_WHILE_WAITING: Duration = Duration::from_millis(100);

/// The UAV's ports.
#[derive(Debug)]
pub struct Link<'c> {
    child: &'c Child,
    telemetry: Publisher<Telemetry>,
    assignments: Subscriber<Assignment>,
    deliver: DeliverClient,
    wake_allocator: Notifier,
    wake_ledger: Notifier,
    /// One collection client and wake-up per sink process, opened at start
    /// so memory does not grow as the UAV meets new sinks.
    collect: Vec<CollectClient>,
    wake_sinks: Vec<Notifier>,
    /// Each sink process's staged payloads, where it stages (it hosts a
    /// sink whose readings are staged, [`ipc::stages`]): elsewhere no
    /// subscriber, and nothing to poll between hand-overs.
    staged: Vec<Option<PayloadSubscriber>>,
    /// Buffers of delivered payloads, reused by the next collections.
    pool: std::cell::RefCell<Pool>,
}

impl<'c> Link<'c> {
    /// The ports of UAV `u`.
    pub fn open(child: &'c Child, u: usize) -> Result<Self, IpcError> {
        let node = child.node();
        let mut collect = Vec::new();
        let mut wake_sinks = Vec::new();
        let mut staged = Vec::new();
        let (p, cfg) = (&child.scenario.problem, &child.cfg);
        for k in 0..child.info.sink_procs {
            collect.push(ipc::collect_client(node, k)?);
            wake_sinks.push(ipc::notifier(node, &topic::WAKE_SINK, k)?);
            let mut hosted = cfg.sinks_of_process(k, p.sinks.len());
            let stages = hosted.any(|s| ipc::stages(cfg.reading_bytes_of(&p.sinks[s].id) as usize));
            staged.push(if stages { Some(ipc::payload_subscriber(node, k)?) } else { None });
        }
        Ok(Link {
            child,
            telemetry: ipc::publisher(node, &topic::TELEMETRY, 0)?,
            assignments: ipc::subscriber(node, &topic::ASSIGNMENT, u)?,
            deliver: ipc::deliver_client(node)?,
            wake_allocator: ipc::notifier(node, &topic::WAKE_ALLOCATOR, 0)?,
            wake_ledger: ipc::notifier(node, &topic::WAKE_LEDGER, 0)?,
            collect,
            wake_sinks,
            staged,
            pool: std::cell::RefCell::new(Pool::new(child.scenario.problem.uavs.get(u).and_then(|v| v.memory))),
        })
    }

    /// Read the assignments waiting (copied out of shared memory; the
    /// agent checks them when it takes them, [`Agent::take_heard`]).
    pub fn read_assignments(&self, agent: &mut Agent<'_>) {
        while let Ok(Some(sample)) = self.assignments.receive() {
            let a: Assignment = *sample.payload();
            // Only the allocator's process plans.
            if !self.child.believe(&sample.header().node_id(), Member::ALLOCATOR, Some(a.header.incarnation)) {
                continue;
            }
            // The service is this UAV's own: another UAV's assignment on it
            // is malformed.
            if a.uav as usize == agent.u {
                agent.hear(&a);
            } else {
                agent.saved.dropped_messages += 1;
            }
        }
    }

    /// Publish the agent's telemetry and wake the allocator.
    pub fn send_telemetry(&self, agent: &mut Agent<'_>) {
        let _ = self.telemetry.send_copy(agent.telemetry());
        let _ = self.wake_allocator.notify();
    }

    /// Wait for the answers to one request, keeping telemetry going:
    /// `take` reads what has come and says whether the last answer is in.
    /// Whether it came before the timeout (or termination).
    fn await_answers(&self, agent: &mut Agent<'_>, mut take: impl FnMut() -> bool) -> bool {
        let start = Instant::now();
        // A server that answers at once is caught spinning, without a wake-up
        // on either side (`datamule bench --only answer`).
        if ipc::spin_for(ipc::ANSWER_SPIN, &mut take) {
            return true;
        }
        while start.elapsed() < ANSWER_TIMEOUT {
            if take() {
                return true;
            }
            // Assignments are read while waiting (and taken once the answer
            // is in), so a slow answer does not delay a new plan.
            self.read_assignments(agent);
            self.child.beat();
            if self.child.node().wait(Duration::ZERO).is_err() {
                return false;
            }
            let _ = self.child.wake().timed_wait(|_| {}, Duration::from_millis(5));
            if agent.last_telemetry.elapsed() >= TELEMETRY_WHILE_WAITING {
                self.send_telemetry(agent);
            }
        }
        false
    }

    /// Drop the staged samples waiting that no hand-over of this UAV's
    /// is taking: other UAVs' (every UAV hears every sink process's), or
    /// a timed-out one's. Called between hand-overs, so each sample's
    /// slot goes back to its sink soon.
    pub fn drop_stale_staged(&self) {
        for sub in self.staged.iter().flatten() {
            drop_all(sub);
        }
    }

    /// Collect `sink`'s pending readings (as many as the memory left
    /// allows); whether the sink answered.
    pub fn collect(&self, agent: &mut Agent<'_>, sink: usize) -> bool {
        let k = sink / agent.per_proc;
        let (Some(client), Some(wake)) = (self.collect.get(k), self.wake_sinks.get(k)) else { return false };
        let staged = self.staged.get(k).and_then(Option::as_ref);
        let max_staged = match staged {
            Some(sub) => {
                drop_all(sub);
                let held = agent
                    .carried
                    .iter()
                    .filter(|c| {
                        matches!(c.payload, Payload::Staged(_)) && c.reading.sink as usize / agent.per_proc == k
                    })
                    .count();
                MAX_HELD_STAGED.saturating_sub(held) as u32
            }
            None => 0,
        };
        let room = agent.p.uavs[agent.u].memory.map_or(u64::MAX, |m| m.saturating_sub(agent.carried_bytes()));
        let req = CollectRequest {
            header: agent.header(),
            uav: agent.u as u32,
            sink: sink as u32,
            max_bytes: room,
            max_staged,
            _reserved: 0,
        };
        let Ok(pending) = client.send_copy(req) else { return false };
        let _ = wake.notify();
        let mut got: Vec<Carried> = Vec::new();
        let mut expect: Vec<Reading> = Vec::new();
        let mut refused = 0u64;
        let mut hold = Hold { room, on_board: agent.own_carried_bytes() };
        let answered = self.await_answers(agent, || {
            while let Ok(Some(answer)) = pending.receive() {
                // Only the sink process's own answer counts.
                if !self.child.believe(&answer.header().node_id(), Member::sink(k), None) {
                    continue;
                }
                // The header is copied out of shared memory before it is
                // checked; each payload is checked against the slice it is in.
                let (b, bad) =
                    take_answer(&answer, sink, &mut hold, &mut self.pool.borrow_mut(), &mut got, &mut expect);
                refused += bad;
                if b.more == 0 {
                    return true;
                }
            }
            false
        });
        if let (true, Some(staged)) = (answered, staged) {
            // Sent before the batches that list them: here by now, unless
            // this UAV's buffer was full (the sink hands them again after
            // the lease).
            let from_sink = |s: &StagedSample| self.child.believe(&s.header().node_id(), Member::sink(k), None);
            refused += take_staged(staged, &req, &from_sink, &mut expect, &mut got);
        }
        agent.saved.dropped_messages += refused;
        agent.carried.extend(got);
        answered
    }

    /// Deliver everything carried to the ledger at `base`, batch by batch;
    /// a batch is dropped only after its ack. Whether all were acked.
    pub fn deliver(&self, agent: &mut Agent<'_>, base: usize) -> bool {
        while !agent.carried.is_empty() {
            let n = batch_len(&agent.carried);
            let bytes: usize = agent.carried[..n].iter().map(|c| c.payload.len()).sum();
            let mut msg = match self.deliver.loan_slice_uninit(bytes.max(1)) {
                Ok(m) => m,
                Err(e) => {
                    tracing::warn!("cannot loan {bytes} bytes for a delivery: {e:?}");
                    return false;
                }
            };
            let mut d = Delivery {
                header: agent.header(),
                uav: agent.u as u32,
                base: base as u32,
                count: n as u32,
                ..Delivery::default()
            };
            let buf = msg.payload_mut();
            let mut at = 0;
            for (k, c) in agent.carried[..n].iter().enumerate() {
                write_bytes(&mut buf[at..at + c.payload.len()], &c.payload);
                d.readings[k] = Reading { offset: at as u64, bytes: c.payload.len() as u32, ..c.reading };
                at += c.payload.len();
            }
            for byte in &mut buf[at..] {
                byte.write(0);
            }
            *msg.user_header_mut() = d;
            // SAFETY: every byte of the payload was written just above: the
            // readings' payloads back to back, then zeros to the end (the
            // one byte of an empty delivery).
            #[allow(unsafe_code)]
            let msg = unsafe { msg.assume_init() };
            let pending = match msg.send() {
                Ok(p) => p,
                Err(e) => {
                    tracing::warn!("delivery not sent: {e:?}");
                    return false;
                }
            };
            let _ = self.wake_ledger.notify();
            let mut ack = None;
            let answered = self.await_answers(agent, || {
                if let Ok(Some(a)) = pending.receive() {
                    // Only the ledger's ack lets the UAV drop its copies.
                    if self.child.believe(&a.header().node_id(), Member::LEDGER, None) {
                        ack = Some(*a.payload());
                    }
                }
                ack.is_some()
            });
            match ack {
                Some(a) if answered && a.status() == Some(DeliveryStatus::Committed) => {
                    agent.saved.delivered += a.accepted as u64;
                    agent.saved.duplicates += a.duplicates as u64;
                    if a.forged + a.rejected > 0 {
                        tracing::warn!("the ledger refused {} readings (MAC) and {} (malformed)", a.forged, a.rejected);
                    }
                    let delivered: Vec<Carried> = agent.carried.drain(..n).collect();
                    let on_board = agent.own_carried_bytes();
                    let mut pool = self.pool.borrow_mut();
                    for c in delivered {
                        match c.payload {
                            Payload::Own(b) => pool.give(b, on_board),
                            // Read once, for the delivery: its pages go back
                            // with it, and its slot to the sink.
                            Payload::Staged(s) => {
                                ipc::give_back_read_pages(&s);
                            }
                        }
                    }
                }
                None => {
                    tracing::warn!("no delivery ack within {ANSWER_TIMEOUT:?}");
                    return false;
                }
                _ => return false,
            }
        }
        true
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

/// Copy `src` into the uninitialised `dst` of the same length, byte by
/// byte (`write_copy_of_slice` is newer than the workspace's minimum Rust).
fn write_bytes(dst: &mut [std::mem::MaybeUninit<u8>], src: &[u8]) {
    debug_assert_eq!(dst.len(), src.len());
    for (d, s) in dst.iter_mut().zip(src) {
        d.write(*s);
    }
}

/// Readings at the front of `carried` that go in one delivery: at most
/// [`MAX_BATCH`], and at most [`MAX_BATCH_BYTES`] of payload (one at least).
fn batch_len(carried: &[Carried]) -> usize {
    let mut bytes = 0u64;
    let mut n = 0;
    for c in carried {
        let next = c.payload.len() as u64;
        if starts_new_message(n, bytes, next, MAX_BATCH, MAX_BATCH_BYTES as u64) {
            break;
        }
        bytes += next;
        n += 1;
    }
    n
}

/// [`take_batch`] of a batch received (its header copied out first), whose
/// pages the UAV then gives back ([`ipc::give_back_read_pages`]): what it
/// carries is its own copy, and the sinks' segments it has read stay out
/// of its RSS. Returns the header and the readings refused.
pub fn take_answer(
    answer: &ipc::CollectAnswer,
    sink: usize,
    hold: &mut Hold,
    pool: &mut Pool,
    got: &mut Vec<Carried>,
    expect: &mut Vec<Reading>,
) -> (CollectBatch, u64) {
    let b: CollectBatch = *answer.user_header();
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
fn drop_all(sub: &ipc::PayloadSubscriber) {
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
    from_sink: &impl Fn(&StagedSample) -> bool,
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
            Some(i) if from_sink(&s) => {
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

    #[test]
    fn deliveries_are_cut_by_count_and_bytes() {
        let c = |bytes: usize| Carried { reading: Reading::default(), payload: vec![0; bytes].into() };
        assert_eq!(batch_len(&(0..300).map(|_| c(1)).collect::<Vec<_>>()), MAX_BATCH);
        assert_eq!(batch_len(&[c(MAX_BATCH_BYTES / 2), c(MAX_BATCH_BYTES / 2), c(1)]), 2);
        assert_eq!(batch_len(&[c(MAX_BATCH_BYTES + 5), c(1)]), 1, "one at least");
        assert_eq!(batch_len(&[]), 0);
    }
}
