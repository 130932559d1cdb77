//! Opening a run's services and making ports on them. Every failure names
//! what was attempted and on which service.

use std::fmt::Debug;

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::prelude::*;

use super::names::{assignment, collect_service, payload_service, DELIVER, INITIAL_SLICE_BYTES, STAGE_LOANS};
use super::{
    err, service_name, Client, CollectClient, CollectServer, CollectService, DeliverClient, DeliverServer,
    DeliverService, Event, Ipc, IpcError, Listener, Notifier, PayloadPublisher, PayloadService, PayloadSubscriber,
    PubSub, Publisher, ReqRes, Server, Subscriber,
};
use crate::abi::allocator_to_uav::Assignment;
use crate::abi::uav_to_ledger::{Delivery, DeliveryAck};
use crate::abi::uav_to_sink::{CollectBatch, CollectRequest, Staged};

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
pub fn subscriber<T: Debug + ZeroCopySend>(f: &PubSub<T>, name: &str) -> Result<Subscriber<T>, IpcError> {
    f.subscriber_builder().create().map_err(|e| err("subscribe to", name, e))
}

/// A subscriber to UAV `uav`'s assignments.
pub fn assignment_subscriber(node: &Node<Ipc>, uav: usize) -> Result<Subscriber<Assignment>, IpcError> {
    let name = assignment(uav);
    subscriber(&open_pubsub(node, &name)?, &name)
}

/// A subscriber on each of `uavs` UAVs' assignment services (an observer's:
/// the probe's, the soak's), in UAV order.
pub fn assignment_subscribers(node: &Node<Ipc>, uavs: usize) -> Result<Vec<Subscriber<Assignment>>, IpcError> {
    (0..uavs).map(|u| assignment_subscriber(node, u)).collect()
}

/// The publisher of UAV `uav`'s assignments (the allocator's).
pub fn assignment_publisher(node: &Node<Ipc>, uav: usize) -> Result<Publisher<Assignment>, IpcError> {
    let name = assignment(uav);
    publisher(&open_pubsub(node, &name)?, &name)
}

/// A publisher that drops a sample for a full subscriber rather than
/// block (assignments add retransmission on top, see the allocator).
pub fn publisher<T: Debug + ZeroCopySend>(f: &PubSub<T>, name: &str) -> Result<Publisher<T>, IpcError> {
    f.publisher_builder()
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| err("publish to", name, e))
}

/// A publisher that waits while a subscriber's buffer is full rather than
/// drop: for a stream that must arrive whole (a replay's input).
pub fn lossless_publisher<T: Debug + ZeroCopySend>(f: &PubSub<T>, name: &str) -> Result<Publisher<T>, IpcError> {
    f.publisher_builder()
        .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
        .create()
        .map_err(|e| err("publish to", name, e))
}

/// A notifier on an event service.
pub fn notifier(node: &Node<Ipc>, name: &str) -> Result<Notifier, IpcError> {
    open_event(node, name)?.notifier_builder().create().map_err(|e| err("notify on", name, e))
}

/// A listener on an event service.
pub fn listener(node: &Node<Ipc>, name: &str) -> Result<Listener, IpcError> {
    open_event(node, name)?.listener_builder().create().map_err(|e| err("listen on", name, e))
}

/// The server of a request-response service created by the supervisor.
pub fn server<Q: Debug + ZeroCopySend, R: Debug + ZeroCopySend>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<Server<Q, R>, IpcError> {
    open_rr::<Q, R>(node, name)?.server_builder().create().map_err(|e| err("serve", name, e))
}

/// A client of a request-response service created by the supervisor.
pub fn client<Q: Debug + ZeroCopySend, R: Debug + ZeroCopySend>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<Client<Q, R>, IpcError> {
    open_rr::<Q, R>(node, name)?.client_builder().create().map_err(|e| err("be a client of", name, e))
}

