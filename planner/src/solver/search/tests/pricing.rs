//! The search's pricing against the one cost model: every change priced
//! by [`Solution::eval`] costs, once made, what
//! [`crate::cost::evaluate_route`] says, and is refused exactly when the
//! cost model finds a violation; the solution's bookkeeping stays that of
//! a plan built from scratch. On random networks in both weight regimes,
//! with service times, hard bounds, batteries, memory, sparse links and
//! live states (time running, a UAV in flight, one at a sink).

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::super::ctx::Ctx;
use super::super::solution::Solution;
use super::{delivery_of, network, state_for, truth};
use crate::cost::evaluate_route;
use crate::model::Node;
use crate::{Cooperative, Solver};

#[test]
fn eval_prices_changes_as_the_cost_model_does() {
    let mut checked = 0;
    let mut refused = 0;
    let mut inserts = 0;
    for seed in 0..30u64 {
        for kind in 0..10u64 {
            let s = network(seed, kind);
            let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (kind << 8));
            let state = state_for(&s, kind >= 5, &mut rng);
            let ctx = Ctx::new(&s.problem, &state);
            let plan = Cooperative.solve(&s.problem, &state).unwrap();
            let mut sol = Solution::from_plan(&ctx, &plan);
            for _ in 0..60 {
                let r = rng.random_range(0..sol.routes.len());
                let route = &sol.routes[r];
                let m = route.len();
                let p = rng.random_range(0..=m);
                let resume = rng.random_range(p..=m);
                // The window: the replaced sinks shuffled, some dropped, and
                // perhaps an unvisited sink or one of another route.
                let mut window: Vec<usize> = route.seq[p..resume].to_vec();
                window.shuffle(&mut rng);
                window.truncate(rng.random_range(0..=window.len()));
                let outside: Vec<usize> = (0..s.problem.sinks.len())
                    .filter(|&x| ctx.is_open[x] && sol.pos_of[x].is_none_or(|(rr, _)| rr != r))
                    .collect();
                if !outside.is_empty() && rng.random::<f64>() < 0.6 {
                    let x = outside[rng.random_range(0..outside.len())];
                    let at = rng.random_range(0..=window.len());
                    window.insert(at, x);
                }
                let mut new_seq = route.seq[..p].to_vec();
                new_seq.extend(&window);
                new_seq.extend(&route.seq[resume..]);
                let (old_total, old_ok) = truth(&ctx, r, &route.seq, &route.end);
                assert!(old_ok, "the solution's own route is feasible");
                let change = sol.eval(&ctx, r, p, &window, resume);
                if window.len() == 1 && resume == p {
                    // The insertion fast path agrees with the general one.
                    let x = window[0];
                    let d_in = ctx.dist(route.node(&ctx, p.checked_sub(1)), Node::Sink(x));
                    let d_out = if p < m { ctx.dist(Node::Sink(x), Node::Sink(route.seq[p])) } else { 0.0 };
                    let fast = route.insert_cost(&ctx, x, p, d_in, d_out, &mut |last| sol.end_for(&ctx, r, last));
                    match (&change, fast) {
                        (Some(c), Some(f)) => {
                            assert!((c.delta - f).abs() <= 1e-9 * (1.0 + f.abs()), "{} vs {f}", c.delta)
                        }
                        (None, None) => {}
                        (c, f) => panic!("insert_cost {f:?} but replace {c:?}"),
                    }
                    inserts += 1;
                }
                let end = match change.as_ref().and_then(|c| c.end.clone()) {
                    Some(e) => e,
                    None if resume == m => {
                        match sol.end_for(&ctx, r, new_seq.last().map_or(ctx.uavs[r].origin, |&x| Node::Sink(x))) {
                            Some(e) => e,
                            None => {
                                assert!(change.is_none());
                                continue;
                            }
                        }
                    }
                    None => route.end.clone(),
                };
                let (new_total, new_ok) = truth(&ctx, r, &new_seq, &end);
                match change {
                    Some(c) => {
                        assert!(
                            new_ok,
                            "priced a change the cost model refuses: {new_seq:?} (seed {seed}, kind {kind}): {:?}; origin {:?}",
                            evaluate_route(ctx.problem, ctx.state, r, &new_seq, delivery_of(&end).as_ref()).violations,
                            ctx.uavs[r]
                        );
                        let want = new_total - old_total;
                        assert!(
                            (c.delta - want).abs() <= 1e-6 * (1.0 + old_total.abs()),
                            "delta {} but the cost model says {want} for {:?} -> {new_seq:?} (seed {seed}, kind {kind})",
                            c.delta,
                            sol.routes[r].seq
                        );
                        checked += 1;
                        // Make some of them, so later changes start from
                        // varied routes (moving a sink off another route).
                        if rng.random::<f64>() < 0.3 {
                            sol.mark();
                            let moved: Vec<(usize, Vec<usize>)> = sol
                                .routes
                                .iter()
                                .enumerate()
                                .filter(|(rr, o)| *rr != r && o.seq.iter().any(|x| window.contains(x)))
                                .map(|(rr, o)| (rr, o.seq.iter().copied().filter(|x| !window.contains(x)).collect()))
                                .collect();
                            let mut ok = true;
                            for (rr, seq) in moved {
                                ok &= sol.set(&ctx, rr, seq);
                            }
                            ok &= sol.set(&ctx, r, new_seq);
                            if !ok {
                                sol.undo(&ctx);
                            }
                            check_bookkeeping(&ctx, &sol);
                        }
                    }
                    None => {
                        if resume < m {
                            assert!(!new_ok, "refused a feasible change {new_seq:?} (seed {seed}, kind {kind})");
                        }
                        refused += 1;
                    }
                }
            }
        }
    }
    assert!(
        checked > 3_000 && refused > 100 && inserts > 500,
        "checked {checked}, refused {refused}, inserts {inserts}"
    );
}

