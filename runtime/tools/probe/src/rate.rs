//! `probe hz TOPIC`: message rate and period statistics per sender.

use std::collections::BTreeMap;

use datamule_wire::rundir::RunDir;
use serde::Serialize;

use crate::message::{collect, Received, Tap};
use crate::{attach, ProbeError};

/// Rate statistics of one topic, as `ros2 topic hz` prints them.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Rate {
    pub messages: usize,
    pub rate_hz: f64,
    pub period_mean_s: f64,
    pub period_min_s: f64,
    pub period_max_s: f64,
    pub period_std_s: f64,
}

/// Per-sender periods of one topic (each sender publishes its own stream;
/// mixing them would measure the interleaving).
pub fn rate_of(samples: &[Received], seconds: f64) -> Rate {
    let mut by_sender: BTreeMap<(u32, u32, u32), Vec<u64>> = BTreeMap::new();
    for (at, m) in samples {
        let h = m.header();
        by_sender.entry((h.sender, h.incarnation, m.uav().unwrap_or(0))).or_default().push(*at);
    }
    let mut periods = Vec::new();
    for times in by_sender.values() {
        periods.extend(times.windows(2).map(|w| (w[1].saturating_sub(w[0])) as f64 / 1e9));
    }
    let n = periods.len().max(1) as f64;
    let mean = periods.iter().sum::<f64>() / n;
    let var = periods.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / n;
    Rate {
        messages: samples.len(),
        rate_hz: if mean > 0.0 { 1.0 / mean } else { samples.len() as f64 / seconds.max(1e-9) },
        period_mean_s: mean,
        period_min_s: periods.iter().copied().reduce(f64::min).unwrap_or(0.0),
        period_max_s: periods.iter().copied().fold(0.0, f64::max),
        period_std_s: var.sqrt(),
    }
}

/// `probe hz TOPIC --seconds S`.
pub fn hz(dir: &RunDir, topic: &str, seconds: f64) -> Result<Rate, ProbeError> {
    let (info, node) = attach(dir)?;
    let tap = Tap::open(&node, &info, topic)?;
    // History samples arrive at once on connect; they are not a rate.
    let _ = collect(&node, std::slice::from_ref(&tap), 0.05);
    let got = collect(&node, std::slice::from_ref(&tap), seconds);
    Ok(rate_of(&got, seconds))
}
