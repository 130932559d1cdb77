//! `datamule run` and `datamule soak`: the full process set, supervised.

use datamule_planner::SolverName;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Result;
use datamule_supervisor::{self as supervisor, summary, Console, Progress, RunOptions, Until};

use crate::duration::parse_duration;

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Scenario file (.toml or .json); omitted: the built-in paper-random network.
    pub scenario: Option<PathBuf>,
    /// Rounds to fly, then drain and stop (default 3 unless --duration is given).
    #[arg(long, conflicts_with = "duration")]
    pub rounds: Option<u32>,
    /// Wall-clock time to run, e.g. 45s, 2m, 500ms; then drain and stop.
    #[arg(long, value_parser = parse_duration)]
    pub duration: Option<Duration>,
    /// Where the run writes its ledger, logs and summary (default: runs/run-<time>).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Scenario minutes per wall second (default: the scenario's [runtime] time_scale, else 10).
    #[arg(long)]
    pub time_scale: Option<f64>,
    /// Sinks hosted by one sink process (default: the scenario's [runtime] sinks_per_process, else 1).
    #[arg(long)]
    pub sinks_per_process: Option<usize>,
    /// The allocator's solver: search (warm-started from the plan being flown)
    /// or cooperative (the paper's greedy, re-solved on every event); default:
    /// the scenario's [runtime] solver, else search.
    #[arg(long, value_parser = parse_live_solver)]
    pub solver: Option<SolverName>,
    /// Payload bytes of every reading, 0 to 16 MiB (default: the scenario's
    /// [runtime] reading_bytes, else 256).
    #[arg(long)]
    pub reading_bytes: Option<u32>,
    /// Do not echo the children's output.
    #[arg(long)]
    pub quiet: bool,
    /// Start a child (`uav-0`, `sink-2`, `ledger`, `allocator`) or every child of
    /// a role (`uav`, `sink`) under a program: CHILD=PROGRAM [ARGS...], split at
    /// spaces; the child's own command line follows, e.g.
    /// 'uav-0=valgrind --tool=massif' or 'allocator=strace -f -o alloc.trace'.
    #[arg(long, value_name = "CHILD=COMMAND", value_parser = parse_launch_prefix)]
    pub launch_prefix: Vec<(String, Vec<String>)>,
}

/// `run --solver` and `soak --solver`: a solver the allocator can fly.
fn parse_live_solver(s: &str) -> Result<SolverName, String> {
    let name: SolverName = s.parse()?;
    if !name.replans() {
        return Err(format!("the allocator re-plans with cooperative or search, not {name}"));
    }
    Ok(name)
}

fn parse_launch_prefix(s: &str) -> Result<(String, Vec<String>), String> {
    let (name, command) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected CHILD=COMMAND"))?;
    let words: Vec<String> = command.split_whitespace().map(str::to_owned).collect();
    if name.trim().is_empty() || words.is_empty() {
        return Err(format!("`{s}`: expected CHILD=COMMAND with a child name and a program"));
    }
    Ok((name.trim().to_owned(), words))
}

#[derive(Debug, clap::Args)]
pub struct SoakArgs {
    /// Scenario file; omitted: the built-in paper-random network.
    pub scenario: Option<PathBuf>,
    /// Wall-clock length, e.g. 60s, 10m.
    #[arg(long, value_parser = parse_duration)]
    pub duration: Duration,
    /// Mean time between SIGKILLs (roles in turn, the victim at random).
    #[arg(long, value_parser = parse_duration, default_value = "5s")]
    pub kill_every: Duration,
    /// Mean time between freezes (SIGSTOP, then SIGCONT); omitted: none.
    #[arg(long, value_parser = parse_duration)]
    pub freeze_every: Option<Duration>,
    /// Seed of the fault schedule.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Scenario minutes per wall second.
    #[arg(long)]
    pub time_scale: Option<f64>,
    /// The allocator's solver (default: the scenario's [runtime] solver, else search).
    #[arg(long, value_parser = parse_live_solver)]
    pub solver: Option<SolverName>,
    /// Payload bytes of every reading (default: the scenario's).
    #[arg(long)]
    pub reading_bytes: Option<u32>,
}

/// The terminal as a run's console: children's lines prefixed with their
/// name (unless `--quiet`), a progress line a second.
struct Terminal {
    echo: bool,
}

impl Console for Terminal {
    fn child_line(&self, child: &str, incarnation: u32, line: &str) {
        if self.echo {
            println!("[{child}#{incarnation}] {line}");
        }
    }

    fn progress(&self, p: &Progress) {
        let phase = if p.draining { "draining" } else { "running" };
        println!(
            "[run] {phase}: round {}, t = {:.1} min, delivered {}, restarts {}",
            p.round, p.now_min, p.delivered, p.restarts
        );
    }

    fn note(&self, text: &str) {
        println!("[run] {text}");
    }
}

pub fn run(args: RunArgs) -> Result<()> {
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
        solver: args.solver,
        reading_bytes: args.reading_bytes,
        console: Some(Arc::new(Terminal { echo: !args.quiet })),
        launch_prefix: args.launch_prefix,
    };
    let summary = supervisor::run(&opts)?;
    println!("{}", summary::render(&summary));
    if summary.interrupted {
        anyhow::bail!("interrupted by a signal: the run stopped early (summary.json says what was done until then)");
    }
    if !summary.accounting_holds {
        anyhow::bail!("the accounting does not hold: readings were lost (see summary.json)");
    }
    if summary.ledger_never_produced + summary.ledger_conflicts > 0 {
        anyhow::bail!(
            "the ledger holds readings forged with the run's key: {} no sink produced, {} in doubt (see summary.json)",
            summary.ledger_never_produced,
            summary.ledger_conflicts
        );
    }
    Ok(())
}

pub fn soak(args: SoakArgs) -> Result<()> {
    use datamule_soak as soak;
    let opts = soak::SoakOptions {
        scenario: args.scenario,
        duration: args.duration,
        kill_every: args.kill_every,
        freeze_every: args.freeze_every,
        seed: args.seed,
        run_dir: args.run_dir,
        time_scale: args.time_scale,
        solver: args.solver,
        reading_bytes: args.reading_bytes,
        console: Some(Arc::new(Terminal { echo: false })),
    };
    let (report, dir) = soak::soak(&opts)?;
    print!("{}", soak::render(&report));
    println!("report: {}", dir.join("soak-report.json").display());
    if !report.violations.is_empty() {
        anyhow::bail!("{} invariant violation(s)", report.violations.len());
    }
    Ok(())
}
