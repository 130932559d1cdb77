//! An exact solver for small instances, the yardstick for the heuristics.
//!
//! It optimises docs/model.md §4-5 as stated (fewer unvisited sinks, then lower
//! Z) under its constraints: each sink visited at most once, delivery
//! intermediates pairwise disjoint, base capacities counting every UAV that
//! ends there (idle ones stay home), bounds, battery and memory.
//!
//! Method: for each UAV, every feasible visiting order of every subset of
//! the open sinks is enumerated once (at most sum_k C(8,k) k! = 109,601
//! sequences), keeping per (subset, last sink) the Pareto front of
//! (collection cost, energy used). Delivery candidates from each node are
//! the shortest paths avoiding each subset of sinks: an optimal plan never
//! needs any other path (swapping in the shortest path that avoids the
//! same sinks keeps it feasible and is no longer). A depth-first search over
//! UAVs then combines them, pruned by a subset DP over relaxed (delivery
//! conflict free) lower bounds.

use super::{check_state, SolveError, Solver};
use crate::cost::{visit, Cursor, EPS};
use crate::graph::DeliveryPath;
use crate::model::{Node, Problem};
use crate::plan::RoundPlan;
use crate::state::PlanState;

/// Largest sink count the exact solver accepts (the enumeration grows as
/// n! * 2^n; 8 sinks take well under a second per UAV).
pub const EXACT_MAX_SINKS: usize = 8;
/// Largest UAV count the exact solver accepts.
pub const EXACT_MAX_UAVS: usize = 3;

/// Exhaustive search with pruning; optimal for small instances.
#[derive(Debug, Clone, Copy, Default)]
pub struct Exact;

#[derive(Debug, Clone)]
struct Entry {
    last: Node,
    cost: f64,
    energy: f64,
    seq: Vec<usize>,
}

/// Lexicographic objective: (unvisited, cost).
type Key = (usize, f64);

/// One UAV's choice: (subset mask, entry index, delivery candidate).
type Choice = (usize, usize, Option<usize>);

fn less(a: Key, b: Key) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 < b.1 - EPS)
}

struct Search<'a> {
    problem: &'a Problem,
    state: &'a PlanState,
    open: Vec<usize>,
    /// `tables[u][mask]`: entries for UAV u collecting exactly `mask`.
    tables: Vec<Vec<Vec<Entry>>>,
    /// Delivery candidates from each node (bases then sinks).
    cands: Vec<Vec<DeliveryPath>>,
    /// `relaxed[u][mask]`: lower bound for UAVs u.. on the open sinks in
    /// `mask` (unvisited count, cost), ignoring delivery conflicts.
    relaxed: Vec<Vec<Key>>,
    best: Option<(Key, Vec<Choice>)>,
    chosen: Vec<Choice>,
    ends: Vec<usize>,
}

impl Solver for Exact {
    fn name(&self) -> &'static str {
        "exact"
    }

    fn solve(&self, problem: &Problem, state: &PlanState) -> Result<RoundPlan, SolveError> {
        check_state(problem, state)?;
        let (ns, nu) = (problem.sinks.len(), problem.uavs.len());
        if ns > EXACT_MAX_SINKS || nu > EXACT_MAX_UAVS {
            return Err(SolveError::TooLarge {
                sinks: ns,
                uavs: nu,
                max_sinks: EXACT_MAX_SINKS,
                max_uavs: EXACT_MAX_UAVS,
            });
        }
        let open: Vec<usize> = (0..ns).filter(|&s| !state.sinks[s].taken).collect();
        let tables = (0..nu).map(|u| enumerate(problem, state, u, &open)).collect();
        let cands = candidates(problem);
        let mut search = Search {
            problem,
            state,
            open,
            tables,
            cands,
            relaxed: Vec::new(),
            best: None,
            chosen: Vec::new(),
            ends: vec![0; problem.bases.len()],
        };
        search.relax();
        let full = (1usize << search.open.len()) - 1;
        search.dfs(0, full, 0, 0.0);
        let Some((_, choice)) = search.best else {
            unreachable!("staying home is always a candidate for a round start");
        };
        let parts = choice
            .iter()
            .enumerate()
            .map(|(u, &(mask, e, d))| {
                let entry = &search.tables[u][mask][e];
                let delivery = d.map(|d| search.cands[node_index(problem, entry.last)][d].clone());
                (entry.seq.clone(), delivery)
            })
            .collect();
        Ok(RoundPlan::evaluate(problem, state, parts))
    }
}

