//! `datamule plan`: plan rounds of a scenario and show them.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use datamule_planner::plan_json::PlanJson;
use datamule_planner::rounds::{run_rounds, Rounds};
use datamule_planner::{PlanState, Scenario, Search, Solver, SolverKind};
use datamule_report::{map, table};

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Scenario file (.toml or .json); omitted: the built-in paper-random network.
    pub scenario: Option<PathBuf>,
    /// Solver: cooperative (the paper's heuristic), local (local search from it), search
    /// (ruin-and-recreate with annealing; anytime) or exact (small instances).
    #[arg(long, default_value = "cooperative")]
    pub solver: SolverKind,
    /// (search) Wall time per round, milliseconds (default 1000; with --iterations alone: none).
    #[arg(long, value_name = "MS")]
    pub budget_ms: Option<u64>,
    /// (search) Ruin-and-recreate iterations per round; with a seed, the plan is reproducible.
    #[arg(long, value_name = "N")]
    pub iterations: Option<u64>,
    /// (search) Seed of its random choices.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// (search, one round) Start from these routes instead of the cooperative plan: a routes
    /// file as `datamule evaluate` reads it.
    #[arg(long, value_name = "ROUTES")]
    pub start: Option<PathBuf>,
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

/// The search the arguments ask for.
fn search_of(args: &PlanArgs) -> Search {
    Search {
        budget: match (args.budget_ms, args.iterations) {
            (Some(ms), _) => Some(Duration::from_millis(ms)),
            (None, Some(_)) => None,
            (None, None) => Search::default().budget,
        },
        iterations: args.iterations,
        seed: args.seed,
        local_search: true,
    }
}

/// The solver the arguments ask for.
fn solver(args: &PlanArgs) -> Result<Box<dyn Solver + Send + Sync>> {
    if args.solver != SolverKind::Search && (args.budget_ms.is_some() || args.iterations.is_some()) {
        anyhow::bail!("--budget-ms and --iterations are options of --solver search");
    }
    Ok(match args.solver {
        SolverKind::Search => Box::new(search_of(args)),
        other => other.solver(),
    })
}

pub fn plan(args: PlanArgs) -> Result<()> {
    let scenario = load(&args.scenario)?;
    let problem = &scenario.problem;
    let solver = solver(&args)?;
    let started = Instant::now();
    let rounds = match &args.start {
        None => run_rounds(problem, solver.as_ref(), args.rounds as usize)?,
        Some(path) => {
            anyhow::ensure!(
                args.solver == SolverKind::Search && args.rounds == 1,
                "--start is an option of --solver search, for one round"
            );
            let start = crate::model::start_plan(problem, path)?;
            let search = search_of(&args);
            let plan = search.solve_from(problem, &start, &PlanState::round_start(problem))?;
            Rounds { starts: vec![problem.uavs.iter().map(|u| u.base).collect()], plans: vec![plan], period: None }
        }
    };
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
        "{}: {} sinks, {} bases, {} UAVs; solver {}; {} round{} in {}",
        problem.name,
        problem.sinks.len(),
        problem.bases.len(),
        problem.uavs.len(),
        solver.name(),
        args.rounds,
        if args.rounds == 1 { "" } else { "s" },
        human_duration(elapsed_us)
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

/// `37 us`, `4.21 ms`, `1.02 s`.
fn human_duration(us: u64) -> String {
    match us {
        0..10_000 => format!("{us} us"),
        10_000..10_000_000 => format!("{:.2} ms", us as f64 / 1e3),
        _ => format!("{:.2} s", us as f64 / 1e6),
    }
}
