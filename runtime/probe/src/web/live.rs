//! What the live map shows, gathered by the read-only probes: the latest
//! telemetry of every UAV, readiness of every sink and assignment of every
//! UAV (subscribed like `probe echo`, believed only when of the right shape
//! and from the process the supervisor started for the sender they name),
//! the ledger's row count (read-only SQLite), the children's restarts
//! (`children.json`) and, once the run has ended, the summary's lost
//! readings, turned into one JSON document a few times a second.

use std::time::{Duration, Instant};

use datamule_ledger::db as ledger;
use datamule_planner::model::Node;
use datamule_planner::Problem;
use datamule_report::map::drawn_links;
use datamule_wire::abi::allocator_to_uav::Assignment;
use datamule_wire::abi::sink_to_allocator::Readiness;
use datamule_wire::abi::uav_to_allocator::Telemetry;
use datamule_wire::authority::{Role, Roster};
use datamule_wire::nodes::node_from_wire;
use datamule_wire::rundir::{read_json, ChildrenFile, RunDir, RunInfo};
use iceoryx2::identifiers::UniqueNodeId;
use rusqlite::Connection;
use serde_json::{json, Value};

use crate::message::{phase_name, Message, Received, Tap};
use crate::{attach, is_live, ProbeError};

/// How often the page's state is rebuilt and sent.
pub const PUBLISH_EVERY: Duration = Duration::from_millis(200);
/// How often the ledger and `children.json` are read.
const FILES_EVERY: Duration = Duration::from_secs(1);

/// The network, drawn once: bases, sinks, the links of P (sink-sink links
/// of a complete P left out, as on the SVG map), the UAVs.
pub fn network(p: &Problem, geo: bool) -> Value {
    let xy = |n: Node| xy(p, n);
    let links: Vec<[f64; 4]> = drawn_links(p)
        .map(|(a, b)| {
            let (a, b) = (xy(a), xy(b));
            [a[0], a[1], b[0], b[1]]
        })
        .collect();
    json!({
        "name": p.name,
        "geo": geo,
        "bases": p.bases.iter().enumerate().map(|(b, x)| json!({"id": x.id, "pos": xy(Node::Base(b))})).collect::<Vec<_>>(),
        "sinks": p.sinks.iter().enumerate().map(|(s, x)| json!({"id": x.id, "pos": xy(Node::Sink(s)), "revisit": x.revisit})).collect::<Vec<_>>(),
        "uavs": p.uavs.iter().map(|u| json!({"id": u.id, "battery": u.battery, "memory": u.memory})).collect::<Vec<_>>(),
        "links": links,
    })
}

/// The senders heard from so far, with their latest message.
fn heard<T>(latest: &[Option<T>]) -> impl Iterator<Item = (usize, &T)> {
    latest.iter().enumerate().filter_map(|(i, m)| m.as_ref().map(|m| (i, m)))
}

/// A node's position on the map: scenario metres, east and north.
fn xy(p: &Problem, n: Node) -> [f64; 2] {
    let q = p.pos(n);
    [q.x, q.y]
}

/// The latest of everything, per UAV and per sink.
#[derive(Debug)]
pub struct Live {
    telemetry: Vec<Option<Telemetry>>,
    readiness: Vec<Option<Readiness>>,
    assignment: Vec<Option<Box<Assignment>>>,
    drain: bool,
    /// The ledger, opened read-only once it exists.
    ledger: Option<Connection>,
    delivered: Option<u64>,
    /// From `summary.json`, once the run has ended: whether readings were
    /// lost is known only from the whole accounting, not from messages
    /// sampled at different instants.
    lost: Option<u64>,
    restarts: u64,
    /// Messages not believed (not from the process the supervisor started
    /// for the sender they name, or out of shape), dropped.
    refused: u64,
}

impl Live {
    pub fn new(p: &Problem) -> Self {
        Live {
            telemetry: vec![None; p.uavs.len()],
            readiness: vec![None; p.sinks.len()],
            assignment: vec![None; p.uavs.len()],
            drain: false,
            ledger: None,
            delivered: None,
            lost: None,
            restarts: 0,
            refused: 0,
        }
    }

    /// Take in one message (out-of-range senders are ignored: the map shows
    /// what the run's own processes say, never a stranger's index).
    pub fn take(&mut self, m: Message) {
        match m {
            Message::Telemetry(t) => {
                if let Some(slot) = self.telemetry.get_mut(t.uav as usize) {
                    *slot = Some(t);
                }
            }
            Message::Readiness(r) => {
                if let Some(slot) = self.readiness.get_mut(r.sink as usize) {
                    *slot = Some(r);
                }
            }
            Message::Assignment(a) => {
                if let Some(slot) = self.assignment.get_mut(a.uav as usize) {
                    *slot = Some(a);
                }
            }
            Message::Control(c) => self.drain = c.phase == 1,
            Message::Watermark(_) => {}
        }
    }

    /// Read the ledger's rows, the children's restarts and, once the run
    /// has `ended`, the summary's lost readings.
    pub fn read_files(&mut self, dir: &RunDir, ended: bool) {
        if self.ledger.is_none() {
            self.ledger = ledger::open_read_only(&dir.ledger_db()).ok();
        }
        if let Some(n) = self.ledger.as_ref().and_then(|db| ledger::row_count(db).ok()) {
            self.delivered = Some(n);
        }
        if ended {
            if let Ok(summary) = read_json::<Value>(&dir.summary()) {
                self.lost = summary["totals"]["lost"].as_u64();
            }
        }
        if let Some(c) = ChildrenFile::read(dir) {
            self.restarts = c.children.iter().map(|c| c.incarnation as u64).sum();
        }
    }

