//! `datamule probe`: attach read-only to a live run, the way `ros2 topic`
//! or `iox2` do. Probes only subscribe (the supervisor leaves room for
//! [`ipc::PROBE_SLOTS`] of them on every service) and never publish; on
//! telemetry-like topics a slow probe loses samples rather than slowing a
//! publisher, and assignment publishers drop for a full probe rather than
//! block.
//!
//! Topics: `telemetry`, `readiness`, `assignment`, `watermark`, `control`.

use std::collections::BTreeMap;
use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use serde_json::{json, Value};
use thiserror::Error;

use crate::abi::allocator_to_uav::Assignment;
use crate::abi::ledger_to_sink::Watermarks;
use crate::abi::sink_to_allocator::Readiness;
use crate::abi::supervisor_to_all::Control;
use crate::abi::uav_to_allocator::{Telemetry, UavPhase};
use crate::abi::Header;
use crate::clock::wall_ns;
use crate::ipc::{self, Ipc, IpcError};
use crate::rundir::{RunDir, RunDirError, RunInfo};
use crate::summary::Spread;

pub const TOPICS: [&str; 5] = ["telemetry", "readiness", "assignment", "watermark", "control"];

#[derive(Debug, Error)]
pub enum ProbeError {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("no running run found under {0} (start one with `datamule run`, or give --run-dir)")]
    NoRun(PathBuf),
    #[error("several runs are running; give --run-dir: {0}")]
    Ambiguous(String),
    #[error("unknown topic `{0}` (one of telemetry, readiness, assignment, watermark, control)")]
    Topic(String),
}

/// Whether a run is still going: its supervisor lives and no summary yet.
pub fn is_live(dir: &RunDir, info: &RunInfo) -> bool {
    Path::new(&format!("/proc/{}", info.supervisor_pid)).exists() && !dir.summary().exists()
}

/// The run to attach to: the given directory, or the only live run under
/// `./runs`.
pub fn find_run(run_dir: Option<&Path>) -> Result<RunDir, ProbeError> {
    if let Some(d) = run_dir {
        return Ok(RunDir::new(d));
    }
    let root = PathBuf::from("runs");
    let mut live = Vec::new();
    for e in std::fs::read_dir(&root).into_iter().flatten().flatten() {
        let dir = RunDir::new(e.path());
        if dir.read_info().is_ok_and(|info| is_live(&dir, &info)) {
            live.push(dir);
        }
    }
    match live.len() {
        0 => Err(ProbeError::NoRun(root)),
        1 => Ok(live.remove(0)),
        _ => {
            Err(ProbeError::Ambiguous(live.iter().map(|d| d.root.display().to_string()).collect::<Vec<_>>().join(", ")))
        }
    }
}

pub(crate) fn attach(dir: &RunDir) -> Result<(RunInfo, Node<Ipc>), ProbeError> {
    let info = dir.read_info()?;
    let config = ipc::run_config(&info.prefix)?;
    let node = ipc::node(&config, &format!("probe-{}", std::process::id()))?;
    Ok((info, node))
}

/// `probe list`: nodes and services of the run.
pub fn list(dir: &RunDir) -> Result<String, ProbeError> {
    let (info, node) = attach(dir)?;
    let config = ipc::run_config(&info.prefix)?;
    let mut out = String::new();
    let mut nodes = Vec::new();
    let _ = Node::<Ipc>::list(&config, |state| {
        let (kind, name) = match &state {
            NodeState::Alive(v) => ("alive", v.details().as_ref().map(|d| d.name().to_string())),
            NodeState::Dead(v) => ("dead", v.details().as_ref().map(|d| d.name().to_string())),
            _ => ("unknown", None),
        };
        nodes.push((name.unwrap_or_else(|| "?".into()), kind));
        CallbackProgression::Continue
    });
    nodes.sort();
    let _ = writeln!(out, "nodes ({}):", nodes.len());
    for (name, kind) in &nodes {
        let _ = writeln!(out, "  {name:<24} {kind}");
    }
    let mut services = Vec::new();
    let _ = ipc::Ipc::list(&config, |s| {
        services.push((s.static_details.name().to_string(), format!("{:?}", s.static_details.messaging_pattern())));
        CallbackProgression::Continue
    });
    services.sort();
    let _ = writeln!(out, "services ({}):", services.len());
    for (name, pattern) in &services {
        let ports = ports_of(&node, name, pattern);
        let kind = pattern.split(['(', ' ']).next().unwrap_or("?");
        let _ = writeln!(out, "  {name:<28} {kind:<18} {ports}");
    }
    Ok(out)
}

