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
    repair_routes(ctx, previous.routes.iter().map(|r| (r.uav, &r.collect[..])))
}

/// [`repair`] from each UAV's collections alone, in order (what a caller
/// that has not evaluated the previous plan holds).
pub(super) fn repair_routes<'r>(ctx: &Ctx<'_>, previous: impl IntoIterator<Item = (usize, &'r [usize])>) -> Solution {
    let mut sol = Solution::idle(ctx);
    let mut seen = vec![false; ctx.is_open.len()];
    for (uav, collect) in previous {
        if uav >= ctx.uavs.len() {
            continue;
        }
        let keep: Vec<usize> = collect
            .iter()
            .copied()
            .filter(|&s| s < ctx.is_open.len() && ctx.is_open[s] && !std::mem::replace(&mut seen[s], true))
            .collect();
        let _ = sol.set_fitting(ctx, uav, keep);
    }
    sol
}
