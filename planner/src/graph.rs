//! The move graph P and its metric closure (docs/model.md §1).
//!
//! Distances are Euclidean along a link of P and the shortest path over P
//! otherwise. The common case, complete sink-sink links, is never stored as
//! an n-by-n matrix: sink-sink distance is then plain Euclidean (a direct
//! link always beats a detour, by the triangle inequality), and a base's
//! distance to a sink it is not linked to is `min over linked j of
//! |b - j| + |j - i|`, computed once per base. Only a sparse sink-sink graph
//! needs a closure matrix, and that is refused above [`MAX_SPARSE_SINKS`].
//!
//! Delivery paths (docs/model.md §4) are real paths: they list the sinks flown
//! over, may only pass through sinks (never another base), and avoid a
//! caller-given set of blocked sinks (other UAVs' delivery paths).

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use crate::node::{Node, Pos};

/// Largest sink count for which a sparse (not complete) sink-sink graph is
/// accepted: its closure matrix then takes 5000^2 * 8 B = 200 MB.
pub const MAX_SPARSE_SINKS: usize = 5000;

/// A shortest path from a sink to one base, avoiding blocked sinks.
#[derive(Debug, Clone, PartialEq)]
pub struct DeliveryPath {
    pub base: usize,
    /// Sinks flown over between the start and the base, in order.
    pub via: Vec<usize>,
    /// Metres.
    pub length: f64,
}

/// Distances over P, built once per problem.
#[derive(Debug, Clone)]
pub struct Metric {
    nb: usize,
    pos: Vec<Pos>,
    complete: bool,
    /// Explicit links by node index (bases `0..nb`, sinks `nb..`). In
    /// complete mode the implicit sink-sink links are not listed.
    adj: Vec<Vec<(usize, f64)>>,
    /// `base_dist[b][node]`: shortest distance from base b to each node.
    base_dist: Vec<Vec<f64>>,
    /// Sparse mode only: `closure[i * ns + j]` between sinks.
    closure: Option<Vec<f64>>,
    /// Per sink: distance to the nearest base (battery reserve).
    nearest_base: Vec<f64>,
}

impl Metric {
    /// Build the metric. `links` are undirected; duplicates are harmless.
    /// Callers check `MAX_SPARSE_SINKS` first.
    pub fn build(bases: &[Pos], sinks: &[Pos], complete: bool, links: &[(Node, Node)]) -> Self {
        let nb = bases.len();
        let ns = sinks.len();
        let pos: Vec<Pos> = bases.iter().chain(sinks.iter()).copied().collect();
        let mut adj = vec![Vec::new(); nb + ns];
        for &(a, b) in links {
            let (a, b) = (index(nb, a), index(nb, b));
            if a == b || adj[a].iter().any(|&(n, _)| n == b) {
                continue;
            }
            let d = (pos[a] - pos[b]).norm();
            adj[a].push((b, d));
            adj[b].push((a, d));
        }
        for list in &mut adj {
            list.sort_by_key(|&(n, _)| n);
        }
        let mut metric =
            Metric { nb, pos, complete, adj, base_dist: Vec::new(), closure: None, nearest_base: Vec::new() };
        metric.base_dist = (0..nb).map(|b| metric.distances_from_base(b)).collect();
        if !complete {
            let mut closure = vec![f64::INFINITY; ns * ns];
            for i in 0..ns {
                let row = metric.dijkstra(nb + i, |_| true).0;
                closure[i * ns..(i + 1) * ns].copy_from_slice(&row[nb..]);
            }
            metric.closure = Some(closure);
        }
        metric.nearest_base =
            (0..ns).map(|s| (0..nb).map(|b| metric.base_dist[b][nb + s]).fold(f64::INFINITY, f64::min)).collect();
        metric
    }

    /// Whether sink-sink links are complete.
    pub fn is_complete(&self) -> bool {
        self.complete
    }

    /// Shortest distance over P (infinite where P does not connect them).
    pub fn dist(&self, a: Node, b: Node) -> f64 {
        match (a, b) {
            (Node::Base(x), other) | (other, Node::Base(x)) => self.base_dist[x][index(self.nb, other)],
            (Node::Sink(i), Node::Sink(j)) => match &self.closure {
                None => self.euclid(self.nb + i, self.nb + j),
                Some(c) => c[i * (self.pos.len() - self.nb) + j],
            },
        }
    }

    /// Distance from a sink to its nearest base over P.
    pub fn nearest_base_dist(&self, sink: usize) -> f64 {
        self.nearest_base[sink]
    }

