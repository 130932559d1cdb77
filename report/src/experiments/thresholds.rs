//! §4.4: unvisited sinks against the real-time bounds, with the paper's set-
//! up: 3 UAVs at 800 m/min from B1-B3.
//! - late threshold: data ready at once (r = 0) and lateness bounded by L;
//!   L from 0 until every sink is visited;
//! - waiting threshold: every sink matures at T (r = T) and no waiting is
//!   allowed (W = 0), so a UAV that would arrive before T cannot visit; T
//!   from 0 until no sink is visited.
//!
//! Columns `threshold_min,unvisited`.

use super::{build, with_bounds, with_revisit, with_uavs, Csv, ExperimentError, Output, Progress};
use crate::plot::{LineChart, Series};
use datamule_planner::scenario::raw::RawScenario;
use datamule_planner::scenario::Scenario;
use datamule_planner::solver::{Cooperative, Solver};
use datamule_planner::state::PlanState;

const SPEEDS: [f64; 3] = [800.0; 3];
/// Points per sweep; the step is chosen so the sweep spans its range.
const POINTS: usize = 60;

fn unvisited(raw: RawScenario) -> Result<(usize, f64), ExperimentError> {
    let p = build(raw, "threshold")?;
    let plan = Cooperative.solve(&p, &PlanState::round_start(&p))?;
    let last = plan.routes.iter().filter_map(|r| r.eval.arrivals.last().copied()).fold(0.0, f64::max);
    Ok((plan.unvisited.len(), last))
}

fn sweep(
    name: &str,
    title: &str,
    points: &[f64],
    mut at: impl FnMut(f64) -> Result<usize, ExperimentError>,
    progress: Progress<'_>,
) -> Result<Output, ExperimentError> {
    let mut out = Output { csv: Csv::new(&["threshold_min", "unvisited"]), ..Output::default() };
    let mut series = Series { name: "unvisited".into(), points: Vec::new(), emphasis: false };
    for (i, &t) in points.iter().enumerate() {
        let n = at(t)?;
        out.csv.push(vec![format!("{t:.3}"), n.to_string()]);
        series.points.push((t, n as f64));
        progress(i + 1, points.len());
    }
    out.table.push_str(&format!("{:>14} {:>10}\n", "threshold_min", "unvisited"));
    // The table shows where the count changes, not every point.
    let mut prev = None;
    for (t, n) in &series.points {
        if prev != Some(*n) {
            out.table.push_str(&format!("{t:>14.3} {:>10}\n", *n as usize));
            prev = Some(*n);
        }
    }
    let chart = LineChart {
        title: title.into(),
        x_label: "threshold (min)".into(),
        y_label: "unvisited sinks".into(),
        series: vec![series],
        steps: true,
    };
    out.figures.push((name.to_owned(), chart.render()));
    Ok(out)
}

fn grid(end: f64) -> Vec<f64> {
    let step = crate::plot::nice_step(end / POINTS as f64);
    (0..=((end / step).ceil() as usize)).map(|i| i as f64 * step).collect()
}

pub(super) fn late(network: &Scenario, progress: Progress<'_>) -> Result<Output, ExperimentError> {
    let base = with_revisit(&with_uavs(&network.raw, &SPEEDS)?, 0.0);
    // Unbounded, every visit's lateness is at most the last arrival; from
    // that L on the bound excludes no choice the greedy makes.
    let (_, last) = unvisited(with_bounds(&base, None, None))?;
    let points = grid(last * 1.1);
    sweep(
        "late-threshold",
        "Unvisited sinks against the late threshold L (r = 0, 3 UAVs at 800 m/min)",
        &points,
        |l| Ok(unvisited(with_bounds(&base, None, Some(l)))?.0),
        progress,
    )
}

pub(super) fn waiting(network: &Scenario, progress: Progress<'_>) -> Result<Output, ExperimentError> {
    let base = with_uavs(&network.raw, &SPEEDS)?;
    // Find where nothing is visited any more, doubling from 0.5 min.
    let all = build(base.clone(), "waiting")?.sinks.len();
    let mut end = 0.5;
    while unvisited(with_bounds(&with_revisit(&base, end), Some(0.0), None))?.0 < all && end < 1e4 {
        end *= 2.0;
    }
    let mut points = grid(end);
    for paper in [0.3, 0.5, 0.7] {
        if !points.iter().any(|&p| (p - paper).abs() < 1e-9) {
            points.push(paper);
        }
    }
    points.sort_by(f64::total_cmp);
    sweep(
        "waiting-threshold",
        "Unvisited sinks against the waiting threshold T (r = T, W = 0, 3 UAVs at 800 m/min)",
        &points,
        |t| Ok(unvisited(with_bounds(&with_revisit(&base, t), Some(0.0), None))?.0),
        progress,
    )
}
