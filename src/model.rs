//! `datamule model` and `datamule evaluate`: the resolved problem for a
//! solver outside datamule, and the cost of that solver's routes by
//! datamule's own model (deliveries as the cooperative solver chooses
//! them), so the two can be compared on one objective.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use datamule_planner::plan_json::PlanJson;
use datamule_planner::{plan_of, PlanState, Problem, RoundPlan};
use datamule_report::model::ModelJson;
use datamule_report::table;
use serde::Deserialize;

use crate::scenario::load;

#[derive(Debug, clap::Args)]
pub struct ModelArgs {
    /// Scenario file; omitted: the built-in paper-random network.
    pub scenario: Option<PathBuf>,
}

#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// The scenario the routes were planned for.
    pub scenario: PathBuf,
    /// JSON: {"routes": {"<uav id>": ["<sink id>", ...], ...}}; UAVs not named collect nothing.
    pub routes: PathBuf,
    /// Print the plan JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RoutesFile {
    routes: BTreeMap<String, Vec<String>>,
    /// What the other solver said its objective was (shown beside ours).
    #[serde(default)]
    objective: Option<f64>,
    #[serde(default)]
    solver: Option<String>,
    /// How long the other solver took (shown).
    #[serde(default)]
    seconds: Option<f64>,
}

pub fn model(args: ModelArgs) -> Result<()> {
    let s = load(&args.scenario)?;
    println!("{}", serde_json::to_string(&ModelJson::new(&s.problem))?);
    Ok(())
}

/// A routes file's plan at the round start of `p`, and the file.
fn routes_plan(p: &Problem, path: &Path) -> Result<(RoundPlan, RoutesFile)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let file: RoutesFile =
        serde_json::from_str(&text).with_context(|| format!("{}: not a routes file", path.display()))?;
    let mut collect = vec![Vec::new(); p.uavs.len()];
    let mut seen = vec![false; p.sinks.len()];
    for (uav, sinks) in &file.routes {
        let u = p.uav_index(uav).with_context(|| format!("{}: unknown UAV `{uav}`", path.display()))?;
        for id in sinks {
            let k =
                p.sink_index(id).with_context(|| format!("{}: UAV `{uav}`: unknown sink `{id}`", path.display()))?;
            anyhow::ensure!(!std::mem::replace(&mut seen[k], true), "{}: sink `{id}` is on two routes", path.display());
            collect[u].push(k);
        }
    }
    Ok((plan_of(p, &PlanState::round_start(p), collect)?, file))
}

/// The plan of a routes file (`--start` of `datamule plan`).
pub fn start_plan(p: &Problem, path: &Path) -> Result<RoundPlan> {
    Ok(routes_plan(p, path)?.0)
}

pub fn evaluate(args: EvaluateArgs) -> Result<()> {
    let s = load(&Some(args.scenario.clone()))?;
    let p = &s.problem;
    let (plan, file) = routes_plan(p, &args.routes)?;
    let solver = file.solver.unwrap_or_else(|| "external".into());
    if args.json {
        let json = PlanJson::new(p, &solver, std::slice::from_ref(&plan), None, 0);
        println!("{}", serde_json::to_string_pretty(&json)?);
    } else {
        println!("{}: routes of {solver} evaluated by datamule's cost model", p.name);
        if let Some(o) = file.objective {
            let took = file.seconds.map_or(String::new(), |s| format!(" in {s:.1} s"));
            println!("{solver}'s own objective: {o:.2}{took}");
        }
        print!("{}", table::human_round(p, 0, &plan));
        if !plan.is_feasible() {
            let v: Vec<String> =
                plan.routes.iter().flat_map(|r| r.eval.violations.iter().map(|v| format!("{v:?}"))).collect();
            println!("  infeasible: {}", v.join("; "));
        }
    }
    Ok(())
}
