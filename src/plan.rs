//! `datamule plan`: plan rounds of a scenario and show them.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use datamule_planner::plan_json::PlanJson;
use datamule_planner::rounds::run_rounds;
use datamule_planner::{Scenario, SolverKind};
use datamule_report::{map, table};

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Scenario file (.toml or .json); omitted: the built-in paper-random network.
    pub scenario: Option<PathBuf>,
    /// Solver: cooperative (the paper's heuristic), local (local search from it) or exact (small instances).
    #[arg(long, default_value = "cooperative")]
    pub solver: SolverKind,
    /// Persistent rounds to chain (each starts where the last ended).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub rounds: u32,
    /// Print the plan JSON (SCENARIO.md) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write a map of the network and the first round's routes as SVG.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
}

/// The scenario at `path`, or the built-in one.
pub fn load(path: &Option<PathBuf>) -> Result<Scenario> {
    Ok(match path {
        Some(p) => Scenario::load(p)?,
        None => Scenario::default_scenario(),
    })
}

pub fn plan(args: PlanArgs) -> Result<()> {
    let scenario = load(&args.scenario)?;
    let problem = &scenario.problem;
    let solver = args.solver.solver();
    let started = Instant::now();
    let rounds = run_rounds(problem, solver.as_ref(), args.rounds as usize)?;
    let elapsed_us = started.elapsed().as_micros() as u64;
    if let Some(path) = &args.svg {
        let title = format!("{} - {} - round 0", problem.name, solver.name());
        std::fs::write(path, map::render(problem, &rounds.plans[0], &title))
            .with_context(|| format!("cannot write the map to {}", path.display()))?;
    }
    if args.json {
        let json = PlanJson::new(problem, solver.name(), &rounds.plans, rounds.period, elapsed_us);
        println!("{}", serde_json::to_string_pretty(&json)?);
        return Ok(());
    }
    println!(
        "{}: {} sinks, {} bases, {} UAVs; solver {}; {} round{} in {} us",
        problem.name,
        problem.sinks.len(),
        problem.bases.len(),
        problem.uavs.len(),
        solver.name(),
        args.rounds,
        if args.rounds == 1 { "" } else { "s" },
        elapsed_us
    );
    for (i, plan) in rounds.plans.iter().enumerate() {
        println!();
        print!("{}", table::human_round(problem, i, plan));
    }
    if args.rounds > 1 {
        println!();
        match rounds.period {
            Some(p) => println!("paths repeat from round {} with period {}", p.start, p.length),
            None => println!("no period within {} rounds", args.rounds),
        }
    }
    if let Some(path) = &args.svg {
        println!("map written to {}", path.display());
    }
    Ok(())
}
