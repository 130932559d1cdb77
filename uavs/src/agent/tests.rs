use super::*;
use datamule_allocator::Picture;
use datamule_planner::scenario::Format;
use datamule_planner::Scenario;
use datamule_wire::clock::mono_ns;
use datamule_wire::config::RuntimeConfig;
use datamule_wire::nodes::node_from_wire;

/// The tiny network with a sparse P: sinks in a chain, each base linked
/// to its 2 nearest, so legs pass over other sinks; `extra` goes into
/// the scenario text (bounds, say).
fn sparse_tiny(extra: &str) -> Scenario {
    let text = include_str!("../../../scenarios/tiny.toml");
    let chain: Vec<String> = (1..8).map(|i| format!("[\"{i}\", \"{}\"]", i + 1)).collect();
    let text =
        text.replace("sink_sink = \"complete\"", &format!("sink_sink = \"none\"\nextra = [{}]", chain.join(", ")));
    let text = text.replace("[links]", &format!("{extra}\n[links]"));
    Scenario::parse(&text, "tiny-sparse", Format::Toml).expect("the sparse variant loads")
}

/// The round-start assignments the allocator's picture makes.
fn assignments(p: &Problem) -> Vec<Assignment> {
    let mut pic = Picture::new(p, 60.0, &RuntimeConfig::default());
    for u in 0..p.uavs.len() {
        pic.on_telemetry(&Telemetry::standing(u as u32, 1, p.uavs[u].base as i32), 0);
    }
    pic.on_tick(0.0, 0);
    pic.plan(0.0, 1_000_000).expect("a round start plans").sent
}

/// The agent under test: it carries plain bytes.
type Uav<'a> = Agent<'a, Vec<u8>>;

fn agent(p: &Problem, u: usize) -> Uav<'_> {
    Agent::new(u, p, Node::Base(p.uavs[u].base), 0.0, UavSaved::default())
}

/// `ag`'s telemetry now, stamped as a process stamps it: a seq that
/// grows (the allocator drops one that does not), the model's time.
fn telemetry(ag: &Uav<'_>) -> Telemetry {
    static SEQ: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(1);
    let seq = SEQ.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    ag.telemetry(Header { sender: ag.u as u32, seq, sim_time: ag.t, mono_ns: mono_ns(), ..Header::default() })
}

/// Fly `a` in ticks of `tick` scenario minutes, every hand-over answered
/// at once; the nodes reached, in order.
fn fly(agent: &mut Uav<'_>, a: &Assignment, tick: f64) -> Vec<Node> {
    agent.assign(a, 0.0, mono_ns());
    agent.trace = Some(Vec::new());
    let mut now = 0.0;
    while !agent.waypoints.is_empty() && now < 10_000.0 {
        now += tick;
        run_to(agent, now);
    }
    agent.trace.take().unwrap_or_default()
}

/// On time to the end, the energy and every arrival the planned ones.
fn assert_flew_as_planned(ag: &Uav<'_>) {
    let c = &ag.saved.conformance;
    assert!(ag.on_time, "UAV {} kept to the plans it was sent", ag.u);
    assert!((c.energy_planned - c.energy_flown).abs() <= 1e-9 * (1.0 + c.energy_flown), "UAV {}", ag.u);
    assert!(c.arrival_deviation.iter().all(|d| d.abs() < 1e-6), "UAV {}: {:?}", ag.u, c.arrival_deviation);
}

/// Run the flight model up to `now`, every hand-over answered at once.
fn run_to(agent: &mut Uav<'_>, now: f64) {
    loop {
        match agent.advance(now) {
            None => break,
            Some(Need::Collect(_)) => agent.collected(true, now),
            Some(Need::Deliver(_)) => agent.delivered(true, now),
        }
    }
}

