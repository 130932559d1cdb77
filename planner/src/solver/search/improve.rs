//! Local search over granular neighbourhoods (Toth and Vigo's granular
//! tabu search idea: only moves that make a sink adjacent to one of its
//! nearest neighbours are tried), first improvement:
//!
//! - relocate a sink, or a string of two or three (or-opt, also reversed),
//!   next to a neighbour, on its own route or another's;
//! - swap a sink with a neighbour;
//! - 2-opt: reverse the stretch of a route between a sink and a neighbour;
//! - 2-opt*: exchange the tails of two routes after a sink and before its
//!   neighbour;
//! - and, once a pass, moves of whole routes and long stretches: give two
//!   UAVs each other's routes (each possibly reversed), append one route to
//!   another, reverse a route's beginning or end (which changes the sink it
//!   starts or ends at), or hand a stretch of a route to another UAV to
//!   fly first (which lets an idle UAV take over part of a long route).
//!
//! - and the ends: each route to the best delivery open to it now (another
//!   route may have left a base or a path), or to a base that is full,
//!   the route ending there moving to its own best end in turn.
//!
//! Every move is priced by [`Solution::eval`] (the changed windows and a
//! shift of the rest, never the whole plan) and, when it improves, made
//! and checked against the solution's own figures; one that turns out not
//! to improve after all (two routes competing for a base or a delivery
//! path) is undone.

use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use super::clock::Clock;
use super::ctx::Ctx;
use super::insert::EXHAUSTIVE_UP_TO;
use super::route::{End, Piece};
use super::solution::Solution;
use crate::model::Node;

/// A move must gain at least this much (relative to Z) to be made.
const GAIN: f64 = 1e-9;

/// Run local search to a local optimum (or the end of the clock); whether
/// anything improved.
pub(super) fn improve(ctx: &Ctx<'_>, sol: &mut Solution, clock: &Clock, iteration: u64, rng: &mut ChaCha8Rng) -> bool {
    let mut any = false;
    let mut order: Vec<usize> = ctx.open.clone();
    loop {
        order.shuffle(rng);
        let mut improved = false;
        for &x in &order {
            if clock.done(iteration) {
                return any;
            }
            if sol.pos_of[x].is_none() {
                continue;
            }
            let z = sol.z(ctx);
            let moved = relocate(ctx, sol, x, 1, z)
                || relocate(ctx, sol, x, 2, z)
                || relocate(ctx, sol, x, 3, z)
                || two_opt(ctx, sol, x, z)
                || swap(ctx, sol, x, z)
                || two_opt_star(ctx, sol, x, z);
            improved |= moved;
        }
        improved |= whole_routes(ctx, sol);
        improved |= ends(ctx, sol);
        any |= improved;
        if !improved {
            return any;
        }
    }
}

/// Routes longer than this skip the quadratic prefix and suffix reversals.
const REVERSE_ENDS_UP_TO: usize = 300;

/// New sequences for some routes: (route, its sequence).
type Rewrite = Vec<(usize, Vec<usize>)>;
/// The best rewrite found so far and its change in Z.
type BestRewrite = Option<(f64, Rewrite)>;

