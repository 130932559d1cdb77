//! Planning from a live state rather than a round start (the allocator's
//! API): UAVs in flight or at sinks, time already running, batteries part
//! used, bytes on board, sinks already taken.

mod common;

use common::toml;
use datamule_planner::model::Node;
use datamule_planner::{Cooperative, Exact, Location, PlanState, Solver};

/// A line of sinks east of B1 (at 100, 200, 300 m), B2 at 400 m.
const LINE: &str = r#"
[cost]
alpha = 0.0
beta = 1.0
gamma = 0.0
[[base]]
id = "B1"
pos = [0.0, 0.0, 0.0]
[[base]]
id = "B2"
pos = [400.0, 0.0, 0.0]
[[sink]]
id = "1"
pos = [100.0, 0.0, 0.0]
bytes = 10
[[sink]]
id = "2"
pos = [200.0, 0.0, 0.0]
bytes = 10
[[sink]]
id = "3"
pos = [300.0, 0.0, 0.0]
bytes = 10
[[uav]]
id = "U"
base = "B1"
speed = 100.0
memory = 25
"#;

#[test]
fn in_flight_uav_plans_from_the_end_of_its_leg() {
    let s = toml(LINE);
    let p = &s.problem;
    let mut state = PlanState::round_start(p);
    state.now = 5.0;
    // Flying from sink 1 to sink 2, 50 m to go; sink 1 already collected.
    state.uavs[0].at = Location::Flying { from: Node::Sink(0), to: Node::Sink(1), remaining_m: 50.0 };
    state.uavs[0].carried_bytes = 10;
    state.sinks[0].taken = true;
    for solver in [&Cooperative as &dyn Solver, &Exact] {
        let plan = solver.solve(p, &state).unwrap();
        let r = &plan.routes[0];
        assert_eq!(r.start, Node::Sink(1), "{}", solver.name());
        // Memory 25 B, 10 on board: only one more 10 B sink fits, so it
        // collects sink 2 (at its leg's end) and leaves sink 3.
        assert_eq!(r.collect, vec![1], "{}", solver.name());
        assert_eq!(plan.unvisited, vec![2]);
        // Arrives at 5 + 50/100 = 5.5, ready at 0: late 5.5, beta = 1.
        assert!((r.eval.arrivals[0] - 5.5).abs() < 1e-9);
        assert!((r.eval.terms.late - 5.5).abs() < 1e-9);
        // The rest of the leg is flight energy of this plan.
        assert!((r.eval.terms.travel - 50.0).abs() < 1e-9);
        // Delivers to the nearer base, B1 (200 m) and B2 (200 m) tie: lower id.
        assert_eq!(r.eval.end, Node::Base(0));
    }
}

#[test]
fn battery_left_and_sink_readiness_come_from_the_state() {
    let text = LINE.replace("memory = 25", "battery = 10000.0").replace("alpha = 0.0", "alpha = 1.0");
    let s = toml(&text);
    let p = &s.problem;
    let at_sink_3 = |battery: f64| {
        let mut state = PlanState::round_start(p);
        state.uavs[0].at = Location::Sink(2);
        state.uavs[0].battery_left = Some(battery);
        state.sinks[2].taken = true;
        state.sinks[1].ready_at = 30.0;
        Cooperative.solve(p, &state).unwrap()
    };
    // 310 left: sink 2 (100 m, wait 29 min: cost 129) beats sink 1 (200 m,
    // late 2: 202); then sink 1 (arrive 31) and home to B1: 300 m in all.
    let plan = at_sink_3(310.0);
    let r = &plan.routes[0];
    assert_eq!(r.collect, vec![1, 0]);
    assert!((r.eval.arrivals[0] - 1.0).abs() < 1e-9 && (r.eval.arrivals[1] - 31.0).abs() < 1e-9);
    assert!((r.eval.terms.wait - 29.0).abs() < 1e-9);
    assert_eq!(r.eval.end, Node::Base(0));
    assert!(plan.is_feasible());
    // 250 left: sink 2 and then the nearest base need 300; sink 1 needs 300
    // too. Nothing fits: fly straight to B2 (100 m).
    let plan = at_sink_3(250.0);
    let r = &plan.routes[0];
    assert!(r.collect.is_empty());
    assert_eq!(plan.unvisited, vec![0, 1]);
    assert_eq!(r.eval.end, Node::Base(1));
    assert!(plan.is_feasible());
}

#[test]
fn a_uav_at_a_sink_with_nothing_to_collect_still_delivers() {
    let s = toml(LINE);
    let p = &s.problem;
    let mut state = PlanState::round_start(p);
    for sink in &mut state.sinks {
        sink.taken = true;
    }
    state.uavs[0].at = Location::Sink(2);
    let plan = Cooperative.solve(p, &state).unwrap();
    let r = &plan.routes[0];
    assert!(r.collect.is_empty());
    assert_eq!(r.eval.end, Node::Base(1));
    assert!((r.eval.terms.delivery - 100.0).abs() < 1e-9);
    assert!(plan.unvisited.is_empty());
}
