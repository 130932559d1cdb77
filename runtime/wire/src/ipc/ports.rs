//! Opening a run's services by their [`Topic`] and making ports on them.
//! Every failure names what was attempted and on which service.

use std::fmt::Debug;

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::prelude::*;

use datamule_abi::allocator_to_uav::Assignment;
use datamule_abi::service::Kind;
use datamule_abi::topic::{Msg, Topic, Wake, ASSIGNMENT, COLLECT, DELIVER, PAYLOAD};

use super::names::{INITIAL_SLICE_BYTES, STAGE_LOANS};
use super::{
    CollectClient, CollectServer, DeliverClient, DeliverServer, Ipc, IpcError, Listener, Notifier, PayloadPublisher,
    PayloadSubscriber, PubSub, Publisher, Subscriber,
};

/// Open instance `key` of `topic` (0 for a topic of one), created by the
/// supervisor. A layout other than the run's is refused here, at connect.
pub fn open<K: Kind>(node: &Node<Ipc>, topic: &Topic<K>, key: usize) -> Result<K::Factory, IpcError> {
    K::open(node, &topic.name_of(key))
}

/// A subscriber on instance `key` of a pub-sub topic, connected at once.
pub fn subscriber<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    topic: &Topic<Msg<T>>,
    key: usize,
) -> Result<Subscriber<T>, IpcError> {
    let f: PubSub<T> = open(node, topic, key)?;
    f.subscriber_builder().create().map_err(|e| IpcError::new("subscribe to", &topic.name_of(key), e))
}

/// A publisher on instance `key` of a pub-sub topic that drops a sample
/// for a full subscriber rather than block (assignments add
/// retransmission on top, see the allocator).
pub fn publisher<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    topic: &Topic<Msg<T>>,
    key: usize,
) -> Result<Publisher<T>, IpcError> {
    publisher_with(node, topic, key, BackpressureStrategy::DiscardData)
}

/// A publisher that waits while a subscriber's buffer is full rather than
/// drop: for a stream that must arrive whole (a replay's input).
pub fn lossless_publisher<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    topic: &Topic<Msg<T>>,
    key: usize,
) -> Result<Publisher<T>, IpcError> {
    publisher_with(node, topic, key, BackpressureStrategy::RetryUntilDelivered)
}

fn publisher_with<T: Debug + ZeroCopySend + 'static>(
    node: &Node<Ipc>,
    topic: &Topic<Msg<T>>,
    key: usize,
    strategy: BackpressureStrategy,
) -> Result<Publisher<T>, IpcError> {
    let f: PubSub<T> = open(node, topic, key)?;
    f.publisher_builder()
        .backpressure_strategy(strategy)
        .create()
        .map_err(|e| IpcError::new("publish to", &topic.name_of(key), e))
}

/// A subscriber on each of `uavs` UAVs' assignment services (an observer's:
/// the probe's, the soak's), in UAV order.
pub fn assignment_subscribers(node: &Node<Ipc>, uavs: usize) -> Result<Vec<Subscriber<Assignment>>, IpcError> {
    (0..uavs).map(|u| subscriber(node, &ASSIGNMENT, u)).collect()
}

/// A notifier on instance `key` of a wake-up.
pub fn notifier(node: &Node<Ipc>, topic: &Topic<Wake>, key: usize) -> Result<Notifier, IpcError> {
    open(node, topic, key)?.notifier_builder().create().map_err(|e| IpcError::new("notify on", &topic.name_of(key), e))
}

/// A listener on instance `key` of a wake-up.
pub fn listener(node: &Node<Ipc>, topic: &Topic<Wake>, key: usize) -> Result<Listener, IpcError> {
    open(node, topic, key)?.listener_builder().create().map_err(|e| IpcError::new("listen on", &topic.name_of(key), e))
}

/// The server of sink process `k`'s hand-overs: its byte slices start at
/// [`INITIAL_SLICE_BYTES`] and grow by powers of two with the batches.
pub fn collect_server(node: &Node<Ipc>, k: usize) -> Result<CollectServer, IpcError> {
    open(node, &COLLECT, k)?
        .server_builder()
        .initial_max_slice_len(INITIAL_SLICE_BYTES)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(|e| IpcError::new("serve", &COLLECT.name_of(k), e))
}

/// A client of sink process `k`'s hand-overs.
pub fn collect_client(node: &Node<Ipc>, k: usize) -> Result<CollectClient, IpcError> {
    open(node, &COLLECT, k)?
        .client_builder()
        .create()
        .map_err(|e| IpcError::new("be a client of", &COLLECT.name_of(k), e))
}

/// The ledger's server of deliveries.
pub fn deliver_server(node: &Node<Ipc>) -> Result<DeliverServer, IpcError> {
    open(node, &DELIVER, 0)?.server_builder().create().map_err(|e| IpcError::new("serve", DELIVER.name, e))
}

/// A UAV's client of deliveries: its byte slices (what it carries) start
/// at [`INITIAL_SLICE_BYTES`] and grow by powers of two.
pub fn deliver_client(node: &Node<Ipc>) -> Result<DeliverClient, IpcError> {
    open(node, &DELIVER, 0)?
        .client_builder()
        .initial_max_slice_len(INITIAL_SLICE_BYTES)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(|e| IpcError::new("be a client of", DELIVER.name, e))
}

/// Sink process `k`'s publisher of staged payloads: [`STAGE_LOANS`]
/// samples held at once, each of `slot` bytes (its largest reading). A
/// UAV whose buffer is full misses the sample (the reading waits for the
/// lease), the others still get it.
pub fn payload_publisher(node: &Node<Ipc>, k: usize, slot: usize) -> Result<PayloadPublisher, IpcError> {
    open(node, &PAYLOAD, k)?
        .publisher_builder()
        .max_loaned_samples(STAGE_LOANS)
        .initial_max_slice_len(slot.max(1))
        .backpressure_strategy(BackpressureStrategy::DiscardData)
        .create()
        .map_err(|e| IpcError::new("publish to", &PAYLOAD.name_of(k), e))
}

/// A UAV's subscriber to sink process `k`'s staged payloads.
pub fn payload_subscriber(node: &Node<Ipc>, k: usize) -> Result<PayloadSubscriber, IpcError> {
    open(node, &PAYLOAD, k)?
        .subscriber_builder()
        .create()
        .map_err(|e| IpcError::new("subscribe to", &PAYLOAD.name_of(k), e))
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
            std::collections::hash_map::Entry::Vacant(e) => {
                e.insert(notifier(node, &datamule_abi::topic::WAKE_UAV, uav)?)
            }
        };
        let _ = n.notify();
        Ok(())
    }
}