/// Exchange whole routes between UAVs (each forwards or reversed), and
/// reverse a route's beginning or end; the best improving move is made.
fn whole_routes(ctx: &Ctx<'_>, sol: &mut Solution) -> bool {
    let z = sol.z(ctx);
    let n = sol.routes.len();
    let mut best: BestRewrite = None;
    let consider = |d: f64, ch: Rewrite, best: &mut BestRewrite| {
        if d < gain_needed(z) && best.as_ref().is_none_or(|b| d < b.0) {
            *best = Some((d, ch));
        }
    };
    let orient = |seq: &[usize], rev: bool| -> Vec<usize> {
        if rev {
            seq.iter().rev().copied().collect()
        } else {
            seq.to_vec()
        }
    };
    for a in 0..n {
        for b in a + 1..n {
            let (la, lb) = (sol.routes[a].len(), sol.routes[b].len());
            if la + lb == 0 {
                continue;
            }
            for (ra, rb) in [(false, false), (true, false), (false, true), (true, true)] {
                let to_a = orient(&sol.routes[b].seq, rb);
                let to_b = orient(&sol.routes[a].seq, ra);
                let (Some(ca), Some(cb)) = (sol.eval(ctx, a, 0, &to_a, la), sol.eval(ctx, b, 0, &to_b, lb)) else {
                    continue;
                };
                consider(ca.delta + cb.delta, vec![(a, to_a), (b, to_b)], &mut best);
            }
        }
        for b in 0..n {
            // Append b's route (either way) to a's, leaving b at home.
            let (la, lb) = (sol.routes[a].len(), sol.routes[b].len());
            if a == b || lb == 0 || la == 0 {
                continue;
            }
            for rb in [false, true] {
                let tail = orient(&sol.routes[b].seq, rb);
                let (Some(ca), Some(cb)) = (sol.eval(ctx, a, la, &tail, la), sol.eval(ctx, b, 0, &[], lb)) else {
                    continue;
                };
                let mut to_a = sol.routes[a].seq.clone();
                to_a.extend(&tail);
                consider(ca.delta + cb.delta, vec![(b, Vec::new()), (a, to_a)], &mut best);
            }
        }
        let m = sol.routes[a].len();
        if m < 2 {
            continue;
        }
        let seq = &sol.routes[a].seq;
        let ends: Vec<(usize, usize)> = if m <= REVERSE_ENDS_UP_TO {
            (1..m).map(|j| (0, j + 1)).chain((0..m - 1).map(|i| (i, m))).collect()
        } else {
            vec![(0, m)]
        };
        for (lo, hi) in ends {
            let window: Vec<usize> = seq[lo..hi].iter().rev().copied().collect();
            if let Some(c) = sol.eval(ctx, a, lo, &window, hi) {
                let mut new = seq.clone();
                new[lo..hi].reverse();
                consider(c.delta, vec![(a, new)], &mut best);
            }
        }
    }
    split_off(ctx, sol, z, &mut best);
    match best {
        Some((_, changes)) => commit(ctx, sol, z, changes),
        None => false,
    }
}

/// Longest stretch handed to another UAV.
const MAX_STRETCH: usize = 120;

/// A stretch of one route, beginning (or, reversed, ending) at a sink near
/// another UAV's origin, put at the front of that UAV's route.
fn split_off(ctx: &Ctx<'_>, sol: &Solution, z: f64, best: &mut BestRewrite) {
    for b in 0..sol.routes.len() {
        for &x in ctx.origin_near(b) {
            let Some((a, i)) = sol.pos_of[x] else { continue };
            if a == b {
                continue;
            }
            let m = sol.routes[a].len();
            let seq = &sol.routes[a].seq;
            for len in 1..=m.min(MAX_STRETCH) {
                // Forwards from x, or backwards ending at x (x first).
                for (lo, hi, rev) in [(i, i + len, false), (i + 1 - len.min(i + 1), i + 1, true)] {
                    if hi > m || hi - lo != len {
                        continue;
                    }
                    let stretch: Vec<usize> =
                        if rev { seq[lo..hi].iter().rev().copied().collect() } else { seq[lo..hi].to_vec() };
                    let (Some(ca), Some(cb)) = (sol.eval(ctx, a, lo, &[], hi), sol.eval(ctx, b, 0, &stretch, 0)) else {
                        continue;
                    };
                    let d = ca.delta + cb.delta;
                    if d < gain_needed(z) && best.as_ref().is_none_or(|bb| d < bb.0) {
                        let mut from = seq.clone();
                        from.drain(lo..hi);
                        let mut to = stretch;
                        to.extend(&sol.routes[b].seq);
                        *best = Some((d, vec![(a, from), (b, to)]));
                    }
                }
            }
        }
    }
}

