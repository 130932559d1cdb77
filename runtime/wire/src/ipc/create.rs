//! Creating a run's services with their final limits (supervisor and
//! replayer only; every other process opens them).

use iceoryx2::prelude::*;

use super::names::*;
use super::{err, service_name, CollectService, DeliverService, Event, Ipc, IpcError, PayloadService, PubSub};
use crate::abi::allocator_journal::JournalChunk;
use crate::abi::allocator_to_uav::Assignment;
use crate::abi::child_to_supervisor::Heartbeat;
use crate::abi::ledger_to_sink::Watermarks;
use crate::abi::sink_to_allocator::Readiness;
use crate::abi::supervisor_to_all::Control;
use crate::abi::uav_to_allocator::Telemetry;
use crate::abi::uav_to_ledger::{Delivery, DeliveryAck};
use crate::abi::uav_to_sink::{CollectBatch, CollectRequest, Staged};
use crate::abi::WATERMARK_CHUNK;

/// How many of each process a run has.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    pub uavs: usize,
    pub sinks: usize,
    pub sink_procs: usize,
    pub sinks_per_proc: usize,
}

impl Limits {
    fn nodes(&self) -> usize {
        // supervisor, ledger, allocator, sinks, UAVs, probes, restarts.
        3 + self.sink_procs + self.uavs + PROBE_SLOTS + 2 * RESTART_SLACK
    }
    fn watermark_chunks(&self) -> usize {
        self.sinks.div_ceil(WATERMARK_CHUNK).max(1)
    }
}

/// Every service of a run, kept alive by the supervisor for the run's
/// length (dropping this removes them once no child holds them).
#[derive(Debug)]
pub struct RunServices {
    pub control: PubSub<Control>,
    pub telemetry: PubSub<Telemetry>,
    pub readiness: PubSub<Readiness>,
    /// One per UAV ([`assignment`]).
    pub assignment: Vec<PubSub<Assignment>>,
    pub watermark: PubSub<Watermarks>,
    pub journal: PubSub<JournalChunk>,
    pub heartbeat: PubSub<Heartbeat>,
    pub deliver: DeliverService,
    pub collect: Vec<CollectService>,
    /// One per sink process ([`payload_service`]).
    pub payload: Vec<PayloadService>,
    pub wakes: Vec<Event>,
}