#[test]
fn readings_on_board_at_a_base_without_a_plan_are_delivered_there() {
    let s = sparse_tiny("");
    let p = &s.problem;
    let mut ag = agent(p, 0);
    assert_eq!(ag.advance(0.5), None, "nothing on board: it stands idle");
    assert_eq!(ag.phase, UavPhase::Idle);
    let reading = |seq| Reading { sink: 0, seq, ..Reading::default() };
    let got =
        vec![Carried { reading: reading(1), payload: vec![7; 8] }, Carried { reading: reading(2), payload: vec![] }];
    ag.took(got, 3);
    assert_eq!((ag.carried_bytes(), ag.refusals()), (8, 3));
    let saved = ag.to_save();
    assert_eq!(saved.carried.iter().map(|c| (c.seq, c.bytes)).collect::<Vec<_>>(), vec![(1, 8), (2, 0)]);
    let base = p.uavs[0].base;
    assert_eq!(ag.advance(1.0), Some(Need::Deliver(base)));
    assert_eq!(ag.phase, UavPhase::Delivering, "not idle while it carries readings");
    // A failed delivery is tried again; a done one leaves it idle.
    ag.delivered(false, 1.0);
    assert_eq!(ag.advance(1.5), Some(Need::Deliver(base)));
    let first = ag.acked(1, 1, 0);
    assert_eq!((first.len(), first[0].reading.seq, ag.carried().len()), (1, 1, 1), "the acked one leaves");
    assert_eq!(ag.acked(5, 0, 1).len(), 1, "no more than it carries");
    ag.delivered(true, 1.5);
    assert_eq!(ag.advance(2.0), None);
    assert_eq!(ag.phase, UavPhase::Idle);
    let saved = ag.to_save();
    assert_eq!((saved.delivered, saved.duplicates, saved.carried.len()), (1, 1, 0));
}

#[test]
fn another_uavs_assignment_is_refused_and_its_arrivals_are_taken_once() {
    let s = sparse_tiny("");
    let p = &s.problem;
    let plans = assignments(p);
    let a = plans.iter().find(|a| a.n_stops > 0).expect("a UAV with a route");
    let mut other = agent(p, (a.uav as usize + 1) % p.uavs.len());
    other.hear(a, 0.0, mono_ns());
    other.take_heard();
    assert_eq!((other.epoch(), other.refusals()), (0, 1), "not its own: refused, not flown");
    let mut ag = agent(p, a.uav as usize);
    ag.hear(a, 0.0, mono_ns());
    assert_eq!(ag.epoch(), 0, "heard, not yet taken");
    ag.take_heard();
    assert_eq!(ag.epoch(), a.epoch);
    run_to(&mut ag, 10_000.0);
    let stops = a.stops().iter().filter(|s| s.action != StopAction::Pass as u32).count();
    let arrived = ag.take_arrivals();
    assert_eq!(arrived.len(), stops, "one arrival per stop that is not a pass");
    assert!(arrived.iter().all(|x| x.deviation.abs() < 1e-6 && x.at.is_finite()), "{arrived:?}");
    assert!(ag.take_arrivals().is_empty(), "taken once");
}

#[test]
fn flies_the_assignment_path_exactly_over_a_sparse_p() {
    let s = sparse_tiny("");
    let p = &s.problem;
    let mut passes = 0;
    for a in assignments(p) {
        let stops: Vec<Node> = a.stops().iter().map(|s| node_from_wire(p, s.node).unwrap()).collect();
        passes += a.stops().iter().filter(|s| s.action == StopAction::Pass as u32).count();
        // Coarse ticks: reaching a node mid-tick carries the rest on.
        let mut ag = agent(p, a.uav as usize);
        let flown = fly(&mut ag, &a, 0.37);
        assert_eq!(flown, stops, "UAV {}: flown path against the assignment's", a.uav);
        let c = &ag.saved.conformance;
        assert!((c.energy_flown - a.planned_energy).abs() <= 1e-9 * (1.0 + a.planned_energy), "UAV {}", a.uav);
        assert!((c.energy_planned - c.energy_flown).abs() <= 1e-9 * (1.0 + c.energy_flown));
        assert!(c.arrival_deviation.iter().all(|d| d.abs() < 1e-9), "UAV {}: {:?}", a.uav, c.arrival_deviation);
        assert_eq!(c.violations, [0; 4]);
    }
    assert!(passes > 0, "a sparse P makes some UAV pass over sinks");
}