    /// The page's state at scenario time `now`.
    pub fn state(&self, p: &Problem, now: f64, live: bool) -> Value {
        let uavs: Vec<Value> = heard(&self.telemetry)
            .map(|(u, t)| {
                let uav = &p.uavs[u];
                json!({
                    "uav": u, "id": uav.id, "x": t.pos[0], "y": t.pos[1], "phase": phase_name(t.phase),
                    "battery_left": uav.battery.map(|b| b - t.energy_used), "battery": uav.battery,
                    "carried_readings": t.carried_readings, "carried_bytes": t.carried_bytes, "memory": uav.memory,
                    "seq": t.header.seq, "incarnation": t.header.incarnation, "epoch": t.epoch,
                    "route": self.remaining_route(p, u, t),
                })
            })
            .collect();
        let sinks: Vec<Value> = heard(&self.readiness)
            .map(|(s, r)| {
                let age = r.oldest_pending_at.is_finite().then(|| (now - r.oldest_pending_at).max(0.0));
                json!({"sink": s, "pending": r.pending, "pending_bytes": r.pending_bytes, "age": age})
            })
            .collect();
        let sum = |f: fn(&Readiness) -> u64| self.readiness.iter().flatten().map(f).sum::<u64>();
        let (produced, buffered, dropped) = (sum(|r| r.produced), sum(|r| r.buffered), sum(|r| r.dropped));
        let carried: u64 = self.telemetry.iter().flatten().map(|t| t.carried_readings as u64).sum();
        json!({
            "now": now, "live": live, "phase": if self.drain { "drain" } else { "run" },
            "uavs": uavs, "sinks": sinks,
            "counters": {"produced": produced, "delivered": self.delivered, "buffered": buffered, "carried": carried,
                         "dropped": dropped, "lost": self.lost, "restarts": self.restarts,
                         "refused": self.refused},
        })
    }

    /// The rest of UAV `u`'s assigned path, as positions: from the stop it
    /// flies to (`path_index`) to the landing. Empty when it is off plan or
    /// flies another epoch than the latest assignment.
    fn remaining_route(&self, p: &Problem, u: usize, t: &Telemetry) -> Vec<[f64; 2]> {
        let Some(a) = self.assignment[u].as_ref().filter(|a| a.epoch == t.epoch) else { return Vec::new() };
        let Ok(from) = usize::try_from(t.path_index) else { return Vec::new() };
        a.stops().iter().skip(from).filter_map(|s| node_from_wire(p, s.node)).map(|n| xy(p, n)).collect()
    }
}

/// What the map believes: a message of the right shape from the process
/// the supervisor started for the sender it names (as the allocator
/// checks them), so a stranger cannot move a UAV on the map.
struct Belief {
    roster: Roster,
    per_proc: usize,
    uavs: usize,
    sinks: usize,
}

impl Belief {
    fn believes(&mut self, node: &UniqueNodeId, m: &Message) -> bool {
        let (role, incarnation) = match m {
            Message::Telemetry(t) => {
                let u = t.uav as usize;
                if u >= self.uavs || !t.from_its_uav() || !t.pos.iter().all(|x| x.is_finite()) {
                    return false;
                }
                (Role::Uav(u), Some(t.header.incarnation))
            }
            Message::Readiness(r) => {
                let k = r.header.sender as usize;
                if r.sink as usize >= self.sinks || !r.from_its_host(self.per_proc) {
                    return false;
                }
                (Role::Sink(k), Some(r.header.incarnation))
            }
            Message::Assignment(a) => {
                if a.uav as usize >= self.uavs {
                    return false;
                }
                (Role::Allocator, Some(a.header.incarnation))
            }
            Message::Control(_) => (Role::Supervisor, None),
            Message::Watermark(w) => (Role::Ledger, Some(w.header.incarnation)),
        };
        self.roster.allows(node, role, incarnation)
    }
}

/// Follow the run at `dir`, calling `publish` with the page's state every
/// [`PUBLISH_EVERY`] while it runs and once more when it ends; then wait.
/// Returns when the process is asked to stop (SIGINT or SIGTERM, which
/// iceoryx2's handler turns into a failed wait).
pub fn follow(dir: &RunDir, p: &Problem, mut publish: impl FnMut(Value)) -> Result<(), ProbeError> {
    let (info, node): (RunInfo, _) = attach(dir)?;
    let taps = ["telemetry", "readiness", "assignment", "control"]
        .iter()
        .map(|t| Tap::open(&node, &info, t))
        .collect::<Result<Vec<_>, _>>()?;
    let clock = info.clock();
    let mut live = Live::new(p);
    let mut belief = Belief {
        roster: Roster::new(dir, info.supervisor_pid),
        per_proc: info.runtime.sinks_per_process,
        uavs: p.uavs.len(),
        sinks: p.sinks.len(),
    };
    let mut got: Vec<Received> = Vec::new();
    let mut files_at = Instant::now() - FILES_EVERY;
    let mut published = Instant::now() - PUBLISH_EVERY;
    loop {
        for t in &taps {
            t.drain_if(&mut got, |node, m| {
                let ok = belief.believes(node, m);
                live.refused += u64::from(!ok);
                ok
            });
        }
        for (_, m) in got.drain(..) {
            live.take(m);
        }
        let running = is_live(dir, &info);
        if files_at.elapsed() >= FILES_EVERY || !running {
            files_at = Instant::now();
            live.read_files(dir, !running);
        }
        if published.elapsed() >= PUBLISH_EVERY || !running {
            published = Instant::now();
            publish(live.state(p, clock.now(), running));
        }
        if !running {
            break;
        }
        if node.wait(Duration::from_millis(20)).is_err() {
            return Ok(());
        }
    }
    // The run is over: the page keeps its last state until we are stopped.
    while node.wait(Duration::from_secs(1)).is_ok() {}
    Ok(())
}
