//! A probe's subscription to any topic, and what it receives: the message
//! itself, typed (copied out of shared memory), with the time it arrived.
//! JSON only for display ([`Message::to_json`]).

use std::time::{Duration, Instant};

use datamule_abi::allocator_to_uav::Assignment;
use datamule_abi::ledger_to_sink::Watermarks;
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::supervisor_to_all::{Control, Phase};
use datamule_abi::uav_to_allocator::{Telemetry, UavPhase};
use datamule_abi::Header;
use datamule_wire::clock::mono_ns;
use datamule_wire::ipc::{self, Ipc, Subscriber};
use datamule_wire::rundir::RunInfo;
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::prelude::{Node, PayloadHeader};
use serde_json::{json, Value};

use crate::ProbeError;

/// One message of a topic, as its sender sent it.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    Telemetry(Telemetry),
    Readiness(Readiness),
    Assignment(Box<Assignment>),
    Watermark(Box<Watermarks>),
    Control(Control),
}

/// A message and when the probe received it (wall ns).
pub type Received = (u64, Message);

impl Message {
    pub fn header(&self) -> &Header {
        match self {
            Message::Telemetry(m) => &m.header,
            Message::Readiness(m) => &m.header,
            Message::Assignment(m) => &m.header,
            Message::Watermark(m) => &m.header,
            Message::Control(m) => &m.header,
        }
    }

    /// The UAV the message is of or for, where it names one.
    pub fn uav(&self) -> Option<u32> {
        match self {
            Message::Telemetry(t) => Some(t.uav),
            Message::Assignment(a) => Some(a.uav),
            _ => None,
        }
    }

    /// The message as JSON, for `probe echo`.
    pub fn to_json(&self) -> Value {
        match self {
            Message::Telemetry(m) => decode_telemetry(m),
            Message::Readiness(m) => decode_readiness(m),
            Message::Assignment(m) => decode_assignment(m),
            Message::Watermark(m) => decode_watermarks(m),
            Message::Control(m) => decode_control(m),
        }
    }
}

/// The name `probe echo` and `probe status` show for a UAV phase.
pub fn phase_name(phase: u32) -> &'static str {
    match UavPhase::from_wire(phase) {
        Some(UavPhase::Idle) => "idle",
        Some(UavPhase::Flying) => "flying",
        Some(UavPhase::Waiting) => "waiting",
        Some(UavPhase::Delivering) => "delivering",
        None => "?",
    }
}

fn header_json(h: &Header) -> Value {
    json!({"sender": h.sender, "incarnation": h.incarnation, "seq": h.seq, "sim_time": h.sim_time, "mono_ns": h.mono_ns})
}

fn decode_telemetry(t: &Telemetry) -> Value {
    let phase = phase_name(t.phase);
    json!({"header": header_json(&t.header), "uav": t.uav, "phase": phase, "pos": t.pos, "at": t.at,
           "leg": [t.leg_from, t.leg_to, t.leg_remaining_m], "energy_used": t.energy_used,
           "carried_readings": t.carried_readings, "carried_bytes": t.carried_bytes,
           "carried_staged_bytes": t.carried_staged_bytes, "epoch": t.epoch,
           "done": t.done, "last_collected": t.last_collected, "epoch_recv_ns": t.epoch_recv_ns,
           "path_index": t.path_index, "stop_index": t.stop_index, "at_time": t.at_time, "busy_until": t.busy_until,
           "violations": t.violations})
}

fn decode_readiness(r: &Readiness) -> Value {
    json!({"header": header_json(&r.header), "sink": r.sink, "pending": r.pending, "pending_bytes": r.pending_bytes,
           "buffered": r.buffered, "produced": r.produced, "dropped": r.dropped,
           "oldest_pending_at": if r.oldest_pending_at.is_finite() { json!(r.oldest_pending_at) } else { Value::Null },
           "last_collected_at": r.last_collected_at, "last_collected_by": r.last_collected_by})
}

