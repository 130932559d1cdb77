//! The search's plans: valid, never worse than their start, the exact
//! optimum where `exact` reaches, costed by the cost model, reproducible,
//! and valid again after each kind of event a live allocator sees.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::super::ctx::Ctx;
use super::super::warm::repair;
use super::super::{deliveries_ok, Search};
use super::{network, network_of, state_for};
use crate::model::Problem;
use crate::plan::RoundPlan;
use crate::solver::EXACT_MAX_UAVS;
use crate::state::{Location, PlanState};
use crate::{Cooperative, Exact, Solver};

fn by_iterations(iterations: u64, seed: u64) -> Search {
    Search { budget: None, iterations: Some(iterations), seed, local_search: true }
}

/// Whether `a` is no worse than `b` (fewer unvisited, then Z, with a
/// rounding allowance).
fn no_worse(a: (usize, f64), b: (usize, f64)) -> bool {
    a.0 < b.0 || (a.0 == b.0 && a.1 <= b.1 + 1e-9 * (1.0 + b.1.abs()))
}

/// Everything a plan for `state` must be: every route from its UAV's
/// origin, feasible, over open sinks each collected once, docs/model.md §4's
/// delivery rules kept, the unvisited list the open sinks no route takes,
/// and its costs those the cost model computes from its routes.
fn assert_valid(problem: &Problem, state: &PlanState, plan: &RoundPlan, what: &str) {
    assert_eq!(plan.routes.len(), problem.uavs.len(), "{what}: one route per UAV");
    assert!(plan.is_feasible(), "{what}: infeasible plan {plan:?}");
    assert!(deliveries_ok(problem, plan), "{what}: delivery paths cross or a base overflows");
    let mut seen = vec![false; problem.sinks.len()];
    for (u, r) in plan.routes.iter().enumerate() {
        assert_eq!(r.uav, u, "{what}");
        assert_eq!(r.start, state.origin(problem, u).node, "{what}: route {u} starts elsewhere");
        for &s in &r.collect {
            assert!(!state.sinks[s].taken, "{what}: sink {s} was already taken");
            assert!(!std::mem::replace(&mut seen[s], true), "{what}: sink {s} collected twice");
        }
    }
    let open_unseen: Vec<usize> = (0..problem.sinks.len()).filter(|&s| !seen[s] && !state.sinks[s].taken).collect();
    assert_eq!(plan.unvisited, open_unseen, "{what}: unvisited list");
    let parts = plan.routes.iter().map(|r| (r.collect.clone(), r.delivery.clone())).collect();
    let again = RoundPlan::evaluate(problem, state, parts);
    assert_eq!(again.cost, plan.cost, "{what}: reported costs differ from the cost model's");
    let sum: f64 = plan.routes.iter().map(|r| r.eval.terms.total).sum();
    assert!((sum - plan.cost.total).abs() <= 1e-9 * (1.0 + sum.abs()), "{what}: route totals do not add up");
}

#[test]
fn plans_are_valid_and_never_worse_than_their_start() {
    let mut better = 0;
    for seed in 0..25u64 {
        for kind in 0..10u64 {
            let s = network(seed, kind);
            let p = &s.problem;
            let mut rng = ChaCha8Rng::seed_from_u64(seed * 13 + kind);
            let state = state_for(&s, kind >= 5, &mut rng);
            let what = format!("seed {seed}, kind {kind}");
            let start = Cooperative.solve(p, &state).unwrap();
            let plan = by_iterations(150, seed).solve(p, &state).unwrap();
            assert_valid(p, &state, &plan, &what);
            assert!(
                no_worse(plan.key(), start.key()),
                "{what}: {:?} worse than the greedy's {:?}",
                plan.key(),
                start.key()
            );
            better += usize::from(plan.key() != start.key());
            // Warm from its own result, on the same state: no worse again.
            let again = by_iterations(50, seed + 1).solve_from(p, &plan, &state).unwrap();
            assert_valid(p, &state, &again, &what);
            assert!(no_worse(again.key(), plan.key()), "{what}: warm start lost ground");
        }
    }
    // The search is not the greedy under another name.
    assert!(better > 100, "improved on the greedy only {better} times of 250");
}

