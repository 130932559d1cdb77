//! The UAV's requests: collect at a sink process, deliver to the ledger,
//! each answered by request-response, and its telemetry. Waiting for an
//! answer spins briefly, then blocks on the UAV's wake-up while telemetry
//! keeps going.

use std::time::{Duration, Instant};

use datamule_wire::abi::allocator_to_uav::Assignment;
use datamule_wire::abi::uav_to_allocator::Telemetry;
use datamule_wire::abi::uav_to_ledger::{Delivery, DeliveryAck};
use datamule_wire::abi::uav_to_sink::{CollectBatch, CollectRequest};
use datamule_wire::abi::MAX_BATCH;
use datamule_wire::child::Child;
use datamule_wire::ipc::{self, Client, Ipc, IpcError, Notifier, Publisher, Subscriber};
use iceoryx2::prelude::ZeroCopySend;

use crate::agent::Agent;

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
    deliver: Client<Delivery, DeliveryAck>,
    wake_allocator: Notifier,
    wake_ledger: Notifier,
    /// One collection client and wake-up per sink process, opened at start
    /// so memory does not grow as the UAV meets new sinks.
    collect: Vec<Client<CollectRequest, CollectBatch>>,
    wake_sinks: Vec<Notifier>,
}

impl<'c> Link<'c> {
    pub fn open(child: &'c Child) -> Result<Self, IpcError> {
        let node = child.node();
        let mut collect = Vec::new();
        let mut wake_sinks = Vec::new();
        for k in 0..child.info.sink_procs {
            collect.push(ipc::client::<CollectRequest, CollectBatch>(node, &ipc::collect_service(k))?);
            wake_sinks.push(ipc::notifier(node, &ipc::wake_sinks(k))?);
        }
        Ok(Link {
            child,
            telemetry: ipc::publisher(&ipc::open_pubsub::<Telemetry>(node, ipc::TELEMETRY)?, ipc::TELEMETRY)?,
            assignments: ipc::subscriber(&ipc::open_pubsub::<Assignment>(node, ipc::ASSIGNMENT)?, ipc::ASSIGNMENT)?,
            deliver: ipc::client::<Delivery, DeliveryAck>(node, ipc::DELIVER)?,
            wake_allocator: ipc::notifier(node, ipc::WAKE_ALLOCATOR)?,
            wake_ledger: ipc::notifier(node, ipc::WAKE_LEDGER)?,
            collect,
            wake_sinks,
        })
    }

    /// Read the assignments waiting (copied out of shared memory; the
    /// agent checks them when it takes them, [`Agent::take_heard`]).
    pub fn read_assignments(&self, agent: &mut Agent<'_>) {
        while let Ok(Some(sample)) = self.assignments.receive() {
            agent.hear(sample.payload());
        }
    }

    /// Publish the agent's telemetry and wake the allocator.
    pub fn send_telemetry(&self, agent: &mut Agent<'_>) {
        let _ = self.telemetry.send_copy(agent.telemetry());
        let _ = self.wake_allocator.notify();
    }

    /// Wait for answers to one request, keeping telemetry going; None on
    /// timeout or termination.
    fn await_answers<Q: std::fmt::Debug + ZeroCopySend, R: std::fmt::Debug + ZeroCopySend + Copy>(
        &self,
        agent: &mut Agent<'_>,
        pending: &iceoryx2::pending_response::PendingResponse<Ipc, Q, (), R, ()>,
        done: impl Fn(&R) -> bool,
    ) -> Option<Vec<R>> {
        let start = Instant::now();
        let mut out = Vec::new();
        let take = |out: &mut Vec<R>| {
            while let Ok(Some(r)) = pending.receive() {
                let r = *r.payload();
                out.push(r);
                if done(&r) {
                    return true;
                }
            }
            false
        };
        // A server that answers at once is caught spinning, without a wake-up
        // on either side (`datamule bench --only answer`).
        if ipc::spin_for(ipc::ANSWER_SPIN, || take(&mut out)) {
            return Some(out);
        }
        while start.elapsed() < ANSWER_TIMEOUT {
            if take(&mut out) {
                return Some(out);
            }
            // Assignments are read while waiting (and taken once the answer
            // is in), so a slow answer does not delay a new plan.
            self.read_assignments(agent);
            if self.child.node().wait(Duration::ZERO).is_err() {
                return None;
            }
            let _ = self.child.wake().timed_wait(|_| {}, Duration::from_millis(5));
            if agent.last_telemetry.elapsed() >= TELEMETRY_WHILE_WAITING {
                self.send_telemetry(agent);
            }
        }
        None
    }

    /// Collect `sink`'s pending readings (as many as the memory left
    /// allows); whether the sink answered.
    pub fn collect(&self, agent: &mut Agent<'_>, sink: usize) -> bool {
        let k = sink / agent.per_proc;
        let (Some(client), Some(wake)) = (self.collect.get(k), self.wake_sinks.get(k)) else { return false };
        let max_bytes = agent.p.uavs[agent.u].memory.map_or(u64::MAX, |m| m.saturating_sub(agent.carried_bytes()));
        let req = CollectRequest { header: agent.header(), uav: agent.u as u32, sink: sink as u32, max_bytes };
        let Ok(pending) = client.send_copy(req) else { return false };
        let _ = wake.notify();
        let Some(batches) = self.await_answers(agent, &pending, |b: &CollectBatch| b.more == 0) else { return false };
        for b in batches {
            if b.status != 0 || b.sink as usize != sink {
                continue;
            }
            let n = (b.count as usize).min(MAX_BATCH);
            agent.carried.extend(b.readings[..n].iter().filter(|r| r.sink as usize == sink && r.seq > 0));
        }
        true
    }

    /// Deliver everything carried to the ledger at `base`, batch by batch;
    /// a batch is dropped only after its ack. Whether all were acked.
    pub fn deliver(&self, agent: &mut Agent<'_>, base: usize) -> bool {
        while !agent.carried.is_empty() {
            let n = agent.carried.len().min(MAX_BATCH);
            let mut d = Delivery {
                header: agent.header(),
                uav: agent.u as u32,
                base: base as u32,
                count: n as u32,
                ..Delivery::default()
            };
            d.readings[..n].copy_from_slice(&agent.carried[..n]);
            let pending = match self.deliver.send_copy(d) {
                Ok(p) => p,
                Err(e) => {
                    tracing::warn!("delivery not sent: {e:?}");
                    return false;
                }
            };
            let _ = self.wake_ledger.notify();
            let Some(acks) = self.await_answers(agent, &pending, |_| true) else {
                tracing::warn!("no delivery ack within {ANSWER_TIMEOUT:?}");
                return false;
            };
            match acks.first() {
                Some(a) if a.status == 0 => {
                    agent.saved.delivered += a.accepted as u64;
                    agent.saved.duplicates += a.duplicates as u64;
                    agent.carried.drain(..n);
                }
                _ => return false,
            }
        }
        true
    }
}
