//! Combining trials: each case is measured in several interleaved trials
//! and reported as the median of each statistic over them.

use datamule_supervisor::Spread;
use serde::Serialize;

/// One measured case.
#[derive(Debug, Clone, Serialize)]
pub struct Case {
    pub transport: &'static str,
    pub bytes: usize,
    /// Microseconds: one hop (half the round trip) for `hop`, the round
    /// trip for `bulk`.
    pub us: Spread,
}

pub(crate) fn spread_us(v: Vec<f64>, halve: bool) -> Spread {
    Spread::of(v.into_iter().map(|ns| ns / 1e3 / if halve { 2.0 } else { 1.0 }).collect())
}

/// Trials per case, interleaved across transports: the machine is shared
/// and noisy, so one trial's p50 can be off. The median over trials is
/// reported, with the spread of the trials' p50s.
pub(crate) const TRIALS: usize = 5;

pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// Per transport, the median over trials of each statistic.
pub(crate) fn combine(trials: Vec<Spread>) -> Spread {
    let pick = |f: fn(&Spread) -> f64| median(trials.iter().map(f).collect());
    Spread {
        count: trials.iter().map(|t| t.count).sum(),
        mean: pick(|t| t.mean),
        p50: pick(|t| t.p50),
        p95: pick(|t| t.p95),
        p99: pick(|t| t.p99),
        p999: pick(|t| t.p999),
        max: trials.iter().map(|t| t.max).fold(0.0, f64::max),
    }
}
