use super::*;
use datamule_abi::allocator_to_uav::StopAction;
use datamule_abi::uav_to_allocator::UavPhase;
use datamule_abi::{Header, WireNode, MAX_PATH};
use datamule_planner::{Scenario, SolverName};

fn telemetry(u: u32, seq: u64, at: WireNode) -> Telemetry {
    Telemetry::standing(u, seq, at)
}

fn picture<'a>(p: &'a Problem, cfg: RuntimeConfig) -> Picture<'a> {
    let mut pic = Picture::new(p, 10.0, &cfg);
    for u in 0..p.uavs.len() {
        pic.on_telemetry(&telemetry(u as u32, 1, p.uavs[u].base as i32), 0);
    }
    pic
}

/// The shipped network with fresh data weighted heavily: every UAV flies.
fn fresh() -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/paper-random-fresh.toml");
    Scenario::load(std::path::Path::new(path)).expect("the shipped scenario loads")
}

fn collections(a: &Assignment) -> Vec<i32> {
    a.collections().collect()
}

/// Round 0 begins at scenario time 0 and is planned 1 ms later (wall).
fn plan_start(pic: &mut Picture<'_>) -> Planned {
    pic.on_tick(0.0, 0);
    pic.plan(0.0, 1_000_000).expect("a round start plans")
}

/// A picture whose round 0 is planned and acknowledged; what was sent.
fn started<'a>(p: &'a Problem, cfg: RuntimeConfig) -> (Picture<'a>, Vec<Assignment>) {
    let mut pic = picture(p, cfg);
    let first = plan_start(&mut pic).sent;
    acknowledge(&mut pic, p, &first, 2);
    (pic, first)
}

/// Every UAV acknowledges the epoch it was sent, nothing done yet.
fn acknowledge(pic: &mut Picture<'_>, p: &Problem, sent: &[Assignment], seq: u64) {
    for a in sent {
        let mut t = telemetry(a.uav, seq, p.uavs[a.uav as usize].base as i32);
        t.epoch = a.epoch;
        pic.on_telemetry(&t, 1_000);
    }
}

#[test]
fn out_of_range_numbers_never_reach_the_planner() {
    let s = Scenario::default_scenario();
    let p = &s.problem;
    let mut pic = picture(p, RuntimeConfig::default());
    let good = telemetry(0, 1, 0);
    let bad: [fn(&mut Telemetry); 6] = [
        |t| t.leg_remaining_m = f64::INFINITY,
        |t| t.leg_remaining_m = 1e12,
        |t| t.energy_used = -5.0,
        |t| t.at = 10_000,
        |t| t.path_index = -7,
        |t| t.last_collected = 10_000,
    ];
    for (k, spoil) in bad.iter().enumerate() {
        let mut t = Telemetry { header: Header { seq: 10 + k as u64, ..good.header }, ..good };
        spoil(&mut t);
        pic.on_telemetry(&t, 0);
    }
    assert_eq!(pic.dropped(), 6);
    // None of them was taken: a genuine message with a lower sequence
    // number than theirs is still new.
    pic.on_telemetry(&Telemetry { header: Header { seq: 2, ..good.header }, ..good }, 0);
    assert_eq!(pic.dropped(), 6);
    let fine = Readiness { sink: 0, pending: 1, pending_bytes: 256, buffered: 1, produced: 1, ..Readiness::default() };
    let spoilt: [fn(&mut Readiness); 4] =
        [|r| r.pending = 5, |r| r.buffered = 9, |r| r.last_collected_by = 99, |r| r.last_collected_at = f64::NAN];
    for (k, spoil) in spoilt.iter().enumerate() {
        let mut r =
            Readiness { header: Header { seq: 1 + k as u64, ..Header::default() }, last_collected_by: -1, ..fine };
        spoil(&mut r);
        pic.on_readiness(&r, 0);
    }
    assert_eq!(pic.dropped(), 10);
    pic.on_readiness(
        &Readiness {
            header: Header { seq: 9, ..Header::default() },
            last_collected_by: -1,
            last_collected_at: -1.0,
            ..fine
        },
        0,
    );
    assert_eq!(pic.dropped(), 10, "a consistent readiness is taken");
}