#[test]
fn woken_only_at_its_next_events_it_flies_the_plan_exactly() {
    // Transfer times, so holds and service ends are events too.
    let mut s = sparse_tiny("");
    for (k, sink) in s.problem.sinks.iter_mut().enumerate() {
        sink.service = 0.25 * (k % 3) as f64;
    }
    let p = &s.problem;
    let mut waits = 0;
    for a in assignments(p) {
        let stops: Vec<Node> = a.stops().iter().map(|s| node_from_wire(p, s.node).unwrap()).collect();
        let mut ag = agent(p, a.uav as usize);
        ag.assign(&a, 0.0, mono_ns());
        ag.trace = Some(Vec::new());
        run_to(&mut ag, 0.0);
        let mut wakes = 0;
        while let Some(next) = ag.next_event() {
            wakes += 1;
            assert!(wakes <= 4 * stops.len() + 4, "UAV {}: woken {wakes} times for {} stops", a.uav, stops.len());
            assert!(next >= ag.t - 1e-9, "UAV {}: an event in the model's past ({next} < {})", a.uav, ag.t);
            if next > ag.t + 1e-3 {
                // Not late: just short of it (beyond the model's own
                // tolerance on times), nothing is reached or due,
                // and the event is still where it was.
                let reached = ag.trace.as_ref().map_or(0, Vec::len);
                assert_eq!(ag.advance(next - 1e-4), None, "UAV {}: something due before {next}", a.uav);
                assert_eq!(ag.trace.as_ref().map_or(0, Vec::len), reached, "UAV {}: a node before {next}", a.uav);
                let again = ag.next_event().expect("still to come");
                assert!((again - next).abs() < 1e-9, "UAV {}: {again} after {next}", a.uav);
                waits += 1;
            }
            run_to(&mut ag, next);
        }
        assert!(ag.waypoints.is_empty(), "UAV {}: idle with stops left", a.uav);
        assert_eq!(ag.trace.take().unwrap_or_default(), stops, "UAV {}: flown path against the assignment's", a.uav);
        assert_flew_as_planned(&ag);
    }
    assert!(waits > 0, "some event was in the future");
}

#[test]
fn keeps_w_zero_and_says_so_when_it_cannot() {
    let s = sparse_tiny("[bounds]\nmax_wait = 0.0\n");
    let p = &s.problem;
    for a in assignments(p) {
        let mut ag = agent(p, a.uav as usize);
        fly(&mut ag, &a, 0.05);
        assert_eq!(ag.saved.conformance.violations[VIOLATION_WAITING], 0, "UAV {}", a.uav);
    }
    // An assignment that arrives a minute before the data is mature,
    // with W = 0: the UAV collects on arrival, no waiting, and counts
    // the broken bound.
    let mut a = assignments(p).into_iter().find(|a| a.n_collect > 0).expect("someone collects");
    let k = a.stops().iter().position(|s| s.action == StopAction::Collect as u32).unwrap();
    a.path[k].ready_at = a.path[k].arrive + 1.0;
    let mut ag = agent(p, a.uav as usize);
    fly(&mut ag, &a, 0.05);
    assert_eq!(ag.saved.conformance.violations[VIOLATION_WAITING], 1);
    assert!(ag.saved.conformance.arrival_deviation.iter().all(|d| d.abs() < 1e-9));
}