fn node_index(problem: &Problem, n: Node) -> usize {
    match n {
        Node::Base(b) => b,
        Node::Sink(s) => problem.bases.len() + s,
    }
}

/// Every feasible order of every subset of `open` for UAV u.
fn enumerate(problem: &Problem, state: &PlanState, u: usize, open: &[usize]) -> Vec<Vec<Entry>> {
    let mut table: Vec<Vec<Entry>> = vec![Vec::new(); 1 << open.len()];
    let start = Cursor::start(problem, state, u);
    let mut seq = Vec::new();
    grow(problem, state, u, open, &start, 0, start.energy, &mut seq, &mut table);
    table
}

#[allow(clippy::too_many_arguments)]
fn grow(
    problem: &Problem,
    state: &PlanState,
    u: usize,
    open: &[usize],
    cur: &Cursor,
    mask: usize,
    cost: f64,
    seq: &mut Vec<usize>,
    table: &mut [Vec<Entry>],
) {
    insert(&mut table[mask], Entry { last: cur.node, cost, energy: cur.energy, seq: seq.clone() });
    for (i, &s) in open.iter().enumerate() {
        if mask & (1 << i) != 0 {
            continue;
        }
        let Ok(v) = visit(problem, state, u, cur, s) else { continue };
        let next = v.advance(cur, state.sinks[s].bytes);
        seq.push(s);
        grow(problem, state, u, open, &next, mask | (1 << i), cost + v.step_cost(), seq, table);
        seq.pop();
    }
}

/// Keep the Pareto front per last node over (cost, energy).
fn insert(list: &mut Vec<Entry>, e: Entry) {
    let dominated = list.iter().any(|x| x.last == e.last && x.cost <= e.cost && x.energy <= e.energy);
    if dominated {
        return;
    }
    list.retain(|x| !(x.last == e.last && e.cost <= x.cost && e.energy <= x.energy));
    list.push(e);
}

/// Shortest delivery paths from every node avoiding each subset of sinks.
fn candidates(problem: &Problem) -> Vec<Vec<DeliveryPath>> {
    let ns = problem.sinks.len();
    let nodes = (0..problem.bases.len()).map(Node::Base).chain((0..ns).map(Node::Sink));
    nodes
        .map(|from| {
            let mut out: Vec<DeliveryPath> = Vec::new();
            for y in 0..(1usize << ns) {
                let blocked: Vec<bool> = (0..ns).map(|s| y & (1 << s) != 0).collect();
                for p in problem.metric.delivery_paths(from, &blocked).into_iter().flatten() {
                    if !out.iter().any(|q| q.base == p.base && q.via == p.via) {
                        out.push(p);
                    }
                }
            }
            out.sort_by(|a, b| a.length.total_cmp(&b.length));
            out
        })
        .collect()
}

