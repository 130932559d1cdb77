//! `probe latency`: publish-to-receive delay per topic, and the re-plan
//! path from a readiness message to the assignment it triggered arriving
//! at its UAV.

use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

use datamule_allocator::state::TriggerKind;
use datamule_supervisor::Spread;
use datamule_wire::clock::mono_ns;
use datamule_wire::rundir::RunDir;

use crate::message::{Message, Tap};
use crate::{attach, ProbeError, TOPICS};

/// The re-plan path's name in [`latency`]'s table: from a readiness.
pub const REPLAN_PATH: &str = "readiness->uav";
/// From any event a re-plan answered (a readiness, a telemetry, the
/// clock's round start or silence deadline, the drain's control); each
/// also has its own path, `telemetry->uav`, `clock->uav`, `control->uav`.
pub const EVENT_PATH: &str = "event->uav";
/// Its last part: an assignment published until its UAV received it.
pub const ASSIGNMENT_PATH: &str = "assignment->uav";

/// `probe latency --seconds S`: publish-to-receive delay per topic, from
/// the header's wall time, in microseconds; and the re-plan path
/// ([`REPLAN_PATH`]): a readiness published until the UAV received the
/// assignment it triggered (the assignment names its trigger's publish
/// time, the UAV's telemetry the receipt time of its epoch), the same from
/// every kind of event ([`EVENT_PATH`]; the kind is the message whose
/// publish time the assignment names, or else the clock's, whose time is
/// when its event was due); and its last leg ([`ASSIGNMENT_PATH`]): the
/// assignment published until received.
pub fn latency(dir: &RunDir, seconds: f64) -> Result<BTreeMap<String, Spread>, ProbeError> {
    let (info, node) = attach(dir)?;
    let taps: Vec<(String, Tap)> =
        TOPICS.iter().map(|t| Ok(((*t).to_owned(), Tap::open(&node, &info, t)?))).collect::<Result<_, ProbeError>>()?;
    let mut delays: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    // (uav, epoch) -> trigger publish time; -> receipt at the UAV.
    let mut triggered: BTreeMap<(u32, u64), u64> = BTreeMap::new();
    let mut received: BTreeMap<(u32, u64), u64> = BTreeMap::new();
    let mut sent: BTreeMap<(u32, u64), u64> = BTreeMap::new();
    // Publish time -> the kind of message published then.
    let mut kinds: HashMap<u64, &'static str> = HashMap::new();
    let start = Instant::now();
    // History arrives on connect, published long before: not a delay. The
    // first samples after connecting are skipped for the same reason.
    let since = mono_ns() + 50_000_000;
    while start.elapsed().as_secs_f64() < seconds {
        for (name, tap) in &taps {
            let mut got = Vec::new();
            tap.drain(&mut got);
            let fresh: Vec<_> = got.iter().filter(|(_, m)| m.header().mono_ns >= since).collect();
            for (_, m) in &fresh {
                match m {
                    Message::Assignment(a) => {
                        let key = (a.uav, a.epoch);
                        // The first send of an epoch, not its re-sends.
                        sent.entry(key).or_insert(a.header.mono_ns);
                        if a.trigger_published_ns >= since {
                            triggered.entry(key).or_insert(a.trigger_published_ns);
                        }
                    }
                    Message::Telemetry(t) => {
                        if t.epoch_recv_ns > 0 {
                            received.entry((t.uav, t.epoch)).or_insert(t.epoch_recv_ns);
                        }
                        kinds.insert(t.header.mono_ns, TriggerKind::Telemetry.name());
                    }
                    Message::Readiness(r) => {
                        kinds.insert(r.header.mono_ns, TriggerKind::Readiness.name());
                    }
                    Message::Control(c) => {
                        kinds.insert(c.header.mono_ns, TriggerKind::Control.name());
                    }
                    Message::Watermark(_) => {}
                }
            }
            delays
                .entry(name.clone())
                .or_default()
                .extend(fresh.iter().map(|(at, m)| at.saturating_sub(m.header().mono_ns) as f64 / 1e3));
        }
        if node.wait(Duration::from_millis(1)).is_err() {
            break;
        }
    }
    for (k, &t) in &triggered {
        let Some(&r) = received.get(k) else { continue };
        let us = r.saturating_sub(t) as f64 / 1e3;
        let kind = kinds.get(&t).copied().unwrap_or(TriggerKind::Clock.name());
        delays.entry(format!("{kind}->uav")).or_default().push(us);
        delays.entry(EVENT_PATH.to_owned()).or_default().push(us);
    }
    delays.entry(REPLAN_PATH.to_owned()).or_default();
    delays.entry(EVENT_PATH.to_owned()).or_default();
    let last_leg: Vec<f64> =
        sent.iter().filter_map(|(k, &t)| received.get(k).map(|&r| r.saturating_sub(t) as f64 / 1e3)).collect();
    delays.insert(ASSIGNMENT_PATH.to_owned(), last_leg);
    Ok(delays.into_iter().map(|(k, v)| (k, Spread::of(v))).collect())
}