#[test]
fn plans_each_sink_once_and_drops_replays_and_nan() {
    for solver in [SolverName::Search, SolverName::Cooperative] {
        let s = Scenario::default_scenario();
        let p = &s.problem;
        let mut pic = picture(p, RuntimeConfig { uav_silence_ms: 1_000, solver, ..RuntimeConfig::default() });
        pic.on_telemetry(&telemetry(0, 1, 0), 0);
        let mut nan = telemetry(1, 5, 1);
        nan.pos[0] = f64::NAN;
        pic.on_telemetry(&nan, 0);
        pic.on_telemetry(&telemetry(99, 9, 0), 0);
        assert_eq!(pic.dropped(), 3);
        let planned = plan_start(&mut pic);
        assert_eq!(planned.sent.len(), p.uavs.len());
        let mut seen = std::collections::HashSet::new();
        for a in &planned.sent {
            for s in a.collections() {
                assert!(seen.insert(s), "sink {s} assigned twice in one epoch");
            }
        }
        assert_eq!(seen.len(), p.sinks.len());
        assert!(pic.plan(0.0, 2_000_000).is_none(), "nothing changed: no re-plan");
        // A UAV silent past its deadline is planned as unable to fly.
        pic.on_tick(0.1, 2_000_000_000);
        let again = pic.plan(0.1, 2_000_000_000).expect("silence re-plans");
        assert!(again.sent.is_empty(), "no UAV alive, nothing to send");
    }
}

#[test]
fn a_replan_sends_only_routes_that_changed() {
    let s = Scenario::default_scenario();
    let p = &s.problem;
    let (mut pic, first) = started(p, RuntimeConfig { uav_silence_ms: 10_000, ..RuntimeConfig::default() });
    assert_eq!(first.len(), p.uavs.len());
    // UAV 0 restarts: it has no assignment any more.
    let mut t = telemetry(0, 1, p.uavs[0].base as i32);
    t.header.incarnation = 1;
    pic.on_telemetry(&t, 2_000);
    let again = pic.plan(0.0, 3_000_000).expect("a restart re-plans").sent;
    let to: Vec<u32> = again.iter().map(|a| a.uav).collect();
    assert_eq!(to, vec![0], "only the restarted UAV needs its route again");
    let before = first.iter().find(|a| a.uav == 0).unwrap();
    assert_eq!(collections(&again[0]), collections(before));
    assert!(again[0].epoch > before.epoch);
}

#[test]
fn a_warm_replan_after_a_uav_is_lost_keeps_the_other_routes() {
    let s = fresh();
    let p = &s.problem;
    // No improvement is worth a change here: what is sent is the repair.
    let cfg = RuntimeConfig { uav_silence_ms: 1_000, resend_margin: 1.0, ..RuntimeConfig::default() };
    let mut pic = picture(p, cfg);
    let first = plan_start(&mut pic).sent;
    let flying = first.iter().filter(|a| a.n_collect > 0).count();
    assert!(flying >= 3, "the network needs several UAVs flying, {flying} do");
    acknowledge(&mut pic, p, &first, 2);
    // UAV 0 falls silent; the others keep talking.
    for a in first.iter().filter(|a| a.uav != 0) {
        let mut t = telemetry(a.uav, 3, p.uavs[a.uav as usize].base as i32);
        t.epoch = a.epoch;
        pic.on_telemetry(&t, 1_500_000_000);
    }
    pic.on_tick(0.0, 1_600_000_000);
    let lost = collections(first.iter().find(|a| a.uav == 0).unwrap());
    let again = pic.plan(0.0, 1_600_000_000).expect("a lost UAV re-plans").sent;
    assert!(again.iter().all(|a| a.uav != 0), "nothing is sent to a UAV presumed dead");
    let mut now_assigned: Vec<i32> = Vec::new();
    for a in &first {
        if a.uav == 0 {
            continue;
        }
        let new = again.iter().find(|b| b.uav == a.uav).map_or_else(|| collections(a), collections);
        // What it flew before is still its route, in order; the lost
        // UAV's sinks may have been added.
        let old = collections(a);
        let mut it = new.iter();
        assert!(old.iter().all(|s| it.any(|x| x == s)), "UAV {}: {old:?} not kept in {new:?}", a.uav);
        now_assigned.extend(new);
    }
    assert!(lost.iter().all(|s| now_assigned.contains(s)), "every sink of the lost UAV is taken over");
}

