//! The `datamule` command line: parse arguments, call into the crates, map
//! errors to a message and a non-zero exit. No behaviour lives here; each
//! command's arguments and its call are in their own module.

mod bench;
mod child;
mod duration;
mod experiment;
mod ledger;
mod logging;
mod model;
mod plan;
mod probe;
mod run;
mod scenario;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(name = "datamule", version, about = "Real-time data muling with a team of heterogeneous UAVs")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Plan rounds of data collection for a scenario (default: the paper's random network).
    Plan(plan::PlanArgs),
    /// Fly a scenario with the full process set over iceoryx2 (default: the paper's random network).
    Run(run::RunArgs),
    /// Reproduce one of the paper's experiments (`datamule experiment list`).
    Experiment(experiment::ExperimentArgs),
    /// Run the process set under seeded SIGKILLs and freezes, checking invariants.
    Soak(run::SoakArgs),
    /// Attach read-only to a running run: list, echo, hz, latency, status, web, record, export, replay.
    Probe(probe::ProbeArgs),
    /// Measure side by side: message hops, bulk and run hand-overs, the live re-plan, idle CPU.
    Bench(bench::BenchArgs),
    /// Print the resolved problem as JSON, for solvers outside datamule.
    Model(model::ModelArgs),
    /// Cost routes planned elsewhere by datamule's model.
    Evaluate(model::EvaluateArgs),
    /// Read a run's ledger: `ledger get RUN_DIR SINK SEQ` writes a reading's payload.
    Ledger(ledger::LedgerArgs),
    /// (child of `run`) the central allocator.
    #[command(hide = true)]
    Allocator(child::ChildArgs),
    /// (child of `run`) a sink-cluster process.
    #[command(hide = true)]
    Sink(child::ChildArgs),
    /// (child of `run`) a UAV agent.
    #[command(hide = true)]
    Uav(child::ChildArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    datamule_wire::quiet_iceoryx2();
    let is_child = matches!(
        cli.command,
        Command::Ledger(ledger::LedgerArgs { command: None, .. })
            | Command::Allocator(_)
            | Command::Sink(_)
            | Command::Uav(_)
    );
    logging::init(is_child);
    let result = match cli.command {
        Command::Plan(args) => plan::plan(args),
        Command::Run(args) => run::run(args),
        Command::Experiment(args) => experiment::experiment(args),
        Command::Soak(args) => run::soak(args),
        Command::Probe(args) => probe::probe(args),
        Command::Bench(args) => bench::bench(args),
        Command::Model(args) => model::model(args),
        Command::Evaluate(args) => model::evaluate(args),
        Command::Ledger(ledger::LedgerArgs {
            command: Some(ledger::LedgerCommand::Get { run_dir, sink, seq, out }),
            ..
        }) => ledger::get(run_dir, sink, seq, out),
        Command::Ledger(ledger::LedgerArgs { command: Some(ledger::LedgerCommand::Verify { run_dir }), .. }) => {
            ledger::verify(run_dir)
        }
        Command::Ledger(a) if a.child.run_dir.is_none() => Err(anyhow::anyhow!(
            "usage: datamule ledger get RUN_DIR SINK SEQ [--out FILE] | datamule ledger verify RUN_DIR (the ledger process itself is started by `datamule run`)"
        )),
        Command::Ledger(a) => child::child(datamule_wire::authority::Role::Ledger, a.child),
        Command::Allocator(a) => child::child(datamule_wire::authority::Role::Allocator, a),
        Command::Sink(a) => child::child(datamule_wire::authority::Role::Sink, a),
        Command::Uav(a) => child::child(datamule_wire::authority::Role::Uav, a),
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