#[test]
fn refuses_a_path_that_leaves_p() {
    let s = sparse_tiny("");
    let p = &s.problem;
    let mut a = assignments(p).into_iter().find(|a| a.n_stops > 2).expect("a route of some length");
    // Skip a node: the hop is no longer a link of P.
    let n = a.n_stops as usize;
    a.path.copy_within(2..n, 1);
    a.n_stops -= 1;
    let mut ag = agent(p, a.uav as usize);
    ag.assign(&a, 0.0, mono_ns());
    assert!(ag.waypoints.is_empty() && ag.saved.dropped_messages == 1 && ag.epoch == 0);
}

#[test]
fn a_battery_short_of_the_next_collection_flies_home_and_says_so() {
    let s = sparse_tiny("");
    let mut p = s.problem.clone();
    let a = assignments(&p).into_iter().find(|a| a.n_collect > 0).expect("someone collects");
    let u = a.uav as usize;
    // Enough to fly home from the base, not to go collecting.
    p.uavs[u].battery = Some(1.0);
    let mut ag = agent(&p, u);
    let flown = fly(&mut ag, &a, 0.1);
    assert_eq!(ag.saved.conformance.violations[VIOLATION_BATTERY], 1);
    assert!(ag.waypoints.is_empty(), "it ends its way home");
    assert!(matches!(ag.at, Some(Node::Base(_))), "at a base: {flown:?}");
    assert_eq!(ag.done, 0, "nothing collected");
}

#[test]
fn a_replan_in_flight_joins_the_committed_prefix_and_flies_exactly_as_planned() {
    // Fresh data weighted heavily: every UAV flies.
    let s = Scenario::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../scenarios/paper-random-fresh.toml"
    )))
    .expect("the shipped scenario loads");
    let p = &s.problem;
    // A long dispatch lead (20 scenario minutes): the prefix runs through
    // several collections and the landing, and the new route leaves the
    // base when the plan says.
    let cfg = RuntimeConfig {
        uav_silence_ms: 1_000,
        resend_margin: 1.0,
        dispatch_lead_ms: 2_000.0,
        ..RuntimeConfig::default()
    };
    let mut pic = Picture::new(p, 60.0, &cfg);
    let mut agents: Vec<Uav<'_>> = (0..p.uavs.len()).map(|u| agent(p, u)).collect();
    for ag in &mut agents {
        pic.on_telemetry(&telemetry(ag), 0);
    }
    pic.on_tick(0.0, 0);
    let first = pic.plan(0.0, 1_000_000).expect("a round start plans").sent;
    for a in &first {
        agents[a.uav as usize].assign(a, 0.0, mono_ns());
    }
    // Fly until every route is under way, reporting as a UAV does.
    let tick = 0.37;
    let mid = first.iter().filter_map(|a| a.stops().first().map(|s| s.arrive)).fold(0.0, f64::max) + 0.5;
    let mut now = 0.0;
    while now < mid {
        now += tick;
        for ag in &mut agents {
            run_to(ag, now);
        }
    }
    let wall = 2_000_000_000;
    for ag in agents.iter_mut().skip(1) {
        let t = telemetry(ag);
        assert!(t.path_index >= 0 || ag.waypoints.is_empty(), "UAV {} flies its plan on time", ag.u);
        pic.on_telemetry(&t, wall);
    }
    // UAV 0 falls silent: its sinks go to the others, whose routes are
    // repaired from where their plans have them.
    pic.on_tick(now, wall);
    let again = pic.plan(now, wall).expect("a lost UAV re-plans").sent;
    assert!(again.iter().any(|a| a.n_prefix > 0), "a re-plan in flight keeps a committed prefix");
    for a in &again {
        agents[a.uav as usize].assign(a, now, mono_ns());
        assert_eq!(agents[a.uav as usize].epoch, a.epoch, "UAV {} takes it", a.uav);
    }
    while agents.iter().skip(1).any(|ag| !ag.waypoints.is_empty()) && now < 10_000.0 {
        now += tick;
        for ag in agents.iter_mut().skip(1) {
            run_to(ag, now);
        }
    }
    for ag in agents.iter().skip(1) {
        assert_flew_as_planned(ag);
    }
}