#[test]
fn assignments_carry_the_path_over_p_and_the_plan_times() {
    // A sparse P: the tiny network's sinks linked in a chain, each base
    // to its 2 nearest, so legs pass over other sinks.
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/tiny.toml"))
        .expect("tiny scenario");
    let chain: Vec<String> = (1..8).map(|i| format!("[\"{i}\", \"{}\"]", i + 1)).collect();
    let sparse =
        text.replace("sink_sink = \"complete\"", &format!("sink_sink = \"none\"\nextra = [{}]", chain.join(", ")));
    let s = Scenario::parse(&sparse, "tiny-sparse", datamule_planner::scenario::Format::Toml)
        .expect("a sparse variant loads");
    let p = &s.problem;
    assert!(!p.metric.is_complete());
    let mut pic = picture(p, RuntimeConfig::default());
    let planned = plan_start(&mut pic);
    let state = pic.state(0.0);
    let mut passes = 0;
    for a in &planned.sent {
        let stops = a.stops();
        let u = a.uav as usize;
        let mut from = Node::Base(p.uavs[u].base);
        let mut energy = 0.0;
        for st in stops {
            let node = node_from_wire(p, st.node).expect("a known node");
            let d = (p.pos(node) - p.pos(from)).norm();
            assert!((d - st.leg_m).abs() < 1e-9, "hop {from:?} -> {node:?}: leg {} m, distance {d}", st.leg_m);
            assert!((p.metric.dist(from, node) - d).abs() < 1e-6, "hop {from:?} -> {node:?} is not a link of P");
            energy += p.uavs[u].energy_per_m * d;
            passes += usize::from(st.action == StopAction::Pass as u32);
            from = node;
        }
        assert!((energy - a.planned_energy).abs() < 1e-6 * (1.0 + energy), "UAV {u}: path energy against the plan's");
        // The collections' planned arrivals are the cost model's.
        let collect: Vec<usize> = a.collections().map(|n| n as usize - p.bases.len()).collect();
        let route = datamule_planner::cost::evaluate_route(p, &state, u, &collect, None);
        let arrivals: Vec<f64> =
            stops.iter().filter(|s| s.action == StopAction::Collect as u32).map(|s| s.arrive).collect();
        assert_eq!(arrivals, route.arrivals, "UAV {u}");
        if !collect.is_empty() {
            assert_eq!(stops.last().map(|s| s.action), Some(StopAction::Land as u32), "UAV {u} lands");
        }
    }
    assert!(passes > 0, "a sparse P makes the UAVs pass over sinks");
}

