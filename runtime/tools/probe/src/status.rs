//! `probe status`: a table of UAVs and sinks from their latest messages.

use std::collections::BTreeMap;
use std::fmt::Write;

use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_supervisor::summary::human_bytes;
use datamule_wire::rundir::RunDir;

use crate::message::{collect, phase_name, Message, Tap};
use crate::{node_of, started, ProbeError};

/// `probe status`: a table of UAVs and sinks from their latest messages.
pub fn status(dir: &RunDir, seconds: f64) -> Result<String, ProbeError> {
    let (info, time) = started(dir)?;
    let node = node_of(dir, &info)?;
    let (scenario, _) = dir.scenario(&info)?;
    let p = &scenario.problem;
    let taps = [Tap::open(&node, &info, "telemetry")?, Tap::open(&node, &info, "readiness")?];
    let got = collect(&node, &taps, seconds);
    let mut uavs: BTreeMap<u32, Telemetry> = BTreeMap::new();
    let mut sinks: BTreeMap<u32, Readiness> = BTreeMap::new();
    for (_, m) in got {
        match m {
            Message::Telemetry(t) => {
                uavs.insert(t.uav, t);
            }
            Message::Readiness(r) => {
                sinks.insert(r.sink, r);
            }
            _ => {}
        }
    }
    let now = time.now();
    let mut out = format!("run {} at t = {now:.1} min\n", dir.root.display());
    let _ = writeln!(
        out,
        "{:<10} {:<11} {:>17} {:>9} {:>8} {:>23} {:>6}",
        "UAV", "state", "position (m)", "battery", "carried", "payload / memory", "epoch"
    );
    for (u, t) in &uavs {
        let id = p.uavs.get(*u as usize).map_or("?", |x| x.id.as_str());
        let battery = p
            .uavs
            .get(*u as usize)
            .and_then(|x| x.battery)
            .map_or("-".to_owned(), |b| format!("{:.0}", b - t.energy_used));
        let memory = p.uavs.get(*u as usize).and_then(|x| x.memory).map_or("-".to_owned(), |m| human_bytes(m as f64));
        let payload = format!("{} / {memory}", human_bytes(t.carried_bytes as f64));
        let _ = writeln!(
            out,
            "{id:<10} {:<11} {:>8.0},{:>8.0} {battery:>9} {:>8} {payload:>23} {:>6}",
            phase_name(t.phase),
            t.pos[0],
            t.pos[1],
            t.carried_readings,
            t.epoch % 1_000_000
        );
    }
    let _ = writeln!(
        out,
        "{:<10} {:>8} {:>12} {:>9} {:>12}",
        "sink", "pending", "pending data", "buffered", "oldest (min)"
    );
    for (s, r) in &sinks {
        let id = p.sinks.get(*s as usize).map_or("?", |x| x.id.as_str());
        let age =
            if r.oldest_pending_at.is_finite() { format!("{:.1}", now - r.oldest_pending_at) } else { "-".into() };
        let data = human_bytes(r.pending_bytes as f64);
        let _ = writeln!(out, "{id:<10} {:>8} {data:>12} {:>9} {age:>12}", r.pending, r.buffered);
    }
    Ok(out)
}
