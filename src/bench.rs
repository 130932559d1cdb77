//! `datamule bench`: transports and live re-planning measured side by side.

use anyhow::Result;
use datamule_bench::Part;

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Run only these parts, comma-separated: hop, bulk, floor, answer, handover, payload, replan,
    /// idle (default: all).
    #[arg(long, value_delimiter = ',', value_parser = parse_part)]
    pub only: Vec<Part>,
}

fn parse_part(s: &str) -> Result<Part, String> {
    Part::parse(s).ok_or_else(|| {
        let names: Vec<&str> = Part::ALL.iter().map(|p| p.name()).collect();
        format!("`{s}`: expected one of {}", names.join(", "))
    })
}

pub fn bench(args: BenchArgs) -> Result<()> {
    use datamule_bench as bench;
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