/// Against `exact` on networks of 3 to 7 sinks: never more unvisited,
/// never below (the optimum is the optimum), the optimum itself on at
/// least 99 in 100, and within 2% of it on every one.
#[test]
fn reaches_the_exact_optimum_on_small_instances() {
    let mut compared = 0;
    let mut misses = Vec::new();
    for seed in 0..40u64 {
        for kind in 0..10u64 {
            let s = network_of(seed, kind, 3..=7);
            let p = &s.problem;
            if p.uavs.len() > EXACT_MAX_UAVS {
                continue;
            }
            let mut rng = ChaCha8Rng::seed_from_u64(seed * 17 + kind);
            let state = state_for(&s, kind >= 5, &mut rng);
            let Ok(best) = Exact.solve(p, &state) else { continue };
            let plan = by_iterations(2_000, seed).solve(p, &state).unwrap();
            let (got, want) = (plan.key(), best.key());
            assert_eq!(got.0, want.0, "seed {seed}, kind {kind}: unvisited {} against the optimum's {}", got.0, want.0);
            let gap = (got.1 - want.1) / want.1.abs().max(1e-9);
            assert!(gap > -1e-9, "seed {seed}, kind {kind}: Z {} below the optimum {}", got.1, want.1);
            assert!(
                gap <= 0.02,
                "seed {seed}, kind {kind}: Z {} is {:.1}% above the optimum {}",
                got.1,
                gap * 100.0,
                want.1
            );
            if gap > 1e-6 {
                misses.push(format!(
                    "seed {seed}, kind {kind}: {:.3}% above ({} sinks, {} UAVs)",
                    gap * 100.0,
                    p.sinks.len(),
                    p.uavs.len()
                ));
            }
            compared += 1;
        }
    }
    assert!(compared >= 300, "compared only {compared}");
    // Ruin-and-recreate with cheapest insertion cannot build every plan
    // in one step (a sink that only pays on a route that is empty until
    // another sink joins it): a few in a hundred may stay short of the
    // optimum, by little.
    assert!(
        misses.len() * 100 <= compared,
        "{} of {compared} short of the optimum:\n{}",
        misses.len(),
        misses.join("\n")
    );
}

#[test]
fn same_seed_and_iterations_give_the_same_plan() {
    for (seed, kind) in [(1u64, 0u64), (2, 3), (5, 6), (9, 8)] {
        let s = network(seed, kind);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let state = state_for(&s, kind >= 5, &mut rng);
        let a = by_iterations(300, 7).solve(&s.problem, &state).unwrap();
        let b = by_iterations(300, 7).solve(&s.problem, &state).unwrap();
        assert_eq!(a, b, "seed {seed}, kind {kind}");
    }
}

/// The events a live allocator re-plans on.
#[derive(Debug, Clone, Copy)]
enum Event {
    /// A sink's data is mature earlier than planned.
    ReadyEarly,
    /// A UAV is lost: planned as unable to fly.
    UavLost,
    /// A lost UAV is back at its base.
    UavBack,
    /// Time passed along the plan: the first sinks of each route are
    /// collected and each UAV is at, or flying to, the next.
    RouteDone,
}