fn ports_of(node: &Node<Ipc>, name: &str, pattern: &str) -> String {
    macro_rules! pubsub {
        ($t:ty) => {
            ipc::open_pubsub::<$t>(node, name).map(|f| {
                let d = f.dynamic_config();
                format!("{} publishers, {} subscribers", d.number_of_publishers(), d.number_of_subscribers())
            })
        };
    }
    let r = if pattern.starts_with("PublishSubscribe") {
        match name {
            ipc::TELEMETRY => pubsub!(Telemetry),
            ipc::READINESS => pubsub!(Readiness),
            ipc::ASSIGNMENT => pubsub!(Assignment),
            ipc::WATERMARK => pubsub!(Watermarks),
            ipc::CONTROL => pubsub!(Control),
            ipc::JOURNAL => pubsub!(crate::abi::allocator_journal::JournalChunk),
            _ => return String::new(),
        }
    } else if pattern.starts_with("Event") {
        ipc::open_event(node, name).map(|f| {
            let d = f.dynamic_config();
            format!("{} notifiers, {} listeners", d.number_of_notifiers(), d.number_of_listeners())
        })
    } else {
        return String::new();
    };
    r.unwrap_or_else(|e| e.detail)
}

/// One decoded message.
#[derive(Debug, Clone)]
pub struct Decoded {
    pub header: Header,
    pub json: Value,
}

fn header_json(h: &Header) -> Value {
    json!({"sender": h.sender, "incarnation": h.incarnation, "seq": h.seq, "sim_time": h.sim_time, "wall_ns": h.wall_ns})
}

fn decode_telemetry(t: &Telemetry) -> Value {
    let phase = match UavPhase::from_wire(t.phase) {
        Some(UavPhase::Idle) => "idle",
        Some(UavPhase::Flying) => "flying",
        Some(UavPhase::Waiting) => "waiting",
        Some(UavPhase::Delivering) => "delivering",
        None => "?",
    };
    json!({"header": header_json(&t.header), "uav": t.uav, "phase": phase, "pos": t.pos, "at": t.at,
           "leg": [t.leg_from, t.leg_to, t.leg_remaining_m], "energy_used": t.energy_used,
           "carried_readings": t.carried_readings, "carried_bytes": t.carried_bytes, "epoch": t.epoch,
           "done": t.done, "last_collected": t.last_collected, "epoch_recv_ns": t.epoch_recv_ns})
}

fn decode_readiness(r: &Readiness) -> Value {
    json!({"header": header_json(&r.header), "sink": r.sink, "pending": r.pending, "pending_bytes": r.pending_bytes,
           "buffered": r.buffered, "produced": r.produced, "dropped": r.dropped,
           "oldest_pending_at": if r.oldest_pending_at.is_finite() { json!(r.oldest_pending_at) } else { Value::Null },
           "last_collected_at": r.last_collected_at, "last_collected_by": r.last_collected_by})
}

fn decode_assignment(a: &Assignment) -> Value {
    let n = (a.n_collect as usize).min(a.collect.len());
    json!({"header": header_json(&a.header), "epoch": a.epoch, "uav": a.uav, "round": a.round,
           "collect": &a.collect[..n], "ready_at": &a.ready_at[..n], "base": a.base,
           "via": &a.via[..(a.n_via as usize).min(a.via.len())], "trigger_published_ns": a.trigger_published_ns})
}