#[test]
fn a_route_too_long_for_an_assignment_is_cut_and_lands() {
    // One UAV and 400 sinks: its route's path does not fit MAX_PATH.
    let text = "name = \"long\"\n[cost]\nalpha = 0.5\nbeta = 0.5\ngamma = 1.0\n\
                [links]\nsink_sink = \"complete\"\nbase_sink = { nearest = 3 }\n\
                [generate]\nseed = 3\nsinks = 400\nbases = 2\narea = [3000.0, 3000.0]\n\
                energy = [1.0, 5.0]\nrevisit = [0.0, 1.0]\n\
                [[uav]]\nid = \"U\"\nbase = \"B1\"\nspeed = 500.0\n";
    let s = Scenario::parse(text, "long", datamule_planner::scenario::Format::Toml).expect("loads");
    let p = &s.problem;
    for solver in [SolverName::Cooperative, SolverName::Search] {
        let mut pic = picture(p, RuntimeConfig { solver, ..RuntimeConfig::default() });
        let planned = plan_start(&mut pic);
        let a = &planned.sent[0];
        let stops = a.stops();
        assert!(stops.len() <= MAX_PATH && a.n_collect > 100, "{} stops, {} collections", stops.len(), a.n_collect);
        assert_eq!(stops.last().map(|s| s.action), Some(StopAction::Land as u32), "a cut route lands");
        assert!(planned.unvisited > 0, "the cut sinks wait for the next plan");
    }
}

#[test]
fn a_late_uav_caught_by_the_next_round_finishes_its_route_and_lands_first() {
    let s = fresh();
    let p = &s.problem;
    let cfg = RuntimeConfig { uav_silence_ms: 1_000_000, ..RuntimeConfig::default() };
    // Round 0's plan, whatever the round's length; the round ends while
    // the longest route is under way.
    let mut dry = picture(p, cfg.clone());
    dry.on_tick(0.0, 0);
    let a = dry.plan(0.0, 1_000_000).expect("a round start plans").sent.into_iter().max_by_key(|a| a.n_collect);
    let a = a.expect("some route");
    let stops = a.stops();
    let second = (0..stops.len()).filter(|&i| stops[i].action == StopAction::Collect as u32).nth(1);
    let i = second.expect("a route of two collections or more");
    let land = stops.len() - 1;
    let round = stops[i].arrive;
    let mut pic = Picture::new(p, round, &cfg);
    for u in 0..p.uavs.len() {
        pic.on_telemetry(&telemetry(u as u32, 1, p.uavs[u].base as i32), 0);
    }
    let first = plan_start(&mut pic).sent;
    assert_eq!(first.iter().find(|b| b.uav == a.uav), Some(&a), "the same plan");
    acknowledge(&mut pic, p, &first, 2);
    // Off plan (late), it has just left its first collection for the
    // second as round 1 starts, with data on board.
    let now = round + 0.1;
    let t = Telemetry {
        header: Header { seq: 3, sim_time: now, ..Header::default() },
        uav: a.uav,
        at: datamule_abi::NO_NODE,
        leg_from: stops[i - 1].node,
        leg_to: stops[i].node,
        leg_remaining_m: stops[i].leg_m,
        path_index: -1,
        stop_index: i as i32,
        epoch: a.epoch,
        done: 1,
        last_collected: -1,
        carried_bytes: 4096,
        at_time: now,
        busy_until: -1.0,
        ..Telemetry::default()
    };
    pic.on_telemetry(&t, 2_000);
    pic.on_tick(now, 3_000_000);
    let again = pic.plan(now, 3_000_000).expect("a round start re-plans").sent;
    let b = again.iter().find(|b| b.uav == a.uav).expect("its round-1 route is sent");
    // The rest of its round-0 route, through its landing, as planned:
    // nothing of round 1 before it lands.
    assert_eq!((b.commit_from, b.prefix_from, b.n_prefix), (a.epoch, i as u32, (land + 1 - i) as u32));
    assert_eq!(&b.stops()[..land + 1 - i], &stops[i..]);
    // The new route leaves the base after the UAV can have landed there.
    let speed = p.uavs[a.uav as usize].speed;
    let landing = now + stops[i..].iter().map(|s| s.leg_m).sum::<f64>() / speed;
    if let Some(next) = b.stops().get(land + 1 - i) {
        assert!(next.arrive - next.leg_m / speed >= landing - 1e-9, "it leaves before it lands");
    }
}