#[test]
fn a_prefix_from_an_epoch_it_missed_is_joined_at_the_stop_it_is_at() {
    let s = sparse_tiny("");
    let p = &s.problem;
    let a = assignments(p).into_iter().max_by_key(|a| a.n_stops).expect("some route");
    let mut ag = agent(p, a.uav as usize);
    ag.assign(&a, 0.0, mono_ns());
    ag.trace = Some(Vec::new());
    // Fly until two stops are behind it.
    let mut now = 0.0;
    while ag.waypoints.front().and_then(|w| w.index).is_some_and(|i| i < 2) {
        now += 0.05;
        run_to(&mut ag, now);
    }
    let j = ag.waypoints.front().and_then(|w| w.index).expect("on its path") as usize;
    assert!(ag.on_time && j + 1 < a.n_stops as usize, "under way on time, stop {j}");
    // The allocator made epoch +1 (never heard) and then +2, whose
    // prefix is copied from +1: the stops from one it has passed on.
    let mut c = Assignment { epoch: a.epoch + 2, commit_from: a.epoch + 1, ..a };
    let rest = &a.stops()[j - 1..];
    c.path[..rest.len()].copy_from_slice(rest);
    c.n_stops = rest.len() as u32;
    c.n_prefix = rest.len() as u32;
    c.prefix_from = 7;
    ag.assign(&c, now, mono_ns());
    assert_eq!(ag.epoch, c.epoch, "it takes the plan");
    assert_eq!(ag.waypoints.front().and_then(|w| w.index), Some(1), "joined at the stop it flies to");
    while !ag.waypoints.is_empty() && now < 10_000.0 {
        now += 0.05;
        run_to(&mut ag, now);
    }
    let flown = ag.trace.take().unwrap_or_default();
    let planned: Vec<Node> = a.stops().iter().map(|s| node_from_wire(p, s.node).unwrap()).collect();
    assert_eq!(flown, planned, "the path as first planned, nothing flown twice");
    assert_flew_as_planned(&ag);
}

