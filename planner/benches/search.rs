//! `search`: ruin-and-recreate iterations per second against network size
//! (issue 11), on the networks of `common` (30 sinks and 4 UAVs, 200 and
//! 8, 1,000 and 20, 10,000 and 100). Each iteration ruins strings of sinks
//! near a random seed, reinserts them and every unvisited sink at their
//! cheapest positions, and accepts or undoes the result; criterion's
//! "elem/s" is iterations per second. The session starts from the greedy's
//! plan (or the construction, when better), without the first local
//! search, and keeps improving while measured.
//!
//! `cargo bench -p datamule-planner --bench search`

mod common;

use common::network;
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use datamule_planner::{PlanState, Search};

fn iterations(c: &mut Criterion) {
    let mut group = c.benchmark_group("search-iteration");
    group.sample_size(20);
    group.throughput(Throughput::Elements(1));
    for (sinks, uavs) in [(30, 4), (200, 8), (1_000, 20), (10_000, 100)] {
        let s = network(sinks, uavs);
        let state = PlanState::round_start(&s.problem);
        let search = Search { seed: 1, ..Search::default() };
        let mut session = search.session(&s.problem, &state).expect("a valid network");
        session.iterate(20);
        group.bench_function(BenchmarkId::from_parameter(format!("{sinks}x{uavs}")), |b| b.iter(|| session.iterate(1)));
        let (unvisited, z) = session.best_key();
        eprintln!("{sinks}x{uavs}: {} iterations, best Z {z:.1} with {unvisited} unvisited", session.iterations());
    }
    group.finish();
}

criterion_group!(benches, iterations);
criterion_main!(benches);
