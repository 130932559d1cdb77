//! Creating and opening a topic's services with iceoryx2: one impl per
//! pattern and payload shape (a fixed-size message or a byte slice), so
//! the table in [`crate::topic`] is walked with its types.

use core::fmt::{self, Debug};

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe, request_response};

use crate::topic::{Limits, Msg, Pattern, Rpc, Wake};

/// The service type of every port: inter-process, ports not `Send`.
pub type Ipc = ipc::Service;

/// A failed iceoryx2 operation, with the service it concerned and
/// iceoryx2's own error value.
#[derive(Debug)]
pub struct IpcError {
    pub action: &'static str,
    pub service: String,
    pub source: Box<dyn std::error::Error + Send + Sync>,
    /// What the failure means for datamule, when iceoryx2's value alone
    /// would not say.
    pub hint: Option<String>,
}

impl IpcError {
    /// `action` on `service` failed with `source`.
    pub fn new(action: &'static str, service: &str, source: impl std::error::Error + Send + Sync + 'static) -> Self {
        IpcError { action, service: service.to_owned(), source: Box::new(source), hint: None }
    }
}

impl IpcError {
    /// `action` on `service` failed for a reason that is not an error
    /// value (a message, or a foreign error kept as its description).
    pub fn described(action: &'static str, service: &str, what: impl Debug) -> Self {
        IpcError::new(action, service, Described(format!("{what:?}")))
    }
}

/// A failure kept as its description.
#[derive(Debug)]
struct Described(String);

impl fmt::Display for Described {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Described {}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "iceoryx2: cannot {} `{}`: {:?}", self.action, self.service, self.source)?;
        if let Some(h) = &self.hint {
            write!(f, " ({h})")?;
        }
        Ok(())
    }
}

impl std::error::Error for IpcError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        Some(&*self.source)
    }
}

/// A service name iceoryx2 accepts.
pub fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| IpcError::new("name service", name, e))
}

/// A topic's message types, with how to create and open its services.
pub trait Kind {
    const PATTERN: Pattern;
    /// What creating or opening gives: iceoryx2's port factory.
    type Factory: Debug + 'static;
    /// Create service `name` with limits `l` (0 in a limit: iceoryx2's
    /// default).
    fn create(node: &Node<Ipc>, name: &str, l: &Limits) -> Result<Self::Factory, IpcError>;
    /// Open service `name`, created by the supervisor. A layout other than
    /// this binary's (another ABI version) is refused here.
    fn open(node: &Node<Ipc>, name: &str) -> Result<Self::Factory, IpcError>;
    /// The ports on a service now: its senders and its receivers
    /// (publishers and subscribers, clients and servers, notifiers and
    /// listeners).
    fn ports(f: &Self::Factory) -> [usize; 2];
}

/// What a pattern's senders and receivers are called.
pub fn port_names(p: Pattern) -> [&'static str; 2] {
    match p {
        Pattern::PublishSubscribe => ["publishers", "subscribers"],
        Pattern::RequestResponse => ["clients", "servers"],
        Pattern::Event => ["notifiers", "listeners"],
    }
}

fn incompatible<T: ?Sized>(name: &str, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
    IpcError {
        hint: Some(format!(
            "incompatible message layout: this binary speaks {}, the run's service another type or ABI version",
            core::any::type_name::<T>(),
        )),
        ..IpcError::new("open", name, e)
    }
}

macro_rules! pubsub_builder {
    ($b:expr, $l:expr) => {{
        let l = $l;
        let mut b = $b.enable_safe_overflow(!l.lossless).history_size(l.history);
        if l.senders > 0 {
            b = b.max_publishers(l.senders);
        }
        if l.receivers > 0 {
            b = b.max_subscribers(l.receivers);
        }
        if l.buffer > 0 {
            b = b.subscriber_max_buffer_size(l.buffer);
        }
        if l.borrowed > 0 {
            b = b.subscriber_max_borrowed_samples(l.borrowed);
        }
        if l.nodes > 0 {
            b = b.max_nodes(l.nodes);
        }
        b
    }};
}

macro_rules! pubsub_kind {
    ($($impl_head:tt)*) => {
        $($impl_head)* {
            const PATTERN: Pattern = Pattern::PublishSubscribe;
            type Factory = publish_subscribe::PortFactory<Ipc, <Self as PubSubTypes>::Payload, <Self as PubSubTypes>::Header>;
            fn create(node: &Node<Ipc>, name: &str, l: &Limits) -> Result<Self::Factory, IpcError> {
                let b = node.service_builder(&service_name(name)?).publish_subscribe::<<Self as PubSubTypes>::Payload>().user_header::<<Self as PubSubTypes>::Header>();
                pubsub_builder!(b, l).create().map_err(|e| IpcError::new("create", name, e))
            }
            fn open(node: &Node<Ipc>, name: &str) -> Result<Self::Factory, IpcError> {
                use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError as E;
                node.service_builder(&service_name(name)?)
                    .publish_subscribe::<<Self as PubSubTypes>::Payload>()
                    .user_header::<<Self as PubSubTypes>::Header>()
                    .open()
                    .map_err(|e| match e {
                        E::IncompatibleTypes => incompatible::<<Self as PubSubTypes>::Payload>(name, e),
                        e => IpcError::new("open", name, e),
                    })
            }
            fn ports(f: &Self::Factory) -> [usize; 2] {
                let d = f.dynamic_config();
                [d.number_of_publishers(), d.number_of_subscribers()]
            }
        }
    };
}

