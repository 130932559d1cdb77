//! The experiments' trends as properties on several seeded networks of the
//! paper's kind (30 sinks and 5 bases in 1 km^2, bases linked to their 3
//! nearest sinks), and their CSV columns.

use datamule_planner::scenario::Format;
use datamule_planner::Scenario;
use datamule_report::experiments::{self, Output};

fn network(seed: u64) -> Scenario {
    let text = datamule_planner::scenario::DEFAULT_SCENARIO.replace("seed = 1912", &format!("seed = {seed}"));
    Scenario::parse(&text, "seeded.toml", Format::Toml).unwrap()
}

fn run(name: &str, seed: u64) -> Output {
    let mut calls = 0;
    let out = experiments::run(name, &network(seed), &mut |done, total| {
        assert!(done <= total);
        calls += 1;
    })
    .unwrap();
    assert!(calls > 0, "{name} reports progress");
    out
}

fn counts(out: &Output) -> Vec<(f64, usize)> {
    assert_eq!(out.csv.header, vec!["threshold_min", "unvisited"]);
    let text = out.csv.to_text();
    assert!(text.starts_with("threshold_min,unvisited\n"));
    out.csv.rows.iter().map(|r| (r[0].parse().unwrap(), r[1].parse().unwrap())).collect()
}

const SEEDS: [u64; 5] = [1912, 1, 2, 3, 4];

#[test]
fn unvisited_falls_as_the_late_threshold_grows() {
    // The paper says unvisited "does never increase" as L grows. That holds
    // for the exact solver (tests/properties.rs) and on the default network
    // for the greedy; on other networks the greedy may rise by a sink at a
    // point (seed 3, below), so there the test bounds the rise.
    for seed in SEEDS {
        let c = counts(&run("late-threshold", seed));
        assert_eq!(c.first().unwrap().0, 0.0);
        assert_eq!(c.last().unwrap().1, 0, "seed {seed}: the sweep ends where every sink is visited");
        let slack = if seed == 1912 { 0 } else { 1 };
        let mut best = usize::MAX;
        for w in c.windows(2) {
            assert!(w[1].0 > w[0].0);
            best = best.min(w[0].1);
            assert!(w[1].1 <= best + slack, "seed {seed}: L = {}: {} unvisited, {best} at a smaller L", w[1].0, w[1].1);
        }
    }
}

#[test]
fn the_greedy_is_not_monotone_in_the_late_threshold_everywhere() {
    // Regression: seed 3, L = 2.35 -> 2.4 min: 0 -> 1 unvisited. A change
    // to the heuristic that removes this is welcome; update docs/experiments.md.
    let c = counts(&run("late-threshold", 3));
    let at = |l: f64| c.iter().find(|(t, _)| (t - l).abs() < 1e-9).map(|&(_, n)| n);
    assert_eq!((at(2.35), at(2.4)), (Some(0), Some(1)));
}

#[test]
fn unvisited_never_falls_as_the_waiting_threshold_grows() {
    for seed in SEEDS {
        let c = counts(&run("waiting-threshold", seed));
        assert_eq!(c.first().unwrap(), &(0.0, 0), "seed {seed}: at T = 0 every sink can be visited");
        for w in c.windows(2) {
            assert!(w[1].1 >= w[0].1, "seed {seed}: T {} -> {}: unvisited {} -> {}", w[0].0, w[1].0, w[0].1, w[1].1);
        }
        assert_eq!(c.last().unwrap().1, 30, "seed {seed}: the sweep ends where no sink is visited");
    }
}

#[test]
fn persistent_rounds_reach_a_period() {
    for seed in SEEDS {
        let out = run("persistent", seed);
        for case in ["unconstrained", "waiting-0.2min"] {
            let line = out.table.lines().find(|l| l.starts_with(case)).unwrap();
            assert!(line.contains("period "), "seed {seed}: {line}");
            assert!(!line.contains("no period"), "seed {seed}: {line}");
        }
    }
}

#[test]
fn csv_columns_and_figures() {
    let expect = [
        ("paths", vec!["network", "case", "uav", "speed", "source", "collection_path", "returning_path", "cost"], 6),
        ("speed-distribution", vec!["case", "round", "uav", "speed", "cost"], 3),
        ("parameters", vec!["parameter", "round", "value", "uav", "cost"], 4),
        ("persistent", vec!["case", "round", "uav", "start", "collected", "returning_path", "unvisited"], 2),
    ];
    for (name, header, figures) in expect {
        let out = run(name, 1912);
        assert_eq!(out.csv.header, header, "{name}");
        assert!(!out.csv.rows.is_empty());
        assert!(out.csv.rows.iter().all(|r| r.len() == header.len()));
        assert_eq!(out.figures.len(), figures, "{name}");
        assert!(out.figures.iter().all(|(_, svg)| svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>")));
    }
    // 20 rounds x (4 UAVs + average) x 3 cases.
    assert_eq!(run("speed-distribution", 1912).csv.rows.len(), 20 * 5 * 3);
    assert!(matches!(
        experiments::run("nope", &network(1), &mut |_, _| {}),
        Err(experiments::ExperimentError::Unknown(_))
    ));
}
