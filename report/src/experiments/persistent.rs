//! §4.5: consecutive rounds with and without a waiting bound; when the
//! paths become periodic, and the period. The bounded case is the paper's
//! "waiting threshold set to 12 seconds": every sink matures at 0.2 min and
//! no waiting is allowed.

use super::{build, with_bounds, with_revisit, with_uavs, Csv, ExperimentError, Output, Progress};
use crate::table::returning_path;
use datamule_planner::rounds::{run_rounds, Period};
use datamule_planner::scenario::Scenario;
use datamule_planner::solver::Cooperative;

const ROUNDS: usize = 30;

/// The line every report of a period uses.
pub fn period_line(case: &str, period: Option<Period>, rounds: usize) -> String {
    match period {
        Some(p) => format!("{case}: paths are periodic from round {} with period {}", p.start + 1, p.length),
        None => format!("{case}: no period within {rounds} rounds"),
    }
}

pub(super) fn run(network: &Scenario, progress: Progress<'_>) -> Result<Output, ExperimentError> {
    let mut out = Output {
        csv: Csv::new(&["case", "round", "uav", "start", "collected", "returning_path", "unvisited"]),
        ..Output::default()
    };
    let four = with_uavs(&network.raw, &[500.0; 4])?;
    let cases = [
        ("unconstrained", with_bounds(&four, None, None)),
        ("waiting-0.2min", with_bounds(&with_revisit(&with_uavs(&network.raw, &[800.0; 3])?, 0.2), Some(0.0), None)),
    ];
    for (ci, (case, raw)) in cases.into_iter().enumerate() {
        let p = build(raw, case)?;
        let rounds = run_rounds(&p, &Cooperative, ROUNDS)?;
        for (k, plan) in rounds.plans.iter().enumerate() {
            for r in &plan.routes {
                out.csv.push(vec![
                    case.to_owned(),
                    (k + 1).to_string(),
                    p.uavs[r.uav].id.clone(),
                    p.node_id(r.start).to_owned(),
                    r.collect.len().to_string(),
                    returning_path(&p, r),
                    plan.unvisited.len().to_string(),
                ]);
            }
        }
        out.table.push_str(&period_line(case, rounds.period, ROUNDS));
        out.table.push('\n');
        if let Some(plan) = rounds.plans.get(rounds.period.map_or(0, |q| q.start)) {
            let title = format!("{case}: first round of the periodic regime");
            out.figures.push((format!("persistent-{case}"), crate::map::render(&p, plan, &title)));
        }
        progress(ci + 1, 2);
    }
    Ok(out)
}