/// The payload and header types of a pub-sub topic (named, so the two
/// impls below share one body).
pub trait PubSubTypes {
    type Payload: Debug + ZeroCopySend + ?Sized + 'static;
    type Header: Debug + ZeroCopySend + 'static;
}
impl<T: Debug + ZeroCopySend + ?Sized + 'static, H: Debug + ZeroCopySend + 'static> PubSubTypes for Msg<T, H> {
    type Payload = T;
    type Header = H;
}

pubsub_kind!(impl<T: Debug + ZeroCopySend + 'static, H: Debug + ZeroCopySend + 'static> Kind for Msg<T, H>);
pubsub_kind!(impl<H: Debug + ZeroCopySend + 'static> Kind for Msg<[u8], H>);

macro_rules! rpc_builder {
    ($b:expr, $l:expr) => {{
        let l = $l;
        let mut b = $b.enable_safe_overflow_for_requests(!l.lossless).enable_safe_overflow_for_responses(!l.lossless);
        if l.receivers > 0 {
            b = b.max_servers(l.receivers);
        }
        if l.senders > 0 {
            b = b.max_clients(l.senders);
        }
        if l.in_flight > 0 {
            b = b.max_active_requests_per_client(l.in_flight);
        }
        if l.loaned > 0 {
            b = b.max_loaned_requests(l.loaned);
        }
        if l.buffer > 0 {
            b = b.max_response_buffer_size(l.buffer);
        }
        if l.borrowed > 0 {
            b = b.max_borrowed_responses_per_pending_response(l.borrowed);
        }
        if l.nodes > 0 {
            b = b.max_nodes(l.nodes);
        }
        b
    }};
}

/// The four types of a request-response topic.
pub trait RpcTypes {
    type Request: Debug + ZeroCopySend + ?Sized + 'static;
    type Response: Debug + ZeroCopySend + ?Sized + 'static;
    type RequestHeader: Debug + ZeroCopySend + 'static;
    type ResponseHeader: Debug + ZeroCopySend + 'static;
}
impl<Q, R, QH, RH> RpcTypes for Rpc<Q, R, QH, RH>
where
    Q: Debug + ZeroCopySend + ?Sized + 'static,
    R: Debug + ZeroCopySend + ?Sized + 'static,
    QH: Debug + ZeroCopySend + 'static,
    RH: Debug + ZeroCopySend + 'static,
{
    type Request = Q;
    type Response = R;
    type RequestHeader = QH;
    type ResponseHeader = RH;
}

macro_rules! rpc_kind {
    ($($impl_head:tt)*) => {
        $($impl_head)* {
            const PATTERN: Pattern = Pattern::RequestResponse;
            type Factory = request_response::PortFactory<
                Ipc,
                <Self as RpcTypes>::Request,
                <Self as RpcTypes>::RequestHeader,
                <Self as RpcTypes>::Response,
                <Self as RpcTypes>::ResponseHeader,
            >;
            fn create(node: &Node<Ipc>, name: &str, l: &Limits) -> Result<Self::Factory, IpcError> {
                let b = node
                    .service_builder(&service_name(name)?)
                    .request_response::<<Self as RpcTypes>::Request, <Self as RpcTypes>::Response>()
                    .request_user_header::<<Self as RpcTypes>::RequestHeader>()
                    .response_user_header::<<Self as RpcTypes>::ResponseHeader>();
                rpc_builder!(b, l).create().map_err(|e| IpcError::new("create", name, e))
            }
            fn open(node: &Node<Ipc>, name: &str) -> Result<Self::Factory, IpcError> {
                node.service_builder(&service_name(name)?)
                    .request_response::<<Self as RpcTypes>::Request, <Self as RpcTypes>::Response>()
                    .request_user_header::<<Self as RpcTypes>::RequestHeader>()
                    .response_user_header::<<Self as RpcTypes>::ResponseHeader>()
                    .open()
                    .map_err(|e| IpcError::new("open", name, e))
            }
            fn ports(f: &Self::Factory) -> [usize; 2] {
                let d = f.dynamic_config();
                [d.number_of_clients(), d.number_of_servers()]
            }
        }
    };
}

rpc_kind!(impl<Q: Debug + ZeroCopySend + 'static, QH: Debug + ZeroCopySend + 'static, RH: Debug + ZeroCopySend + 'static> Kind for Rpc<Q, [u8], QH, RH>);
rpc_kind!(impl<R: Debug + ZeroCopySend + 'static, QH: Debug + ZeroCopySend + 'static, RH: Debug + ZeroCopySend + 'static> Kind for Rpc<[u8], R, QH, RH>);

impl Kind for Wake {
    const PATTERN: Pattern = Pattern::Event;
    type Factory = event::PortFactory<Ipc>;
    fn create(node: &Node<Ipc>, name: &str, l: &Limits) -> Result<Self::Factory, IpcError> {
        let mut b = node.service_builder(&service_name(name)?).event();
        if l.senders > 0 {
            b = b.max_notifiers(l.senders);
        }
        if l.receivers > 0 {
            b = b.max_listeners(l.receivers);
        }
        if l.nodes > 0 {
            b = b.max_nodes(l.nodes);
        }
        b.create().map_err(|e| IpcError::new("create", name, e))
    }
    fn open(node: &Node<Ipc>, name: &str) -> Result<Self::Factory, IpcError> {
        node.service_builder(&service_name(name)?).event().open().map_err(|e| IpcError::new("open", name, e))
    }
    fn ports(f: &Self::Factory) -> [usize; 2] {
        let d = f.dynamic_config();
        [d.number_of_notifiers(), d.number_of_listeners()]
    }
}