/// Re-choose where routes deliver (see the module's list); whether Z fell.
fn ends(ctx: &Ctx<'_>, sol: &mut Solution) -> bool {
    let mut any = false;
    for r in 0..sol.routes.len() {
        let last = sol.routes[r].seq.last().map_or(ctx.uavs[r].origin, |&s| Node::Sink(s));
        let Node::Sink(s) = last else { continue };
        if sol.shorten_end(ctx, r) {
            any = true;
            continue;
        }
        // A shorter delivery to a full base: the route there moves on.
        let here = sol.routes[r].end.clone();
        let options: Vec<_> = ctx
            .delivery_options(s)
            .iter()
            .filter(|o| o.length < here.length() && o.base != here.base())
            .cloned()
            .collect();
        for o in options {
            let z = sol.z(ctx);
            let others: Vec<usize> = (0..sol.routes.len())
                .filter(|&q| q != r && sol.routes[q].end.base() == o.base && !sol.routes[q].is_empty())
                .collect();
            let mut done = false;
            for q in others {
                sol.mark();
                let end = End::Deliver { base: o.base, via: o.via.clone(), length: o.length };
                if !sol.set_end(ctx, r, end) {
                    sol.undo(ctx);
                    break;
                }
                let q_last = sol.routes[q].seq.last().map_or(ctx.uavs[q].origin, |&x| Node::Sink(x));
                // q leaves o.base: its own slot there does not count.
                let moved = sol.end_for_leaving(ctx, q, q_last, o.base).is_some_and(|e| sol.set_end(ctx, q, e));
                if moved && sol.ends_fit(ctx) && sol.z(ctx) < z + gain_needed(z) {
                    done = true;
                    break;
                }
                sol.undo(ctx);
            }
            if done {
                any = true;
                break;
            }
        }
    }
    any
}

/// Make the move (a list of new sequences) if it really lowers Z.
fn commit(ctx: &Ctx<'_>, sol: &mut Solution, z_before: f64, changes: Vec<(usize, Vec<usize>)>) -> bool {
    let unvisited = sol.unvisited.len();
    sol.mark();
    for (r, seq) in changes {
        if !sol.set(ctx, r, seq) {
            sol.undo(ctx);
            return false;
        }
    }
    let z = sol.z(ctx);
    if sol.unvisited.len() > unvisited || z > z_before - GAIN * (1.0 + z_before.abs()) {
        sol.undo(ctx);
        return false;
    }
    true
}

fn gain_needed(z: f64) -> f64 {
    -GAIN * (1.0 + z.abs())
}

/// A move found, made only if it is the best of its neighbourhood.
#[derive(Debug, Clone, Copy)]
enum Move {
    /// The string `[i, i + len)` of route `a` (reversed or not) to position
    /// `p` of route `r` (positions of the route as it is).
    Relocate { a: usize, i: usize, len: usize, rev: bool, r: usize, p: usize },
    /// Exchange the sinks at `(a, i)` and `(b, j)`.
    Swap { a: usize, i: usize, b: usize, j: usize },
    /// Reverse `[lo, hi)` of route `a`.
    Reverse { a: usize, lo: usize, hi: usize },
    /// Route `a` keeps `[..=i]` and takes `b`'s `[j..]`; `b` keeps `[..j]`
    /// and takes `a`'s `[i + 1..]`; each tail reversed if its flag says.
    Tails { a: usize, i: usize, b: usize, j: usize, rev_a: bool, rev_b: bool },
}

/// The new sequences a move makes.
fn realize(sol: &Solution, mv: Move) -> Vec<(usize, Vec<usize>)> {
    let seq = |r: usize| &sol.routes[r].seq;
    match mv {
        Move::Relocate { a, i, len, rev, r, p } => {
            let mut s: Vec<usize> = seq(a)[i..i + len].to_vec();
            if rev {
                s.reverse();
            }
            if r == a {
                let q = seq(a);
                let new: Vec<usize> = if p < i {
                    q[..p].iter().chain(&s).chain(&q[p..i]).chain(&q[i + len..]).copied().collect()
                } else {
                    q[..i].iter().chain(&q[i + len..p]).chain(&s).chain(&q[p..]).copied().collect()
                };
                vec![(a, new)]
            } else {
                let mut from = seq(a).clone();
                from.drain(i..i + len);
                let mut to = seq(r).clone();
                to.splice(p..p, s);
                vec![(a, from), (r, to)]
            }
        }
        Move::Swap { a, i, b, j } => {
            if a == b {
                let mut new = seq(a).clone();
                new.swap(i, j);
                vec![(a, new)]
            } else {
                let (mut sa, mut sb) = (seq(a).clone(), seq(b).clone());
                std::mem::swap(&mut sa[i], &mut sb[j]);
                vec![(a, sa), (b, sb)]
            }
        }
        Move::Reverse { a, lo, hi } => {
            let mut new = seq(a).clone();
            new[lo..hi].reverse();
            vec![(a, new)]
        }
        Move::Tails { a, i, b, j, rev_a, rev_b } => {
            let mut tail_b = seq(b)[j..].to_vec();
            let mut tail_a = seq(a)[i + 1..].to_vec();
            if rev_b {
                tail_b.reverse();
            }
            if rev_a {
                tail_a.reverse();
            }
            let sa: Vec<usize> = seq(a)[..=i].iter().chain(&tail_b).copied().collect();
            let sb: Vec<usize> = seq(b)[..j].iter().chain(&tail_a).copied().collect();
            vec![(a, sa), (b, sb)]
        }
    }
}