fn decode_watermarks(w: &Watermarks) -> Value {
    let n = (w.count as usize).min(w.sink.len());
    let marks: BTreeMap<String, u64> = (0..n).map(|k| (w.sink[k].to_string(), w.upto[k])).collect();
    json!({"header": header_json(&w.header), "upto": marks})
}

fn decode_control(c: &Control) -> Value {
    json!({"header": header_json(&c.header), "phase": if c.phase == 1 { "drain" } else { "run" },
           "epoch_ns": c.epoch_ns, "scale": c.scale})
}

/// A subscriber to any topic, decoding what it receives.
enum Tap {
    Telemetry(iceoryx2::port::subscriber::Subscriber<Ipc, Telemetry, ()>),
    Readiness(iceoryx2::port::subscriber::Subscriber<Ipc, Readiness, ()>),
    Assignment(iceoryx2::port::subscriber::Subscriber<Ipc, Assignment, ()>),
    Watermark(iceoryx2::port::subscriber::Subscriber<Ipc, Watermarks, ()>),
    Control(iceoryx2::port::subscriber::Subscriber<Ipc, Control, ()>),
}

impl Tap {
    fn open(node: &Node<Ipc>, topic: &str) -> Result<Tap, ProbeError> {
        Ok(match topic {
            "telemetry" => Tap::Telemetry(ipc::subscriber(&ipc::open_pubsub(node, ipc::TELEMETRY)?, ipc::TELEMETRY)?),
            "readiness" => Tap::Readiness(ipc::subscriber(&ipc::open_pubsub(node, ipc::READINESS)?, ipc::READINESS)?),
            "assignment" => {
                Tap::Assignment(ipc::subscriber(&ipc::open_pubsub(node, ipc::ASSIGNMENT)?, ipc::ASSIGNMENT)?)
            }
            "watermark" => Tap::Watermark(ipc::subscriber(&ipc::open_pubsub(node, ipc::WATERMARK)?, ipc::WATERMARK)?),
            "control" => Tap::Control(ipc::subscriber(&ipc::open_pubsub(node, ipc::CONTROL)?, ipc::CONTROL)?),
            other => return Err(ProbeError::Topic(other.to_owned())),
        })
    }

    /// Everything received since the last call, with its receive time.
    fn drain(&self, out: &mut Vec<(u64, Decoded)>) {
        macro_rules! take {
            ($s:expr, $f:expr) => {
                while let Ok(Some(m)) = $s.receive() {
                    let p = m.payload();
                    out.push((wall_ns(), Decoded { header: p.header, json: $f(p) }));
                }
            };
        }
        match self {
            Tap::Telemetry(s) => take!(s, decode_telemetry),
            Tap::Readiness(s) => take!(s, decode_readiness),
            Tap::Assignment(s) => take!(s, decode_assignment),
            Tap::Watermark(s) => take!(s, decode_watermarks),
            Tap::Control(s) => take!(s, decode_control),
        }
    }
}

/// Poll `taps` for `seconds` (or until `stop` says so), every 5 ms.
fn collect(
    node: &Node<Ipc>,
    taps: &[Tap],
    seconds: f64,
    mut stop: impl FnMut(&[(u64, Decoded)]) -> bool,
) -> Vec<(u64, Decoded)> {
    let mut got = Vec::new();
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds && !stop(&got) {
        for t in taps {
            t.drain(&mut got);
        }
        if node.wait(Duration::from_millis(5)).is_err() {
            break;
        }
    }
    got
}

/// `probe echo TOPIC`: decoded messages, as JSON lines or human lines.
pub fn echo(
    dir: &RunDir,
    topic: &str,
    count: usize,
    json_lines: bool,
    mut emit: impl FnMut(String),
) -> Result<(), ProbeError> {
    let (_, node) = attach(dir)?;
    let tap = Tap::open(&node, topic)?;
    let mut shown = 0;
    let start = Instant::now();
    while shown < count && start.elapsed() < Duration::from_secs(60) {
        let mut got = Vec::new();
        tap.drain(&mut got);
        for (_, d) in got.into_iter().take(count - shown) {
            emit(if json_lines { d.json.to_string() } else { human(topic, &d.json) });
            shown += 1;
        }
        if node.wait(Duration::from_millis(5)).is_err() {
            break;
        }
    }
    Ok(())
}