    /// Sinks linked directly to a base.
    pub fn base_links(&self, base: usize) -> impl Iterator<Item = usize> + '_ {
        self.adj[base].iter().filter(|&&(n, _)| n >= self.nb).map(move |&(n, _)| n - self.nb)
    }

    /// The explicit links of P, each once (implicit complete sink-sink
    /// links are not listed).
    pub fn links(&self) -> impl Iterator<Item = (Node, Node)> + '_ {
        let node = move |i: usize| if i < self.nb { Node::Base(i) } else { Node::Sink(i - self.nb) };
        self.adj
            .iter()
            .enumerate()
            .flat_map(move |(a, list)| list.iter().filter(move |&&(b, _)| a < b).map(move |&(b, _)| (node(a), node(b))))
    }

    /// Degree of a node in P (implicit complete sink-sink links included).
    pub fn degree(&self, node: Node) -> usize {
        let i = index(self.nb, node);
        match node {
            Node::Base(_) => self.adj[i].len(),
            Node::Sink(_) if self.complete => {
                let ns = self.pos.len() - self.nb;
                self.adj[i].iter().filter(|&&(n, _)| n < self.nb).count() + ns - 1
            }
            Node::Sink(_) => self.adj[i].len(),
        }
    }

    /// Connected component of every node (bases first, then sinks).
    pub fn components(&self) -> Vec<usize> {
        let n = self.pos.len();
        let mut parent: Vec<usize> = (0..n).collect();
        fn find(p: &mut [usize], mut x: usize) -> usize {
            while p[x] != x {
                p[x] = p[p[x]];
                x = p[x];
            }
            x
        }
        let union = |p: &mut Vec<usize>, a: usize, b: usize| {
            let (ra, rb) = (find(p, a), find(p, b));
            if ra != rb {
                p[ra.max(rb)] = ra.min(rb);
            }
        };
        for (a, list) in self.adj.iter().enumerate() {
            for &(b, _) in list {
                union(&mut parent, a, b);
            }
        }
        if self.complete {
            for s in self.nb + 1..n {
                union(&mut parent, self.nb, s);
            }
        }
        (0..n).map(|x| find(&mut parent, x)).collect()
    }

    /// Shortest delivery path from `from` to every base, passing only over
    /// sinks not marked in `blocked` (indexed by sink). `None` where no such
    /// path exists. From a base, only that base is reachable (length 0).
    pub fn delivery_paths(&self, from: Node, blocked: &[bool]) -> Vec<Option<DeliveryPath>> {
        self.delivery_paths_avoiding(from, |v| blocked[v])
    }

    /// [`Metric::delivery_paths`] with the blocked sinks given by a
    /// predicate (no vector over every sink per call).
    pub fn delivery_paths_avoiding(&self, from: Node, blocked: impl Fn(usize) -> bool) -> Vec<Option<DeliveryPath>> {
        let s = match from {
            Node::Base(b) => {
                let mut out = vec![None; self.nb];
                out[b] = Some(DeliveryPath { base: b, via: Vec::new(), length: 0.0 });
                return out;
            }
            Node::Sink(s) => s,
        };
        if self.complete {
            return (0..self.nb).map(|b| self.two_hop_delivery(s, b, &blocked)).collect();
        }
        let start = self.nb + s;
        let (dist, prev) = self.dijkstra(start, |n| n == start || !blocked(n - self.nb));
        (0..self.nb)
            .map(|b| {
                if !dist[b].is_finite() {
                    return None;
                }
                let mut via = Vec::new();
                let mut at = prev[b];
                while at != start {
                    via.push(at - self.nb);
                    at = prev[at];
                }
                via.reverse();
                Some(DeliveryPath { base: b, via, length: dist[b] })
            })
            .collect()
    }

    /// The nodes flown over between `a` and `b` on a shortest path over P
    /// (both excluded; empty along a link), consistent with
    /// [`Metric::dist`]: what a UAV flies for a leg the plan prices at that
    /// distance. `None` where P does not connect them.
    pub fn path(&self, a: Node, b: Node) -> Option<Vec<Node>> {
        if a == b {
            return Some(Vec::new());
        }
        let (ia, ib) = (index(self.nb, a), index(self.nb, b));
        if !self.dist(a, b).is_finite() {
            return None;
        }
        if self.complete {
            return Some(self.complete_path(ia, ib));
        }
        let (_, prev) = self.dijkstra(ia, |_| true);
        let mut via = Vec::new();
        let mut at = prev[ib];
        while at != ia {
            if at == usize::MAX {
                return None;
            }
            via.push(self.node(at));
            at = prev[at];
        }
        via.reverse();
        Some(via)
    }

    /// [`Metric::path`] with complete sink-sink links: direct, except
    /// between a base and a sink it is not linked to (through the linked
    /// sink that makes the distance) and between two bases.
    fn complete_path(&self, ia: usize, ib: usize) -> Vec<Node> {
        let (base, other) = match (ia < self.nb, ib < self.nb) {
            (false, false) => return Vec::new(),
            (true, _) => (ia, ib),
            (false, true) => (ib, ia),
        };
        if self.adj[base].iter().any(|&(n, _)| n == other) {
            return Vec::new();
        }
        let target = self.base_dist[base][other];
        let mut best: Option<(f64, Vec<usize>)> = None;
        for &(j, d) in &self.adj[base] {
            if j < self.nb {
                continue;
            }
            let (len, mut hops) = if other < self.nb {
                // Base to base: the linked sinks of each, then direct.
                match self.adj[other]
                    .iter()
                    .filter(|&&(k, _)| k >= self.nb)
                    .map(|&(k, e)| (d + self.euclid(j, k) + e, k))
                    .min_by(|x, y| x.0.total_cmp(&y.0))
                {
                    Some((len, k)) if k == j => (len, vec![j]),
                    Some((len, k)) => (len, vec![j, k]),
                    None => continue,
                }
            } else {
                (d + self.euclid(j, other), vec![j])
            };
            if best.as_ref().is_none_or(|(l, _)| len < *l) {
                if ib == base {
                    hops.reverse();
                }
                best = Some((len, hops));
            }
        }
        debug_assert!(best.as_ref().is_none_or(|(l, _)| (l - target).abs() <= 1e-6 * target.max(1.0)));
        best.map_or_else(Vec::new, |(_, hops)| hops.into_iter().map(|i| self.node(i)).collect())
    }

    fn node(&self, i: usize) -> Node {
        if i < self.nb {
            Node::Base(i)
        } else {
            Node::Sink(i - self.nb)
        }
    }

    fn two_hop_delivery(&self, s: usize, b: usize, blocked: &impl Fn(usize) -> bool) -> Option<DeliveryPath> {
        let from = self.nb + s;
        if let Some(&(_, d)) = self.adj[b].iter().find(|&&(n, _)| n == from) {
            return Some(DeliveryPath { base: b, via: Vec::new(), length: d });
        }
        let mut best: Option<DeliveryPath> = None;
        for j in self.base_links(b) {
            if j == s || blocked(j) {
                continue;
            }
            let length = self.euclid(from, self.nb + j) + self.euclid(self.nb + j, b);
            if best.as_ref().is_none_or(|p| length < p.length) {
                best = Some(DeliveryPath { base: b, via: vec![j], length });
            }
        }
        best
    }

    fn distances_from_base(&self, b: usize) -> Vec<f64> {
        if !self.complete {
            return self.dijkstra(b, |_| true).0;
        }
        let n = self.pos.len();
        let mut dist = vec![f64::INFINITY; n];
        dist[b] = 0.0;
        let linked: Vec<(usize, f64)> = self.adj[b].iter().copied().filter(|&(j, _)| j >= self.nb).collect();
        for &(j, d) in &linked {
            dist[j] = d;
        }
        // Unlinked sinks: one linked sink, then the direct sink-sink link.
        for (i, slot) in dist.iter_mut().enumerate().skip(self.nb) {
            if slot.is_finite() {
                continue;
            }
            for &(j, d) in &linked {
                *slot = slot.min(d + self.euclid(j, i));
            }
        }
        // Other bases: through the sink they are linked to.
        for other in 0..self.nb {
            if other == b {
                continue;
            }
            for &(j, d) in &self.adj[other] {
                dist[other] = dist[other].min(dist[j] + d);
            }
        }
        dist
    }

    /// Dijkstra over the explicit links from `start`; nodes for which
    /// `through` is false are reached but not expanded, and bases are never
    /// expanded except the start. Returns distances and predecessors.
    fn dijkstra(&self, start: usize, through: impl Fn(usize) -> bool) -> (Vec<f64>, Vec<usize>) {
        let n = self.pos.len();
        let mut dist = vec![f64::INFINITY; n];
        let mut prev = vec![usize::MAX; n];
        let mut heap = BinaryHeap::new();
        dist[start] = 0.0;
        heap.push(Reverse((OrdF64(0.0), start)));
        while let Some(Reverse((OrdF64(d), u))) = heap.pop() {
            if d > dist[u] {
                continue;
            }
            let expand = u == start || (u >= self.nb && through(u));
            if !expand {
                continue;
            }
            for &(v, w) in &self.adj[u] {
                let nd = d + w;
                if nd < dist[v] {
                    dist[v] = nd;
                    prev[v] = u;
                    heap.push(Reverse((OrdF64(nd), v)));
                }
            }
        }
        // Bases are never intermediates in the closure either: a UAV that
        // lands at a base ends its round there.
        (dist, prev)
    }

    fn euclid(&self, a: usize, b: usize) -> f64 {
        (self.pos[a] - self.pos[b]).norm()
    }
}

