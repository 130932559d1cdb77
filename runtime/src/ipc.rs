//! Service names, limits and the per-run iceoryx2 configuration.
//!
//! Every run has its own prefix, so two runs (or a test and a run) on one
//! host never see each other's resources. The supervisor creates every
//! service with its final limits, sized from the scenario with room for
//! probes and for a restarted child whose dead predecessor is not cleaned
//! yet; children only open them. Pub-sub services are paired with event
//! services ("wake-ups"), one per receiving process: a sender notifies the
//! receiver's wake-up after it sends, and each process blocks in a WaitSet
//! on its own wake-up and an interval, never in a sleep loop.

use std::fmt::Debug;

use iceoryx2::config::Config;
use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe, request_response};
use thiserror::Error;

use crate::abi::allocator_journal::JournalChunk;
use crate::abi::allocator_to_uav::Assignment;
use crate::abi::ledger_to_sink::Watermarks;
use crate::abi::sink_to_allocator::Readiness;
use crate::abi::supervisor_to_all::Control;
use crate::abi::uav_to_allocator::Telemetry;
use crate::abi::uav_to_ledger::{Delivery, DeliveryAck};
use crate::abi::uav_to_sink::{CollectBatch, CollectRequest};
use crate::abi::WATERMARK_CHUNK;

/// The service type of every port: inter-process, ports not `Send`.
pub type Ipc = ipc::Service;
pub type PubSub<T> = publish_subscribe::PortFactory<Ipc, T, ()>;
pub type Event = event::PortFactory<Ipc>;
pub type ReqRes<Q, R> = request_response::PortFactory<Ipc, Q, (), R, ()>;

/// Read-only observers a run leaves room for on every service.
pub const PROBE_SLOTS: usize = 4;
/// Room for a restarted child while its dead predecessor's ports remain.
const RESTART_SLACK: usize = 2;
/// Batches a sink may send for one collection request (256 readings each).
pub const MAX_COLLECT_BATCHES: usize = 32;

pub const CONTROL: &str = "datamule/control";
pub const READINESS: &str = "datamule/readiness";
pub const TELEMETRY: &str = "datamule/telemetry";
pub const ASSIGNMENT: &str = "datamule/assignment";
pub const WATERMARK: &str = "datamule/watermark";
pub const DELIVER: &str = "datamule/deliver";
/// The allocator's journal (`probe record` subscribes).
pub const JOURNAL: &str = "datamule/allocator/journal";
/// A replay's input to its allocator (`probe replay` only).
pub const REPLAY: &str = "datamule/replay/input";
/// Chunks a journal subscriber may hold unread (4 KiB each).
pub const JOURNAL_BUFFER: usize = 512;
pub const WAKE_ALLOCATOR: &str = "datamule/wake/allocator";
pub const WAKE_LEDGER: &str = "datamule/wake/ledger";
/// A replay's allocator notifies this after each answered step.
pub const WAKE_REPLAYER: &str = "datamule/wake/replayer";

pub fn collect_service(sink_proc: usize) -> String {
    format!("datamule/collect/{sink_proc}")
}
pub fn wake_sinks(sink_proc: usize) -> String {
    format!("datamule/wake/sinks/{sink_proc}")
}
pub fn wake_uav(uav: usize) -> String {
    format!("datamule/wake/uav/{uav}")
}

/// A failed iceoryx2 operation, with the service it concerned.
#[derive(Debug, Error)]
#[error("iceoryx2: cannot {action} `{service}`: {detail}")]
pub struct IpcError {
    pub action: &'static str,
    pub service: String,
    pub detail: String,
}

fn err(action: &'static str, service: &str, e: impl Debug) -> IpcError {
    IpcError { action, service: service.to_owned(), detail: format!("{e:?}") }
}

/// The iceoryx2 configuration of a run: the default with the run's prefix.
pub fn run_config(prefix: &str) -> Result<Config, IpcError> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| err("use prefix", prefix, e))?;
    Ok(config)
}

/// A node of this run, named for logs and `Node::list`.
pub fn node(config: &Config, name: &str) -> Result<Node<Ipc>, IpcError> {
    let node_name = NodeName::new(name).map_err(|e| err("name node", name, e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<Ipc>()
        .map_err(|e| err("create node", name, e))
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| err("name service", name, e))
}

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
    pub assignment: PubSub<Assignment>,
    pub watermark: PubSub<Watermarks>,
    pub journal: PubSub<JournalChunk>,
    pub deliver: ReqRes<Delivery, DeliveryAck>,
    pub collect: Vec<ReqRes<CollectRequest, CollectBatch>>,
    pub wakes: Vec<Event>,
}