fn human(topic: &str, v: &Value) -> String {
    let h = &v["header"];
    let head = format!(
        "[{topic} from {}#{} seq {} t={:.2}]",
        h["sender"],
        h["incarnation"],
        h["seq"],
        h["sim_time"].as_f64().unwrap_or(0.0)
    );
    let mut body = v.as_object().cloned().unwrap_or_default();
    body.remove("header");
    let fields: Vec<String> = body.iter().map(|(k, x)| format!("{k}={x}")).collect();
    format!("{head} {}", fields.join(" "))
}

/// Rate statistics of one topic, as `ros2 topic hz` prints them.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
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
pub fn rate_of(samples: &[(u64, Decoded)], seconds: f64) -> Rate {
    let mut by_sender: BTreeMap<(u32, u32, u64), Vec<u64>> = BTreeMap::new();
    for (at, d) in samples {
        let id = (d.header.sender, d.header.incarnation, d.json.get("uav").and_then(Value::as_u64).unwrap_or(0));
        by_sender.entry(id).or_default().push(*at);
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
    let (_, node) = attach(dir)?;
    let tap = Tap::open(&node, topic)?;
    // History samples arrive at once on connect; they are not a rate.
    let _ = collect(&node, std::slice::from_ref(&tap), 0.05, |_| false);
    let got = collect(&node, std::slice::from_ref(&tap), seconds, |_| false);
    Ok(rate_of(&got, seconds))
}

/// The re-plan path's name in [`latency`]'s table.
pub const REPLAN_PATH: &str = "readiness->uav";
/// Its last part: an assignment published until its UAV received it.
pub const ASSIGNMENT_PATH: &str = "assignment->uav";

/// `probe latency --seconds S`: publish-to-receive delay per topic, from
/// the header's wall time, in microseconds; and the re-plan path
/// ([`REPLAN_PATH`]): a readiness published until the UAV received the
/// assignment it triggered (the assignment names its trigger's publish
/// time, the UAV's telemetry the receipt time of its epoch); and its last
/// leg ([`ASSIGNMENT_PATH`]): the assignment published until received.
pub fn latency(dir: &RunDir, seconds: f64) -> Result<BTreeMap<String, Spread>, ProbeError> {
    let (_, node) = attach(dir)?;
    let taps: Vec<(String, Tap)> =
        TOPICS.iter().map(|t| Ok(((*t).to_owned(), Tap::open(&node, t)?))).collect::<Result<_, ProbeError>>()?;
    let mut delays: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    // (uav, epoch) -> trigger publish time; -> receipt at the UAV.
    let mut triggered: BTreeMap<(u64, u64), u64> = BTreeMap::new();
    let mut received: BTreeMap<(u64, u64), u64> = BTreeMap::new();
    let mut sent: BTreeMap<(u64, u64), u64> = BTreeMap::new();
    let start = Instant::now();
    // History arrives on connect, published long before: not a delay. The
    // first samples after connecting are skipped for the same reason.
    let since = wall_ns() + 50_000_000;
    while start.elapsed().as_secs_f64() < seconds {
        for (name, tap) in &taps {
            let mut got = Vec::new();
            tap.drain(&mut got);
            let fresh: Vec<_> = got.iter().filter(|(_, d)| d.header.wall_ns >= since).collect();
            for (_, d) in &fresh {
                let u64_of = |k: &str| d.json.get(k).and_then(Value::as_u64).unwrap_or(0);
                let key = (u64_of("uav"), u64_of("epoch"));
                match name.as_str() {
                    "assignment" => {
                        // The first send of an epoch, not its re-sends.
                        sent.entry(key).or_insert(d.header.wall_ns);
                        if u64_of("trigger_published_ns") >= since {
                            triggered.entry(key).or_insert(u64_of("trigger_published_ns"));
                        }
                    }
                    "telemetry" if u64_of("epoch_recv_ns") > 0 => {
                        received.entry(key).or_insert(u64_of("epoch_recv_ns"));
                    }
                    _ => {}
                }
            }
            delays
                .entry(name.clone())
                .or_default()
                .extend(fresh.iter().map(|(at, d)| at.saturating_sub(d.header.wall_ns) as f64 / 1e3));
        }
        if node.wait(Duration::from_millis(1)).is_err() {
            break;
        }
    }
    let path: Vec<f64> =
        triggered.iter().filter_map(|(k, &t)| received.get(k).map(|&r| r.saturating_sub(t) as f64 / 1e3)).collect();
    delays.insert(REPLAN_PATH.to_owned(), path);
    let last_leg: Vec<f64> =
        sent.iter().filter_map(|(k, &t)| received.get(k).map(|&r| r.saturating_sub(t) as f64 / 1e3)).collect();
    delays.insert(ASSIGNMENT_PATH.to_owned(), last_leg);
    Ok(delays.into_iter().map(|(k, v)| (k, Spread::of(v))).collect())
}

/// `probe status`: a table of UAVs and sinks from their latest messages.
pub fn status(dir: &RunDir, seconds: f64) -> Result<String, ProbeError> {
    let (info, node) = attach(dir)?;
    let (scenario, _) = dir.scenario(&info)?;
    let p = &scenario.problem;
    let taps = [Tap::open(&node, "telemetry")?, Tap::open(&node, "readiness")?];
    let got = collect(&node, &taps, seconds, |_| false);
    let mut uavs: BTreeMap<u64, Value> = BTreeMap::new();
    let mut sinks: BTreeMap<u64, Value> = BTreeMap::new();
    for (_, d) in got {
        if let Some(u) = d.json.get("phase").and(d.json.get("uav")).and_then(Value::as_u64) {
            uavs.insert(u, d.json);
        } else if let Some(s) = d.json.get("sink").and_then(Value::as_u64) {
            sinks.insert(s, d.json);
        }
    }
    let now = info.clock().now();
    let mut out = format!("run {} at t = {now:.1} min\n", dir.root.display());
    let _ = writeln!(
        out,
        "{:<10} {:<11} {:>17} {:>9} {:>8} {:>6}",
        "UAV", "state", "position (m)", "battery", "carried", "epoch"
    );
    for (u, t) in &uavs {
        let id = p.uavs.get(*u as usize).map_or("?", |x| x.id.as_str());
        let pos = &t["pos"];
        let battery = p
            .uavs
            .get(*u as usize)
            .and_then(|x| x.battery)
            .map_or("-".to_owned(), |b| format!("{:.0}", b - t["energy_used"].as_f64().unwrap_or(0.0)));
        let _ = writeln!(
            out,
            "{id:<10} {:<11} {:>8.0},{:>8.0} {battery:>9} {:>8} {:>6}",
            t["phase"].as_str().unwrap_or("?"),
            pos[0].as_f64().unwrap_or(0.0),
            pos[1].as_f64().unwrap_or(0.0),
            t["carried_readings"].as_u64().unwrap_or(0),
            t["epoch"].as_u64().unwrap_or(0) % 1_000_000
        );
    }
    let _ = writeln!(out, "{:<10} {:>8} {:>9} {:>12}", "sink", "pending", "buffered", "oldest (min)");
    for (s, r) in &sinks {
        let id = p.sinks.get(*s as usize).map_or("?", |x| x.id.as_str());
        let age = r["oldest_pending_at"].as_f64().map_or("-".to_owned(), |t| format!("{:.1}", now - t));
        let n = |k: &str| r[k].as_u64().unwrap_or(0);
        let _ = writeln!(out, "{id:<10} {:>8} {:>9} {age:>12}", n("pending"), n("buffered"));
    }
    Ok(out)
}
