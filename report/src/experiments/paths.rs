//! §4.1: the delivery tables (UAV, speed, source, returning path) for the
//! random and the Cape Town networks with equal, decreasing and increasing
//! speeds, and a route map per case.

use super::{build, num, with_uavs, Csv, ExperimentError, Output, Progress, CAPE_TOWN_SCENARIO, SPEED_CASES};
use crate::map;
use crate::table::{collection_path, returning_path};
use datamule_planner::scenario::{Format, Scenario};
use datamule_planner::solver::{Cooperative, Solver};
use datamule_planner::state::PlanState;

pub(super) fn run(network: &Scenario, progress: Progress<'_>) -> Result<Output, ExperimentError> {
    let cape = Scenario::parse(CAPE_TOWN_SCENARIO, "cape-town.toml", Format::Toml)?;
    let networks = [("random", network), ("cape-town", &cape)];
    let mut out = Output {
        csv: Csv::new(&["network", "case", "uav", "speed", "source", "collection_path", "returning_path", "cost"]),
        ..Output::default()
    };
    let total = networks.len() * SPEED_CASES.len();
    let mut done = 0;
    for (net, s) in networks {
        for (case, speeds) in SPEED_CASES {
            let p = build(with_uavs(&s.raw, &speeds)?, &format!("{net}-{case}"))?;
            let plan = Cooperative.solve(&p, &PlanState::round_start(&p))?;
            out.table.push_str(&format!("{net}, {case} speeds:\n"));
            for r in &plan.routes {
                let uav = &p.uavs[r.uav];
                let row = vec![
                    net.to_owned(),
                    case.to_owned(),
                    uav.id.clone(),
                    num(uav.speed),
                    p.node_id(r.start).to_owned(),
                    collection_path(&p, r),
                    returning_path(&p, r),
                    num(r.eval.terms.total),
                ];
                out.table.push_str(&format!("  {:<7} {:>4} {:<4} {}\n", row[2], uav.speed, row[4], row[6]));
                out.csv.push(row);
            }
            if !plan.unvisited.is_empty() {
                out.table.push_str(&format!("  unvisited: {}\n", plan.unvisited.len()));
            }
            let title = format!("{net}, {case} speeds: cooperative, round 0");
            out.figures.push((format!("paths-{net}-{case}"), map::render(&p, &plan, &title)));
            done += 1;
            progress(done, total);
        }
    }
    Ok(out)
}
