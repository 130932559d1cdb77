//! Cooperative solver time against network size (issue: scale), on the
//! networks of `common`.
//!
//! `cargo bench -p datamule-planner --bench cooperative`

mod common;

use common::network;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use datamule_planner::{Cooperative, PlanState, Solver};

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