fn index(nb: usize, node: Node) -> usize {
    match node {
        Node::Base(b) => b,
        Node::Sink(s) => nb + s,
    }
}

/// A totally ordered f64 for heaps (all planner numbers are finite).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct OrdF64(pub f64);

impl Eq for OrdF64 {}

impl PartialOrd for OrdF64 {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for OrdF64 {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> Pos {
        Pos::new(x, y, 0.0)
    }

    #[test]
    fn complete_mode_routes_bases_through_linked_sinks() {
        // B0 at the origin linked only to sink 0 at (100, 0); sink 1 at (100, 100).
        let m =
            Metric::build(&[p(0.0, 0.0)], &[p(100.0, 0.0), p(100.0, 100.0)], true, &[(Node::Base(0), Node::Sink(0))]);
        assert_eq!(m.dist(Node::Base(0), Node::Sink(0)), 100.0);
        assert_eq!(m.dist(Node::Base(0), Node::Sink(1)), 200.0);
        assert_eq!(m.dist(Node::Sink(1), Node::Sink(0)), 100.0);
        let paths = m.delivery_paths(Node::Sink(1), &[false, false]);
        assert_eq!(paths[0].as_ref().unwrap().via, vec![0]);
        assert!(m.delivery_paths(Node::Sink(1), &[true, false])[0].is_none());
    }

