//! One UAV's route with what the search caches along it, and the cost of
//! changing it without re-evaluating it.
//!
//! Along the route the cache holds, per position, the arrival, waiting,
//! lateness and departure times, the energy and bytes so far and the cost
//! so far (prefix sums), so anything before a change is read, not
//! recomputed. After a change, only the changed window is simulated; the
//! unchanged rest of the route sees its arrival move by some delta, and
//! [`Route::shift`] prices that move from runs: a run is a stretch of
//! positions where the UAV does not wait, so a delay adds `beta * delay`
//! to each of them, and an advance no larger than the run's smallest
//! lateness takes `beta * advance` off each; a position where the UAV
//! waits absorbs a delay up to its waiting time (and an advance wholly).
//! So pricing a change costs the window plus one step per waiting position
//! the delay reaches, not the route's length.
//!
//! The formulas are those of [`crate::cost`] (Eq. 1 with waiting up to
//! maturity, service time, the hard bounds W and L, battery with the way
//! to the nearest base reserved, memory); the reported figures of a plan
//! still come from [`crate::cost::evaluate_route`], and the tests check
//! that the two agree.

use super::ctx::{Ctx, Uav};
use crate::cost::EPS;
use crate::model::Node;

/// How a route ends.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum End {
    /// A UAV at a base with nothing to collect stays there.
    Stay(usize),
    /// It flies to `base` over `via` (`length` metres).
    Deliver { base: usize, via: Vec<usize>, length: f64 },
}

impl End {
    pub fn base(&self) -> usize {
        match self {
            End::Stay(b) | End::Deliver { base: b, .. } => *b,
        }
    }

    pub fn length(&self) -> f64 {
        match self {
            End::Stay(_) => 0.0,
            End::Deliver { length, .. } => *length,
        }
    }

    pub fn via(&self) -> &[usize] {
        match self {
            End::Stay(_) => &[],
            End::Deliver { via, .. } => via,
        }
    }
}

/// The state after a position: where, when it leaves, what it has used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Point {
    pub node: Node,
    pub dep: f64,
    pub energy: f64,
    pub bytes: u64,
    /// Collection cost so far (flight and node costs).
    pub cost: f64,
}

/// A route and its cache.
#[derive(Debug, Clone)]
pub(super) struct Route {
    pub uav: usize,
    pub seq: Vec<usize>,
    arr: Vec<f64>,
    wait: Vec<f64>,
    late: Vec<f64>,
    dep: Vec<f64>,
    energy: Vec<f64>,
    bytes: Vec<u64>,
    cost: Vec<f64>,
    /// First position at or after each one where the UAV waits (or `len`).
    next_wait: Vec<usize>,
    /// Over `[j, next_wait[j])`: the smallest lateness, and the smallest
    /// room left under the lateness bound.
    run_min_late: Vec<f64>,
    run_min_room: Vec<f64>,
    /// Largest `energy + k * nearest base` from each position on (the
    /// battery reserve of every visit).
    reserve_max: Vec<f64>,
    pub end: End,
}

/// What a change of a route costs.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Change {
    /// Change of the route's cost (collection and delivery).
    pub delta: f64,
    /// The new end, where the route's last node changes.
    pub end: Option<End>,
}

/// A piece of a rearranged route (see [`Route::eval_pieces`]).
#[derive(Debug, Clone, Copy)]
pub(super) enum Piece<'a> {
    /// Positions `[a, b)` of the route as it is.
    Old(usize, usize),
    /// Sinks not taken from the route's present order.
    New(&'a [usize]),
}

/// The node cost terms of one visit.
#[derive(Debug, Clone, Copy)]
pub(super) struct Visit {
    pub arr: f64,
    pub wait: f64,
    pub late: f64,
    pub dep: f64,
    pub flight_m: f64,
}

impl Route {
    /// A route of `seq` for UAV `uav`, with its end; the cache is built.
    pub fn new(ctx: &Ctx<'_>, uav: usize, seq: Vec<usize>, end: End) -> Route {
        let mut r = Route {
            uav,
            seq,
            arr: Vec::new(),
            wait: Vec::new(),
            late: Vec::new(),
            dep: Vec::new(),
            energy: Vec::new(),
            bytes: Vec::new(),
            cost: Vec::new(),
            next_wait: Vec::new(),
            run_min_late: Vec::new(),
            run_min_room: Vec::new(),
            reserve_max: Vec::new(),
            end,
        };
        r.rebuild(ctx);
        r
    }

