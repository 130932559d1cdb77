//! The `datamule` command line: parse arguments, call into the crates, map
//! errors to a message and a non-zero exit. No behaviour lives here.

mod render;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use datamule_planner::output::{human_round, PlanJson};
use datamule_planner::rounds::run_rounds;
use datamule_planner::{svg, Scenario, SolverKind};
use datamule_runtime::rundir::RunDir;
use datamule_runtime::summary;
use datamule_runtime::supervisor::{self, RunOptions, Until};

#[derive(Debug, Parser)]
#[command(name = "datamule", version, about = "Real-time data muling with a team of heterogeneous UAVs")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Plan rounds of data collection for a scenario (default: the paper's random network).
    Plan(PlanArgs),
    /// Fly a scenario with the full process set over iceoryx2 (default: the paper's random network).
    Run(RunArgs),
    /// Reproduce one of the paper's experiments (`datamule experiment list`).
    Experiment(ExperimentArgs),
    /// Run the process set under seeded SIGKILLs and freezes, checking invariants.
    Soak(SoakArgs),
    /// Attach read-only to a running run: list, echo, hz, latency, status.
    Probe(ProbeArgs),
    /// Measure the transports side by side: message hops and bulk hand-over.
    Bench(BenchArgs),
    /// (child of `run`) the base-station ledger.
    #[command(hide = true)]
    Ledger(ChildArgs),
    /// (child of `run`) the central allocator.
    #[command(hide = true)]
    Allocator(ChildArgs),
    /// (child of `run`) a sink-cluster process.
    #[command(hide = true)]
    Sink(ChildArgs),
    /// (child of `run`) a UAV agent.
    #[command(hide = true)]
    Uav(ChildArgs),
    /// (supervisor tests) a misbehaving child: crash, ignore-term or hang.
    #[command(hide = true)]
    Fixture(FixtureArgs),
    /// (tests) send malformed messages into a live run, or connect with another ABI.
    #[command(hide = true)]
    Rogue(RogueArgs),
}

#[derive(Debug, clap::Args)]
struct RunArgs {
    /// Scenario file (.toml or .json); omitted: the built-in paper-random network.
    scenario: Option<PathBuf>,
    /// Rounds to fly, then drain and stop (default 3 unless --duration is given).
    #[arg(long, conflicts_with = "duration")]
    rounds: Option<u32>,
    /// Wall-clock time to run, e.g. 45s, 2m, 500ms; then drain and stop.
    #[arg(long, value_parser = parse_duration)]
    duration: Option<Duration>,
    /// Where the run writes its ledger, logs and summary (default: runs/run-<time>).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Scenario minutes per wall second (default: the scenario's [runtime] time_scale, else 10).
    #[arg(long)]
    time_scale: Option<f64>,
    /// Sinks hosted by one sink process (default: the scenario's [runtime] sinks_per_process, else 1).
    #[arg(long)]
    sinks_per_process: Option<usize>,
    /// Do not echo the children's output.
    #[arg(long)]
    quiet: bool,
    /// (supervisor tests) run a misbehaving fixture instead of a child: NAME=KIND.
    #[arg(long, hide = true, value_parser = parse_fixture)]
    fixture: Vec<(String, String)>,
}

fn parse_fixture(s: &str) -> Result<(String, String), String> {
    let (name, kind) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected NAME=KIND"))?;
    Ok((name.to_owned(), kind.to_owned()))
}

#[derive(Debug, clap::Args)]
struct BenchArgs {
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// Run only these parts, comma-separated: hop, bulk, floor, answer, replan, idle (default: all).
    #[arg(long, value_delimiter = ',', value_parser = parse_part)]
    only: Vec<datamule_runtime::bench::Part>,
}

fn parse_part(s: &str) -> Result<datamule_runtime::bench::Part, String> {
    datamule_runtime::bench::Part::parse(s)
        .ok_or_else(|| format!("`{s}`: expected one of hop, bulk, floor, answer, replan, idle"))
}

