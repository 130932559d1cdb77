//! Putting sinks on routes: the cheapest feasible position of one sink
//! (over every position of every route on small networks; over the
//! positions next to its nearest neighbours and the ends of every route on
//! large ones), and the recreate step of ruin-and-recreate, which inserts
//! a list of sinks one at a time, each where it costs least, skipping a
//! position now and then ("blinks", Christiaens and Vanden Berghe's SISR)
//! so that repeated recreates do not always build the same routes.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::ctx::Ctx;
use super::solution::Solution;
use crate::model::Node;

/// Networks up to this many open sinks try every position of every route
/// for an insertion; larger ones the granular positions only.
pub(super) const EXHAUSTIVE_UP_TO: usize = 400;

/// How a recreate strays from pure cheapest insertion: each candidate
/// position skipped with probability `blink` (SISR), and each position's
/// cost moved by up to `noise` either way (Ropke and Pisinger's noised
/// insertion), so that recreates build what a greedy never would.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct Stray {
    pub blink: f64,
    pub noise: f64,
}

impl Stray {
    /// Cheapest insertion, no straying.
    pub const NONE: Stray = Stray { blink: 0.0, noise: 0.0 };
}

/// A position to insert at: route, index, and the cost of inserting there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Spot {
    pub route: usize,
    pub pos: usize,
    pub delta: f64,
}

/// The positions worth trying for sink `x`.
pub(super) fn candidates(ctx: &Ctx<'_>, sol: &Solution, x: usize, out: &mut Vec<(usize, usize)>) {
    out.clear();
    if ctx.open.len() <= EXHAUSTIVE_UP_TO {
        for (r, route) in sol.routes.iter().enumerate() {
            out.extend((0..=route.len()).map(|p| (r, p)));
        }
        return;
    }
    // The front of the routes starting nearest, and either side of each
    // neighbour (the front already in where the neighbour is first).
    out.extend(ctx.near_origins(x).iter().map(|&r| (r, 0)));
    for &y in &ctx.near[x] {
        if let Some((r, j)) = sol.pos_of[y] {
            if j > 0 || !ctx.near_origins(x).contains(&r) {
                out.push((r, j));
            }
            out.push((r, j + 1));
        }
    }
}

/// The front and the end of every route: where a sink goes when none of
/// its granular positions is feasible.
fn route_ends(sol: &Solution, out: &mut Vec<(usize, usize)>) {
    out.clear();
    for (r, route) in sol.routes.iter().enumerate() {
        out.push((r, 0));
        if !route.is_empty() {
            out.push((r, route.len()));
        }
    }
}

/// The cheapest feasible spot for `x`, as `stray` sees the costs (the
/// spot's `delta` is its true cost).
pub(super) fn best_spot(
    ctx: &Ctx<'_>,
    sol: &Solution,
    x: usize,
    stray: Stray,
    rng: &mut ChaCha8Rng,
    scratch: &mut Vec<(usize, usize)>,
) -> Option<Spot> {
    candidates(ctx, sol, x, scratch);
    let best = cheapest(ctx, sol, x, stray, rng, scratch);
    if best.is_some() || ctx.open.len() <= EXHAUSTIVE_UP_TO {
        return best;
    }
    route_ends(sol, scratch);
    cheapest(ctx, sol, x, stray, rng, scratch)
}

/// The cheapest of the spots `candidates` (see [`best_spot`]).
fn cheapest(
    ctx: &Ctx<'_>,
    sol: &Solution,
    x: usize,
    stray: Stray,
    rng: &mut ChaCha8Rng,
    candidates: &[(usize, usize)],
) -> Option<Spot> {
    let mut best: Option<(f64, Spot)> = None;
    let mut dist_to: Vec<f64> = Vec::new();
    let mut at_route = usize::MAX;
    for &(r, p) in candidates {
        if stray.blink > 0.0 && rng.random::<f64>() < stray.blink {
            continue;
        }
        let route = &sol.routes[r];
        if r != at_route && ctx.open.len() <= EXHAUSTIVE_UP_TO {
            // Every position of this route follows: the distance from x to
            // each of its nodes serves two positions.
            at_route = r;
            dist_to.clear();
            dist_to.push(ctx.dist(route.node(ctx, None), Node::Sink(x)));
            dist_to.extend(route.seq.iter().map(|&s| ctx.dist(Node::Sink(s), Node::Sink(x))));
        }
        let (d_in, d_out) = if at_route == r {
            (dist_to[p], dist_to.get(p + 1).copied().unwrap_or(0.0))
        } else {
            let d_in = ctx.dist(route.node(ctx, p.checked_sub(1)), Node::Sink(x));
            let d_out = if p < route.len() { ctx.dist(Node::Sink(x), Node::Sink(route.seq[p])) } else { 0.0 };
            (d_in, d_out)
        };
        let cost = route.insert_cost(ctx, x, p, d_in, d_out, &mut |last| sol.end_for(ctx, r, last));
        if let Some(delta) = cost {
            let seen = if stray.noise > 0.0 { delta + stray.noise * rng.random_range(-1.0..1.0) } else { delta };
            if best.is_none_or(|(b, _)| seen < b) {
                best = Some((seen, Spot { route: r, pos: p, delta }));
            }
        }
    }
    best.map(|(_, spot)| spot)
}

/// Insert `x` at `spot`; false if the solution refuses it (its end or
/// battery after all, which the spot's cost only estimated).
pub(super) fn put(ctx: &Ctx<'_>, sol: &mut Solution, x: usize, spot: Spot) -> bool {
    let mut seq = sol.routes[spot.route].seq.clone();
    seq.insert(spot.pos, x);
    sol.set(ctx, spot.route, seq)
}

/// Insert every sink of `order` at its cheapest spot, in order; those
/// with no feasible spot stay unvisited.
pub(super) fn recreate(ctx: &Ctx<'_>, sol: &mut Solution, order: &[usize], stray: Stray, rng: &mut ChaCha8Rng) {
    let mut scratch = Vec::new();
    for &x in order {
        if sol.pos_of[x].is_some() {
            continue;
        }
        if let Some(spot) = best_spot(ctx, sol, x, stray, rng, &mut scratch) {
            if !put(ctx, sol, x, spot) {
                // The estimate was off (a delivery conflict): try again
                // with what the solution says now, not straying.
                if let Some(spot) = best_spot(ctx, sol, x, Stray::NONE, rng, &mut scratch) {
                    let _ = put(ctx, sol, x, spot);
                }
            }
        }
    }
}
