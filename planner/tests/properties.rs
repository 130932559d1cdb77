//! Property tests of the planner's invariants on random scenarios.

mod common;

use std::collections::HashSet;

use common::{build, generated};
use datamule_planner::cost::EPS;
use datamule_planner::model::Node;
use datamule_planner::plan_json::PlanJson;
use datamule_planner::scenario::raw::{RawBounds, RawScenario};
use datamule_planner::{Cooperative, Exact, Local, PlanState, Problem, RoundPlan, Solver};
use proptest::prelude::*;

fn config() -> ProptestConfig {
    ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() }
}

/// Small random networks: up to 8 sinks and 3 UAVs, so the exact solver
/// can check them; heterogeneous speeds; sparse or complete base links.
fn small() -> impl Strategy<Value = RawScenario> {
    small_with(prop_oneof![Just(None), (1i64..=3).prop_map(Some)].boxed())
}

/// Small networks where every base is linked to every sink, so no delivery
/// needs an intermediate sink.
fn small_direct() -> impl Strategy<Value = RawScenario> {
    small_with(Just(None).boxed())
}

fn small_with(nearest: BoxedStrategy<Option<i64>>) -> impl Strategy<Value = RawScenario> {
    (any::<u64>(), 1i64..=8, 1i64..=3, 1usize..=3, nearest, prop::collection::vec(200.0f64..900.0, 3)).prop_map(
        |(seed, sinks, bases, uavs, nearest, speeds)| {
            generated(seed, sinks, bases, uavs.min(bases as usize), nearest, &speeds)
        },
    )
}

fn with_bounds(mut raw: RawScenario, max_wait: Option<f64>, max_late: Option<f64>) -> RawScenario {
    raw.bounds = Some(RawBounds { max_wait, max_late });
    raw
}

fn solve(solver: &dyn Solver, p: &Problem) -> RoundPlan {
    solver.solve(p, &PlanState::round_start(p)).expect("solves")
}

/// Invariants every plan from a round start must satisfy.
fn check_plan(p: &Problem, plan: &RoundPlan) {
    let mut seen = HashSet::new();
    for r in &plan.routes {
        for &s in &r.collect {
            assert!(seen.insert(s), "sink {} visited twice", p.sinks[s].id);
        }
    }
    let mut inter = HashSet::new();
    for r in &plan.routes {
        if let Some(d) = &r.delivery {
            for &s in &d.via {
                assert!(inter.insert(s), "sink {} is an intermediate of two delivery paths", p.sinks[s].id);
            }
        }
    }
    let mut ends = vec![0usize; p.bases.len()];
    for r in &plan.routes {
        let Node::Base(b) = r.eval.end else { panic!("route does not end at a base") };
        ends[b] += 1;
        if r.collect.is_empty() {
            assert_eq!(r.eval.end, r.start, "an idle UAV stays at its base");
            assert_eq!(r.eval.terms.total, 0.0);
        }
    }
    for (b, &n) in ends.iter().enumerate() {
        assert!(
            n <= p.bases[b].capacity,
            "base {} ends {} UAVs over capacity {}",
            p.bases[b].id,
            n,
            p.bases[b].capacity
        );
    }
    assert!(plan.is_feasible(), "{:?}", plan.routes.iter().map(|r| &r.eval.violations).collect::<Vec<_>>());
    assert_eq!(plan.unvisited.len() + seen.len(), p.sinks.len());
}

/// Recompute every route's terms from the plan JSON alone, by Eq. 1-5.
fn recompute(p: &Problem, json: &PlanJson) {
    let node = |id: &str| p.base_index(id).map(Node::Base).or_else(|| p.sink_index(id).map(Node::Sink)).unwrap();
    let w = p.weights;
    let mut total = 0.0;
    for r in &json.rounds[0].routes {
        let u = &p.uavs[p.uav_index(&r.uav).unwrap()];
        let (mut at, mut t) = (node(&r.start), 0.0);
        let (mut travel, mut wait, mut late, mut transfer) = (0.0, 0.0, 0.0, 0.0);
        for (i, id) in r.collect.iter().enumerate() {
            let s = p.sink_index(id).unwrap();
            let d = p.dist(at, Node::Sink(s));
            travel += u.energy_per_m * d;
            t += d / u.speed;
            assert!((t - r.arrivals[i]).abs() < 1e-9);
            let sink = &p.sinks[s];
            wait += w.alpha * (sink.revisit - t).max(0.0);
            late += w.beta * (t - sink.revisit).max(0.0);
            transfer += w.gamma * sink.energy;
            t = t.max(sink.revisit) + sink.service;
            at = Node::Sink(s);
        }
        let mut delivery = 0.0;
        let mut hops: Vec<Node> = vec![at];
        hops.extend(r.deliver_via.iter().map(|id| node(id)));
        hops.push(node(&r.end));
        if r.end != r.start || !r.collect.is_empty() {
            for h in hops.windows(2) {
                // Each hop of a delivery path is a link of P: its length is
                // the Euclidean distance.
                delivery += u.energy_per_m * (p.pos(h[0]) - p.pos(h[1])).norm();
            }
        }
        let sum = travel + wait + late + transfer + delivery;
        for (got, want) in [
            (r.cost.travel, travel),
            (r.cost.wait, wait),
            (r.cost.late, late),
            (r.cost.transfer, transfer),
            (r.cost.delivery, delivery),
            (r.cost.total, sum),
        ] {
            assert!((got - want).abs() < 1e-6 * (1.0 + want.abs()), "{}: reported {got}, recomputed {want}", r.uav);
        }
        total += sum;
    }
    assert!((json.rounds[0].cost.total - total).abs() < 1e-6 * (1.0 + total));
}

