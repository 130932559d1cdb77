//! The scenario a command names: a file, or the built-in network.

use std::path::PathBuf;

use anyhow::Result;
use datamule_planner::Scenario;

/// The scenario at `path`, or the built-in one.
pub fn load(path: &Option<PathBuf>) -> Result<Scenario> {
    Ok(match path {
        Some(p) => Scenario::load(p)?,
        None => Scenario::default_scenario(),
    })
}
