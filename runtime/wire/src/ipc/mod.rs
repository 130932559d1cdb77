//! iceoryx2 for a run: the per-run configuration, the services created by
//! walking the topic table ([`datamule_abi::topic`]), and the ports every
//! process opens by naming a topic.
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

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe;

use datamule_abi::uav_to_ledger::{Delivery, DeliveryAck};
use datamule_abi::uav_to_sink::{CollectBatch, CollectRequest, Staged};

pub use create::{create_all, create_replay, RunServices};
pub use datamule_abi::service::{Ipc, IpcError};
pub use datamule_abi::topic::{self, RunSize};
pub use names::*;
pub use pages::{give_back_read_pages, SharedPayload};
pub use ports::{
    assignment_subscribers, collect_client, collect_server, deliver_client, deliver_server, listener,
    lossless_publisher, notifier, open, payload_publisher, payload_subscriber, publisher, subscriber, UavWakes,
};
pub use wait::{await_start, should_stop, spin_for, wait_error, ANSWER_SPIN};

pub type PubSub<T> = publish_subscribe::PortFactory<Ipc, T, ()>;
pub type Publisher<T> = iceoryx2::port::publisher::Publisher<Ipc, T, ()>;
pub type Subscriber<T> = iceoryx2::port::subscriber::Subscriber<Ipc, T, ()>;
pub type Notifier = iceoryx2::port::notifier::Notifier<Ipc>;
pub type CollectServer = iceoryx2::port::server::Server<Ipc, CollectRequest, (), [u8], CollectBatch>;
pub type CollectClient = iceoryx2::port::client::Client<Ipc, CollectRequest, (), [u8], CollectBatch>;
/// A hand-over request as the sink process serves it.
pub type CollectIn = iceoryx2::active_request::ActiveRequest<Ipc, CollectRequest, (), [u8], CollectBatch>;
/// One hand-over batch as the UAV receives it.
pub type CollectAnswer = iceoryx2::response::Response<Ipc, [u8], CollectBatch>;
/// Staged payloads of a sink process: one reading's payload a sample, its
/// metadata and addressee the user header.
pub type PayloadPublisher = iceoryx2::port::publisher::Publisher<Ipc, [u8], Staged>;
pub type PayloadSubscriber = iceoryx2::port::subscriber::Subscriber<Ipc, [u8], Staged>;
/// A staged payload written and held by its sink until a hand-over.
pub type StagedLoan = iceoryx2::sample_mut::SampleMut<Ipc, [u8], Staged>;
/// A staged payload as a UAV receives and carries it.
pub type StagedSample = iceoryx2::sample::Sample<Ipc, [u8], Staged>;
pub type DeliverServer = iceoryx2::port::server::Server<Ipc, [u8], Delivery, DeliveryAck, ()>;
pub type DeliverClient = iceoryx2::port::client::Client<Ipc, [u8], Delivery, DeliveryAck, ()>;
/// One delivery as the ledger receives it.
pub type DeliveryIn = iceoryx2::active_request::ActiveRequest<Ipc, [u8], Delivery, DeliveryAck, ()>;
/// A delivery sample loaned and filled: what a UAV carries.
pub type Onboard = iceoryx2::request_mut::RequestMut<Ipc, [u8], Delivery, DeliveryAck, ()>;
pub type Listener = iceoryx2::port::listener::Listener<Ipc>;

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

/// The longest iceoryx2 root a run takes: iceoryx2 paths are at most 255
/// bytes, and the longest file seen under a run's root is a node's
/// service tag, 104 bytes (`nodes/<30-digit node id>/<prefix>_<40-hex
/// service hash>.service_tag`, read off a live run's directory).
pub const MAX_ROOT_BYTES: usize = 140;

/// The iceoryx2 configuration of a run whose root is `root` (made 0700 if
/// it is missing; absolute, so every process of the run, whatever its
/// working directory, finds the same files).
pub fn run_config_in(prefix: &str, root: &std::path::Path) -> Result<Config, IpcError> {
    use std::os::unix::fs::DirBuilderExt;
    let shown = root.display().to_string();
    match std::fs::DirBuilder::new().recursive(true).mode(0o700).create(root) {
        Ok(()) => {}
        Err(e) => return Err(IpcError::new("make the root", &shown, e)),
    }
    let abs = std::fs::canonicalize(root).map_err(|e| IpcError::new("find the root", &shown, e))?;
    let mut bytes = abs.as_os_str().as_encoded_bytes().to_vec();
    bytes.push(b'/');
    if bytes.len() > MAX_ROOT_BYTES {
        return Err(IpcError::described(
            "use the root",
            &shown,
            format!("{} bytes long, at most {MAX_ROOT_BYTES}: use a shorter run directory", bytes.len()),
        ));
    }
    let mut config = run_config(prefix)?;
    let path = Path::new(&bytes).map_err(|e| IpcError::new("use the root", &shown, e))?;
    config.global.set_root_path(&path);
    Ok(config)
}

/// The iceoryx2 configuration of a run: the default with the run's prefix
/// (and iceoryx2's own root; a run's processes use [`run_config_in`]).
pub fn run_config(prefix: &str) -> Result<Config, IpcError> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| IpcError::new("use prefix", prefix, e))?;
    Ok(config)
}

/// A node of this run, named for logs and `Node::list`.
pub fn node(config: &Config, name: &str) -> Result<Node<Ipc>, IpcError> {
    let node_name = NodeName::new(name).map_err(|e| IpcError::new("name node", name, e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(config)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<Ipc>()
        .map_err(|e| IpcError::new("create node", name, e))
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_root_too_long_for_iceoryx2_is_refused_by_name() {
        let base = std::env::temp_dir().join(format!("dmroot{}", std::process::id()));
        let ok = base.join("short");
        let config = super::run_config_in("dmtest_", &ok).unwrap();
        let root = config.global.root_path().to_string();
        assert!(root.starts_with('/') && root.ends_with("short/"), "absolute, as a directory: {root}");
        let long = base.join("x".repeat(super::MAX_ROOT_BYTES));
        let e = super::run_config_in("dmtest_", &long).unwrap_err().to_string();
        assert!(e.contains("use a shorter run directory"), "{e}");
        let _ = std::fs::remove_dir_all(&base);
    }
}