/// Keep the better of `best` and (`delta`, `mv`) if it improves at all.
fn keep(best: &mut Option<(f64, Move)>, delta: f64, mv: Move, z: f64) {
    if delta < gain_needed(z) && best.is_none_or(|b| delta < b.0) {
        *best = Some((delta, mv));
    }
}

/// Make the best move found, if any.
fn make(ctx: &Ctx<'_>, sol: &mut Solution, z: f64, best: Option<(f64, Move)>) -> bool {
    match best {
        Some((_, mv)) => {
            let changes = realize(sol, mv);
            commit(ctx, sol, z, changes)
        }
        None => false,
    }
}

/// Move the string of `len` sinks starting at `x` (forwards or reversed)
/// next to one of `x`'s neighbours or to either end of a route.
fn relocate(ctx: &Ctx<'_>, sol: &mut Solution, x: usize, len: usize, z: f64) -> bool {
    let Some((a, i)) = sol.pos_of[x] else { return false };
    let route_a = &sol.routes[a];
    let m = route_a.len();
    if i + len > m {
        return false;
    }
    let seg: Vec<usize> = route_a.seq[i..i + len].to_vec();
    let reversed: Vec<usize> = seg.iter().rev().copied().collect();
    let Some(out) = sol.eval(ctx, a, i, &[], i + len) else { return false };
    let mut best: Option<(f64, Move)> = None;
    let try_at = |r: usize, p: usize, best: &mut Option<(f64, Move)>| {
        for (rev, s) in [(false, &seg), (true, &reversed)] {
            if rev && len == 1 {
                continue;
            }
            let delta = if r == a {
                if p >= i && p <= i + len {
                    continue;
                }
                let pieces = if p < i {
                    [Piece::Old(0, p), Piece::New(s), Piece::Old(p, i), Piece::Old(i + len, m)]
                } else {
                    [Piece::Old(0, i), Piece::Old(i + len, p), Piece::New(s), Piece::Old(p, m)]
                };
                route_a.eval_pieces(ctx, &pieces, &mut |last| sol.end_for(ctx, a, last)).map(|c| c.delta)
            } else {
                sol.eval(ctx, r, p, s, p).map(|c| out.delta + c.delta)
            };
            if let Some(d) = delta {
                keep(best, d, Move::Relocate { a, i, len, rev, r, p }, z);
            }
        }
    };
    for &y in &ctx.near[x] {
        if let Some((r, j)) = sol.pos_of[y] {
            try_at(r, j, &mut best);
            try_at(r, j + 1, &mut best);
        }
    }
    // The front of the routes starting nearest (every route's, and every
    // route's end, on small networks).
    if ctx.open.len() <= EXHAUSTIVE_UP_TO {
        for r in 0..sol.routes.len() {
            try_at(r, 0, &mut best);
            try_at(r, sol.routes[r].len(), &mut best);
        }
    } else {
        for &r in ctx.near_origins(x) {
            try_at(r, 0, &mut best);
        }
    }
    make(ctx, sol, z, best)
}