/// Positions, the unvisited list and the totals are those of the routes.
fn check_bookkeeping(ctx: &Ctx<'_>, sol: &Solution) {
    let mut seen = vec![false; ctx.problem.sinks.len()];
    for (r, route) in sol.routes.iter().enumerate() {
        for (j, &x) in route.seq.iter().enumerate() {
            assert_eq!(sol.pos_of[x], Some((r, j)));
            assert!(!std::mem::replace(&mut seen[x], true), "sink {x} on two routes");
        }
    }
    let mut unvisited = sol.unvisited.clone();
    unvisited.sort_unstable();
    let want: Vec<usize> = ctx.open.iter().copied().filter(|&x| !seen[x]).collect();
    assert_eq!(unvisited, want);
    let plan = crate::plan::RoundPlan::evaluate(ctx.problem, ctx.state, sol.parts());
    assert!(
        (plan.cost.total - sol.z(ctx)).abs() <= 1e-6 * (1.0 + plan.cost.total),
        "{} vs {}",
        plan.cost.total,
        sol.z(ctx)
    );
    assert!(plan.is_feasible());
}

#[test]
fn eval_pieces_prices_rearrangements_as_the_cost_model_does() {
    use super::super::route::Piece;
    let mut checked = 0;
    for seed in 0..30u64 {
        for kind in 0..10u64 {
            let s = network(seed, kind);
            let mut rng = ChaCha8Rng::seed_from_u64(seed * 7 + kind);
            let state = state_for(&s, kind >= 5, &mut rng);
            let ctx = Ctx::new(&s.problem, &state);
            let plan = Cooperative.solve(&s.problem, &state).unwrap();
            let sol = Solution::from_plan(&ctx, &plan);
            for _ in 0..40 {
                let r = rng.random_range(0..sol.routes.len());
                let route = &sol.routes[r];
                let m = route.len();
                // Cut the route into stretches, drop some, shuffle them, and
                // put an outside sink between two of them.
                let mut cuts: Vec<usize> = (0..rng.random_range(0..4)).map(|_| rng.random_range(0..=m)).collect();
                cuts.extend([0, m]);
                cuts.sort_unstable();
                cuts.dedup();
                let mut stretches: Vec<(usize, usize)> = cuts.windows(2).map(|w| (w[0], w[1])).collect();
                stretches.retain(|_| rng.random::<f64>() < 0.85);
                stretches.shuffle(&mut rng);
                let outside: Vec<usize> = (0..s.problem.sinks.len())
                    .filter(|&x| ctx.is_open[x] && sol.pos_of[x].is_none_or(|(rr, _)| rr != r))
                    .collect();
                let extra: Vec<usize> = if !outside.is_empty() && rng.random::<f64>() < 0.5 {
                    vec![outside[rng.random_range(0..outside.len())]]
                } else {
                    Vec::new()
                };
                let at = rng.random_range(0..=stretches.len());
                let mut pieces: Vec<Piece<'_>> = stretches.iter().map(|&(a, b)| Piece::Old(a, b)).collect();
                pieces.insert(at, Piece::New(&extra));
                let mut new_seq = Vec::new();
                for p in &pieces {
                    match *p {
                        Piece::Old(a, b) => new_seq.extend(&route.seq[a..b]),
                        Piece::New(w) => new_seq.extend(w),
                    }
                }
                let change = route.eval_pieces(&ctx, &pieces, &mut |last| sol.end_for(&ctx, r, last));
                let end = match change.as_ref().and_then(|c| c.end.clone()) {
                    Some(e) => e,
                    None => {
                        let same = new_seq.last() == route.seq.last();
                        if same {
                            route.end.clone()
                        } else {
                            match sol.end_for(&ctx, r, new_seq.last().map_or(ctx.uavs[r].origin, |&x| Node::Sink(x))) {
                                Some(e) => e,
                                None => continue,
                            }
                        }
                    }
                };
                let (old_total, _) = truth(&ctx, r, &route.seq, &route.end);
                let (new_total, new_ok) = truth(&ctx, r, &new_seq, &end);
                match change {
                    Some(c) => {
                        assert!(new_ok, "priced an infeasible rearrangement {new_seq:?} (seed {seed}, kind {kind})");
                        assert!(
                            (c.delta - (new_total - old_total)).abs() <= 1e-6 * (1.0 + old_total.abs()),
                            "delta {} but the cost model says {} for {:?} -> {new_seq:?} (seed {seed}, kind {kind})",
                            c.delta,
                            new_total - old_total,
                            route.seq
                        );
                        checked += 1;
                    }
                    // A long stretch's battery reserve is bounded, not exact:
                    // a refusal is allowed only with a battery.
                    None => assert!(
                        !new_ok || s.problem.uavs[r].battery.is_some(),
                        "refused {new_seq:?} (seed {seed}, kind {kind})"
                    ),
                }
            }
        }
    }
    assert!(checked > 3_000, "checked {checked}");
}
