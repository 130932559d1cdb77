//! §4.2: cost per UAV and the average over 20 persistent rounds (the
//! paper's "runs" are consecutive rounds, each starting where the last
//! ended) for the three speed distributions.

use super::{
    build, cost_series, num, persistent_rounds, with_uavs, Csv, ExperimentError, Output, Progress, SPEED_CASES,
};
use crate::plot::LineChart;
use datamule_planner::scenario::Scenario;

/// Rounds per case, as in the paper.
pub(super) const ROUNDS: usize = 20;

pub(super) fn run(network: &Scenario, progress: Progress<'_>) -> Result<Output, ExperimentError> {
    let mut out = Output { csv: Csv::new(&["case", "round", "uav", "speed", "cost"]), ..Output::default() };
    out.table.push_str(&format!("{:<11} {:>14} {:>14} {:>14}\n", "case", "mean avg cost", "min avg", "max avg"));
    let total = SPEED_CASES.len() * ROUNDS;
    for (ci, (case, speeds)) in SPEED_CASES.iter().enumerate() {
        let raw = with_uavs(&network.raw, speeds)?;
        let mut sub = |k: usize, _: usize| progress(ci * ROUNDS + k, total);
        let runs = persistent_rounds(ROUNDS, |_| build(raw.clone(), case), &mut sub)?;
        let mut avgs = Vec::new();
        for (k, (p, plan)) in runs.iter().enumerate() {
            for r in &plan.routes {
                let u = &p.uavs[r.uav];
                out.csv.push(vec![
                    case.to_string(),
                    (k + 1).to_string(),
                    u.id.clone(),
                    num(u.speed),
                    num(r.eval.terms.total),
                ]);
            }
            let avg = plan.cost.total / plan.routes.len() as f64;
            out.csv.push(vec![case.to_string(), (k + 1).to_string(), "average".into(), String::new(), num(avg)]);
            avgs.push(avg);
        }
        let mean = avgs.iter().sum::<f64>() / avgs.len() as f64;
        let (lo, hi) = avgs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        out.table.push_str(&format!("{case:<11} {mean:>14.1} {lo:>14.1} {hi:>14.1}\n"));
        let chart = LineChart {
            title: format!(
                "Cost per UAV, {ROUNDS} persistent rounds, {case} speeds ({} m/min)",
                speeds.iter().map(|v| format!("{v}")).collect::<Vec<_>>().join("/")
            ),
            x_label: "round".into(),
            y_label: "cost (Eq. 5 terms of the UAV)".into(),
            series: cost_series(&runs),
            steps: false,
        };
        out.figures.push((format!("speed-distribution-{case}"), chart.render()));
    }
    Ok(out)
}