    /// Sparse: s0 - B0 - s1, and s0 - s2 - s1 around the base.
    fn around_a_base() -> Metric {
        let bases = [p(0.0, 0.0)];
        let sinks = [p(-10.0, 0.0), p(10.0, 0.0), p(0.0, 10.0)];
        let links = [
            (Node::Base(0), Node::Sink(0)),
            (Node::Base(0), Node::Sink(1)),
            (Node::Sink(0), Node::Sink(2)),
            (Node::Sink(2), Node::Sink(1)),
        ];
        Metric::build(&bases, &sinks, false, &links)
    }

    #[test]
    fn sparse_mode_uses_the_closure_and_never_flies_through_a_base() {
        // Chain: s0 - B0 - s1 and s0 - s2 - s1 (longer). Through B0 would be
        // 20 m, but a base is not an intermediate, so s0 -> s1 is 30 m.
        let m = around_a_base();
        let d = m.dist(Node::Sink(0), Node::Sink(1));
        assert!((d - 2.0 * 200f64.sqrt()).abs() < 1e-9, "{d}");
        let via = m.delivery_paths(Node::Sink(2), &[false; 3])[0].clone().unwrap();
        assert_eq!(via.via.len(), 1);
        assert_eq!(m.degree(Node::Base(0)), 2);
    }

    #[test]
    fn paths_are_the_legs_the_distances_price() {
        // Complete: B0 reaches sink 1 only through sink 0, its one link.
        let m =
            Metric::build(&[p(0.0, 0.0)], &[p(100.0, 0.0), p(100.0, 100.0)], true, &[(Node::Base(0), Node::Sink(0))]);
        assert_eq!(m.path(Node::Base(0), Node::Sink(1)), Some(vec![Node::Sink(0)]));
        assert_eq!(m.path(Node::Sink(1), Node::Base(0)), Some(vec![Node::Sink(0)]));
        assert_eq!(m.path(Node::Sink(0), Node::Sink(1)), Some(vec![]));
        // Sparse: s0 - s2 - s1 around B0, which is never flown over.
        let m = around_a_base();
        let via = m.path(Node::Sink(0), Node::Sink(1)).unwrap();
        assert_eq!(via, vec![Node::Sink(2)]);
        let hops: f64 = [Node::Sink(0), Node::Sink(2), Node::Sink(1)].windows(2).map(|w| m.dist(w[0], w[1])).sum();
        assert!((hops - m.dist(Node::Sink(0), Node::Sink(1))).abs() < 1e-9);
        assert_eq!(m.path(Node::Base(0), Node::Sink(2)).unwrap().len(), 1);
    }
}
