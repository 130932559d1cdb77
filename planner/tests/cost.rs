//! The cost model on small cases computed by hand (docs/model.md §3-5).

mod common;

use common::toml;
use datamule_planner::model::Node;
use datamule_planner::{Cooperative, Exact, PlanState, RoundPlan, Solver};

fn plan(text: &str) -> (datamule_planner::Scenario, RoundPlan) {
    let s = toml(text);
    let p = Cooperative.solve(&s.problem, &PlanState::round_start(&s.problem)).unwrap();
    (s, p)
}

fn close(a: f64, b: f64) {
    assert!((a - b).abs() < 1e-9, "{a} != {b}");
}

/// One base at the origin, one sink 500 m east; speed 500 m/min, so the
/// UAV arrives at t = 1 min. `extra` adds sink fields.
fn one_sink(revisit: f64, extra: &str) -> String {
    format!(
        r#"
[cost]
alpha = 0.5
beta = 0.25
gamma = 2.0
[[base]]
id = "B1"
pos = [0.0, 0.0, 0.0]
[[sink]]
id = "7"
pos = [300.0, 400.0, 0.0]
revisit = {revisit}
energy = 3.0
{extra}
[[uav]]
id = "U"
base = "B1"
speed = 500.0
"#
    )
}

#[test]
fn early_arrival_waits_and_pays_alpha() {
    let (_, p) = plan(&one_sink(3.0, ""));
    let c = p.routes[0].eval.terms;
    // Arrives at 1.0, waits 2.0 min: alpha * 2 = 1.0.
    close(p.routes[0].eval.arrivals[0], 1.0);
    close(c.travel, 500.0);
    close(c.wait, 1.0);
    close(c.late, 0.0);
    close(c.transfer, 6.0); // gamma * e = 2 * 3
    close(c.delivery, 500.0); // straight back to B1
    close(c.total, 1007.0);
}

#[test]
fn late_arrival_pays_beta() {
    let (_, p) = plan(&one_sink(0.2, ""));
    let c = p.routes[0].eval.terms;
    // Arrives at 1.0, data ready at 0.2: late 0.8 min, beta * 0.8 = 0.2.
    close(c.wait, 0.0);
    close(c.late, 0.2);
    close(c.total, 500.0 + 0.2 + 6.0 + 500.0);
}

#[test]
fn bounds_turn_penalties_into_constraints() {
    // Late 0.8 min against L = 0.5: no UAV can visit, the UAV stays home.
    let (_, p) = plan(&one_sink(0.2, "max_late = 0.5"));
    assert_eq!(p.unvisited, vec![0]);
    assert!(p.routes[0].collect.is_empty());
    close(p.cost.total, 0.0);
    // Late 0.8 against L = 0.8 exactly: allowed.
    let (_, p) = plan(&one_sink(0.2, "max_late = 0.8"));
    assert!(p.unvisited.is_empty());
    // Waiting 2 min against W = 1: refused; against W = 2: allowed.
    let (_, p) = plan(&one_sink(3.0, "max_wait = 1.0"));
    assert_eq!(p.unvisited, vec![0]);
    let (_, p) = plan(&one_sink(3.0, "max_wait = 2.0"));
    assert!(p.unvisited.is_empty());
}

#[test]
fn service_time_delays_the_next_arrival() {
    let text = r#"
[cost]
alpha = 1.0
beta = 1.0
gamma = 0.0
[[base]]
id = "B1"
pos = [0.0, 0.0, 0.0]
[[sink]]
id = "1"
pos = [100.0, 0.0, 0.0]
revisit = 0.0
service = 2.0
[[sink]]
id = "2"
pos = [200.0, 0.0, 0.0]
revisit = 0.0
[[uav]]
id = "U"
base = "B1"
speed = 100.0
"#;
    let (_, p) = plan(text);
    let r = &p.routes[0];
    assert_eq!(r.collect, vec![0, 1]);
    // Arrive at 1 (late 1), leave at 3, arrive at 4 (late 4).
    close(r.eval.arrivals[0], 1.0);
    close(r.eval.arrivals[1], 4.0);
    close(r.eval.terms.late, 5.0);
    close(r.eval.terms.delivery, 200.0);
}

#[test]
fn delivery_flies_over_a_sink_when_the_last_one_has_no_base_link() {
    // B1 is linked only to sink 1 (its nearest); sink 2 sits 100 m north
    // of sink 1. Collect 1 then 2, deliver 2 -> 1 -> B1.
    let text = r#"
[cost]
alpha = 0.0
beta = 0.0
gamma = 1.0
[links]
sink_sink = "complete"
base_sink = { nearest = 1 }
[[base]]
id = "B1"
pos = [0.0, 0.0, 0.0]
[[sink]]
id = "1"
pos = [100.0, 0.0, 0.0]
energy = 1.0
[[sink]]
id = "2"
pos = [100.0, 100.0, 0.0]
energy = 1.0
[[uav]]
id = "U"
base = "B1"
speed = 100.0
"#;
    let (s, p) = plan(text);
    let r = &p.routes[0];
    assert_eq!(r.collect, vec![0, 1]);
    let d = r.delivery.as_ref().unwrap();
    assert_eq!(d.via, vec![0]);
    close(r.eval.terms.travel, 200.0);
    close(r.eval.terms.delivery, 200.0);
    close(r.eval.terms.transfer, 2.0);
    close(p.cost.total, 402.0);
    // Distance from B1 to sink 2 over P is through sink 1.
    close(s.problem.dist(Node::Base(0), Node::Sink(1)), 200.0);
}