    /// Become a copy of `other`, reusing this route's buffers.
    pub fn copy_from(&mut self, other: &Route) {
        self.uav = other.uav;
        self.seq.clone_from(&other.seq);
        self.arr.clone_from(&other.arr);
        self.wait.clone_from(&other.wait);
        self.late.clone_from(&other.late);
        self.dep.clone_from(&other.dep);
        self.energy.clone_from(&other.energy);
        self.bytes.clone_from(&other.bytes);
        self.cost.clone_from(&other.cost);
        self.next_wait.clone_from(&other.next_wait);
        self.run_min_late.clone_from(&other.run_min_late);
        self.run_min_room.clone_from(&other.run_min_room);
        self.reserve_max.clone_from(&other.reserve_max);
        self.end.clone_from(&other.end);
    }

    pub fn len(&self) -> usize {
        self.seq.len()
    }

    pub fn is_empty(&self) -> bool {
        self.seq.is_empty()
    }

    /// Recompute the cache after `seq` changed.
    pub fn rebuild(&mut self, ctx: &Ctx<'_>) {
        self.rebuild_from(ctx, 0);
    }

    /// Recompute the cache after `seq` changed from position `p` on (the
    /// positions before it are as they were).
    pub fn rebuild_from(&mut self, ctx: &Ctx<'_>, p: usize) {
        let m = self.seq.len();
        let p = p.min(m).min(self.arr.len());
        for v in [&mut self.arr, &mut self.wait, &mut self.late, &mut self.dep, &mut self.energy, &mut self.cost] {
            v.truncate(p);
            v.reserve(m - p);
        }
        self.bytes.truncate(p);
        let u = &ctx.uavs[self.uav];
        let mut at = self.point(ctx, p.checked_sub(1));
        for &s in &self.seq[p..] {
            let v = visit(ctx, u, at.node, at.dep, s);
            at = Point {
                node: Node::Sink(s),
                dep: v.dep,
                energy: at.energy + u.k * v.flight_m,
                bytes: at.bytes + ctx.state.sinks[s].bytes,
                cost: at.cost + node_cost(ctx, u, s, &v),
            };
            self.arr.push(v.arr);
            self.wait.push(v.wait);
            self.late.push(v.late);
            self.dep.push(v.dep);
            self.energy.push(at.energy);
            self.bytes.push(at.bytes);
            self.cost.push(at.cost);
        }
        self.next_wait.clear();
        self.next_wait.resize(m, m);
        for v in [&mut self.run_min_late, &mut self.run_min_room, &mut self.reserve_max] {
            v.clear();
            v.resize(m, f64::INFINITY);
        }
        let (mut next, mut min_late, mut min_room, mut reserve) = (m, f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY);
        for j in (0..m).rev() {
            let s = self.seq[j];
            reserve = reserve.max(self.energy[j] + u.k * ctx.nearest_base[s]);
            self.reserve_max[j] = reserve;
            if self.wait[j] > 0.0 {
                next = j;
                min_late = f64::INFINITY;
                min_room = f64::INFINITY;
            } else {
                min_late = min_late.min(self.late[j]);
                let room = ctx.problem.sinks[s].max_late.map_or(f64::INFINITY, |l| l - self.late[j]);
                min_room = min_room.min(room);
            }
            self.next_wait[j] = next;
            self.run_min_late[j] = min_late;
            self.run_min_room[j] = min_room;
        }
    }

    /// Before the first position: the UAV's origin.
    pub fn start(&self, ctx: &Ctx<'_>) -> Point {
        let u = &ctx.uavs[self.uav];
        // The rest of a leg in flight is flown whatever the plan: it counts
        // as travel (as in the cost model) from the start.
        Point { node: u.origin, dep: u.t0, energy: u.e0, bytes: u.b0, cost: u.e0 }
    }

    /// After position `j` (`None`: before the first).
    pub fn point(&self, ctx: &Ctx<'_>, j: Option<usize>) -> Point {
        match j {
            None => self.start(ctx),
            Some(j) => Point {
                node: Node::Sink(self.seq[j]),
                dep: self.dep[j],
                energy: self.energy[j],
                bytes: self.bytes[j],
                cost: self.cost[j],
            },
        }
    }

