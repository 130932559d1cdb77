//! `datamule ledger get RUN_DIR SINK SEQ`: a delivered reading's payload,
//! read back from the run's ledger and verified against the run's key;
//! `datamule ledger verify RUN_DIR`: every reading's MAC checked. The key
//! is on disk only once the run has ended (`datamule_wire::seal`).
//! (`datamule ledger --run-dir ...` without a subcommand is the ledger
//! process the supervisor starts.)

use std::io::{IsTerminal, Write};
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use datamule_abi::MAC_LEN;
use datamule_wire::files::ledger as db;
use datamule_wire::rundir::RunDir;
use datamule_wire::seal::Key;

use crate::child::ChildArgs;

#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct LedgerArgs {
    #[command(subcommand)]
    pub command: Option<LedgerCommand>,
    #[command(flatten)]
    pub child: ChildArgs,
}

#[derive(Debug, clap::Subcommand)]
pub enum LedgerCommand {
    /// Write a delivered reading's payload to stdout (or --out), after
    /// checking its MAC with the run's key; what it is goes to stderr.
    Get {
        /// The run's directory (it holds ledger.sqlite and key).
        run_dir: PathBuf,
        /// The sink's id in the scenario.
        sink: String,
        /// The reading's sequence number (from 1).
        seq: u64,
        /// Write the payload to this file instead of stdout.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Check every delivered reading's MAC with the run's key (written when
    /// the run ended); exits non-zero if one does not verify.
    Verify {
        /// The run's directory (it holds ledger.sqlite and key).
        run_dir: PathBuf,
    },
}

/// The run's key, once the run has ended.
fn key_of(dir: &RunDir) -> Result<Key> {
    if !dir.key().exists() {
        bail!(
            "{}: no key yet: it is written when the run ends (a run still going, or one whose supervisor was \
             killed, has none on disk)",
            dir.key().display()
        );
    }
    Key::load(&dir.key()).context("cannot check the MAC")
}

pub fn verify(run_dir: PathBuf) -> Result<()> {
    let dir = RunDir::new(&run_dir);
    let path = dir.ledger_db();
    if !path.exists() {
        bail!("{}: no ledger here (is {} a run directory?)", path.display(), run_dir.display());
    }
    let key = key_of(&dir)?;
    let conn = db::open_read_only(&path).with_context(|| path.display().to_string())?;
    let mut bad = Vec::new();
    let n = db::each_stored(&conn, |r| {
        let mac: Option<[u8; MAC_LEN]> = r.mac.as_slice().try_into().ok();
        if !mac.is_some_and(|m| key.verify(&r.row.sink, r.row.seq, r.row.produced_at, &r.payload, &m)) {
            bad.push((r.row.sink, r.row.seq));
        }
    })
    .with_context(|| path.display().to_string())?;
    if bad.is_empty() {
        println!("{}: {n} readings, every MAC verifies", path.display());
        return Ok(());
    }
    for (sink, seq) in bad.iter().take(20) {
        println!("sink {sink} seq {seq}: MAC DOES NOT VERIFY");
    }
    bail!("{}: {} of {n} readings do not verify under {}", path.display(), bad.len(), dir.key().display())
}

pub fn get(run_dir: PathBuf, sink: String, seq: u64, out: Option<PathBuf>) -> Result<()> {
    let dir = RunDir::new(&run_dir);
    let path = dir.ledger_db();
    if !path.exists() {
        bail!("{}: no ledger here (is {} a run directory?)", path.display(), run_dir.display());
    }
    let conn = db::open_read_only(&path).with_context(|| path.display().to_string())?;
    let Some(r) = db::get(&conn, &sink, seq).with_context(|| path.display().to_string())? else {
        bail!("{}: no reading {seq} of sink `{sink}` was delivered", path.display());
    };
    let key = key_of(&dir)?;
    let mac: Option<[u8; MAC_LEN]> = r.mac.as_slice().try_into().ok();
    let verified = mac.is_some_and(|m| key.verify(&sink, seq, r.row.produced_at, &r.payload, &m));
    eprintln!(
        "sink {sink} seq {seq}: {} bytes, produced at {:.3} min, delivered at {:.3} min by {} at {}; MAC {}",
        r.payload.len(),
        r.row.produced_at,
        r.row.delivered_at,
        r.uav,
        r.base,
        if verified { "verified" } else { "DOES NOT VERIFY" }
    );
    if !verified {
        bail!("the stored reading does not match its MAC under {}", dir.key().display());
    }
    match out {
        Some(p) => std::fs::write(&p, &r.payload).with_context(|| p.display().to_string())?,
        None if std::io::stdout().is_terminal() => {
            eprintln!("(payload not written to a terminal: redirect stdout or give --out FILE)");
        }
        None => std::io::stdout().lock().write_all(&r.payload)?,
    }
    Ok(())
}
