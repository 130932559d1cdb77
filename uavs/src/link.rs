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

use std::cell::{Cell, RefCell};
use std::time::{Duration, Instant};

use datamule_abi::allocator_to_uav::Assignment;
use datamule_abi::topic;
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_abi::uav_to_ledger::{Delivery, DeliveryAck, DeliveryStatus};
use datamule_abi::uav_to_sink::{CollectBatch, CollectRequest, Staged};
use datamule_abi::{starts_new_message, Header, Reading, MAX_BATCH, MAX_BATCH_BYTES};
use datamule_wire::authority::Member;
use datamule_wire::child::Child;
use datamule_wire::clock::{mono_ns, SimClock, Stamper};
use datamule_wire::ipc::{
    self, CollectClient, DeliverClient, IpcError, Notifier, PayloadSubscriber, Publisher, StagedSample, Subscriber,
    MAX_HELD_STAGED,
};
use iceoryx2::prelude::PayloadHeader;

use crate::agent::{Agent, OnBoard};
use crate::onboard::{drop_all, take_answer, take_staged, Carried, Hold, Payload, Pool};

/// The agent the process flies: it carries shared-memory samples.
pub type UavAgent<'p> = Agent<'p, Payload>;

/// How long to wait for a sink's or the ledger's answer before retrying.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);
/// Telemetry goes on at this period while the UAV waits for an answer.
const TELEMETRY_WHILE_WAITING: Duration = Duration::from_millis(100);

/// The UAV's ports, opened before the start.
#[derive(Debug)]
pub struct Ports<'c> {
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
    /// Sinks a sink process hosts ([`RuntimeConfig::sinks_per_process`]).
    ///
    /// [`RuntimeConfig::sinks_per_process`]: datamule_wire::config::RuntimeConfig::sinks_per_process
    per_proc: usize,
    memory: Option<u64>,
}

/// The UAV's ports once the run has started: its messages stamped on the
/// run's clock. It does the talking for the agent and changes it only
/// through the agent's own methods.
#[derive(Debug)]
pub struct Link<'c> {
    ports: Ports<'c>,
    stamp: RefCell<Stamper>,
    clock: SimClock,
    /// When telemetry last went out.
    sent_telemetry: Cell<Instant>,
    /// Buffers of delivered payloads, reused by the next collections.
    pool: RefCell<Pool>,
}

impl<'c> Ports<'c> {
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
        Ok(Ports {
            child,
            telemetry: ipc::publisher(node, &topic::TELEMETRY, 0)?,
            assignments: ipc::subscriber(node, &topic::ASSIGNMENT, u)?,
            deliver: ipc::deliver_client(node)?,
            wake_allocator: ipc::notifier(node, &topic::WAKE_ALLOCATOR, 0)?,
            wake_ledger: ipc::notifier(node, &topic::WAKE_LEDGER, 0)?,
            collect,
            wake_sinks,
            staged,
            per_proc: cfg.sinks_per_process,
            memory: p.uavs.get(u).and_then(|v| v.memory),
        })
    }

    /// Started: messages go out under `stamp` (its clock the run's).
    pub fn start(self, stamp: Stamper) -> Link<'c> {
        let memory = self.memory;
        Link {
            ports: self,
            clock: stamp.clock,
            stamp: RefCell::new(stamp),
            sent_telemetry: Cell::new(Instant::now()),
            pool: RefCell::new(Pool::new(memory)),
        }
    }
}

