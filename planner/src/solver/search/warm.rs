//! A warm start: a previous plan repaired for a new state. Each UAV keeps
//! the sinks of its previous route that are still open, in their order,
//! from wherever it now is, as far as they still fit (bounds, battery,
//! memory, a way to a base); a sink that no longer fits is left for the
//! search to place again, with every other open sink not on a route.

use super::ctx::Ctx;
use super::solution::Solution;
use crate::plan::RoundPlan;

/// The previous plan's routes, kept where they still hold.
pub(super) fn repair(ctx: &Ctx<'_>, previous: &RoundPlan) -> Solution {
    let mut sol = Solution::idle(ctx);
    let mut seen = vec![false; ctx.is_open.len()];
    for r in &previous.routes {
        if r.uav >= ctx.uavs.len() {
            continue;
        }
        let keep: Vec<usize> = r
            .collect
            .iter()
            .copied()
            .filter(|&s| s < ctx.is_open.len() && ctx.is_open[s] && !std::mem::replace(&mut seen[s], true))
            .collect();
        let _ = sol.set_fitting(ctx, r.uav, keep);
    }
    sol
}