/// Create every service with its final limits (supervisor only).
pub fn create_all(node: &Node<Ipc>, l: &Limits) -> Result<RunServices, IpcError> {
    let nodes = l.nodes();
    let children = 2 + l.sink_procs + l.uavs;
    let pubsub = |name: &str| -> Result<_, IpcError> { Ok(node.service_builder(&service_name(name)?)) };
    let control = pubsub(CONTROL)?
        .publish_subscribe::<Control>()
        .max_publishers(1 + RESTART_SLACK)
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
    // Assignments must not be overwritten unread.
    let assignment = pubsub(ASSIGNMENT)?
        .publish_subscribe::<Assignment>()
        .enable_safe_overflow(false)
        .max_publishers(1 + RESTART_SLACK)
        .max_subscribers(l.uavs + PROBE_SLOTS + RESTART_SLACK)
        .history_size(l.uavs)
        .subscriber_max_buffer_size(l.uavs + 32)
        .max_nodes(nodes)
        .create()
        .map_err(|e| err("create", ASSIGNMENT, e))?;
    let watermark = pubsub(WATERMARK)?
        .publish_subscribe::<Watermarks>()
        .max_publishers(1 + RESTART_SLACK)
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
        .max_publishers(1 + RESTART_SLACK)
        .max_subscribers(PROBE_SLOTS + RESTART_SLACK)
        .history_size(0)
        .subscriber_max_buffer_size(JOURNAL_BUFFER)
        .max_nodes(nodes)
        .create()
        .map_err(|e| err("create", JOURNAL, e))?;
    let deliver = pubsub(DELIVER)?
        .request_response::<Delivery, DeliveryAck>()
        .enable_safe_overflow_for_requests(false)
        .enable_safe_overflow_for_responses(false)
        .max_servers(1 + RESTART_SLACK)
        .max_clients(l.uavs + RESTART_SLACK)
        .max_active_requests_per_client(4)
        .max_response_buffer_size(4)
        .max_nodes(nodes)
        .create()
        .map_err(|e| err("create", DELIVER, e))?;
    let mut collect = Vec::new();
    for k in 0..l.sink_procs {
        let name = collect_service(k);
        collect.push(
            pubsub(&name)?
                .request_response::<CollectRequest, CollectBatch>()
                .enable_safe_overflow_for_requests(false)
                .enable_safe_overflow_for_responses(false)
                .max_servers(1 + RESTART_SLACK)
                .max_clients(l.uavs + RESTART_SLACK)
                .max_active_requests_per_client(2)
                .max_response_buffer_size(MAX_COLLECT_BATCHES)
                .max_borrowed_responses_per_pending_response(MAX_COLLECT_BATCHES)
                .max_nodes(nodes)
                .create()
                .map_err(|e| err("create", &name, e))?,
        );
    }
    let mut wake_names = vec![WAKE_ALLOCATOR.to_owned(), WAKE_LEDGER.to_owned()];
    wake_names.extend((0..l.sink_procs).map(wake_sinks));
    wake_names.extend((0..l.uavs).map(wake_uav));
    let mut wakes = Vec::new();
    for name in &wake_names {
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
    Ok(RunServices { control, telemetry, readiness, assignment, watermark, journal, deliver, collect, wakes })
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

/// Open a pub-sub service created by the supervisor. A layout other than
/// the run's (another ABI version) is refused here, at connect.
pub fn open_pubsub<T: Debug + ZeroCopySend>(node: &Node<Ipc>, name: &str) -> Result<PubSub<T>, IpcError> {
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as E;
    node.service_builder(&service_name(name)?).publish_subscribe::<T>().open().map_err(|e| match e {
        E::IncompatibleTypes => IpcError {
            action: "open",
            service: name.to_owned(),
            detail: format!(
                "incompatible message layout: this binary speaks {} ({} bytes), the run's service another type or ABI version",
                core::any::type_name::<T>(),
                core::mem::size_of::<T>()
            ),
        },
        e => err("open", name, e),
    })
}

/// Open an event service created by the supervisor.
pub fn open_event(node: &Node<Ipc>, name: &str) -> Result<Event, IpcError> {
    node.service_builder(&service_name(name)?).event().open().map_err(|e| err("open", name, e))
}

/// Open a request-response service created by the supervisor.
pub fn open_rr<Q: Debug + ZeroCopySend, R: Debug + ZeroCopySend>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<ReqRes<Q, R>, IpcError> {
    node.service_builder(&service_name(name)?).request_response::<Q, R>().open().map_err(|e| err("open", name, e))
}

/// A subscriber, connected at once.
pub fn subscriber<T: Debug + ZeroCopySend>(
    f: &PubSub<T>,
    name: &str,
) -> Result<iceoryx2::port::subscriber::Subscriber<Ipc, T, ()>, IpcError> {
    f.subscriber_builder().create().map_err(|e| err("subscribe to", name, e))
}

/// A publisher that drops a sample for a full subscriber rather than
/// block (assignments add retransmission on top, see the allocator).
pub fn publisher<T: Debug + ZeroCopySend>(
    f: &PubSub<T>,
    name: &str,
) -> Result<iceoryx2::port::publisher::Publisher<Ipc, T, ()>, IpcError> {
    f.publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| err("publish to", name, e))
}

/// A notifier on an event service.
pub fn notifier(node: &Node<Ipc>, name: &str) -> Result<iceoryx2::port::notifier::Notifier<Ipc>, IpcError> {
    open_event(node, name)?.notifier_builder().create().map_err(|e| err("notify on", name, e))
}

/// A listener on an event service.
pub fn listener(node: &Node<Ipc>, name: &str) -> Result<iceoryx2::port::listener::Listener<Ipc>, IpcError> {
    open_event(node, name)?.listener_builder().create().map_err(|e| err("listen on", name, e))
}

/// Wait until the supervisor has published the run's start (the clock
/// epoch), or SIGTERM. Children call this once after reporting ready; a
/// restarted child finds the start in the control service's history.
pub fn await_start(
    node: &Node<Ipc>,
    control: &iceoryx2::port::subscriber::Subscriber<Ipc, Control, ()>,
    wake: &iceoryx2::port::listener::Listener<Ipc>,
) -> Option<Control> {
    loop {
        let mut last = None;
        while let Ok(Some(c)) = control.receive() {
            let c: Control = *c.payload();
            if c.epoch_ns > 0 && c.scale.is_finite() && c.scale > 0.0 {
                last = Some(c);
            }
        }
        if last.is_some() {
            return last;
        }
        if node.wait(std::time::Duration::ZERO).is_err() {
            return None;
        }
        let _ = wake.timed_wait(|_| {}, std::time::Duration::from_millis(100));
    }
}

/// A WaitSet failure as an [`IpcError`].
pub fn wait_error(e: &impl Debug) -> IpcError {
    err("wait on", "waitset", e)
}

/// Whether a WaitSet result means "stop": SIGTERM, SIGINT or the callback
/// said so. `Interrupt` alone does not: any signal that interrupts the wait
/// (a SIGCONT after a SIGSTOP, say) reports it, so the node is asked whether
/// a termination was really requested.
pub fn should_stop(node: &Node<Ipc>, result: &iceoryx2::waitset::WaitSetRunResult) -> bool {
    use iceoryx2::waitset::WaitSetRunResult as R;
    match result {
        R::TerminationRequest | R::StopRequest => true,
        R::Interrupt => node.wait(std::time::Duration::ZERO).is_err(),
        R::AllEventsHandled => false,
    }
}

/// Wait and dispatch until SIGTERM or SIGINT (Ok) or until the callback
/// returns `CallbackProgression::Stop` (Ok as well: the caller knows why).
pub fn dispatch_until_stopped<F: FnMut(WaitSetAttachmentId<Ipc>) -> CallbackProgression>(
    node: &Node<Ipc>,
    waitset: &WaitSet<Ipc>,
    mut on_event: F,
) -> Result<(), IpcError> {
    loop {
        match waitset.wait_and_process_once(&mut on_event) {
            Ok(result) if should_stop(node, &result) => return Ok(()),
            Ok(_) => {}
            Err(e) => return Err(wait_error(&e)),
        }
    }
}

/// How long a request-response client spins for its answer before it
/// blocks on its wake-up (see `datamule bench`, "answer wait"): long enough
/// to catch a server that answers at once, short enough to cost little when
/// it does not. Only after a request: an idle process never spins.
pub const ANSWER_SPIN: std::time::Duration = std::time::Duration::from_micros(50);

/// Poll `ready` until it says yes or `budget` passes, spinning; whether it
/// said yes. The first half of an adaptive wait: the caller blocks on its
/// wake-up event afterwards.
pub fn spin_for(budget: std::time::Duration, mut ready: impl FnMut() -> bool) -> bool {
    let start = std::time::Instant::now();
    loop {
        if ready() {
            return true;
        }
        if start.elapsed() >= budget {
            return false;
        }
        std::hint::spin_loop();
    }
}
