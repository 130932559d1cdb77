//! The cooperative heuristic's optimality gap against the exact solver on
//! random small networks (8 sinks, 3 UAVs, 3 bases, paper density and
//! weights, heterogeneous speeds), in both regimes of docs/model.md §4 "Units
//! matter": the paper's weights (alpha = beta = 0.5) and fresh-data weights
//! (alpha = beta = 100).
//!
//! `cargo run --release -p datamule-planner --example gap [instances]`

use datamule_planner::scenario::raw::{
    RawBaseSink, RawBaseSinkRule, RawCost, RawGenerate, RawLinks, RawScenario, RawUav, SinkSinkLinks,
};
use datamule_planner::scenario::Format;
use datamule_planner::{Cooperative, Exact, Local, PlanState, Scenario, Solver};

fn network(seed: u64, weight: f64) -> Scenario {
    let raw = RawScenario {
        name: Some(format!("gap-{seed}")),
        cost: Some(RawCost { alpha: Some(weight), beta: Some(weight), gamma: Some(1.0) }),
        links: Some(RawLinks {
            sink_sink: Some(SinkSinkLinks::Complete.into()),
            base_sink: Some(RawBaseSink::Rule(RawBaseSinkRule { nearest: Some(3), radius: None })),
            extra: Vec::new(),
        }),
        generate: Some(RawGenerate {
            seed,
            sinks: 8,
            bases: 3,
            area: vec![520.0, 520.0],
            energy: Some(vec![1.0, 20.0]),
            revisit: Some(vec![0.0, 5.0]),
        }),
        uav: (0..3)
            .map(|u| RawUav {
                id: format!("U{u}"),
                base: format!("B{}", u + 1),
                speed: [500.0, 600.0, 800.0][u],
                ..RawUav::default()
            })
            .collect(),
        ..RawScenario::default()
    };
    Scenario::from_raw(raw, "", "gap", Format::Json).expect("valid network")
}

fn main() {
    let n: u64 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(200);
    println!("{n} random networks, 8 sinks, 3 UAVs (500/600/800 m/min), 3 bases each linked to 3 nearest sinks");
    println!(
        "{:>12}  {:>12}  {:>10}  {:>10}  {:>10}  {:>9}  {:>12}",
        "alpha = beta", "solver", "mean gap", "median", "max gap", "optimal", "UAVs flown"
    );
    for weight in [0.5, 100.0] {
        let solvers: [&dyn Solver; 2] = [&Cooperative, &Local::default()];
        for solver in solvers {
            let mut gaps = Vec::new();
            let (mut optimal, mut flown_h, mut flown_e) = (0, 0, 0);
            for seed in 0..n {
                let s = network(seed, weight);
                let state = PlanState::round_start(&s.problem);
                let h = solver.solve(&s.problem, &state).expect("solves");
                let e = Exact.solve(&s.problem, &state).expect("solves");
                assert!(h.unvisited.len() >= e.unvisited.len());
                let gap = (h.cost.total - e.cost.total) / e.cost.total;
                assert!(gap >= -1e-9, "{} beat the exact solver on seed {seed}", solver.name());
                if gap < 1e-9 {
                    optimal += 1;
                }
                flown_h += h.routes.iter().filter(|r| !r.collect.is_empty()).count();
                flown_e += e.routes.iter().filter(|r| !r.collect.is_empty()).count();
                gaps.push(gap);
            }
            gaps.sort_by(f64::total_cmp);
            let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
            println!(
                "{:>12}  {:>12}  {:>9.1}%  {:>9.1}%  {:>9.1}%  {:>4}/{:<4}  {:>5.2} / {:.2}",
                weight,
                solver.name(),
                100.0 * mean,
                100.0 * gaps[gaps.len() / 2],
                100.0 * gaps.last().unwrap(),
                optimal,
                n,
                flown_h as f64 / n as f64,
                flown_e as f64 / n as f64
            );
        }
    }
    println!("(UAVs flown: the solver's / exact's, mean per instance)");
}
