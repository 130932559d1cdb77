//! The hidden roles the supervisor starts its children as: `datamule
//! ledger|allocator|sink|uav --run-dir DIR --index I --incarnation N`.

use std::path::PathBuf;

use anyhow::Result;
use datamule_wire::authority::Role;
use datamule_wire::rundir::RunDir;

#[derive(Debug, clap::Args)]
pub struct ChildArgs {
    #[arg(long, hide = true)]
    pub run_dir: Option<PathBuf>,
    #[arg(long, default_value_t = 0, hide = true)]
    pub index: usize,
    #[arg(long, default_value_t = 0, hide = true)]
    pub incarnation: u32,
    /// (allocator) take inputs from a replayer instead of the run.
    #[arg(long, hide = true)]
    pub replay: bool,
}

/// Run a child until SIGTERM.
pub fn child(role: Role, a: ChildArgs) -> Result<()> {
    let Some(run_dir) = &a.run_dir else {
        anyhow::bail!("the {} child needs --run-dir DIR (the supervisor gives it)", role.name());
    };
    let dir = RunDir::new(run_dir);
    match role {
        Role::Ledger => datamule_ledger::run(&dir, a.incarnation)?,
        Role::Allocator => datamule_allocator::run(&dir, a.incarnation, a.replay)?,
        Role::Sink => datamule_sinks::run(&dir, a.index, a.incarnation)?,
        Role::Uav => datamule_uavs::run(&dir, a.index, a.incarnation)?,
        other => anyhow::bail!("{} is not a child the supervisor starts", other.name()),
    }
    Ok(())
}