/// Create every service with its final limits (supervisor only).
pub fn create_all(node: &Node<Ipc>, l: &Limits) -> Result<RunServices, IpcError> {
    let nodes = l.nodes();
    let children = 2 + l.sink_procs + l.uavs;
    let pubsub = |name: &str| -> Result<_, IpcError> { Ok(node.service_builder(&service_name(name)?)) };
    let control = pubsub(CONTROL)?
        .publish_subscribe::<Control>()
        .max_publishers(1)
        .max_subscribers(children + PROBE_SLOTS + RESTART_SLACK)
        .history_size(1)
        .subscriber_max_buffer_size(4)
        .max_nodes(nodes)
        .create()
        .map_err(|e| err("create", CONTROL, e))?;
    let telemetry = pubsub(TELEMETRY)?
        .publish_subscribe::<Telemetry>()
        .max_publishers(l.uavs + RESTART_SLACK)
        .max_subscribers(2 + PROBE_SLOTS + RESTART_SLACK)
        .history_size(1)
        .subscriber_max_buffer_size(64)
        .max_nodes(nodes)
        .create()
        .map_err(|e| err("create", TELEMETRY, e))?;
    let readiness = pubsub(READINESS)?
        .publish_subscribe::<Readiness>()
        .max_publishers(l.sink_procs + RESTART_SLACK)
        .max_subscribers(2 + PROBE_SLOTS + RESTART_SLACK)
        .history_size(l.sinks_per_proc)
        .subscriber_max_buffer_size(l.sinks_per_proc.max(16) * 4)
        .max_nodes(nodes)
        .create()
        .map_err(|e| err("create", READINESS, e))?;
    // One service per UAV: its assignments must not be overwritten unread,
    // and its history holds its latest for a restarted UAV or a late probe
    // (delivered when the allocator's publisher next looks for new
    // subscribers: at a send, and once a second).
    let assignment = (0..l.uavs)
        .map(|u| {
            let name = assignment(u);
            pubsub(&name)?
                .publish_subscribe::<Assignment>()
                .enable_safe_overflow(false)
                .max_publishers(1)
                .max_subscribers(1 + PROBE_SLOTS + RESTART_SLACK)
                .history_size(1)
                .subscriber_max_buffer_size(ASSIGNMENT_BUFFER)
                .max_nodes(nodes)
                .create()
                .map_err(|e| err("create", &name, e))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let watermark = pubsub(WATERMARK)?
        .publish_subscribe::<Watermarks>()
        .max_publishers(1)
        .max_subscribers(l.sink_procs + PROBE_SLOTS + RESTART_SLACK)
        .history_size(l.watermark_chunks())
        .subscriber_max_buffer_size(l.watermark_chunks() * 4)
        .max_nodes(nodes)
        .create()
        .map_err(|e| err("create", WATERMARK, e))?;
    // Lossy: a slow recorder loses chunks (and sees the gap), the
    // allocator never waits for it.
    let journal = pubsub(JOURNAL)?
        .publish_subscribe::<JournalChunk>()
        .max_publishers(1)
        .max_subscribers(PROBE_SLOTS + RESTART_SLACK)
        .history_size(0)
        .subscriber_max_buffer_size(JOURNAL_BUFFER)
        .max_nodes(nodes)
        .create()
        .map_err(|e| err("create", JOURNAL, e))?;
    let heartbeat = pubsub(HEARTBEAT)?
        .publish_subscribe::<Heartbeat>()
        .max_publishers(children + RESTART_SLACK)
        .max_subscribers(1 + PROBE_SLOTS)
        .history_size(0)
        .subscriber_max_buffer_size(4 * children)
        .max_nodes(nodes)
        .create()
        .map_err(|e| err("create", HEARTBEAT, e))?;
    let deliver = pubsub(DELIVER)?
        .request_response::<[u8], DeliveryAck>()
        .request_user_header::<Delivery>()
        .enable_safe_overflow_for_requests(false)
        .enable_safe_overflow_for_responses(false)
        .max_servers(1)
        .max_clients(l.uavs + RESTART_SLACK)
        .max_active_requests_per_client(4)
        // A UAV carries what it collected in loaned delivery samples.
        .max_loaned_requests(MAX_ONBOARD_BATCHES)
        .max_response_buffer_size(4)
        .max_nodes(nodes)
        .create()
        .map_err(|e| err("create", DELIVER, e))?;
    let mut collect = Vec::new();
    for k in 0..l.sink_procs {
        let name = collect_service(k);
        collect.push(
            pubsub(&name)?
                .request_response::<CollectRequest, [u8]>()
                .response_user_header::<CollectBatch>()
                .enable_safe_overflow_for_requests(false)
                .enable_safe_overflow_for_responses(false)
                .max_servers(1)
                .max_clients(l.uavs + RESTART_SLACK)
                .max_active_requests_per_client(2)
                .max_response_buffer_size(MAX_COLLECT_BATCHES)
                // A UAV copies each batch out and drops it before the next.
                .max_borrowed_responses_per_pending_response(2)
                .max_nodes(nodes)
                .create()
                .map_err(|e| err("create", &name, e))?,
        );
    }
    // Staged payloads: every UAV subscribes; lossless into a buffer (a
    // full one drops the sample for that UAV alone, which then leaves the
    // reading to the lease); a UAV carries what it was handed.
    let mut payload = Vec::new();
    for k in 0..l.sink_procs {
        let name = payload_service(k);
        payload.push(
            pubsub(&name)?
                .publish_subscribe::<[u8]>()
                .user_header::<Staged>()
                .enable_safe_overflow(false)
                .max_publishers(1)
                .max_subscribers(l.uavs + RESTART_SLACK)
                .history_size(0)
                .subscriber_max_buffer_size(STAGED_QUEUE)
                .subscriber_max_borrowed_samples(MAX_HELD_STAGED)
                .max_nodes(nodes)
                .create()
                .map_err(|e| err("create", &name, e))?,
        );
    }
    let mut wakes = Vec::new();
    for name in &wake_services(l.sink_procs, l.uavs) {
        wakes.push(
            node.service_builder(&service_name(name)?)
                .event()
                .max_notifiers(children + 1 + PROBE_SLOTS + RESTART_SLACK)
                .max_listeners(1 + PROBE_SLOTS + RESTART_SLACK)
                .max_nodes(nodes)
                .create()
                .map_err(|e| err("create", name, e))?,
        );
    }
    Ok(RunServices {
        control,
        telemetry,
        readiness,
        assignment,
        watermark,
        journal,
        heartbeat,
        deliver,
        collect,
        payload,
        wakes,
    })
}

/// The input service of a replay and the replayer's wake-up (replayer
/// only): lossless, one publisher.
pub fn create_replay(node: &Node<Ipc>) -> Result<(PubSub<JournalChunk>, Event), IpcError> {
    let wake = node
        .service_builder(&service_name(WAKE_REPLAYER)?)
        .event()
        .create()
        .map_err(|e| err("create", WAKE_REPLAYER, e))?;
    let input = node
        .service_builder(&service_name(REPLAY)?)
        .publish_subscribe::<JournalChunk>()
        .enable_safe_overflow(false)
        .max_publishers(1)
        .max_subscribers(1 + PROBE_SLOTS + RESTART_SLACK)
        .history_size(0)
        .subscriber_max_buffer_size(JOURNAL_BUFFER)
        .create()
        .map_err(|e| err("create", REPLAY, e))?;
    Ok((input, wake))
}