#[test]
fn a_readiness_that_waited_for_the_fleet_is_not_timed_as_a_replan() {
    let s = Scenario::default_scenario();
    let p = &s.problem;
    let mut pic = Picture::new(p, 60.0, &RuntimeConfig::default());
    let readiness = |seq: u64, at: f64| Readiness {
        header: Header { seq, ..Header::default() },
        sink: 0,
        pending: 1,
        buffered: 1,
        produced: 1,
        last_collected_at: at,
        ..Readiness::default()
    };
    // One UAV heard, a sink's news: the start waits for the others.
    pic.on_telemetry(&telemetry(0, 1, p.uavs[0].base as i32), 0);
    pic.on_readiness(&readiness(1, -1.0), 5);
    pic.on_tick(0.0, 10);
    assert!(pic.plan(0.0, 10).is_none(), "the start waits for every UAV");
    for u in 1..p.uavs.len() {
        pic.on_telemetry(&telemetry(u as u32, 1, p.uavs[u].base as i32), 20);
    }
    let first = pic.plan(0.0, 30).expect("the whole fleet heard: the first plan");
    assert_eq!(first.trigger, None, "the readiness waited for the fleet, not for a re-plan");
    // News after the start is timed from its receipt.
    pic.on_readiness(&readiness(2, 0.5), 40);
    let next = pic.plan(0.6, 50).expect("a sink's news re-plans");
    let t = next.trigger.expect("timed");
    assert_eq!((t.kind, t.received), (TriggerKind::Readiness, 40));
}

#[test]
fn the_clock_s_events_are_timed_from_when_they_were_due() {
    let s = fresh();
    let p = &s.problem;
    let cfg = RuntimeConfig::default();
    let ns_per_min = 1e9 / cfg.time_scale;
    let silence = cfg.uav_silence_ms * 1_000_000;
    let mut pic = picture(p, cfg);
    pic.on_tick(0.0, 0);
    let first = pic.plan(0.0, 0).expect("the first plan");
    assert_eq!(first.trigger, None, "the start answers no event");
    acknowledge(&mut pic, p, &first.sent, 2);
    // Heard at 1 us: the next round (at 10 min) is due before anyone's
    // silence, or the silence first.
    let round_due = (10.0 * ns_per_min) as u64;
    assert_eq!(pic.next_due(0.0, 0), Some(round_due.min(1_000 + silence + 1)));
    // The step that sees round 1 comes half a minute late.
    let late = (0.5 * ns_per_min) as u64;
    pic.on_tick(10.5, round_due + late);
    let next = pic.plan(10.5, round_due + late).expect("a round's start re-plans");
    let t = next.trigger.expect("timed");
    assert_eq!(t.kind, TriggerKind::Clock);
    assert_eq!(t.received, round_due + late);
    assert!(t.published.abs_diff(round_due) <= 1, "due at the round's start: {} vs {round_due}", t.published);
    assert!(!next.sent.is_empty(), "the new round's routes go out");
    assert!(next.sent.iter().all(|a| a.trigger_published_ns == t.published), "each names the event it answers");
    // A UAV silent past its deadline: due when the deadline passed.
    let wall = 1_000 + silence + 5_000_000;
    pic.on_tick(10.6, wall);
    let dead = pic.plan(10.6, wall).expect("the silent fleet re-plans");
    let t = dead.trigger.expect("timed");
    assert_eq!((t.kind, t.received, t.published), (TriggerKind::Clock, wall, 1_000 + silence));
}