impl Link<'_> {
    /// The header of the next message.
    fn header(&self) -> Header {
        self.stamp.borrow_mut().stamp()
    }

    /// Read the assignments waiting (copied out of shared memory; the
    /// agent checks them when it takes them, [`Agent::take_heard`]).
    pub fn read_assignments(&self, agent: &mut UavAgent<'_>) {
        while let Ok(Some(sample)) = self.ports.assignments.receive() {
            let a: Assignment = *sample.payload();
            // Only the allocator's process plans.
            if !self.ports.child.believe(&sample.header().node_id(), Member::ALLOCATOR, &a, Some(a.header.incarnation))
            {
                continue;
            }
            // (The service is this UAV's own: the agent refuses another
            // UAV's assignment on it.)
            agent.hear(&a, self.clock.now(), mono_ns());
        }
    }

    /// Publish the agent's telemetry and wake the allocator.
    pub fn send_telemetry(&self, agent: &UavAgent<'_>) {
        let _ = self.ports.telemetry.send_copy(self.ports.child.sealed(agent.telemetry(self.header())));
        let _ = self.ports.wake_allocator.notify();
        self.sent_telemetry.set(Instant::now());
    }

    /// Whether telemetry last went out `period` ago or longer.
    pub fn telemetry_due(&self, period: Duration) -> bool {
        self.sent_telemetry.get().elapsed() >= period
    }

    /// Wait for the answers to one request, keeping telemetry going:
    /// `take` reads what has come and says whether the last answer is in.
    /// Whether it came before the timeout (or termination).
    fn await_answers(&self, agent: &mut UavAgent<'_>, mut take: impl FnMut() -> bool) -> bool {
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
            let child = self.ports.child;
            child.beat();
            if child.node().wait(Duration::ZERO).is_err() {
                return false;
            }
            let _ = child.wake().timed_wait(|_| {}, Duration::from_millis(5));
            if self.telemetry_due(TELEMETRY_WHILE_WAITING) {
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
        for sub in self.ports.staged.iter().flatten() {
            drop_all(sub);
        }
    }

    /// Collect `sink`'s pending readings (as many as the memory left
    /// allows); whether the sink answered.
    pub fn collect(&self, agent: &mut UavAgent<'_>, sink: usize) -> bool {
        let Ports { child, per_proc, .. } = self.ports;
        let k = sink / per_proc;
        let (Some(client), Some(wake)) = (self.ports.collect.get(k), self.ports.wake_sinks.get(k)) else {
            return false;
        };
        let staged = self.ports.staged.get(k).and_then(Option::as_ref);
        let max_staged = match staged {
            Some(sub) => {
                drop_all(sub);
                let held = agent
                    .carried()
                    .iter()
                    .filter(|c| c.payload.staged() && c.reading.sink as usize / per_proc == k)
                    .count();
                MAX_HELD_STAGED.saturating_sub(held) as u32
            }
            None => 0,
        };
        let room = agent.room();
        let req = child.sealed(CollectRequest {
            header: self.header(),
            uav: agent.uav() as u32,
            sink: sink as u32,
            max_bytes: room,
            max_staged,
            _reserved: 0,
        });
        let Ok(pending) = client.send_copy(req) else { return false };
        let _ = wake.notify();
        let mut got: Vec<Carried> = Vec::new();
        let mut expect: Vec<Reading> = Vec::new();
        let mut refused = 0u64;
        let mut hold = Hold { room, on_board: agent.own_carried_bytes() };
        let answered = self.await_answers(agent, || {
            while let Ok(Some(answer)) = pending.receive() {
                // Only the sink process's own answer counts: its header is
                // copied out of shared memory, its seal checked, and the
                // copy is what is used.
                let b: CollectBatch = *answer.user_header();
                if !child.believe(&answer.header().node_id(), Member::sink(k), &b, None) {
                    continue;
                }
                // The header is copied out of shared memory before it is
                // checked; each payload is checked against the slice it is in.
                let (b, bad) =
                    take_answer(&answer, b, sink, &mut hold, &mut self.pool.borrow_mut(), &mut got, &mut expect);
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
            let from_sink =
                |s: &StagedSample, h: &Staged| child.believe(&s.header().node_id(), Member::sink(k), h, None);
            refused += take_staged(staged, &req, &from_sink, &mut expect, &mut got);
        }
        agent.took(got, refused);
        answered
    }

    /// Deliver everything carried to the ledger at `base`, batch by batch;
    /// a batch is dropped only after its ack. Whether all were acked.
    pub fn deliver(&self, agent: &mut UavAgent<'_>, base: usize) -> bool {
        while !agent.carried().is_empty() {
            let n = batch_len(agent.carried());
            let bytes: usize = agent.carried()[..n].iter().map(|c| c.payload.len()).sum();
            let mut msg = match self.ports.deliver.loan_slice_uninit(bytes.max(1)) {
                Ok(m) => m,
                Err(e) => {
                    tracing::warn!("cannot loan {bytes} bytes for a delivery: {e:?}");
                    return false;
                }
            };
            let mut d = Delivery {
                header: self.header(),
                uav: agent.uav() as u32,
                base: base as u32,
                count: n as u32,
                ..Delivery::default()
            };
            let buf = msg.payload_mut();
            let mut at = 0;
            for (k, c) in agent.carried()[..n].iter().enumerate() {
                write_bytes(&mut buf[at..at + c.payload.len()], &c.payload);
                d.readings[k] = Reading { offset: at as u64, bytes: c.payload.len() as u32, ..c.reading };
                at += c.payload.len();
            }
            for byte in &mut buf[at..] {
                byte.write(0);
            }
            *msg.user_header_mut() = self.ports.child.sealed(d);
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
            let _ = self.ports.wake_ledger.notify();
            let mut ack = None;
            let answered = self.await_answers(agent, || {
                if let Ok(Some(a)) = pending.receive() {
                    // Only the ledger's ack lets the UAV drop its copies.
                    let msg: DeliveryAck = *a.payload();
                    if self.ports.child.believe(&a.header().node_id(), Member::LEDGER, &msg, None) {
                        ack = Some(msg);
                    }
                }
                ack.is_some()
            });
            match ack {
                Some(a) if answered && a.status() == Some(DeliveryStatus::Committed) => {
                    if a.forged + a.rejected > 0 {
                        tracing::warn!("the ledger refused {} readings (MAC) and {} (malformed)", a.forged, a.rejected);
                    }
                    let delivered = agent.acked(n, a.accepted as u64, a.duplicates as u64);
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deliveries_are_cut_by_count_and_bytes() {
        let c = |bytes: usize| Carried { reading: Reading::default(), payload: vec![0; bytes].into() };
        assert_eq!(batch_len(&(0..300).map(|_| c(1)).collect::<Vec<_>>()), MAX_BATCH);
        assert_eq!(batch_len(&[c(MAX_BATCH_BYTES / 2), c(MAX_BATCH_BYTES / 2), c(1)]), 2);
        assert_eq!(batch_len(&[c(MAX_BATCH_BYTES + 5), c(1)]), 1, "one at least");
        assert_eq!(batch_len(&[]), 0);
    }
}