    /// After the last position.
    pub fn last(&self, ctx: &Ctx<'_>) -> Point {
        self.point(ctx, self.seq.len().checked_sub(1))
    }

    /// Collection and delivery.
    pub fn total(&self, ctx: &Ctx<'_>) -> f64 {
        self.last(ctx).cost + ctx.uavs[self.uav].k * self.end.length()
    }

    /// Whether every visit keeps its bounds and the way to the nearest
    /// base in the battery, and the whole route, delivery included, fits
    /// the battery and the memory.
    pub fn is_feasible(&self, ctx: &Ctx<'_>) -> bool {
        let u = &ctx.uavs[self.uav];
        let visits_ok = (0..self.seq.len()).all(|j| {
            let s = self.seq[j];
            let sink = &ctx.problem.sinks[s];
            self.arr[j].is_finite()
                && sink.max_wait.is_none_or(|mw| self.wait[j] <= mw + EPS)
                && sink.max_late.is_none_or(|ml| self.late[j] <= ml + EPS)
                && self.energy[j] + u.k * ctx.nearest_base[s] <= u.battery + EPS
        });
        let last = self.last(ctx);
        visits_ok && last.energy + u.k * self.end.length() <= u.battery + EPS && last.bytes <= u.memory
    }

    /// The cost change of the rest of the route, from position `p` on,
    /// when the UAV arrives there `delta` minutes later (earlier when
    /// negative) and nothing else changes; None if a bound breaks.
    pub fn shift(&self, ctx: &Ctx<'_>, p: usize, delta: f64) -> Option<f64> {
        self.shift_range(ctx, p, self.seq.len(), delta).map(|(cost, _)| cost)
    }

    /// The cost change of positions `[p, q)` when the UAV arrives at `p`
    /// `delta` minutes later (earlier when negative), and by how much its
    /// departure from `q - 1` moves; None if a bound breaks there.
    pub fn shift_range(&self, ctx: &Ctx<'_>, p: usize, q: usize, delta: f64) -> Option<(f64, f64)> {
        let w = &ctx.problem.weights;
        let sinks = &ctx.problem.sinks;
        let (mut j, mut d, mut out) = (p, delta, 0.0);
        while j < q && d.abs() > 1e-12 {
            let run_end = self.next_wait[j];
            // A whole run is priced at once only when it ends within the
            // range (its minima are over the whole run).
            let whole_run = run_end > j && run_end <= q;
            if d > 0.0 {
                if whole_run && d <= self.run_min_room[j] + EPS {
                    // No waiting in the run: every position is late by d more.
                    out += w.beta * d * (run_end - j) as f64;
                    j = run_end;
                    continue;
                }
                let wait = self.wait[j];
                if wait <= 0.0 {
                    if sinks[self.seq[j]].max_late.is_some_and(|l| self.late[j] + d > l + EPS) {
                        return None;
                    }
                    out += w.beta * d;
                    j += 1;
                    continue;
                }
                if d <= wait {
                    return Some((out - w.alpha * d, 0.0));
                }
                let late = d - wait;
                if sinks[self.seq[j]].max_late.is_some_and(|l| late > l + EPS) {
                    return None;
                }
                out += -w.alpha * wait + w.beta * late;
                d = late;
                j += 1;
            } else {
                let adv = -d;
                if self.wait[j] > 0.0 {
                    // It waits here already: longer, and leaves as before.
                    let wait = self.wait[j] + adv;
                    if sinks[self.seq[j]].max_wait.is_some_and(|mw| wait > mw + EPS) {
                        return None;
                    }
                    return Some((out + w.alpha * adv, 0.0));
                }
                if whole_run && adv <= self.run_min_late[j] {
                    out -= w.beta * adv * (run_end - j) as f64;
                    j = run_end;
                    continue;
                }
                let late = self.late[j];
                if adv <= late {
                    out -= w.beta * adv;
                    j += 1;
                    continue;
                }
                // Early by adv - late: it waits that long, leaves on time.
                let wait = adv - late;
                if sinks[self.seq[j]].max_wait.is_some_and(|mw| wait > mw + EPS) {
                    return None;
                }
                out += -w.beta * late + w.alpha * wait;
                d = -late;
                j += 1;
            }
        }
        Some((out, if j >= q { d } else { 0.0 }))
    }

