//! `datamule plan`: plan rounds of a scenario and show them.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use datamule_planner::plan_json::PlanJson;
use datamule_planner::rounds::{run_rounds, Rounds};
use datamule_planner::scenario::GeoFrame;
use datamule_planner::{PlanState, Scenario, Search, Solver, SolverName};
use datamule_report::export::{self, geojson, qgc};
use datamule_report::{map, table};

use crate::scenario::load;

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// Scenario file (.toml or .json); omitted: the built-in paper-random network.
    pub scenario: Option<PathBuf>,
    /// Solver: cooperative (the paper's heuristic), local (local search from it), search
    /// (ruin-and-recreate with annealing; anytime) or exact (small instances).
    #[arg(long, default_value = "cooperative")]
    pub solver: SolverName,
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
    /// Print the plan JSON (docs/scenario.md) instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Write a map of the network and the first round's routes as SVG.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Write the first round as QGroundControl missions: DIR/<uav>.plan, one per UAV that flies.
    #[arg(long, value_name = "DIR")]
    pub export_qgc: Option<PathBuf>,
    /// Write the network and the first round's routes as GeoJSON.
    #[arg(long, value_name = "FILE")]
    pub geojson: Option<PathBuf>,
    /// (exports of a scenario in metres) Latitude and longitude of its (0, 0), degrees.
    #[arg(long, value_name = "LAT,LON", value_parser = parse_origin, allow_hyphen_values = true)]
    pub origin: Option<(f64, f64)>,
}

fn parse_origin(s: &str) -> Result<(f64, f64), String> {
    export::parse_origin(s).map_err(|e| e.to_string())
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
    if args.solver != SolverName::Search && (args.budget_ms.is_some() || args.iterations.is_some()) {
        anyhow::bail!("--budget-ms and --iterations are options of --solver search");
    }
    Ok(match args.solver {
        SolverName::Search => Box::new(search_of(args)),
        other => other.solver(),
    })
}

pub fn plan(args: PlanArgs) -> Result<()> {
    let scenario = load(&args.scenario)?;
    let problem = &scenario.problem;
    let solver = solver(&args)?;
    let frame = export_frame(&args, &scenario)?;
    let started = Instant::now();
    let rounds = match &args.start {
        None => run_rounds(problem, solver.as_ref(), args.rounds as usize)?,
        Some(path) => {
            anyhow::ensure!(
                args.solver == SolverName::Search && args.rounds == 1,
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
    let exported = match frame {
        Some(frame) => write_exports(&args, &scenario, &frame, &rounds)?,
        None => Vec::new(),
    };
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
    for line in exported {
        println!("{line}");
    }
    Ok(())
}

/// The frame the exports asked for use (None: no export asked for), known
/// before anything is planned so a missing `--origin` fails at once.
fn export_frame(args: &PlanArgs, scenario: &Scenario) -> Result<Option<GeoFrame>> {
    if args.export_qgc.is_none() && args.geojson.is_none() {
        anyhow::ensure!(args.origin.is_none(), "--origin is an option of --export-qgc and --geojson");
        return Ok(None);
    }
    let what = if args.export_qgc.is_some() { "--export-qgc" } else { "--geojson" };
    Ok(Some(export::frame(scenario, args.origin, what)?))
}

/// Write the QGroundControl missions and the GeoJSON the arguments ask for
/// (the first round); what was written, one line each.
fn write_exports(args: &PlanArgs, scenario: &Scenario, frame: &GeoFrame, rounds: &Rounds) -> Result<Vec<String>> {
    let mut written = Vec::new();
    let problem = &scenario.problem;
    let state = PlanState::round_start_at(problem, &rounds.starts[0]);
    let flights = export::flights(problem, &state, &rounds.plans[0])?;
    if let Some(dir) = &args.export_qgc {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let missions = qgc::missions(problem, &state, &flights, frame, scenario.export.altitude_m);
        let mut names = std::collections::HashSet::new();
        for (u, doc) in &missions {
            let id = &problem.uavs[*u].id;
            let stem = qgc::file_stem(id);
            anyhow::ensure!(
                names.insert(stem.clone()),
                "UAV ids {id:?} and another give the same file name {stem}.plan"
            );
            let path = dir.join(format!("{stem}.plan"));
            std::fs::write(&path, serde_json::to_string_pretty(doc)? + "\n")
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
        let idle = problem.uavs.len() - missions.len();
        written.push(format!(
            "{} QGroundControl mission{} written to {}{}",
            missions.len(),
            if missions.len() == 1 { "" } else { "s" },
            dir.display(),
            if idle > 0 {
                format!(" ({idle} UAV{} stay at base: no mission)", if idle == 1 { "" } else { "s" })
            } else {
                String::new()
            }
        ));
    }
    if let Some(path) = &args.geojson {
        let fc = geojson::collection(problem, &rounds.plans[0], &flights, frame);
        std::fs::write(path, serde_json::to_string_pretty(&fc)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        written.push(format!("GeoJSON ({} features) written to {}", fc.features.len(), path.display()));
    }
    Ok(written)
}

/// `37 us`, `4.21 ms`, `1.02 s`.
fn human_duration(us: u64) -> String {
    match us {
        0..10_000 => format!("{us} us"),
        10_000..10_000_000 => format!("{:.2} ms", us as f64 / 1e3),
        _ => format!("{:.2} s", us as f64 / 1e6),
    }
}
