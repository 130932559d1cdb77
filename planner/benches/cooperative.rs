//! Cooperative solver time against network size (issue: scale). Networks
//! keep the paper's density (30 sinks per km^2) and complete sink-sink
//! links; 10 bases, each linked to its nearest max(3, uavs / 10) sinks so
//! that every base can hold the UAVs that start there.
//!
//! `cargo bench -p datamule-planner --bench cooperative`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use datamule_planner::scenario::raw::{
    RawBaseSink, RawBaseSinkRule, RawGenerate, RawLinks, RawScenario, RawUav, SinkSinkLinks,
};
use datamule_planner::scenario::Format;
use datamule_planner::{Cooperative, PlanState, Scenario, Solver};

fn network(sinks: i64, uavs: usize) -> Scenario {
    let bases = 10i64;
    let side = 1000.0 * (sinks as f64 / 30.0).sqrt();
    let raw = RawScenario {
        name: Some(format!("bench-{sinks}-{uavs}")),
        links: Some(RawLinks {
            sink_sink: Some(SinkSinkLinks::Complete.into()),
            base_sink: Some(RawBaseSink::Rule(RawBaseSinkRule {
                nearest: Some((uavs as i64 / bases).max(3)),
                radius: None,
            })),
            extra: Vec::new(),
        }),
        generate: Some(RawGenerate {
            seed: 7,
            sinks,
            bases,
            area: vec![side, side],
            energy: Some(vec![1.0, 20.0]),
            revisit: Some(vec![0.0, 5.0]),
        }),
        uav: (0..uavs)
            .map(|u| RawUav {
                id: format!("U{u}"),
                base: format!("B{}", u as i64 % bases + 1),
                speed: 500.0 + 100.0 * (u % 4) as f64,
                ..RawUav::default()
            })
            .collect(),
        ..RawScenario::default()
    };
    Scenario::from_raw(raw, "", "bench", Format::Json).expect("valid bench network")
}

fn cooperative(c: &mut Criterion) {
    let mut group = c.benchmark_group("cooperative");
    group.sample_size(10);
    for (sinks, uavs) in [(30, 4), (1_000, 20), (3_000, 50), (10_000, 100)] {
        let s = network(sinks, uavs);
        let state = PlanState::round_start(&s.problem);
        group.bench_with_input(BenchmarkId::from_parameter(format!("{sinks}x{uavs}")), &s, |b, s| {
            b.iter(|| Cooperative.solve(&s.problem, &state).expect("solves"))
        });
    }
    group.finish();
}

fn load(c: &mut Criterion) {
    // Building the problem (validation, metric) is part of a cold plan.
    let mut group = c.benchmark_group("build");
    group.sample_size(10);
    for (sinks, uavs) in [(1_000, 20), (10_000, 100)] {
        group.bench_function(format!("{sinks}x{uavs}"), |b| b.iter(|| network(sinks, uavs)));
    }
    group.finish();
}

criterion_group!(benches, cooperative, load);
criterion_main!(benches);