/// Swap `x` with one of its neighbours.
fn swap(ctx: &Ctx<'_>, sol: &mut Solution, x: usize, z: f64) -> bool {
    let Some((a, i)) = sol.pos_of[x] else { return false };
    let mut best: Option<(f64, Move)> = None;
    for &y in &ctx.near[x] {
        let Some((b, j)) = sol.pos_of[y] else { continue };
        let delta = if a == b {
            let (lo, hi) = (i.min(j), i.max(j));
            let route = &sol.routes[a];
            let (first, second) = ([route.seq[hi]], [route.seq[lo]]);
            let pieces = [
                Piece::Old(0, lo),
                Piece::New(&first),
                Piece::Old(lo + 1, hi),
                Piece::New(&second),
                Piece::Old(hi + 1, route.len()),
            ];
            route.eval_pieces(ctx, &pieces, &mut |last| sol.end_for(ctx, a, last)).map(|c| c.delta)
        } else {
            match (sol.eval(ctx, a, i, &[y], i + 1), sol.eval(ctx, b, j, &[x], j + 1)) {
                (Some(ca), Some(cb)) => Some(ca.delta + cb.delta),
                _ => None,
            }
        };
        if let Some(d) = delta {
            keep(&mut best, d, Move::Swap { a, i, b, j }, z);
        }
    }
    make(ctx, sol, z, best)
}

/// Reverse the stretch between `x` and a neighbour on the same route, so
/// that they become adjacent.
fn two_opt(ctx: &Ctx<'_>, sol: &mut Solution, x: usize, z: f64) -> bool {
    let Some((a, i)) = sol.pos_of[x] else { return false };
    let mut best: Option<(f64, Move)> = None;
    let seq = &sol.routes[a].seq;
    let mut window = Vec::new();
    for &y in &ctx.near[x] {
        let Some((b, j)) = sol.pos_of[y] else { continue };
        if b != a {
            continue;
        }
        // x then y: reverse (i, j]; y then x: reverse (j, i].
        let (lo, hi) = if j > i + 1 {
            (i + 1, j + 1)
        } else if j + 1 < i {
            (j + 1, i + 1)
        } else {
            continue;
        };
        window.clear();
        window.extend(seq[lo..hi].iter().rev());
        if let Some(c) = sol.eval(ctx, a, lo, &window, hi) {
            keep(&mut best, c.delta, Move::Reverse { a, lo, hi }, z);
        }
    }
    make(ctx, sol, z, best)
}

/// Exchange tails: `x`'s route continues with a neighbour `y` and the
/// rest of `y`'s route, `y`'s route with what followed `x`.
fn two_opt_star(ctx: &Ctx<'_>, sol: &mut Solution, x: usize, z: f64) -> bool {
    let Some((a, i)) = sol.pos_of[x] else { return false };
    let mut best: Option<(f64, Move)> = None;
    for &y in &ctx.near[x] {
        let Some((b, j)) = sol.pos_of[y] else { continue };
        if b == a {
            continue;
        }
        let (ra, rb) = (&sol.routes[a], &sol.routes[b]);
        let tail_a = &ra.seq[i + 1..];
        let tail_b = &rb.seq[j..];
        let reversed = |t: &[usize]| -> Vec<usize> { t.iter().rev().copied().collect() };
        let (rev_tail_a, rev_tail_b) = (reversed(tail_a), reversed(tail_b));
        // Into a: b's tail, forwards or reversed; into b: a's tail, likewise.
        let into_a = [
            (false, sol.eval(ctx, a, i + 1, tail_b, ra.len())),
            (true, sol.eval(ctx, a, i + 1, &rev_tail_b, ra.len())),
        ];
        let into_b =
            [(false, sol.eval(ctx, b, j, tail_a, rb.len())), (true, sol.eval(ctx, b, j, &rev_tail_a, rb.len()))];
        for (rev_b, ca) in &into_a {
            for (rev_a, cb) in &into_b {
                if let (Some(ca), Some(cb)) = (ca, cb) {
                    let mv = Move::Tails { a, i, b, j, rev_a: *rev_a, rev_b: *rev_b };
                    keep(&mut best, ca.delta + cb.delta, mv, z);
                }
            }
        }
    }
    make(ctx, sol, z, best)
}
