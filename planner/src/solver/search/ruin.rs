//! The ruin step of ruin-and-recreate: strings of consecutive sinks taken
//! off routes near a random seed sink (SISR: Christiaens and Vanden
//! Berghe, "Slack Induction by String Removals for Vehicle Routing
//! Problems", Transportation Science 2020), so that the recreate can
//! rebuild that neighbourhood differently. Now and then a whole short
//! route goes, so a UAV can be left at home.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::ctx::Ctx;
use super::solution::Solution;

/// Average number of sinks removed (SISR's c-bar).
const AVERAGE_REMOVED: f64 = 10.0;
/// Longest string removed (SISR's L-max).
const MAX_STRING: usize = 10;
/// Chance that a ruin empties the shortest route outright.
const ROUTE_DROP: f64 = 0.05;

/// Take strings off routes near a random seed; returns the sinks removed
/// (in removal order) and the seed.
pub(super) fn ruin(ctx: &Ctx<'_>, sol: &mut Solution, rng: &mut ChaCha8Rng) -> (Vec<usize>, Option<usize>) {
    let mut removed = Vec::new();
    let flying: Vec<usize> = (0..sol.routes.len()).filter(|&r| !sol.routes[r].is_empty()).collect();
    if flying.is_empty() {
        return (removed, None);
    }
    if flying.len() > 1 && rng.random::<f64>() < ROUTE_DROP {
        let r = *flying.iter().min_by_key(|&&r| (sol.routes[r].len(), r)).expect("non-empty");
        let seq = sol.routes[r].seq.clone();
        if sol.set(ctx, r, Vec::new()) {
            return (seq, None);
        }
        // Its base is full: ruin strings instead.
    }
    let visited: usize = flying.iter().map(|&r| sol.routes[r].len()).sum();
    let avg_card = visited as f64 / flying.len() as f64;
    let l_max = (MAX_STRING as f64).min(avg_card).max(1.0);
    let k_max = (4.0 * AVERAGE_REMOVED / (1.0 + l_max) - 1.0).max(1.0);
    let strings = rng.random_range(1.0..=k_max + 1.0).floor() as usize;
    // The seed: a random visited sink.
    let r0 = flying[rng.random_range(0..flying.len())];
    let seed = sol.routes[r0].seq[rng.random_range(0..sol.routes[r0].len())];
    let mut ruined: Vec<usize> = Vec::new();
    for c in std::iter::once(seed).chain(ctx.near[seed].iter().copied()) {
        if ruined.len() >= strings {
            break;
        }
        let Some((r, j)) = sol.pos_of[c] else { continue };
        if ruined.contains(&r) {
            continue;
        }
        let len = sol.routes[r].len();
        let l = rng.random_range(1.0..=l_max.min(len as f64) + 1.0).floor().min(len as f64) as usize;
        // A window of length l holding position j.
        let lo = j.saturating_sub(l - 1);
        let hi = j.min(len - l);
        let start = rng.random_range(lo..=hi);
        let mut seq = sol.routes[r].seq.clone();
        let taken: Vec<usize> = seq.drain(start..start + l).collect();
        // What follows the string arrives earlier and may now wait longer
        // than its bound: those go too.
        if let Some(dropped) = sol.set_fitting(ctx, r, seq) {
            removed.extend(taken);
            removed.extend(dropped);
            ruined.push(r);
        }
    }
    (removed, Some(seed))
}
