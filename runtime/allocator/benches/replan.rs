//! The allocator's own re-plan, without IPC: a picture that flies a plan
//! gets one event (a sink collected, as its readiness says) and plans again
//! (`Picture::plan`: the state, the warm-started solver, the assignments'
//! paths). On the built-in network (30 sinks, 4 UAVs) and the shipped
//! 1,000-sink, 50-UAV one, with each runtime solver.
//!
//! And a round's start, where every UAV gets a new route.
//!
//! `cargo bench -p datamule-allocator --bench replan`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_abi::Header;
use datamule_allocator::Picture;
use datamule_planner::Scenario;
use datamule_planner::SolverName;
use datamule_wire::config::RuntimeConfig;

/// When the re-plans happen, scenario minutes: the round-start plan is
/// under way, so every UAV is planned from its committed prefix.
const NOW: f64 = 2.0;
/// The rounds' length, scenario minutes.
const ROUND: f64 = 60.0;

fn replan(c: &mut Criterion) {
    let mut group = c.benchmark_group("allocator-replan");
    group.sample_size(30);
    for (label, scenario) in networks() {
        let p = &scenario.problem;
        // The default event re-plan (repair and 8 iterations), the repair
        // alone (`replan_iterations = 0`), and the greedy's re-solve.
        let default = RuntimeConfig::default().replan_iterations;
        for (solver, it) in [(SolverName::Search, default), (SolverName::Search, 0), (SolverName::Cooperative, default)]
        {
            let cfg =
                RuntimeConfig { solver, improve_iterations: 0, replan_iterations: it, ..RuntimeConfig::default() };
            if solver == SolverName::Search && it == default {
                // Idle: the background improvement (default iterations),
                // what a readiness arriving meanwhile waits behind.
                let mut pic = fed(p, &RuntimeConfig::default());
                let mut wall = 1_000_000_000u64;
                group.bench_function(BenchmarkId::new("search-background", label), |b| {
                    b.iter(|| {
                        wall += 1_000_000_000;
                        pic.plan(NOW, wall)
                    })
                });
            }
            let mut pic = fed(p, &cfg);
            // Each sample: a sink reports a new readiness (pending data
            // changed; counts that can be true together, or the picture
            // drops it), and the picture re-plans.
            let mut k = 0u64;
            group.bench_function(
                BenchmarkId::new(if it == 0 { "search-repair-only".to_owned() } else { solver.to_string() }, label),
                |b| {
                    b.iter(|| {
                        k += 1;
                        let r = Readiness {
                            header: Header { seq: k, ..Header::default() },
                            sink: (k % p.sinks.len() as u64) as u32,
                            pending: k as u32,
                            buffered: k,
                            produced: k,
                            last_collected_at: -1.0 - k as f64,
                            ..Readiness::default()
                        };
                        pic.on_readiness(&r, 0);
                        let planned = pic.plan(NOW, 2_000_000);
                        assert!(planned.is_some(), "the readiness is taken and re-planned");
                        planned
                    })
                },
            );
        }
    }
    group.finish();
}

/// A round's start: every sink open again and every UAV given a new route,
/// with the shipped scenario's own `[runtime]` (the 1,000-sink one re-plans
/// by repair alone). Each sample starts from a fresh picture flying round
/// 0 (not timed) and times the tick that sees round 1 and its plan.
fn round_start(c: &mut Criterion) {
    let mut group = c.benchmark_group("allocator-round-start");
    group.sample_size(20);
    for (label, scenario) in networks() {
        let p = &scenario.problem;
        let cfg = RuntimeConfig::of(&scenario).expect("valid");
        let cfg = RuntimeConfig { improve_iterations: 0, ..cfg };
        group.bench_function(BenchmarkId::new("search", label), |b| {
            b.iter_batched(
                || fed(p, &cfg),
                |mut pic| {
                    pic.on_tick(ROUND + NOW, 3_000_000);
                    let planned = pic.plan(ROUND + NOW, 3_000_000);
                    assert!(planned.as_ref().is_some_and(|x| x.round == 1 && x.trigger.is_some()), "round 1 planned");
                    (planned, pic)
                },
                criterion::BatchSize::PerIteration,
            )
        });
    }
    group.finish();
}

/// The built-in network and the shipped 1,000-sink, 50-UAV one.
fn networks() -> [(&'static str, Scenario); 2] {
    let big = concat!(env!("CARGO_MANIFEST_DIR"), "/../../scenarios/big-1000x50.toml");
    [
        ("30x4", Scenario::default_scenario()),
        ("1000x50", Scenario::load(std::path::Path::new(big)).expect("the shipped scenario")),
    ]
}

/// A picture that has heard from every UAV, made its round-start plan and
/// had every assignment acknowledged.
fn fed<'a>(p: &'a datamule_planner::Problem, cfg: &RuntimeConfig) -> Picture<'a> {
    let mut pic = Picture::new(p, ROUND, cfg);
    let mut seq = 1;
    for u in 0..p.uavs.len() {
        pic.on_telemetry(&Telemetry::standing(u as u32, seq, p.uavs[u].base as i32), 0);
    }
    pic.on_tick(0.0, 0);
    let first = pic.plan(0.0, 1_000_000).expect("a round start plans");
    for a in &first.sent {
        seq += 1;
        // On plan, before its first leg: re-plans start each UAV where its
        // plan has it (its committed prefix).
        let t = Telemetry {
            epoch: a.epoch,
            path_index: 0,
            stop_index: 0,
            ..Telemetry::standing(a.uav, seq, p.uavs[a.uav as usize].base as i32)
        };
        pic.on_telemetry(&t, 0);
    }
    pic
}

criterion_group!(benches, replan, round_start);
criterion_main!(benches);
