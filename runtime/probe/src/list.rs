//! `probe list`: the run's nodes (alive or dead) and services, with the
//! ports on each.

use std::fmt::Write;

use datamule_wire::abi::allocator_journal::JournalChunk;
use datamule_wire::abi::allocator_to_uav::Assignment;
use datamule_wire::abi::ledger_to_sink::Watermarks;
use datamule_wire::abi::sink_to_allocator::Readiness;
use datamule_wire::abi::supervisor_to_all::Control;
use datamule_wire::abi::uav_to_allocator::Telemetry;
use datamule_wire::ipc::{self, Ipc};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::{attach, ProbeError};
use datamule_wire::rundir::RunDir;

/// `probe list`: nodes and services of the run.
pub fn list(dir: &RunDir) -> Result<String, ProbeError> {
    let (info, node) = attach(dir)?;
    let config = ipc::run_config(&info.prefix)?;
    let mut out = String::new();
    let mut nodes = Vec::new();
    let _ = Node::<Ipc>::list(&config, |state| {
        let (kind, name) = match &state {
            NodeState::Alive(v) => ("alive", v.details().as_ref().map(|d| d.name().to_string())),
            NodeState::Dead(v) => ("dead", v.details().as_ref().map(|d| d.name().to_string())),
            _ => ("unknown", None),
        };
        nodes.push((name.unwrap_or_else(|| "?".into()), kind));
        CallbackProgression::Continue
    });
    nodes.sort();
    let _ = writeln!(out, "nodes ({}):", nodes.len());
    for (name, kind) in &nodes {
        let _ = writeln!(out, "  {name:<24} {kind}");
    }
    let mut services = Vec::new();
    let _ = ipc::Ipc::list(&config, |s| {
        services.push((s.static_details.name().to_string(), format!("{:?}", s.static_details.messaging_pattern())));
        CallbackProgression::Continue
    });
    services.sort();
    let _ = writeln!(out, "services ({}):", services.len());
    for (name, pattern) in &services {
        let ports = ports_of(&node, name, pattern);
        let kind = pattern.split(['(', ' ']).next().unwrap_or("?");
        let _ = writeln!(out, "  {name:<28} {kind:<18} {ports}");
    }
    Ok(out)
}

fn ports_of(node: &Node<Ipc>, name: &str, pattern: &str) -> String {
    macro_rules! pubsub {
        ($t:ty) => {
            ipc::open_pubsub::<$t>(node, name).map(|f| {
                let d = f.dynamic_config();
                format!("{} publishers, {} subscribers", d.number_of_publishers(), d.number_of_subscribers())
            })
        };
    }
    let r = if pattern.starts_with("PublishSubscribe") {
        match name {
            ipc::TELEMETRY => pubsub!(Telemetry),
            ipc::READINESS => pubsub!(Readiness),
            n if n.starts_with(ipc::ASSIGNMENT_PREFIX) => pubsub!(Assignment),
            ipc::WATERMARK => pubsub!(Watermarks),
            ipc::CONTROL => pubsub!(Control),
            ipc::JOURNAL => pubsub!(JournalChunk),
            _ => return String::new(),
        }
    } else if pattern.starts_with("Event") {
        ipc::open_event(node, name).map(|f| {
            let d = f.dynamic_config();
            format!("{} notifiers, {} listeners", d.number_of_notifiers(), d.number_of_listeners())
        })
    } else {
        return String::new();
    };
    r.unwrap_or_else(|e| e.detail)
}