#[test]
fn a_route_caught_by_the_next_round_lands_before_the_new_rounds_collections() {
    // One UAV for the network: a new round's sinks would be cheapest
    // collected on the way, before it lands.
    let text = include_str!("../../../scenarios/paper-random-fresh.toml");
    let one = &text[..text.match_indices("[[uav]]").nth(1).map_or(text.len(), |(i, _)| i)];
    let s = Scenario::parse(one, "fresh-one-uav", Format::Toml).expect("the one-UAV variant loads");
    assert_eq!(s.problem.uavs.len(), 1);
    let p = &s.problem;
    let cfg = RuntimeConfig { uav_silence_ms: 1_000_000, resend_margin: 1.0, ..RuntimeConfig::default() };
    // The round ends in the middle of the longest route: between its
    // second collection and its landing (a round's first plan is the same
    // whatever its length).
    let longest = assignments(p).into_iter().max_by_key(|a| a.n_collect).expect("some route");
    assert!(longest.n_collect >= 3, "a route of several collections");
    let second = longest.stops().iter().filter(|s| s.action == StopAction::Collect as u32).nth(1).unwrap();
    let land = longest.stops().last().unwrap().arrive;
    let round = 0.5 * (second.departure() + land);
    let mut pic = Picture::new(p, round, &cfg);
    let mut agents: Vec<Uav<'_>> = (0..p.uavs.len()).map(|u| agent(p, u)).collect();
    for ag in &mut agents {
        pic.on_telemetry(&telemetry(ag), 0);
    }
    pic.on_tick(0.0, 0);
    // (Each assignment is read at the wall time it was sent, on the test's
    // clock: the dispatch lead stays the configured one.)
    for a in pic.plan(0.0, 1_000_000).expect("a round start plans").sent {
        agents[a.uav as usize].assign(&a, 0.0, mono_ns());
        agents[a.uav as usize].epoch_recv_ns = 1_000_000;
    }
    // Fly, reporting as a UAV does, answering every hand-over at once and
    // taking each new plan; what each UAV does, in order.
    let tick = 0.37;
    let mut now = 0.0;
    let mut wall = 1_000_000;
    let mut done: Vec<Vec<Need>> = vec![Vec::new(); agents.len()];
    let mut at_boundary: Vec<Vec<usize>> = Vec::new();
    while now < 2.5 * round + 200.0 {
        now += tick;
        wall += 37_000_000;
        for (u, ag) in agents.iter_mut().enumerate() {
            while let Some(need) = ag.advance(now) {
                match need {
                    Need::Collect(_) => ag.collected(true, now),
                    Need::Deliver(_) => ag.delivered(true, now),
                }
                done[u].push(need);
            }
            pic.on_telemetry(&telemetry(ag), wall);
        }
        if at_boundary.is_empty() && now >= round {
            // Under way in round 0: the collections still to do before it lands.
            at_boundary = agents
                .iter()
                .map(|ag| {
                    let to_land = ag.waypoints.iter().take_while(|w| w.action != StopAction::Land);
                    let left: Vec<usize> = to_land
                        .filter_map(|w| match (w.action, w.node) {
                            (StopAction::Collect, Node::Sink(s)) => Some(s),
                            _ => None,
                        })
                        .collect();
                    if ag.at.is_some_and(|n| matches!(n, Node::Base(_))) {
                        Vec::new()
                    } else {
                        left
                    }
                })
                .collect();
            done.iter_mut().for_each(Vec::clear);
        }
        pic.on_tick(now, wall);
        if let Some(planned) = pic.plan(now, wall) {
            for a in &planned.sent {
                agents[a.uav as usize].assign(a, now, mono_ns());
                agents[a.uav as usize].epoch_recv_ns = wall;
            }
        }
    }
    // No more plans: each finishes the path it has.
    while agents.iter().any(|ag| !ag.waypoints.is_empty()) && now < 100_000.0 {
        now += tick;
        for ag in &mut agents {
            run_to(ag, now);
        }
    }
    let caught: Vec<usize> = (0..agents.len()).filter(|&u| !at_boundary[u].is_empty()).collect();
    assert!(caught.contains(&(longest.uav as usize)), "the longest route is under way at the round's end");
    for &u in &caught {
        // Its next hand-overs: the rest of its round-0 route, then it lands.
        let first_delivery = done[u].iter().position(|n| matches!(n, Need::Deliver(_)));
        let before: Vec<usize> = done[u][..first_delivery.unwrap_or(done[u].len())]
            .iter()
            .filter_map(|n| match n {
                Need::Collect(s) => Some(*s),
                Need::Deliver(_) => None,
            })
            .collect();
        assert!(first_delivery.is_some(), "UAV {u} lands");
        assert_eq!(before, at_boundary[u], "UAV {u} finishes its round-0 route, and only it, before it lands");
    }
    assert!(
        caught.iter().any(|&u| done[u].iter().skip_while(|n| matches!(n, Need::Collect(_))).count() > 1),
        "a UAV caught by the round goes on to collect after landing"
    );
    for ag in &agents {
        assert_flew_as_planned(ag);
    }
}

#[test]
fn the_memory_peak_keeps_the_highest_sample_and_the_most_carried() {
    use datamule_wire::resident::Resident;
    let mut m = datamule_wire::files::uav::MemoryPeak::default();
    let at = |total_kb, anon_kb| Resident { total_kb, anon_kb, shmem_kb: total_kb - anon_kb };
    m.note(at(100.0, 40.0), 10);
    m.note(at(90.0, 60.0), 30);
    m.note(at(120.0, 50.0), 20);
    assert_eq!(m.rss, at(120.0, 50.0), "the highest resident sample, whole");
    assert_eq!((m.anon_peak_kb, m.payload_peak_bytes), (60.0, 30));
}