impl Search<'_> {
    fn uav_k(&self, u: usize) -> f64 {
        self.problem.uavs[u].energy_per_m
    }

    /// Cheapest completion of one entry ignoring conflicts (None: it cannot
    /// end at a base within its battery).
    fn entry_bound(&self, u: usize, e: &Entry) -> Option<f64> {
        if let Node::Base(_) = e.last {
            if e.seq.is_empty() {
                return Some(e.cost);
            }
        }
        let left = self.state.uavs[u].battery_left.unwrap_or(f64::INFINITY);
        self.cands[node_index(self.problem, e.last)]
            .iter()
            .map(|p| self.uav_k(u) * p.length)
            .find(|&d| e.energy + d <= left + EPS)
            .map(|d| e.cost + d)
    }

    fn relax(&mut self) {
        let nu = self.problem.uavs.len();
        let m = self.open.len();
        let full = 1usize << m;
        let mut relaxed = vec![vec![(usize::MAX, f64::INFINITY); full]; nu + 1];
        for (mask, slot) in relaxed[nu].iter_mut().enumerate() {
            *slot = (mask.count_ones() as usize, 0.0);
        }
        for u in (0..nu).rev() {
            let own: Vec<f64> = (0..full)
                .map(|mask| {
                    self.tables[u][mask].iter().filter_map(|e| self.entry_bound(u, e)).fold(f64::INFINITY, f64::min)
                })
                .collect();
            for rest in 0..full {
                let mut best = (usize::MAX, f64::INFINITY);
                let mut sub = rest;
                loop {
                    let after = relaxed[u + 1][rest & !sub];
                    if own[sub].is_finite() && after.0 != usize::MAX {
                        let k = (after.0, after.1 + own[sub]);
                        if less(k, best) || best.0 == usize::MAX {
                            best = k;
                        }
                    }
                    if sub == 0 {
                        break;
                    }
                    sub = (sub - 1) & rest;
                }
                relaxed[u][rest] = best;
            }
        }
        self.relaxed = relaxed;
    }

    fn dfs(&mut self, u: usize, rest: usize, inter: usize, cost: f64) {
        let nu = self.problem.uavs.len();
        let bound = self.relaxed[u][rest];
        if bound.0 == usize::MAX {
            return;
        }
        if let Some((best, _)) = &self.best {
            if !less((bound.0, cost + bound.1), *best) {
                return;
            }
        }
        if u == nu {
            let key = (rest.count_ones() as usize, cost);
            self.best = Some((key, self.chosen.clone()));
            return;
        }
        let left = self.state.uavs[u].battery_left.unwrap_or(f64::INFINITY);
        let k = self.uav_k(u);
        let mut sub = rest;
        loop {
            for ei in 0..self.tables[u][sub].len() {
                let e = self.tables[u][sub][ei].clone();
                if let (Node::Base(b), true) = (e.last, e.seq.is_empty()) {
                    // Idle: stays at its base, which must have room.
                    if self.ends[b] < self.problem.bases[b].capacity {
                        self.step(u, rest & !sub, (sub, ei, None), b, inter, cost + e.cost);
                    }
                    continue;
                }
                let from = node_index(self.problem, e.last);
                for di in 0..self.cands[from].len() {
                    let p = &self.cands[from][di];
                    let (b, d) = (p.base, k * p.length);
                    let pmask = p.via.iter().fold(0usize, |m, &s| m | (1 << s));
                    if pmask & inter != 0 || self.ends[b] >= self.problem.bases[b].capacity || e.energy + d > left + EPS
                    {
                        continue;
                    }
                    self.step(u, rest & !sub, (sub, ei, Some(di)), b, inter | pmask, cost + e.cost + d);
                }
            }
            if sub == 0 {
                break;
            }
            sub = (sub - 1) & rest;
        }
    }

    fn step(&mut self, u: usize, rest: usize, choice: Choice, base: usize, inter: usize, cost: f64) {
        self.ends[base] += 1;
        self.chosen.push(choice);
        self.dfs(u + 1, rest, inter, cost);
        self.chosen.pop();
        self.ends[base] -= 1;
    }
}

/// Recompute an entry's cost from its sequence (used by tests of the
/// enumeration against the cost model).
#[cfg(test)]
fn replay_cost(problem: &Problem, state: &PlanState, u: usize, seq: &[usize]) -> f64 {
    let mut cur = Cursor::start(problem, state, u);
    let mut cost = cur.energy;
    for &s in seq {
        let v = crate::cost::evaluate_visit(problem, state, u, &cur, s);
        cost += v.step_cost();
        cur = v.advance(&cur, state.sinks[s].bytes);
    }
    cost
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    #[test]
    fn enumeration_costs_match_the_cost_model() {
        let problem = Scenario::parse(crate::scenario::tests::SMALL, "small.toml", crate::scenario::Format::Toml)
            .unwrap()
            .problem;
        let state = PlanState::round_start(&problem);
        let open: Vec<usize> = (0..problem.sinks.len()).collect();
        let table = enumerate(&problem, &state, 0, &open);
        let mut seen = 0;
        for list in &table {
            for e in list {
                let c = replay_cost(&problem, &state, 0, &e.seq);
                assert!((c - e.cost).abs() < 1e-9, "{:?}: {} vs {}", e.seq, c, e.cost);
                seen += 1;
            }
        }
        assert!(seen > open.len());
    }
}