#[derive(Debug, clap::Args)]
struct ProbeArgs {
    #[command(subcommand)]
    what: ProbeCommand,
    /// The run to attach to (default: the only one running under ./runs).
    #[arg(long, global = true)]
    run_dir: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
enum ProbeCommand {
    /// The run's nodes (alive or dead) and services, with their ports.
    List,
    /// Decoded messages of a topic, one a line.
    Echo {
        /// telemetry, readiness, assignment, watermark or control.
        topic: String,
        #[arg(long, default_value_t = 10)]
        count: usize,
        /// JSON lines instead of human lines.
        #[arg(long)]
        json: bool,
    },
    /// Message rate and period statistics of a topic.
    Hz {
        topic: String,
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
    },
    /// Publish-to-receive delay per topic, from the message header.
    Latency {
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
    },
    /// A live table of UAVs and sinks, refreshing in place (Ctrl-C to stop).
    Status {
        /// Print one table and exit.
        #[arg(long)]
        once: bool,
    },
    /// Record the allocator's inputs and decisions to FILE, until the run ends (or Ctrl-C).
    Record {
        file: PathBuf,
        /// Stop after this many seconds.
        #[arg(long)]
        seconds: Option<f64>,
        /// Overwrite FILE if it exists.
        #[arg(long)]
        force: bool,
    },
    /// Replay a recording into a fresh allocator and check it decides what it decided live.
    Replay {
        file: PathBuf,
        /// Keep the replay's run directory here (default: a temporary one, removed);
        /// probes can attach to it while the replay runs.
        #[arg(long)]
        keep_dir: Option<PathBuf>,
        /// Pace the steps as recorded instead of as fast as the allocator answers.
        #[arg(long)]
        realtime: bool,
        /// Print the report as JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Debug, clap::Args)]
struct SoakArgs {
    /// Scenario file; omitted: the built-in paper-random network.
    scenario: Option<PathBuf>,
    /// Wall-clock length, e.g. 60s, 10m.
    #[arg(long, value_parser = parse_duration)]
    duration: Duration,
    /// Mean time between SIGKILLs (roles in turn, the victim at random).
    #[arg(long, value_parser = parse_duration, default_value = "5s")]
    kill_every: Duration,
    /// Mean time between freezes (SIGSTOP, then SIGCONT); omitted: none.
    #[arg(long, value_parser = parse_duration)]
    freeze_every: Option<Duration>,
    /// Seed of the fault schedule.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Scenario minutes per wall second.
    #[arg(long)]
    time_scale: Option<f64>,
}

#[derive(Debug, clap::Args)]
struct ExperimentArgs {
    /// The experiment, or `list`.
    name: String,
    /// The network to use as the paper's random network (default: the built-in one).
    scenario: Option<PathBuf>,
    /// Where to write the CSV and the figures.
    #[arg(long, default_value = "experiments")]
    out: PathBuf,
}

#[derive(Debug, clap::Args)]
struct RogueArgs {
    #[arg(long)]
    run_dir: PathBuf,
    /// messages or abi.
    #[arg(long)]
    attack: String,
}

#[derive(Debug, clap::Args)]
struct FixtureArgs {
    #[arg(long)]
    kind: String,
    /// The arguments a real child would get, ignored.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    rest: Vec<String>,
}

#[derive(Debug, clap::Args)]
struct ChildArgs {
    #[arg(long)]
    run_dir: PathBuf,
    #[arg(long, default_value_t = 0)]
    index: usize,
    #[arg(long, default_value_t = 0)]
    incarnation: u32,
    /// (allocator) take inputs from a replayer instead of the run.
    #[arg(long)]
    replay: bool,
}

fn parse_duration(s: &str) -> Result<Duration, String> {
    let s = s.trim();
    let (num, unit) = s.split_at(s.find(|c: char| !(c.is_ascii_digit() || c == '.')).unwrap_or(s.len()));
    let v: f64 = num.parse().map_err(|_| format!("`{s}` is not a duration (examples: 45s, 2m, 500ms)"))?;
    let secs = match unit {
        "ms" => v / 1000.0,
        "" | "s" => v,
        "m" | "min" => v * 60.0,
        "h" => v * 3600.0,
        other => return Err(format!("unknown unit `{other}` in `{s}` (use ms, s, m or h)")),
    };
    if !secs.is_finite() || secs <= 0.0 {
        return Err(format!("`{s}`: a duration must be positive"));
    }
    Ok(Duration::from_secs_f64(secs))
}

#[derive(Debug, clap::Args)]
struct PlanArgs {
    /// Scenario file (.toml or .json); omitted: the built-in paper-random network.
    scenario: Option<PathBuf>,
    /// Solver: cooperative (the paper's heuristic), local (local search from it) or exact (small instances).
    #[arg(long, default_value = "cooperative")]
    solver: SolverKind,
    /// Persistent rounds to chain (each starts where the last ended).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    rounds: u32,
    /// Print the plan JSON (SCENARIO.md) instead of the table.
    #[arg(long)]
    json: bool,
    /// Write a map of the network and the first round's routes as SVG.
    #[arg(long, value_name = "FILE")]
    svg: Option<PathBuf>,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    datamule_runtime::quiet_iceoryx2();
    let result = match cli.command {
        Command::Plan(args) => plan(args),
        Command::Run(args) => run(args),
        Command::Experiment(args) => experiment(args),
        Command::Soak(args) => soak(args),
        Command::Probe(args) => probe(args),
        Command::Bench(args) => bench(args),
        Command::Ledger(a) => {
            datamule_runtime::ledger::run(&RunDir::new(&a.run_dir), a.incarnation).map_err(Into::into)
        }
        Command::Allocator(a) => {
            datamule_runtime::allocator::run(&RunDir::new(&a.run_dir), a.incarnation, a.replay).map_err(Into::into)
        }
        Command::Sink(a) => datamule_sinks::run(&RunDir::new(&a.run_dir), a.index, a.incarnation).map_err(Into::into),
        Command::Uav(a) => datamule_uavs::run(&RunDir::new(&a.run_dir), a.index, a.incarnation).map_err(Into::into),
        Command::Fixture(a) => std::process::exit(datamule_runtime::supervisor::fixture::run(&a.kind)),
        Command::Rogue(a) => datamule_runtime::rogue::attack(&RunDir::new(&a.run_dir), &a.attack)
            .map(|r| println!("rogue: sent {} messages; ledger accepted/rejected {:?}", r.sent, r.ledger_ack))
            .map_err(Into::into),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("datamule: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes, each cause once: library errors often put
/// their source in their own message already.
fn error_chain(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if !out.contains(&text) {
            if !out.is_empty() {
                out.push_str(": ");
            }
            out.push_str(&text);
        }
    }
    out
}

fn load(path: &Option<PathBuf>) -> Result<Scenario> {
    Ok(match path {
        Some(p) => Scenario::load(p)?,
        None => Scenario::default_scenario(),
    })
}

fn plan(args: PlanArgs) -> Result<()> {
    let scenario = load(&args.scenario)?;
    let problem = &scenario.problem;
    let solver = args.solver.solver();
    let started = Instant::now();
    let rounds = run_rounds(problem, solver.as_ref(), args.rounds as usize)?;
    let elapsed_us = started.elapsed().as_micros() as u64;
    if let Some(path) = &args.svg {
        let title = format!("{} - {} - round 0", problem.name, solver.name());
        std::fs::write(path, svg::render(problem, &rounds.plans[0], &title))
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
        print!("{}", human_round(problem, i, plan));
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

fn run(args: RunArgs) -> Result<()> {
    let until = match (args.rounds, args.duration) {
        (_, Some(d)) => Until::Wall(d),
        (Some(n), None) => Until::Rounds(n),
        (None, None) => Until::Rounds(3),
    };
    let opts = RunOptions {
        scenario: args.scenario,
        until,
        run_dir: args.run_dir,
        time_scale: args.time_scale,
        sinks_per_process: args.sinks_per_process,
        echo: !args.quiet,
        progress: true,
        fixtures: args.fixture,
    };
    let summary = supervisor::run(&opts)?;
    println!("{}", summary::render(&summary));
    if !summary.accounting_holds {
        anyhow::bail!("the accounting does not hold: readings were lost (see summary.json)");
    }
    Ok(())
}

fn experiment(args: ExperimentArgs) -> Result<()> {
    use datamule_planner::experiments;
    if args.name == "list" {
        for (name, what) in experiments::EXPERIMENTS {
            println!("{name:<20} {what}");
        }
        return Ok(());
    }
    if !experiments::EXPERIMENTS.iter().any(|(n, _)| *n == args.name) {
        anyhow::bail!("unknown experiment `{}` (see `datamule experiment list`)", args.name);
    }
    let network = load(&args.scenario)?;
    std::fs::create_dir_all(&args.out).with_context(|| format!("cannot create {}", args.out.display()))?;
    let bar = indicatif::ProgressBar::new(0).with_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_message(args.name.clone());
    let mut progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let out = experiments::run(&args.name, &network, &mut progress)?;
    bar.finish_and_clear();
    let csv = args.out.join(format!("{}.csv", args.name));
    std::fs::write(&csv, out.csv.to_text()).with_context(|| format!("cannot write {}", csv.display()))?;
    let mut written = vec![csv];
    for (stem, svg) in &out.figures {
        let path = args.out.join(format!("{stem}.svg"));
        std::fs::write(&path, svg).with_context(|| format!("cannot write {}", path.display()))?;
        let png = path.with_extension("png");
        render::svg_to_png(svg, &png)?;
        written.extend([path, png]);
    }
    print!("{}", out.table);
    println!("wrote {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    Ok(())
}

fn soak(args: SoakArgs) -> Result<()> {
    use datamule_runtime::soak;
    let opts = soak::SoakOptions {
        scenario: args.scenario,
        duration: args.duration,
        kill_every: args.kill_every,
        freeze_every: args.freeze_every,
        seed: args.seed,
        run_dir: args.run_dir,
        time_scale: args.time_scale,
    };
    let (report, dir) = soak::soak(&opts)?;
    print!("{}", soak::render(&report));
    println!("report: {}", dir.join("soak-report.json").display());
    if !report.violations.is_empty() {
        anyhow::bail!("{} invariant violation(s)", report.violations.len());
    }
    Ok(())
}

fn probe(args: ProbeArgs) -> Result<()> {
    use datamule_runtime::{probe, recording};
    if let ProbeCommand::Replay { file, keep_dir, realtime, json } = &args.what {
        if let (Some(d), false) = (keep_dir, *json) {
            println!("replaying into {} (attach probes with --run-dir {})", d.display(), d.display());
        }
        let r = recording::replay(file, keep_dir.as_deref(), *realtime)?;
        if *json {
            println!("{}", serde_json::to_string_pretty(&r)?);
        } else {
            println!(
                "replayed {}: {} inputs, {} steps in {:.2} s; decisions recorded {}, replayed {}",
                r.recording, r.inputs, r.steps, r.seconds, r.decisions_recorded, r.decisions_replayed
            );
            for g in &r.skipped {
                println!("not replayed: {g}");
            }
        }
        return match &r.first_difference {
            None => {
                if !*json {
                    println!("identical: the allocator decided exactly what it decided live");
                }
                Ok(())
            }
            Some(d) => Err(anyhow::anyhow!("the replayed allocator decided differently: {d}")),
        };
    }
    let dir = probe::find_run(args.run_dir.as_deref())?;
    match args.what {
        ProbeCommand::List => print!("{}", probe::list(&dir)?),
        ProbeCommand::Echo { topic, count, json } => probe::echo(&dir, &topic, count, json, |l| println!("{l}"))?,
        ProbeCommand::Hz { topic, seconds } => {
            let r = probe::hz(&dir, &topic, seconds)?;
            println!(
                "{topic}: {} messages in {seconds} s; average rate {:.3} Hz per sender\n  period mean {:.4} s, min {:.4} s, max {:.4} s, std dev {:.4} s",
                r.messages, r.rate_hz, r.period_mean_s, r.period_min_s, r.period_max_s, r.period_std_s
            );
        }
        ProbeCommand::Latency { seconds } => {
            println!(
                "{:<12} {:>8} {:>10} {:>10} {:>10} {:>10}",
                "topic", "count", "p50 us", "p99 us", "p99.9 us", "max us"
            );
            for (topic, s) in probe::latency(&dir, seconds)? {
                println!("{topic:<12} {:>8} {:>10.0} {:>10.0} {:>10.0} {:>10.0}", s.count, s.p50, s.p99, s.p999, s.max);
            }
        }
        ProbeCommand::Status { once } => loop {
            let table = probe::status(&dir, 0.3)?;
            if once {
                print!("{table}");
                break;
            }
            print!("\x1b[2J\x1b[H{table}");
            if !dir.info_path().exists() || dir.summary().exists() {
                break;
            }
        },
        ProbeCommand::Record { file, seconds, force } => {
            if file.exists() && !force {
                anyhow::bail!("{} exists; give --force to overwrite it", file.display());
            }
            let bar = indicatif::ProgressBar::new_spinner();
            let stats = recording::record(&dir, &file, seconds, |s| {
                bar.set_message(format!(
                    "{:.0} s: {} records ({} steps, {} decisions), {} chunks lost",
                    s.seconds, s.records, s.steps, s.decisions, s.lost_chunks
                ));
                bar.tick();
            })?;
            bar.finish_and_clear();
            println!(
                "recorded {} records in {:.1} s to {}: {} snapshots, {} inputs, {} steps, {} decisions, {} bytes",
                stats.records,
                stats.seconds,
                file.display(),
                stats.snapshots,
                stats.inputs,
                stats.steps,
                stats.decisions,
                stats.bytes
            );
            if stats.lost_chunks > 0 {
                println!("warning: {} chunks lost (the recorder fell behind); replay stops there", stats.lost_chunks);
            }
            if stats.records == 0 {
                anyhow::bail!("nothing recorded: the allocator never sent a snapshot (is it running?)");
            }
        }
        ProbeCommand::Replay { .. } => unreachable!("handled above"),
    }
    Ok(())
}

fn bench(args: BenchArgs) -> Result<()> {
    use datamule_runtime::bench;
    let parts = if args.only.is_empty() { bench::Part::ALL.to_vec() } else { args.only };
    let report = bench::run(&parts, |case| {
        if !args.json {
            eprintln!("bench: {case}");
        }
    })?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", bench::render(&report));
    }
    Ok(())
}