/// `state` after `event`, given the plan being flown.
fn after(problem: &Problem, state: &PlanState, plan: &RoundPlan, event: Event, rng: &mut ChaCha8Rng) -> PlanState {
    let mut next = state.clone();
    match event {
        Event::ReadyEarly => {
            let now = next.now;
            for s in &mut next.sinks {
                if rng.random::<f64>() < 0.3 {
                    s.ready_at = (s.ready_at - rng.random_range(0.5..3.0)).max(now);
                }
            }
        }
        Event::UavLost => {
            let u = rng.random_range(0..problem.uavs.len());
            next.uavs[u] = crate::state::UavState {
                at: Location::Base(problem.uavs[u].base),
                battery_left: Some(0.0),
                carried_bytes: 0,
            };
        }
        Event::UavBack => {
            // Lost at the start of this state, back now with a full battery.
            let u = rng.random_range(0..problem.uavs.len());
            next.uavs[u] = crate::state::UavState {
                at: Location::Base(problem.uavs[u].base),
                battery_left: problem.uavs[u].battery,
                carried_bytes: 0,
            };
        }
        Event::RouteDone => {
            for r in &plan.routes {
                let done = rng.random_range(0..=r.collect.len());
                for (k, &s) in r.collect.iter().take(done).enumerate() {
                    next.sinks[s].taken = true;
                    next.now = next.now.max(r.eval.arrivals[k]);
                }
                if done > 0 {
                    let last = r.collect[done - 1];
                    next.uavs[r.uav].at = match r.collect.get(done) {
                        Some(&to) if rng.random() => Location::Flying {
                            from: crate::model::Node::Sink(last),
                            to: crate::model::Node::Sink(to),
                            remaining_m: 0.5
                                * problem.dist(crate::model::Node::Sink(last), crate::model::Node::Sink(to)),
                        },
                        _ => Location::Sink(last),
                    };
                    // Some of the battery spent (the amount does not
                    // matter to the test, only that the state is new).
                    if let Some(b) = next.uavs[r.uav].battery_left.as_mut() {
                        *b *= 0.7;
                    }
                }
            }
        }
    }
    next
}

#[test]
fn warm_start_after_each_kind_of_event_yields_a_valid_plan() {
    let events = [Event::ReadyEarly, Event::UavLost, Event::UavBack, Event::RouteDone];
    let mut runs = 0;
    let mut kept_whole = 0;
    for seed in 0..20u64 {
        for kind in 0..10u64 {
            let s = network(seed, kind);
            let p = &s.problem;
            let mut rng = ChaCha8Rng::seed_from_u64(seed * 19 + kind);
            let mut state = state_for(&s, false, &mut rng);
            for &event in &events {
                if matches!(event, Event::UavBack) {
                    // The UAV that comes back was lost in the plan flown.
                    let u = rng.random_range(0..p.uavs.len());
                    state.uavs[u].battery_left = Some(0.0);
                }
                let plan = by_iterations(60, seed).solve(p, &state).unwrap();
                let next = after(p, &state, &plan, event, &mut rng);
                let what = format!("seed {seed}, kind {kind}, {event:?}");
                let warm = by_iterations(60, seed).solve_from(p, &plan, &next).unwrap();
                assert_valid(p, &next, &warm, &what);
                // Never worse than its start, the previous plan repaired.
                let ctx = Ctx::new(p, &next);
                let repaired = RoundPlan::evaluate(p, &next, repair(&ctx, &plan).parts());
                if repaired.is_feasible() {
                    assert!(
                        no_worse(warm.key(), repaired.key()),
                        "{what}: {:?} worse than its start {:?}",
                        warm.key(),
                        repaired.key()
                    );
                }
                // With no iterations, a route whose open sinks all still
                // fit is kept as it was.
                let still = by_iterations(0, seed).solve_from(p, &plan, &next).unwrap();
                assert_valid(p, &next, &still, &what);
                if matches!(event, Event::ReadyEarly) {
                    kept_whole += plan.routes.iter().zip(&still.routes).filter(|(a, b)| a.collect == b.collect).count();
                }
                runs += 1;
                state = next;
            }
        }
    }
    assert_eq!(runs, 800);
    assert!(kept_whole > 200, "routes kept whole after a sink ready early: {kept_whole}");
}
