//! `probe list`: the run's nodes (alive or dead) and services, with the
//! ports on each.

use std::fmt::Write;

use datamule_abi::service::{port_names, Kind};
use datamule_abi::topic::{self, Topic, Visit};
use datamule_wire::ipc::{self, Ipc};
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

use crate::{attach, ProbeError};
use datamule_wire::rundir::RunDir;

/// `probe list`: nodes and services of the run.
pub fn list(dir: &RunDir) -> Result<String, ProbeError> {
    let (info, node) = attach(dir)?;
    let config = dir.ipc_config(&info)?;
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
        let ports = ports_of(&node, name);
        let kind = pattern.split(['(', ' ']).next().unwrap_or("?");
        let _ = writeln!(out, "  {name:<28} {kind:<18} {ports}");
    }
    Ok(out)
}

/// The ports on service `name`, if it is one of the table's.
fn ports_of(node: &Node<Ipc>, name: &str) -> String {
    struct Ports<'a> {
        node: &'a Node<Ipc>,
        name: &'a str,
        found: Option<String>,
    }
    impl Visit for Ports<'_> {
        fn topic<K: Kind>(&mut self, t: &Topic<K>) {
            if self.found.is_some() || t.key_of(self.name).is_none() {
                return;
            }
            let [senders, receivers] = port_names(K::PATTERN);
            self.found = Some(match K::open(self.node, self.name) {
                Ok(f) => {
                    let [s, r] = K::ports(&f);
                    format!("{s} {senders}, {r} {receivers}")
                }
                Err(e) => e.to_string(),
            });
        }
    }
    let mut p = Ports { node, name, found: None };
    topic::walk(&mut p);
    p.found.unwrap_or_default()
}
