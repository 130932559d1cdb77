//! `datamule experiment`: the paper's experiments, written as CSV, SVG and
//! PNG files.

use std::path::PathBuf;

use anyhow::{Context, Result};
use datamule_report::{experiments, png};

use crate::scenario::load;

#[derive(Debug, clap::Args)]
pub struct ExperimentArgs {
    /// The experiment, or `list`.
    pub name: String,
    /// The network to use as the paper's random network (default: the built-in one).
    pub scenario: Option<PathBuf>,
    /// Where to write the CSV and the figures.
    #[arg(long, default_value = "experiments")]
    pub out: PathBuf,
}

pub fn experiment(args: ExperimentArgs) -> Result<()> {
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
    let fonts = png::fonts();
    for (stem, svg) in &out.figures {
        let path = args.out.join(format!("{stem}.svg"));
        std::fs::write(&path, svg).with_context(|| format!("cannot write {}", path.display()))?;
        let png = path.with_extension("png");
        png::svg_to_png(svg, &png, &fonts)?;
        written.extend([path, png]);
    }
    print!("{}", out.table);
    println!("wrote {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    Ok(())
}