fn open_collect(node: &Node<Ipc>, name: &str) -> Result<CollectService, IpcError> {
    node.service_builder(&service_name(name)?)
        .request_response::<CollectRequest, [u8]>()
        .response_user_header::<CollectBatch>()
        .open()
        .map_err(|e| err("open", name, e))
}

fn open_deliver(node: &Node<Ipc>) -> Result<DeliverService, IpcError> {
    node.service_builder(&service_name(DELIVER)?)
        .request_response::<[u8], DeliveryAck>()
        .request_user_header::<Delivery>()
        .open()
        .map_err(|e| err("open", DELIVER, e))
}

/// The server of sink process `k`'s hand-overs: its byte slices start at
/// [`INITIAL_SLICE_BYTES`] and grow by powers of two with the batches.
pub fn collect_server(node: &Node<Ipc>, k: usize) -> Result<CollectServer, IpcError> {
    let name = collect_service(k);
    open_collect(node, &name)?
        .server_builder()
        .initial_max_slice_len(INITIAL_SLICE_BYTES)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(|e| err("serve", &name, e))
}

/// A client of sink process `k`'s hand-overs.
pub fn collect_client(node: &Node<Ipc>, k: usize) -> Result<CollectClient, IpcError> {
    let name = collect_service(k);
    open_collect(node, &name)?.client_builder().create().map_err(|e| err("be a client of", &name, e))
}

/// The ledger's server of deliveries.
pub fn deliver_server(node: &Node<Ipc>) -> Result<DeliverServer, IpcError> {
    open_deliver(node)?.server_builder().create().map_err(|e| err("serve", DELIVER, e))
}

/// A UAV's client of deliveries: its byte slices (what it carries) start
/// at [`INITIAL_SLICE_BYTES`] and grow by powers of two.
pub fn deliver_client(node: &Node<Ipc>) -> Result<DeliverClient, IpcError> {
    open_deliver(node)?
        .client_builder()
        .initial_max_slice_len(INITIAL_SLICE_BYTES)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(|e| err("be a client of", DELIVER, e))
}

fn open_payload(node: &Node<Ipc>, name: &str) -> Result<PayloadService, IpcError> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<[u8]>()
        .user_header::<Staged>()
        .open()
        .map_err(|e| err("open", name, e))
}

/// Sink process `k`'s publisher of staged payloads: [`STAGE_LOANS`]
/// samples held at once, each of `slot` bytes (its largest reading). A
/// UAV whose buffer is full misses the sample (the reading waits for the
/// lease), the others still get it.
pub fn payload_publisher(node: &Node<Ipc>, k: usize, slot: usize) -> Result<PayloadPublisher, IpcError> {
    let name = payload_service(k);
    open_payload(node, &name)?
        .publisher_builder()
        .max_loaned_samples(STAGE_LOANS)
        .initial_max_slice_len(slot.max(1))
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| err("publish to", &name, e))
}

/// A UAV's subscriber to sink process `k`'s staged payloads.
pub fn payload_subscriber(node: &Node<Ipc>, k: usize) -> Result<PayloadSubscriber, IpcError> {
    let name = payload_service(k);
    open_payload(node, &name)?.subscriber_builder().create().map_err(|e| err("subscribe to", &name, e))
}

/// Notifiers on the UAVs' wake-ups, each opened when first needed: a
/// server (a sink process, the ledger) wakes the UAV it answered, and does
/// not know in advance which UAVs will ask.
#[derive(Debug, Default)]
pub struct UavWakes {
    open: std::collections::HashMap<usize, Notifier>,
}

impl UavWakes {
    /// Wake UAV `uav`.
    pub fn notify(&mut self, node: &Node<Ipc>, uav: usize) -> Result<(), IpcError> {
        let n = match self.open.entry(uav) {
            std::collections::hash_map::Entry::Occupied(e) => e.into_mut(),
            std::collections::hash_map::Entry::Vacant(e) => e.insert(notifier(node, &super::wake_uav(uav))?),
        };
        let _ = n.notify();
        Ok(())
    }
}