#[test]
fn a_uav_with_nothing_to_collect_stays_home_at_no_cost() {
    let text = r#"
[[base]]
id = "B1"
pos = [0.0, 0.0, 0.0]
[[base]]
id = "B2"
pos = [5000.0, 0.0, 0.0]
[[sink]]
id = "1"
pos = [10.0, 0.0, 0.0]
[[uav]]
id = "Near"
base = "B1"
speed = 100.0
[[uav]]
id = "Far"
base = "B2"
speed = 100.0
"#;
    let (_, p) = plan(text);
    assert_eq!(p.routes[0].collect, vec![0]);
    let far = &p.routes[1];
    assert!(far.collect.is_empty() && far.delivery.is_none());
    assert_eq!(far.eval.end, Node::Base(1));
    close(far.eval.terms.total, 0.0);
}

#[test]
fn capacity_sends_the_second_uav_elsewhere() {
    // Both UAVs start at B2 and collect next to B1, which takes one UAV:
    // the cheaper delivery (from sink 1, 100 m) gets it, the other (from
    // sink 2, 150 m) flies back to B2 (850 m).
    let text = r#"
[cost]
gamma = 0.0
[[base]]
id = "B1"
pos = [0.0, 0.0, 0.0]
capacity = 1
[[base]]
id = "B2"
pos = [1000.0, 0.0, 0.0]
[[sink]]
id = "1"
pos = [100.0, 0.0, 0.0]
[[sink]]
id = "2"
pos = [150.0, 0.0, 0.0]
[[uav]]
id = "A"
base = "B2"
speed = 100.0
[[uav]]
id = "B"
base = "B2"
speed = 100.0
"#;
    let (_, p) = plan(text);
    // Equal costs to sink 2: the lower UAV index (A) wins it, B takes 1.
    assert_eq!(p.routes[0].collect, vec![1]);
    assert_eq!(p.routes[1].collect, vec![0]);
    let ends: Vec<Node> = p.routes.iter().map(|r| r.eval.end).collect();
    assert_eq!(ends, vec![Node::Base(1), Node::Base(0)]);
    close(p.cost.delivery, 950.0);
}

#[test]
fn battery_limits_what_a_uav_collects() {
    // Sinks at 100 m and 300 m east. 700 m of battery allows B1 -> 1 -> 2
    // (300 m) plus the way back (300 m); 500 m allows only sink 1.
    let text = |battery: f64| {
        format!(
            r#"
[[base]]
id = "B1"
pos = [0.0, 0.0, 0.0]
[[sink]]
id = "1"
pos = [100.0, 0.0, 0.0]
[[sink]]
id = "2"
pos = [300.0, 0.0, 0.0]
[[uav]]
id = "U"
base = "B1"
speed = 100.0
battery = {battery}
"#
        )
    };
    let (_, p) = plan(&text(700.0));
    assert!(p.unvisited.is_empty());
    let (_, p) = plan(&text(500.0));
    assert_eq!(p.routes[0].collect, vec![0]);
    assert_eq!(p.unvisited, vec![1]);
    assert!(p.is_feasible());
}

#[test]
fn delivery_bottleneck_cooperative_gives_up_sinks_exact_does_not() {
    // Regression: two bases hang off the same sink (nearest = 1), so two
    // UAVs cannot both deliver through it. The greedy gives up the sinks it
    // cannot bring home and says so; the exact solver has one UAV collect
    // everything.
    let text = r#"
[links]
base_sink = { nearest = 1 }
[generate]
seed = 4390396245956695987
sinks = 4
bases = 2
area = [1000.0, 1000.0]
[[uav]]
id = "U1"
base = "B1"
speed = 200.0
[[uav]]
id = "U2"
base = "B2"
speed = 200.0
"#;
    let s = toml(text);
    let state = PlanState::round_start(&s.problem);
    let greedy = Cooperative.solve(&s.problem, &state).unwrap();
    let exact = Exact.solve(&s.problem, &state).unwrap();
    assert!(!greedy.unvisited.is_empty());
    assert_eq!(greedy.unvisited, greedy.undeliverable);
    assert!(exact.unvisited.is_empty());
    assert!(greedy.is_feasible() && exact.is_feasible());
}
