//! iceoryx2 for a run: service names, limits, the per-run configuration,
//! and the ports every process opens.
//!
//! Every run has its own prefix, so two runs (or a test and a run) on one
//! host never see each other's resources. The supervisor creates every
//! service with its final limits ([`create`]), sized from the scenario with
//! room for probes and for a restarted child whose dead predecessor is not
//! cleaned yet; children only open them ([`ports`]). Pub-sub services are
//! paired with event services ("wake-ups"), one per receiving process: a
//! sender notifies the receiver's wake-up after it sends, and each process
//! blocks in a WaitSet on its own wake-up and an interval, never in a sleep
//! loop ([`wait`], and the process skeleton in [`crate::child`]).

mod create;
mod names;
mod pages;
mod ports;
mod wait;

use std::fmt::Debug;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe, request_response};
use thiserror::Error;

use crate::abi::uav_to_ledger::{Delivery, DeliveryAck};
use crate::abi::uav_to_sink::{CollectBatch, CollectRequest, Staged};

pub use create::{create_all, create_replay, Limits, RunServices};
pub use names::*;
pub use pages::{give_back_read_pages, SharedPayload};
pub use ports::{
    assignment_publisher, assignment_subscriber, assignment_subscribers, client, collect_client, collect_server,
    deliver_client, deliver_server, listener, lossless_publisher, notifier, open_event, open_pubsub, open_rr,
    payload_publisher, payload_subscriber, publisher, server, subscriber, UavWakes,
};
pub use wait::{await_start, should_stop, spin_for, wait_error, ANSWER_SPIN};

/// The service type of every port: inter-process, ports not `Send`.
pub type Ipc = ipc::Service;
pub type PubSub<T> = publish_subscribe::PortFactory<Ipc, T, ()>;
pub type Event = event::PortFactory<Ipc>;
pub type ReqRes<Q, R> = request_response::PortFactory<Ipc, Q, (), R, ()>;
pub type Publisher<T> = iceoryx2::port::publisher::Publisher<Ipc, T, ()>;
pub type Subscriber<T> = iceoryx2::port::subscriber::Subscriber<Ipc, T, ()>;
pub type Server<Q, R> = iceoryx2::port::server::Server<Ipc, Q, (), R, ()>;
pub type Client<Q, R> = iceoryx2::port::client::Client<Ipc, Q, (), R, ()>;
pub type Notifier = iceoryx2::port::notifier::Notifier<Ipc>;
/// Hand-over: a request, answered by byte slices of payloads with the
/// readings' metadata as user header.
pub type CollectService = request_response::PortFactory<Ipc, CollectRequest, (), [u8], CollectBatch>;
pub type CollectServer = iceoryx2::port::server::Server<Ipc, CollectRequest, (), [u8], CollectBatch>;
pub type CollectClient = iceoryx2::port::client::Client<Ipc, CollectRequest, (), [u8], CollectBatch>;
/// A hand-over request as the sink process serves it.
pub type CollectIn = iceoryx2::active_request::ActiveRequest<Ipc, CollectRequest, (), [u8], CollectBatch>;
/// One hand-over batch as the UAV receives it.
pub type CollectAnswer = iceoryx2::response::Response<Ipc, [u8], CollectBatch>;
/// Staged payloads of a sink process: one reading's payload a sample, its
/// metadata and addressee the user header.
pub type PayloadService = publish_subscribe::PortFactory<Ipc, [u8], Staged>;
pub type PayloadPublisher = iceoryx2::port::publisher::Publisher<Ipc, [u8], Staged>;
pub type PayloadSubscriber = iceoryx2::port::subscriber::Subscriber<Ipc, [u8], Staged>;
/// A staged payload written and held by its sink until a hand-over.
pub type StagedLoan = iceoryx2::sample_mut::SampleMut<Ipc, [u8], Staged>;
/// A staged payload as a UAV receives and carries it.
pub type StagedSample = iceoryx2::sample::Sample<Ipc, [u8], Staged>;
/// Delivery: a byte slice of payloads with the readings' metadata as user
/// header, answered by an ack.
pub type DeliverService = request_response::PortFactory<Ipc, [u8], Delivery, DeliveryAck, ()>;
pub type DeliverServer = iceoryx2::port::server::Server<Ipc, [u8], Delivery, DeliveryAck, ()>;
pub type DeliverClient = iceoryx2::port::client::Client<Ipc, [u8], Delivery, DeliveryAck, ()>;
/// One delivery as the ledger receives it.
pub type DeliveryIn = iceoryx2::active_request::ActiveRequest<Ipc, [u8], Delivery, DeliveryAck, ()>;
/// A delivery sample loaned and filled: what a UAV carries.
pub type Onboard = iceoryx2::request_mut::RequestMut<Ipc, [u8], Delivery, DeliveryAck, ()>;
pub type Listener = iceoryx2::port::listener::Listener<Ipc>;

/// A failed iceoryx2 operation, with the service it concerned.
#[derive(Debug, Error)]
#[error("iceoryx2: cannot {action} `{service}`: {detail}")]
pub struct IpcError {
    pub action: &'static str,
    pub service: String,
    pub detail: String,
}

impl IpcError {
    /// `action` on `service` failed with `e`.
    pub fn new(action: &'static str, service: &str, e: impl Debug) -> Self {
        IpcError { action, service: service.to_owned(), detail: format!("{e:?}") }
    }
}

pub(crate) fn err(action: &'static str, service: &str, e: impl Debug) -> IpcError {
    IpcError::new(action, service, e)
}

/// Remove what dead nodes of a run left behind (their node entries and
/// ports): a service with one publisher then takes a new one.
pub fn remove_dead_nodes(config: &Config) {
    let _ = Node::<Ipc>::list(config, |state| {
        if let NodeState::Dead(view) = state {
            let _ = view.try_remove_stale_resources();
        }
        CallbackProgression::Continue
    });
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

pub(crate) fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| err("name service", name, e))
}