fn decode_assignment(a: &Assignment) -> Value {
    let path: Vec<Value> = a
        .stops()
        .iter()
        .map(|s| {
            json!({"node": s.node, "action": s.action, "leg_m": s.leg_m, "arrive": s.arrive, "ready_at": s.ready_at,
                   "service": s.service, "max_wait": s.max_wait, "latest": s.latest})
        })
        .collect();
    json!({"header": header_json(&a.header), "epoch": a.epoch, "uav": a.uav, "round": a.round,
           "collect": a.collections().collect::<Vec<_>>(), "land": a.land(), "path": path,
           "planned_cost": a.planned_cost, "planned_energy": a.planned_energy,
           "trigger_published_ns": a.trigger_published_ns,
           "commit_from": a.commit_from, "prefix_from": a.prefix_from, "n_prefix": a.n_prefix})
}

fn decode_watermarks(w: &Watermarks) -> Value {
    let n = (w.count as usize).min(w.sink.len());
    let marks: std::collections::BTreeMap<String, u64> = (0..n).map(|k| (w.sink[k].to_string(), w.upto[k])).collect();
    json!({"header": header_json(&w.header), "upto": marks})
}

fn decode_control(c: &Control) -> Value {
    json!({"header": header_json(&c.header), "phase": if Phase::of(c) == Phase::Drain { "drain" } else { "run" },
           "epoch_ns": c.epoch_ns, "scale": c.scale})
}

/// A subscriber to any topic.
#[derive(Debug)]
pub enum Tap {
    Telemetry(Subscriber<Telemetry>),
    Readiness(Subscriber<Readiness>),
    /// Every UAV's assignment service.
    Assignment(Vec<Subscriber<Assignment>>),
    Watermark(Subscriber<Watermarks>),
    Control(Subscriber<Control>),
}

impl Tap {
    /// A tap on `topic` of the run `info` describes.
    pub fn open(node: &Node<Ipc>, info: &RunInfo, short: &str) -> Result<Tap, ProbeError> {
        use datamule_abi::topic::{ASSIGNMENT, CONTROL, READINESS, TELEMETRY, WATERMARK};
        Ok(match short {
            s if s == TELEMETRY.short => Tap::Telemetry(ipc::subscriber(node, &TELEMETRY, 0)?),
            s if s == READINESS.short => Tap::Readiness(ipc::subscriber(node, &READINESS, 0)?),
            s if s == ASSIGNMENT.short && info.uavs == 0 => return Err(ProbeError::NoUavs),
            s if s == ASSIGNMENT.short => Tap::Assignment(ipc::assignment_subscribers(node, info.uavs)?),
            s if s == WATERMARK.short => Tap::Watermark(ipc::subscriber(node, &WATERMARK, 0)?),
            s if s == CONTROL.short => Tap::Control(ipc::subscriber(node, &CONTROL, 0)?),
            other => return Err(ProbeError::Topic(other.to_owned())),
        })
    }

    /// Everything received since the last call, with its receipt time.
    pub fn drain(&self, out: &mut Vec<Received>) {
        self.drain_if(out, |_, _| true);
    }

    /// What `accept` takes of everything received since the last call
    /// (copied out of shared memory first), given the sample's sender node.
    pub fn drain_if(&self, out: &mut Vec<Received>, mut accept: impl FnMut(&UniqueNodeId, &Message) -> bool) {
        macro_rules! take {
            ($s:expr, $wrap:expr) => {
                while let Ok(Some(m)) = $s.receive() {
                    let msg = $wrap(*m.payload());
                    if accept(&m.header().node_id(), &msg) {
                        out.push((mono_ns(), msg));
                    }
                }
            };
        }
        match self {
            Tap::Telemetry(s) => take!(s, Message::Telemetry),
            Tap::Readiness(s) => take!(s, Message::Readiness),
            Tap::Assignment(subs) => {
                for s in subs {
                    take!(s, |a| Message::Assignment(Box::new(a)))
                }
            }
            Tap::Watermark(s) => take!(s, |w| Message::Watermark(Box::new(w))),
            Tap::Control(s) => take!(s, Message::Control),
        }
    }
}

/// Poll `taps` for `seconds`, every 5 ms.
pub fn collect(node: &Node<Ipc>, taps: &[Tap], seconds: f64) -> Vec<Received> {
    let mut got = Vec::new();
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        for t in taps {
            t.drain(&mut got);
        }
        if node.wait(Duration::from_millis(5)).is_err() {
            break;
        }
    }
    got
}