/// Unvisited sinks never rise as the late bound L grows (data ready at
/// once), and never fall as the maturity time T grows with no waiting.
fn check_monotone(solver: &dyn Solver, raw: &RawScenario) -> Result<(), TestCaseError> {
    let unvisited = |revisit: f64, max_wait: Option<f64>, max_late: Option<f64>| {
        let mut r = raw.clone();
        r.generate.as_mut().unwrap().revisit = Some(vec![revisit, revisit]);
        solve(solver, &build(with_bounds(r, max_wait, max_late)).problem).unvisited.len()
    };
    let mut last = usize::MAX;
    for l in [0.0, 0.5, 1.0, 2.0, 4.0, 8.0, 1e6] {
        let n = unvisited(0.0, None, Some(l));
        prop_assert!(n <= last, "{}: L = {l}: {n} unvisited, more than {last} at a smaller L", solver.name());
        last = n;
    }
    let mut last = 0;
    for t in [0.0, 0.3, 0.5, 0.7, 1.0, 2.0] {
        let n = unvisited(t, Some(0.0), None);
        prop_assert!(n >= last, "{}: T = {t}: {n} unvisited, fewer than {last} at a smaller T", solver.name());
        last = n;
    }
    Ok(())
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn plans_hold_the_model_constraints(raw in small()) {
        let s = build(raw);
        for solver in [&Cooperative as &dyn Solver, &Exact] {
            let plan = solve(solver, &s.problem);
            check_plan(&s.problem, &plan);
            // Unbounded and reachable: the exact solver visits every sink;
            // the cooperative one leaves only sinks it had to give up for
            // want of a free delivery path (see `delivery_bottlenecks...`).
            match solver.name() {
                "exact" => prop_assert!(plan.unvisited.is_empty(), "exact left {:?}", plan.unvisited),
                _ => prop_assert_eq!(&plan.unvisited, &plan.undeliverable),
            }
            recompute(&s.problem, &PlanJson::new(&s.problem, solver.name(), &[plan], None, 0));
        }
    }

    #[test]
    fn cooperative_is_never_better_than_exact(raw in small(), late in prop_oneof![Just(None), (0.0f64..3.0).prop_map(Some)]) {
        let s = build(with_bounds(raw, None, late));
        let greedy = solve(&Cooperative, &s.problem);
        let exact = solve(&Exact, &s.problem);
        check_plan(&s.problem, &greedy);
        check_plan(&s.problem, &exact);
        let (g, e) = (greedy.key(), exact.key());
        prop_assert!(g.0 > e.0 || (g.0 == e.0 && g.1 >= e.1 - EPS), "cooperative {g:?} beats exact {e:?}");
    }

    #[test]
    fn local_search_is_between_cooperative_and_exact(raw in small(), late in prop_oneof![Just(None), (0.0f64..3.0).prop_map(Some)]) {
        let s = build(with_bounds(raw, None, late));
        let greedy = solve(&Cooperative, &s.problem).key();
        let local_plan = solve(&Local::default(), &s.problem);
        check_plan(&s.problem, &local_plan);
        let (l, e) = (local_plan.key(), solve(&Exact, &s.problem).key());
        prop_assert!(l.0 < greedy.0 || (l.0 == greedy.0 && l.1 <= greedy.1 + EPS), "local {l:?} worse than cooperative {greedy:?}");
        prop_assert!(l.0 > e.0 || (l.0 == e.0 && l.1 >= e.1 - EPS), "local {l:?} beats exact {e:?}");
    }

    #[test]
    fn plans_are_deterministic(seed in any::<u64>(), n in 1i64..200) {
        let raw = generated(seed, n, 5, 4, Some(3), &[500.0, 600.0, 700.0, 800.0]);
        let a = solve(&Cooperative, &build(raw.clone()).problem);
        let b = solve(&Cooperative, &build(raw).problem);
        prop_assert_eq!(a, b);
    }

    #[test]
    fn exact_unvisited_is_monotone_in_the_bounds(raw in small()) {
        check_monotone(&Exact, &raw)?;
    }

    #[test]
    fn cooperative_visits_everything_when_bases_link_every_sink(raw in small_direct()) {
        let s = build(raw);
        let plan = solve(&Cooperative, &s.problem);
        prop_assert!(plan.unvisited.is_empty(), "left {:?}", plan.unvisited);
    }

    #[test]
    fn cooperative_unvisited_is_monotone_in_the_bounds(raw in small_direct()) {
        check_monotone(&Cooperative, &raw)?;
    }
}
