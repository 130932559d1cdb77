//! `datamule probe`: attach read-only to a running run.

use std::path::PathBuf;

use anyhow::Result;
use clap::Subcommand;

#[derive(Debug, clap::Args)]
pub struct ProbeArgs {
    #[command(subcommand)]
    pub what: ProbeCommand,
    /// The run to attach to (default: the only one running under ./runs). echo, hz, latency,
    /// status, web and record wait for the run to start (and for DIR to appear), saying so.
    #[arg(long, global = true)]
    pub run_dir: Option<PathBuf>,
}

#[derive(Debug, Subcommand)]
pub enum ProbeCommand {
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
    /// Serve a live map of the run in the browser (Ctrl-C to stop).
    Web {
        /// Port to listen on (0: any free one; the address is printed).
        #[arg(long, default_value_t = 8642)]
        port: u16,
        /// Address to listen on. The default serves this machine only; give 0.0.0.0 to
        /// share the map on the network (it has no authentication).
        #[arg(long, default_value = "127.0.0.1")]
        bind: std::net::IpAddr,
    },
    /// Record the allocator's inputs and decisions to FILE, from the run's start until it ends
    /// (or Ctrl-C). FILE.mcap: as MCAP for Foxglove (recorded natively beside it, then
    /// exported); any other name: datamule's own format, which `probe replay` reads. Nothing
    /// recorded: exit 1, no file.
    Record {
        file: PathBuf,
        /// Stop after this many seconds.
        #[arg(long)]
        seconds: Option<f64>,
        /// Overwrite FILE if it exists.
        #[arg(long)]
        force: bool,
    },
    /// Write a recording as MCAP (JSON messages with JSON Schemas; on a geographic scenario
    /// also foxglove.LocationFix and foxglove.GeoJSON for Foxglove's Map panel).
    Export {
        recording: PathBuf,
        out: PathBuf,
        /// Overwrite OUT if it exists.
        #[arg(long)]
        force: bool,
        /// Print what was written as JSON (messages per topic).
        #[arg(long)]
        json: bool,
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

pub fn probe(args: ProbeArgs) -> Result<()> {
    use datamule_probe::{self as probe, export, record, replay};
    if let ProbeCommand::Replay { file, keep_dir, realtime, json } = &args.what {
        if let (Some(d), false) = (keep_dir, *json) {
            println!("replaying into {} (attach probes with --run-dir {})", d.display(), d.display());
        }
        let r = replay::replay(file, keep_dir.as_deref(), *realtime)?;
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
    if let ProbeCommand::Export { recording, out, force, json } = &args.what {
        refuse_existing(out, *force)?;
        let stats = export::export(recording, out)?;
        if *json {
            println!("{}", serde_json::to_string_pretty(&stats)?);
        } else {
            print_export(&stats, out);
        }
        return Ok(());
    }
    let dir = match &args.what {
        ProbeCommand::List => probe::find_run(args.run_dir.as_deref())?,
        // The others follow a run: they wait for one to start.
        _ => probe::find_or_await_run(args.run_dir.as_deref(), || {
            eprintln!("waiting for a run to appear under ./runs (Ctrl-C to stop; --run-dir DIR names one)")
        })?,
    };
    if !matches!(args.what, ProbeCommand::List | ProbeCommand::Web { .. }) {
        await_start(&dir)?;
    }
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
        ProbeCommand::Web { port, bind } => {
            let root = dir.root.display().to_string();
            probe::web::serve(
                &dir,
                std::net::SocketAddr::new(bind, port),
                || eprintln!("{root}: waiting for the run to be set up (Ctrl-C to stop)"),
                |addr| println!("live map of {root} at http://{addr}/ (Ctrl-C to stop)"),
            )?;
        }
        ProbeCommand::Record { file, seconds, force } => {
            refuse_existing(&file, force)?;
            let mcap = file.extension().is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
            let native = if mcap { file.with_extension("mcap.native") } else { file.clone() };
            let bar = indicatif::ProgressBar::new_spinner();
            let stats = record::record(&dir, &native, seconds, |s| {
                bar.set_message(format!(
                    "{:.0} s: {} records ({} steps, {} decisions), {} chunks lost",
                    s.seconds, s.records, s.steps, s.decisions, s.lost_chunks
                ));
                bar.tick();
            });
            bar.finish_and_clear();
            // Nothing recorded: the error says why, and no file is left.
            let stats = stats?;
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
            if mcap {
                let exported = export::export(&native, &file)?;
                std::fs::remove_file(&native)?;
                print_export(&exported, &file);
            }
        }
        ProbeCommand::Replay { .. } | ProbeCommand::Export { .. } => unreachable!("handled above"),
    }
    Ok(())
}

/// Wait for the run at `dir` to start, saying so on standard error while
/// it does (one line per change: the run set up, its processes ready).
fn await_start(dir: &datamule_wire::rundir::RunDir) -> Result<()> {
    let root = dir.root.display().to_string();
    let bar = indicatif::ProgressBar::new_spinner();
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let mut waited = false;
    let r = datamule_wire::start::wait_for_start(dir, |w| {
        // A line once (the spinner shows only on a terminal), then updates.
        if !waited {
            bar.suspend(|| eprintln!("{root}: {w} (Ctrl-C to stop)"));
        }
        waited = true;
        bar.set_message(format!("{root}: {w}"));
    });
    bar.finish_and_clear();
    let (info, _) = r?;
    if waited {
        eprintln!("{root}: the run has started ({} scenario minutes per second)", info.time_scale);
    }
    Ok(())
}

fn refuse_existing(file: &std::path::Path, force: bool) -> Result<()> {
    if file.exists() && !force {
        anyhow::bail!("{} exists; give --force to overwrite it", file.display());
    }
    Ok(())
}

fn print_export(stats: &datamule_probe::export::ExportStats, out: &std::path::Path) {
    let topics: Vec<String> = stats.topics.iter().map(|(t, n)| format!("{t} {n}")).collect();
    println!("MCAP written to {}: {} messages ({})", out.display(), stats.messages, topics.join(", "));
    if !stats.geo {
        println!("(positions in metres: no map topics; a scenario with `geo` positions adds them)");
    }
}
