//! Creating a run's services with their final limits, by walking the
//! topic table (supervisor and replayer only; every other process opens
//! them).

use iceoryx2::prelude::*;

use datamule_abi::service::Kind;
use datamule_abi::topic::{self, RunSize, Scope, Topic, Visit};

use super::{Ipc, IpcError};

/// Every service of a run, kept alive by its creator for the run's length
/// (dropping this removes them once no other process holds them).
pub struct RunServices {
    services: Vec<(String, Box<dyn core::any::Any>)>,
}

impl std::fmt::Debug for RunServices {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.services.iter().map(|(name, _)| name)).finish()
    }
}

impl RunServices {
    /// The names of the services held, in the table's order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.services.iter().map(|(n, _)| n.as_str())
    }

    /// A notifier on every wake-up held: the supervisor wakes every
    /// process after it publishes run control.
    pub fn notifiers(&self) -> Result<Vec<super::Notifier>, IpcError> {
        self.services
            .iter()
            .filter_map(|(name, f)| {
                Some((name, f.downcast_ref::<iceoryx2::service::port_factory::event::PortFactory<Ipc>>()?))
            })
            .map(|(name, f)| f.notifier_builder().create().map_err(|e| IpcError::new("notify on", name, e)))
            .collect()
    }
}

struct Creator<'a> {
    node: &'a Node<Ipc>,
    size: &'a RunSize,
    scope: Scope,
    made: RunServices,
    failed: Option<IpcError>,
}

impl Visit for Creator<'_> {
    fn topic<K: Kind>(&mut self, t: &Topic<K>) {
        if t.scope != self.scope || self.failed.is_some() {
            return;
        }
        let limits = (t.limits)(self.size);
        for name in t.names(self.size) {
            match K::create(self.node, &name, &limits) {
                Ok(f) => self.made.services.push((name, Box::new(f))),
                Err(e) => {
                    self.failed = Some(e);
                    return;
                }
            }
        }
    }
}

fn create(node: &Node<Ipc>, size: &RunSize, scope: Scope) -> Result<RunServices, IpcError> {
    let mut c = Creator { node, size, scope, made: RunServices { services: Vec::new() }, failed: None };
    topic::walk(&mut c);
    match c.failed {
        Some(e) => Err(e),
        None => Ok(c.made),
    }
}

/// Create every service of a run with its final limits (supervisor, or a
/// replayer for its own run).
pub fn create_all(node: &Node<Ipc>, size: &RunSize) -> Result<RunServices, IpcError> {
    create(node, size, Scope::Run)
}

/// The services of a replay alone: its input and the replayer's wake-up.
pub fn create_replay(node: &Node<Ipc>) -> Result<RunServices, IpcError> {
    create(node, &RunSize { uavs: 0, sinks: 0, sink_procs: 0, sinks_per_proc: 0 }, Scope::Replay)
}
