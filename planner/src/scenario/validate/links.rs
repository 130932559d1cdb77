//! The links of P from `[links]`: the sink-sink rule, the base-sink rule
//! and the explicit extra links, each checked.

use super::{Checker, FieldPath, Ids};
use crate::graph::MAX_SPARSE_SINKS;
use crate::model::{Node, Pos};
use crate::scenario::raw::{BaseSinkWord, RawBaseSink, RawBaseSinkRule, RawScenario, SinkSinkLinks, Spelled};

/// Whether sink-sink links are complete, and the explicit links.
pub(super) fn links(
    c: &mut Checker,
    raw: &RawScenario,
    base_pos: &[Pos],
    sink_pos: &[Pos],
    ids: &Ids<'_>,
) -> (bool, Vec<(Node, Node)>) {
    let links_raw = raw.links.clone().unwrap_or_default();
    let lp = FieldPath::key("links");
    let complete = match &links_raw.sink_sink {
        None | Some(Spelled::Known(SinkSinkLinks::Complete)) => true,
        Some(Spelled::Known(SinkSinkLinks::None)) => false,
        Some(Spelled::Other(other)) => {
            c.fail(lp.field("sink_sink"), format!("sink_sink must be \"complete\" or \"none\", got \"{other}\""));
            true
        }
    };
    if !complete && sink_pos.len() > MAX_SPARSE_SINKS {
        c.fail(
            lp.field("sink_sink"),
            format!(
                "a sparse sink-sink graph is limited to {MAX_SPARSE_SINKS} sinks (its distance closure is a matrix), got {}",
                sink_pos.len()
            ),
        );
    }
    let mut links = base_sink(c, links_raw.base_sink.as_ref(), &lp.field("base_sink"), base_pos, sink_pos);
    for (i, pair) in links_raw.extra.iter().enumerate() {
        if let Some(link) = extra(c, raw, pair, lp.field("extra").index(i), ids) {
            links.push(link);
        }
    }
    (complete, links)
}

/// The base-sink links the rule asks for (default: complete).
fn base_sink(
    c: &mut Checker,
    rule: Option<&RawBaseSink>,
    path: &FieldPath,
    base_pos: &[Pos],
    sink_pos: &[Pos],
) -> Vec<(Node, Node)> {
    let all = || (0..base_pos.len()).flat_map(|b| (0..sink_pos.len()).map(move |s| (Node::Base(b), Node::Sink(s))));
    match rule {
        None | Some(RawBaseSink::Word(Spelled::Known(BaseSinkWord::Complete))) => all().collect(),
        Some(RawBaseSink::Word(Spelled::Known(BaseSinkWord::None))) => Vec::new(),
        Some(RawBaseSink::Word(Spelled::Other(w))) => {
            c.fail(
                path.clone(),
                format!("base_sink must be \"complete\", \"none\", {{ nearest = k }} or {{ radius = m }}, got \"{w}\""),
            );
            Vec::new()
        }
        Some(RawBaseSink::Rule(RawBaseSinkRule { nearest: Some(k), radius: None })) if *k >= 1 => {
            let mut links = Vec::new();
            for (b, bp) in base_pos.iter().enumerate() {
                let mut order: Vec<usize> = (0..sink_pos.len()).collect();
                order.sort_by(|&x, &y| (sink_pos[x] - bp).norm().total_cmp(&(sink_pos[y] - bp).norm()).then(x.cmp(&y)));
                links.extend(order.into_iter().take(*k as usize).map(|s| (Node::Base(b), Node::Sink(s))));
            }
            links
        }
        Some(RawBaseSink::Rule(RawBaseSinkRule { nearest: Some(k), radius: None })) => {
            c.fail(path.field("nearest"), format!("nearest must be at least 1, got {k}"));
            Vec::new()
        }
        Some(RawBaseSink::Rule(RawBaseSinkRule { nearest: None, radius: Some(m) })) => {
            if !c.number(path.field("radius"), "radius", *m, 0.0, true) {
                return Vec::new();
            }
            let mut links = Vec::new();
            for (b, bp) in base_pos.iter().enumerate() {
                for (s, sp) in sink_pos.iter().enumerate() {
                    if (sp - bp).norm() <= *m {
                        links.push((Node::Base(b), Node::Sink(s)));
                    }
                }
            }
            links
        }
        Some(RawBaseSink::Rule(_)) => {
            c.fail(path.clone(), "base_sink must give exactly one of `nearest` or `radius`");
            Vec::new()
        }
    }
}

/// One explicit link, between two known nodes, not two bases, not a loop.
fn extra(c: &mut Checker, raw: &RawScenario, pair: &[String], p: FieldPath, ids: &Ids<'_>) -> Option<(Node, Node)> {
    if pair.len() != 2 {
        c.fail(p, format!("a link names exactly two ids, got {}", pair.len()));
        return None;
    }
    match (ids.node(&pair[0]), ids.node(&pair[1])) {
        (Some(Node::Base(_)), Some(Node::Base(_))) => c.fail(
            p,
            format!("link [\"{}\", \"{}\"] joins two bases: P links a base to a sink or two sinks", pair[0], pair[1]),
        ),
        (Some(a), Some(b)) if a == b => {
            c.fail(p, format!("link [\"{}\", \"{}\"] joins a node to itself", pair[0], pair[1]))
        }
        (Some(a), Some(b)) => return Some((a, b)),
        (a, _) => {
            let bad = if a.is_none() { &pair[0] } else { &pair[1] };
            let why = if raw.uav.iter().any(|u| &u.id == bad) {
                "is a UAV, not a base or sink"
            } else {
                "is not a known base or sink id"
            };
            c.fail(p, format!("link names \"{bad}\", which {why}"));
        }
    }
    None
}
