//! The validated network of docs/model.md §1-2: bases, sinks, UAVs, weights and
//! bounds, with every id resolved to an index.
//!
//! A [`Problem`] is only ever built by the scenario loader after validation
//! (or by [`Problem::from_parts`], which validates the same way), so solvers
//! may rely on its invariants: finite numbers, positive speeds, non-negative
//! weights, ids unique across kinds, every sink reachable over P by some UAV.
//! It holds no per-round state; that lives in [`crate::state::PlanState`].

use std::cmp::Ordering;

use crate::graph::Metric;
pub use crate::node::{Node, Pos};

/// Eq. 1 weights (docs/model.md §3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weights {
    /// Per minute of early waiting.
    pub alpha: f64,
    /// Per minute of lateness.
    pub beta: f64,
    /// Weight of the transfer energy e_i.
    pub gamma: f64,
}

/// A base station: where UAVs take off, land and deliver.
#[derive(Debug, Clone, PartialEq)]
pub struct Base {
    pub id: String,
    pub name: Option<String>,
    pub pos: Pos,
    /// The most UAVs that may end a round here.
    pub capacity: usize,
}

/// A sink (cluster head) with its Eq. 1 parameters and real-time bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct Sink {
    pub id: String,
    pub name: Option<String>,
    pub pos: Pos,
    /// r_i: minutes after round start when the data is mature.
    pub revisit: f64,
    /// e_i: energy to transfer the data to the UAV.
    pub energy: f64,
    /// s_i: transfer time, minutes.
    pub service: f64,
    /// W_i: hard bound on waiting (None = unbounded).
    pub max_wait: Option<f64>,
    /// L_i: hard bound on lateness (None = unbounded).
    pub max_late: Option<f64>,
    /// Bytes a visit hands to the UAV (for memory limits; 0 = not modelled).
    pub bytes: u64,
}

/// A UAV and its heterogeneous numbers.
#[derive(Debug, Clone, PartialEq)]
pub struct Uav {
    pub id: String,
    /// Index into [`Problem::bases`] of its start base.
    pub base: usize,
    /// m/min.
    pub speed: f64,
    /// k_u: energy per metre.
    pub energy_per_m: f64,
    /// Flight energy available for a whole round, delivery included.
    pub battery: Option<f64>,
    /// Bytes it can carry.
    pub memory: Option<u64>,
}

/// The validated problem every solver works on.
#[derive(Debug, Clone)]
pub struct Problem {
    pub name: String,
    pub weights: Weights,
    pub bases: Vec<Base>,
    pub sinks: Vec<Sink>,
    pub uavs: Vec<Uav>,
    pub metric: Metric,
    /// `sink_rank[s]`: position of sink s in the tie-breaking order of
    /// docs/model.md §6 (lower id first).
    sink_rank: Vec<usize>,
    /// `base_rank[b]`: the same order over base ids.
    base_rank: Vec<usize>,
}

impl Problem {
    /// Assemble a problem from validated parts. The caller (the scenario
    /// loader) has checked the numbers; this computes the id orders.
    pub(crate) fn assemble(
        name: String,
        weights: Weights,
        bases: Vec<Base>,
        sinks: Vec<Sink>,
        uavs: Vec<Uav>,
        metric: Metric,
    ) -> Self {
        let sink_rank = ranks(sinks.iter().map(|s| s.id.as_str()));
        let base_rank = ranks(bases.iter().map(|b| b.id.as_str()));
        Problem { name, weights, bases, sinks, uavs, metric, sink_rank, base_rank }
    }

    /// Tie-breaking rank of a sink (lower id first).
    pub fn sink_rank(&self, sink: usize) -> usize {
        self.sink_rank[sink]
    }

    /// Tie-breaking rank of a base (lower id first).
    pub fn base_rank(&self, base: usize) -> usize {
        self.base_rank[base]
    }

    /// The id of a node, as written in the scenario.
    pub fn node_id(&self, node: Node) -> &str {
        match node {
            Node::Base(b) => &self.bases[b].id,
            Node::Sink(s) => &self.sinks[s].id,
        }
    }

    /// The position of a node.
    pub fn pos(&self, node: Node) -> Pos {
        match node {
            Node::Base(b) => self.bases[b].pos,
            Node::Sink(s) => self.sinks[s].pos,
        }
    }

    /// Shortest flying distance over P between two nodes (docs/model.md §1).
    pub fn dist(&self, a: Node, b: Node) -> f64 {
        self.metric.dist(a, b)
    }

    /// Find a sink by id.
    pub fn sink_index(&self, id: &str) -> Option<usize> {
        self.sinks.iter().position(|s| s.id == id)
    }

    /// Find a base by id.
    pub fn base_index(&self, id: &str) -> Option<usize> {
        self.bases.iter().position(|b| b.id == id)
    }

    /// Find a UAV by id.
    pub fn uav_index(&self, id: &str) -> Option<usize> {
        self.uavs.iter().position(|u| u.id == id)
    }
}

/// Order ids as docs/model.md §6 asks: numerically where both are numbers, else
/// as text. To be a total order (a sort needs one), every numeric id comes
/// before every non-numeric one; equal numbers fall back to the text.
pub fn compare_ids(a: &str, b: &str) -> Ordering {
    match (numeric(a), numeric(b)) {
        (Some(x), Some(y)) => x.total_cmp(&y).then_with(|| a.cmp(b)),
        (Some(_), None) => Ordering::Less,
        (None, Some(_)) => Ordering::Greater,
        (None, None) => a.cmp(b),
    }
}

fn numeric(id: &str) -> Option<f64> {
    id.parse::<f64>().ok().filter(|v| v.is_finite())
}

fn ranks<'a>(ids: impl Iterator<Item = &'a str>) -> Vec<usize> {
    let ids: Vec<&str> = ids.collect();
    let mut order: Vec<usize> = (0..ids.len()).collect();
    order.sort_by(|&a, &b| compare_ids(ids[a], ids[b]));
    let mut rank = vec![0; ids.len()];
    for (r, &i) in order.iter().enumerate() {
        rank[i] = r;
    }
    rank
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_compare_numerically_then_as_text() {
        assert_eq!(compare_ids("9", "10"), Ordering::Less);
        assert_eq!(compare_ids("B10", "B9"), Ordering::Less);
        assert_eq!(compare_ids("10", "a"), Ordering::Less);
        // The cycle 2 < 10 (numbers) < 1a (text) < 2 (text) cannot happen:
        // numbers always come first.
        assert_eq!(compare_ids("1a", "2"), Ordering::Greater);
        assert_eq!(ranks(["27", "6", "x", "10"].into_iter()), vec![2, 0, 3, 1]);
    }
}
