//! §4.3: cost per UAV over 20 persistent rounds while one parameter grows
//! each round: the common speed (+50 m/min from 500; the paper does not say
//! by how much), alpha (+0.05 from 0.5), beta (+0.05 from 0.5), gamma
//! (+0.05 from 1).

use super::{build, cost_series, num, persistent_rounds, with_uavs, Csv, ExperimentError, Output, Progress};
use crate::plot::LineChart;
use datamule_planner::scenario::raw::RawCost;
use datamule_planner::scenario::Scenario;

const ROUNDS: usize = 20;

/// (name, start, step).
const PARAMETERS: [(&str, f64, f64); 4] =
    [("speed", 500.0, 50.0), ("alpha", 0.5, 0.05), ("beta", 0.5, 0.05), ("gamma", 1.0, 0.05)];

pub(super) fn run(network: &Scenario, progress: Progress<'_>) -> Result<Output, ExperimentError> {
    let mut out = Output { csv: Csv::new(&["parameter", "round", "value", "uav", "cost"]), ..Output::default() };
    out.table.push_str(&format!("{:<9} {:>18} {:>18}\n", "parameter", "avg cost round 1", "avg cost round 20"));
    let total = PARAMETERS.len() * ROUNDS;
    for (pi, (name, start, step)) in PARAMETERS.iter().enumerate() {
        let value = |k: usize| start + step * k as f64;
        let problem_at = |k: usize| {
            let v = value(k);
            let speed = if *name == "speed" { v } else { 500.0 };
            let mut raw = with_uavs(&network.raw, &[speed; 4])?;
            let mut cost = raw.cost.clone().unwrap_or_default();
            let (a, b, g) = (cost.alpha.unwrap_or(0.5), cost.beta.unwrap_or(0.5), cost.gamma.unwrap_or(1.0));
            cost = match *name {
                "alpha" => RawCost { alpha: Some(v), beta: Some(b), gamma: Some(g) },
                "beta" => RawCost { alpha: Some(a), beta: Some(v), gamma: Some(g) },
                "gamma" => RawCost { alpha: Some(a), beta: Some(b), gamma: Some(v) },
                _ => RawCost { alpha: Some(a), beta: Some(b), gamma: Some(g) },
            };
            raw.cost = Some(cost);
            build(raw, name)
        };
        let mut sub = |k: usize, _: usize| progress(pi * ROUNDS + k, total);
        let runs = persistent_rounds(ROUNDS, problem_at, &mut sub)?;
        for (k, (p, plan)) in runs.iter().enumerate() {
            for r in &plan.routes {
                out.csv.push(vec![
                    name.to_string(),
                    (k + 1).to_string(),
                    num(value(k)),
                    p.uavs[r.uav].id.clone(),
                    num(r.eval.terms.total),
                ]);
            }
        }
        let avg = |k: usize| runs[k].1.cost.total / runs[k].1.routes.len() as f64;
        out.table.push_str(&format!("{name:<9} {:>18.1} {:>18.1}\n", avg(0), avg(ROUNDS - 1)));
        let chart = LineChart {
            title: format!("Cost per UAV while {name} grows by {step} per round from {start}"),
            x_label: format!("round ({name} = {start} + {step} x (round - 1))"),
            y_label: "cost".into(),
            series: cost_series(&runs),
            steps: false,
        };
        out.figures.push((format!("parameters-{name}"), chart.render()));
    }
    Ok(out)
}