#[test]
fn a_repair_only_round_start_flies_last_round_as_it_was_flown() {
    let s = fresh();
    let p = &s.problem;
    let cfg = RuntimeConfig { replan_iterations: 0, improve_iterations: 0, ..RuntimeConfig::default() };
    let mut pic = picture(p, cfg);
    pic.on_tick(0.0, 0);
    let first = pic.plan(0.0, 0).expect("the first plan").sent;
    assert!(first.iter().filter(|a| a.n_collect > 1).count() >= 2, "several UAVs fly several sinks");
    // Each UAV flew its route backwards and landed where it started: the
    // sinks say so (by whom, when), and the UAVs that they are done.
    let mut flown: Vec<(u32, Vec<i32>)> = Vec::new();
    for a in &first {
        let mut order = collections(a);
        order.reverse();
        for (k, &node) in order.iter().enumerate() {
            let Some(Node::Sink(sink)) = node_from_wire(p, node) else { panic!("a collection at a sink") };
            let r = Readiness {
                header: Header { seq: 1, ..Header::default() },
                sink: sink as u32,
                produced: 1,
                last_collected_by: a.uav as i32,
                last_collected_at: 1.0 + 0.01 * k as f64,
                ..Readiness::default()
            };
            pic.on_readiness(&r, 1_000);
        }
        let mut t = telemetry(a.uav, 2, p.uavs[a.uav as usize].base as i32);
        (t.epoch, t.done) = (a.epoch, a.n_collect);
        pic.on_telemetry(&t, 1_000);
        flown.push((a.uav, order));
    }
    pic.on_tick(10.5, 1_000_000_000);
    let next = pic.plan(10.5, 1_000_000_000).expect("round 1 plans").sent;
    for (u, order) in flown.iter().filter(|(_, o)| o.len() > 1) {
        let new = next.iter().find(|a| a.uav == *u).map(collections);
        assert_eq!(new.as_ref(), Some(order), "UAV {u}: round 1 starts from the route it flew");
    }
}

#[test]
fn telemetry_the_plan_already_has_is_not_news_where_an_event_is_the_repair_alone() {
    let s = Scenario::default_scenario();
    let p = &s.problem;
    let cfg = RuntimeConfig { uav_silence_ms: 10_000, replan_iterations: 0, ..RuntimeConfig::default() };
    let mut pic = Picture::new(p, 10.0, &cfg);
    // Each UAV had done 3 collections of an older plan when this one starts.
    for u in 0..p.uavs.len() {
        pic.on_telemetry(&Telemetry { done: 3, ..telemetry(u as u32, 1, p.uavs[u].base as i32) }, 0);
    }
    let first = plan_start(&mut pic).sent;
    let a = *first.iter().find(|a| a.collections().next().is_some()).expect("a UAV collects");
    let u = a.uav;
    let base = p.uavs[u as usize].base as i32;
    let report = |seq: u64, phase: UavPhase, path_index: i32, done: u32, last_collected: i32| Telemetry {
        epoch: a.epoch,
        epoch_recv_ns: 1_100_000,
        phase: phase as u32,
        path_index,
        stop_index: path_index,
        done,
        last_collected,
        ..telemetry(u, seq, base)
    };
    // Its acknowledgement: the count restarts under the new epoch.
    pic.on_telemetry(&report(2, UavPhase::Idle, 0, 0, -1), 1_200_000);
    assert!(pic.plan(0.0, 1_300_000).is_none(), "an acknowledgement is not a collection");
    // It leaves on plan.
    pic.on_telemetry(&report(3, UavPhase::Flying, 0, 0, -1), 1_400_000);
    assert!(pic.plan(0.0, 1_500_000).is_none(), "leaving on plan is what the plan has");
    // With iterations, the same report is a search from the new state.
    let mut searching = Picture::new(p, 10.0, &RuntimeConfig { replan_iterations: 8, ..cfg });
    assert!(searching.restore(&pic.snapshot()));
    searching.on_telemetry(&report(4, UavPhase::Waiting, 0, 0, -1), 1_450_000);
    assert!(searching.plan(0.0, 1_500_000).is_some(), "with iterations an on-plan phase re-plans");
    // Off plan, the same phase is news.
    pic.on_telemetry(&report(4, UavPhase::Waiting, -1, 0, -1), 1_600_000);
    let t = pic.plan(0.0, 1_700_000).expect("off plan: re-planned").trigger.expect("timed");
    assert_eq!((t.kind, t.received), (TriggerKind::Telemetry, 1_600_000));
    // A collection is news, on plan or off.
    let sink = a.collections().next().expect("a collection");
    pic.on_telemetry(&report(5, UavPhase::Flying, 1, 1, sink), 1_800_000);
    let t = pic.plan(0.0, 1_900_000).expect("a collection re-plans").trigger.expect("timed");
    assert_eq!((t.kind, t.received), (TriggerKind::Telemetry, 1_800_000));
}