    /// The cost of this route rearranged into `pieces`: stretches of the
    /// route as it is (in order or not) and new sinks, which together must
    /// hold each sink once. A stretch of the route is priced as a shift of
    /// its arrival, never simulated, so moving a sink within a long route
    /// costs the stretches' count, not its length. None if the result
    /// breaks a constraint.
    pub fn eval_pieces(
        &self,
        ctx: &Ctx<'_>,
        pieces: &[Piece<'_>],
        end_for: &mut dyn FnMut(Node) -> Option<End>,
    ) -> Option<Change> {
        let u = &ctx.uavs[self.uav];
        let mut at = self.start(ctx);
        let mut bytes = u.b0;
        // Energy above the old route at the old positions seen so far: a
        // bound for the battery reserve of stretches (exact checks below).
        for piece in pieces {
            match *piece {
                Piece::Old(a, b) => {
                    if a >= b {
                        continue;
                    }
                    let d = ctx.dist(at.node, Node::Sink(self.seq[a]));
                    if !d.is_finite() {
                        return None;
                    }
                    let arrival = at.dep + d / u.speed;
                    let energy_a = at.energy + u.k * d;
                    let de = energy_a - self.energy[a];
                    let (cost, dep_shift) = self.shift_range(ctx, a, b, arrival - self.arr[a])?;
                    // The reserve of every visit of the stretch moves by de.
                    if de > 0.0 && self.reserve_between(ctx, a, b) + de > u.battery + EPS {
                        return None;
                    }
                    let old = self.cost[b - 1] - self.cost[a];
                    let node_a = self.cost[a]
                        - self.point(ctx, a.checked_sub(1)).cost
                        - (self.energy[a] - if a == 0 { u.e0 } else { self.energy[a - 1] });
                    at = Point {
                        node: Node::Sink(self.seq[b - 1]),
                        dep: self.dep[b - 1] + dep_shift,
                        energy: energy_a + (self.energy[b - 1] - self.energy[a]),
                        bytes: 0,
                        cost: at.cost + u.k * d + node_a + old + cost,
                    };
                    bytes += self.bytes[b - 1] - if a == 0 { u.b0 } else { self.bytes[a - 1] };
                }
                Piece::New(window) => {
                    // Written out rather than through `step`: the call here
                    // made whole searches measurably slower (at 10,000
                    // sinks, 5 s reached Z 2.31 M instead of 2.04 M).
                    for &s in window {
                        let v = visit(ctx, u, at.node, at.dep, s);
                        if !within_bounds(ctx, s, &v) {
                            return None;
                        }
                        let energy = at.energy + u.k * v.flight_m;
                        if energy + u.k * ctx.nearest_base[s] > u.battery + EPS {
                            return None;
                        }
                        bytes += ctx.state.sinks[s].bytes;
                        at = Point {
                            node: Node::Sink(s),
                            dep: v.dep,
                            energy,
                            bytes: 0,
                            cost: at.cost + node_cost(ctx, u, s, &v),
                        };
                    }
                }
            }
        }
        if bytes > u.memory {
            return None;
        }
        let last_same =
            Some(at.node) == self.seq.last().map(|&s| Node::Sink(s)) || (self.seq.is_empty() && at.node == u.origin);
        let end = if last_same { None } else { Some(end_for(at.node)?) };
        let length = end.as_ref().map_or(self.end.length(), End::length);
        if at.energy + u.k * length > u.battery + EPS {
            return None;
        }
        Some(Change { delta: at.cost + u.k * length - self.total(ctx), end })
    }

    /// The largest battery reserve (energy so far and the way to the
    /// nearest base) over visits `[a, b)`: exact within a short stretch,
    /// bounded by the rest of the route for a long one.
    fn reserve_between(&self, ctx: &Ctx<'_>, a: usize, b: usize) -> f64 {
        if b - a <= 16 {
            let k = ctx.uavs[self.uav].k;
            (a..b).map(|j| self.energy[j] + k * ctx.nearest_base[self.seq[j]]).fold(f64::NEG_INFINITY, f64::max)
        } else {
            self.reserve_max[a]
        }
    }

    /// The cost of replacing positions `[p, resume)` by `window` (whose
    /// sinks must not be on the route elsewhere), given how the route may
    /// end (`end_for(last node, bytes, energy)` chooses a delivery; None:
    /// no feasible one); None if the new route breaks a constraint.
    pub fn replace(
        &self,
        ctx: &Ctx<'_>,
        p: usize,
        window: &[usize],
        resume: usize,
        end_for: &mut dyn FnMut(Node) -> Option<End>,
    ) -> Option<Change> {
        let u = &ctx.uavs[self.uav];
        let before = self.point(ctx, p.checked_sub(1));
        // Bytes first: cheapest to refuse.
        let old_bytes = self.bytes_between(ctx, p, resume);
        let new_bytes: u64 = window.iter().map(|&s| ctx.state.sinks[s].bytes).sum();
        let total_bytes = self.last(ctx).bytes - old_bytes + new_bytes;
        if total_bytes > u.memory {
            return None;
        }
        let mut at = before;
        for &s in window {
            at = step(ctx, u, &at, s)?;
        }
        let m = self.seq.len();
        let old_window_cost = self.point(ctx, resume.checked_sub(1)).cost - before.cost;
        let window_cost = at.cost - before.cost;
        if resume < m {
            let next = self.seq[resume];
            let d = ctx.dist(at.node, Node::Sink(next));
            if !d.is_finite() {
                return None;
            }
            let arrival = at.dep + d / u.speed;
            let old_leg = self.energy[resume] - if resume == 0 { u.e0 } else { self.energy[resume - 1] };
            // Energy at `resume` moves by this much, and all after it too.
            let de = at.energy + u.k * d - self.energy[resume];
            if self.reserve_max[resume] + de > u.battery + EPS {
                return None;
            }
            let total_energy = self.last(ctx).energy + de;
            if total_energy + u.k * self.end.length() > u.battery + EPS {
                return None;
            }
            let rest = self.shift(ctx, resume, arrival - self.arr[resume])?;
            let leg = u.k * d - old_leg;
            Some(Change { delta: window_cost - old_window_cost + leg + rest, end: None })
        } else {
            let end = end_for(at.node)?;
            if at.energy + u.k * end.length() > u.battery + EPS {
                return None;
            }
            let delta = window_cost - old_window_cost + u.k * (end.length() - self.end.length());
            Some(Change { delta, end: Some(end) })
        }
    }

    /// The cost of inserting `x` at position `p`, given the distances from
    /// the node before `p` to `x` and from `x` to the node at `p` (the
    /// common case of [`Route::replace`], with the distances shared between
    /// neighbouring positions); None if infeasible.
    #[allow(clippy::too_many_arguments)]
    pub fn insert_cost(
        &self,
        ctx: &Ctx<'_>,
        x: usize,
        p: usize,
        d_in: f64,
        d_out: f64,
        end_for: &mut dyn FnMut(Node) -> Option<End>,
    ) -> Option<f64> {
        let u = &ctx.uavs[self.uav];
        let m = self.seq.len();
        let last = self.last(ctx);
        if last.bytes + ctx.state.sinks[x].bytes > u.memory || !d_in.is_finite() {
            return None;
        }
        let before = self.point(ctx, p.checked_sub(1));
        let arr = before.dep + d_in / u.speed;
        let ready = ctx.state.sinks[x].ready_at;
        let v = Visit {
            arr,
            wait: (ready - arr).max(0.0),
            late: (arr - ready).max(0.0),
            dep: arr.max(ready) + ctx.problem.sinks[x].service,
            flight_m: d_in,
        };
        if !within_bounds(ctx, x, &v) {
            return None;
        }
        let energy = before.energy + u.k * d_in;
        if energy + u.k * ctx.nearest_base[x] > u.battery + EPS {
            return None;
        }
        let here = node_cost(ctx, u, x, &v);
        if p < m {
            if !d_out.is_finite() {
                return None;
            }
            let de = energy + u.k * d_out - self.energy[p];
            if self.reserve_max[p] + de > u.battery + EPS
                || last.energy + de + u.k * self.end.length() > u.battery + EPS
            {
                return None;
            }
            let rest = self.shift(ctx, p, v.dep + d_out / u.speed - self.arr[p])?;
            let leg = u.k * d_out - (self.energy[p] - before.energy);
            Some(here + leg + rest)
        } else {
            let end = end_for(Node::Sink(x))?;
            if energy + u.k * end.length() > u.battery + EPS {
                return None;
            }
            Some(here + u.k * (end.length() - self.end.length()))
        }
    }

    /// The node at position `j` (`None`: the origin).
    pub fn node(&self, ctx: &Ctx<'_>, j: Option<usize>) -> Node {
        j.map_or(ctx.uavs[self.uav].origin, |j| Node::Sink(self.seq[j]))
    }

    /// Bytes collected at positions `[p, resume)`.
    fn bytes_between(&self, ctx: &Ctx<'_>, p: usize, resume: usize) -> u64 {
        if resume == 0 {
            return 0;
        }
        let before = if p == 0 { ctx.uavs[self.uav].b0 } else { self.bytes[p - 1] };
        self.bytes[resume - 1] - before
    }
}

/// Arriving at sink `s` from `from`, leaving at `dep`.
/// Visit sink `s` from `at`: the point after it, or None where a bound or
/// the battery (with the way to the nearest base kept) forbids it.
fn step(ctx: &Ctx<'_>, u: &Uav, at: &Point, s: usize) -> Option<Point> {
    let v = visit(ctx, u, at.node, at.dep, s);
    if !within_bounds(ctx, s, &v) {
        return None;
    }
    let energy = at.energy + u.k * v.flight_m;
    if energy + u.k * ctx.nearest_base[s] > u.battery + EPS {
        return None;
    }
    Some(Point {
        node: Node::Sink(s),
        dep: v.dep,
        energy,
        bytes: at.bytes + ctx.state.sinks[s].bytes,
        cost: at.cost + node_cost(ctx, u, s, &v),
    })
}

pub(super) fn visit(ctx: &Ctx<'_>, u: &Uav, from: Node, dep: f64, s: usize) -> Visit {
    let d = ctx.dist(from, Node::Sink(s));
    let arr = dep + d / u.speed;
    let ready = ctx.state.sinks[s].ready_at;
    let wait = (ready - arr).max(0.0);
    let late = (arr - ready).max(0.0);
    Visit { arr, wait, late, dep: arr + wait + ctx.problem.sinks[s].service, flight_m: d }
}

/// Flight and Eq. 1 node cost of a visit.
pub(super) fn node_cost(ctx: &Ctx<'_>, u: &Uav, s: usize, v: &Visit) -> f64 {
    let w = &ctx.problem.weights;
    u.k * v.flight_m + w.alpha * v.wait + w.beta * v.late + w.gamma * ctx.problem.sinks[s].energy
}

/// The hard bounds of a visit (and P connecting the nodes).
pub(super) fn within_bounds(ctx: &Ctx<'_>, s: usize, v: &Visit) -> bool {
    let sink = &ctx.problem.sinks[s];
    v.flight_m.is_finite()
        && sink.max_wait.is_none_or(|mw| v.wait <= mw + EPS)
        && sink.max_late.is_none_or(|ml| v.late <= ml + EPS)
}

/// The longest feasible subsequence of `seq` that keeps each sink that
/// still fits after those kept before it: visits are taken in order and
/// one that would break its bounds, the battery's reserve or the memory is
/// dropped. Returns (kept, dropped). The way to a base is not checked.
pub(super) fn keep_fitting(ctx: &Ctx<'_>, uav: usize, seq: &[usize]) -> (Vec<usize>, Vec<usize>) {
    let u = &ctx.uavs[uav];
    let (mut kept, mut dropped) = (Vec::new(), Vec::new());
    let (mut node, mut dep, mut energy, mut bytes) = (u.origin, u.t0, u.e0, u.b0);
    for &s in seq {
        let v = visit(ctx, u, node, dep, s);
        let e = energy + u.k * v.flight_m;
        let b = bytes + ctx.state.sinks[s].bytes;
        if within_bounds(ctx, s, &v) && e + u.k * ctx.nearest_base[s] <= u.battery + EPS && b <= u.memory {
            kept.push(s);
            (node, dep, energy, bytes) = (Node::Sink(s), v.dep, e, b);
        } else {
            dropped.push(s);
        }
    }
    (kept, dropped)
}