#[test]
fn a_clock_event_is_answered_by_the_repair_and_refined_at_the_next_step() {
    let s = Scenario::default_scenario();
    let p = &s.problem;
    let (mut pic, _) = started(p, RuntimeConfig { uav_silence_ms: 10_000, ..RuntimeConfig::default() });
    assert_ne!(pic.next_due(0.0, 1_000_000), Some(1_000_000), "the start is not refined");
    // Round 1 begins (rounds of 10 minutes): the repair alone answers it.
    let wall = 2_000_000;
    pic.on_tick(10.5, wall);
    let repaired = pic.plan(10.5, wall).expect("a round start re-plans");
    assert_eq!(repaired.trigger.map(|t| t.kind), Some(TriggerKind::Clock));
    assert!(!repaired.background);
    // Its iterations are due at once, as a background improvement.
    assert_eq!(pic.next_due(10.5, wall), Some(wall), "the refinement is due at once");
    let refined = pic.plan(10.5, wall + 100_000);
    if let Some(r) = &refined {
        assert!(r.background && r.trigger.is_none(), "a refinement is not an event's re-plan");
        assert!(r.z < repaired.z || r.unvisited < repaired.unvisited, "sent only when better");
    }
    assert_ne!(pic.next_due(10.5, wall + 100_000), Some(wall + 100_000), "refined once");
    assert!(pic.plan(10.5, wall + 200_000).is_none(), "nothing more to do");
    // Repair alone, there is nothing to refine.
    let cfg = RuntimeConfig { uav_silence_ms: 10_000, replan_iterations: 0, ..RuntimeConfig::default() };
    let (mut alone, _) = started(p, cfg);
    alone.on_tick(10.5, wall);
    assert!(alone.plan(10.5, wall).is_some());
    assert_ne!(alone.next_due(10.5, wall), Some(wall));
}

#[test]
fn a_seq_pushed_far_ahead_is_refused_and_the_genuine_messages_go_on() {
    let s = Scenario::default_scenario();
    let p = &s.problem;
    let mut pic = picture(p, RuntimeConfig::default());
    pic.on_telemetry(&telemetry(0, 1, 0), 1_000);
    let before = pic.dropped();
    // One telemetry (or readiness) with seq 2^62 would make every later
    // genuine one look old; it is not further ahead than UAV 0 could have
    // sent in the microseconds since its last one.
    pic.on_telemetry(&telemetry(0, 1 << 62, 0), 2_000);
    assert_eq!(pic.dropped(), before + 1, "pushed away: refused");
    pic.on_telemetry(&telemetry(0, 2, 0), 3_000);
    assert_eq!(pic.dropped(), before + 1, "the genuine next one is taken");
    pic.on_telemetry(&telemetry(0, 2, 0), 4_000);
    assert_eq!(pic.dropped(), before + 2, "a repeat is not");
    let ready = |seq| Readiness {
        header: Header { seq, mono_ns: 1_000, ..Header::default() },
        sink: 0,
        oldest_pending_at: f64::NAN,
        ..Readiness::default()
    };
    pic.on_readiness(&ready(1), 1_000);
    pic.on_readiness(&ready(1 << 62), 2_000);
    assert_eq!(pic.dropped(), before + 3, "nor a readiness pushed away");
    pic.on_readiness(&ready(2), 3_000);
    assert_eq!(pic.dropped(), before + 3);
}
