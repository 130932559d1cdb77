//! What the live map shows, gathered by the read-only probes: the latest
//! telemetry of every UAV, readiness of every sink and assignment of every
//! UAV (subscribed like `probe echo`, believed only when of the right shape
//! and from the process the supervisor started for the sender they name),
//! the ledger's row count (read-only SQLite), the children's restarts
//! (`children.json`) and, once the run has ended, the summary's final
//! counts, turned into one JSON document a few times a second.
//!
//! Time is the run's ([`RunTime`]): the follower waits for the start
//! (publishing a "starting" state with the processes ready so far), so the
//! page's clock never reads a time before it. Each UAV gets a line that
//! says what it does and, when idle, why (from its assignment: when it
//! leaves, or that the round's plan does without it).

use std::time::{Duration, Instant};

use datamule_abi::allocator_to_uav::{Assignment, StopAction};
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::uav_to_allocator::{Telemetry, UavPhase};
use datamule_planner::model::Node;
use datamule_planner::node::Pos;
use datamule_planner::scenario::GeoFrame;
use datamule_planner::Problem;
use datamule_report::map::drawn_links;
use datamule_report::palette;
use datamule_supervisor::summary::Summary;
use datamule_wire::authority::{Member, Roster};
use datamule_wire::clock::mono_ns;
use datamule_wire::files::ledger;
use datamule_wire::nodes::node_from_wire;
use datamule_wire::rundir::{read_json, ChildrenFile, RunDir};
use datamule_wire::start::{self, RunTime, Waiting};
use iceoryx2::identifiers::UniqueNodeId;
use rusqlite::Connection;
use serde_json::{json, Value};

use crate::message::{phase_name, Message, Received, Tap};
use crate::{node_of, ProbeError};

/// How often the page's state is rebuilt and sent.
pub const PUBLISH_EVERY: Duration = Duration::from_millis(200);
/// How often the ledger and `children.json` are read.
const FILES_EVERY: Duration = Duration::from_secs(1);

/// The network, drawn once: bases, sinks, the links of P (sink-sink links
/// of a complete P left out, as on the SVG map), the UAVs with their
/// colours, the colours of every other mark, the round length, and for a
/// geographic scenario every node's latitude and longitude and a linear
/// map from metres to degrees about the network's centre (for the
/// pointer's coordinates; within a metre over a city).
pub fn network(p: &Problem, geo: Option<&GeoFrame>, round_minutes: f64) -> Value {
    let xy = |n: Node| xy(p, n);
    let links: Vec<[f64; 4]> = drawn_links(p)
        .map(|(a, b)| {
            let (a, b) = (xy(a), xy(b));
            [a[0], a[1], b[0], b[1]]
        })
        .collect();
    let latlon = |n: Node| geo.map(|f| f.to_geo(p.pos(n))).map(|g| [g[0], g[1]]);
    json!({
        "name": p.name,
        "geo": geo.is_some(),
        "round_minutes": round_minutes,
        "bases": p.bases.iter().enumerate().map(|(b, x)| json!({"id": x.id, "pos": xy(Node::Base(b)), "latlon": latlon(Node::Base(b))})).collect::<Vec<_>>(),
        "sinks": p.sinks.iter().enumerate().map(|(s, x)| json!({"id": x.id, "pos": xy(Node::Sink(s)), "revisit": x.revisit, "latlon": latlon(Node::Sink(s))})).collect::<Vec<_>>(),
        "uavs": p.uavs.iter().enumerate().map(|(u, x)| json!({"id": x.id, "battery": x.battery, "memory": x.memory, "colour": palette::uav(u).hex()})).collect::<Vec<_>>(),
        "links": links,
        "colours": {
            "base": palette::BASE.hex(), "link": palette::LINK.hex(), "sink_idle": palette::SINK_IDLE.hex(),
            "sink_fresh": palette::SINK_FRESH.hex(), "sink_old": palette::SINK_OLD.hex(),
        },
        "degrees": geo.map(|f| degrees_per_metre(p, f)),
    })
}

/// Latitude and longitude about the centre of the network's bounding box,
/// as `lat = lat0 + a x + b y` (and the same for the longitude): the
/// derivatives of the exact projection, taken over 1 km.
fn degrees_per_metre(p: &Problem, f: &GeoFrame) -> Value {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for q in p.bases.iter().map(|b| b.pos).chain(p.sinks.iter().map(|s| s.pos)) {
        lo = [lo[0].min(q.x), lo[1].min(q.y)];
        hi = [hi[0].max(q.x), hi[1].max(q.y)];
    }
    let (cx, cy) = ((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0);
    let at = |dx: f64, dy: f64| f.to_geo(Pos::new(cx + dx, cy + dy, 0.0));
    let step = 1000.0;
    let (g0, ge, gn) = (at(0.0, 0.0), at(step, 0.0), at(0.0, step));
    json!({
        "at": [cx, cy],
        "lat": [g0[0], (ge[0] - g0[0]) / step, (gn[0] - g0[0]) / step],
        "lon": [g0[1], (ge[1] - g0[1]) / step, (gn[1] - g0[1]) / step],
    })
}

/// The page's state while the run starts: no clock, no fleet yet.
pub fn starting(w: Waiting) -> Value {
    let (ready, children) = match w {
        Waiting::NoRun => (0, 0),
        Waiting::Starting { ready, children } => (ready, children),
    };
    json!({
        "now": null, "live": true, "phase": "starting", "uavs": [], "sinks": [],
        "starting": { "ready": ready, "children": children, "text": w.to_string() },
        "counters": {},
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
    /// `summary.json`, once the run has ended: the final counts (the
    /// latest messages are not one instant; whether readings were lost is
    /// known only from the whole accounting).
    summary: Option<Summary>,
    restarts: u64,
    /// Messages not believed (not from the process the supervisor started
    /// for the sender they name, or out of shape), dropped.
    refused: u64,
    /// The run's round length, minutes (when an idle UAV's next round is).
    round_minutes: f64,
}

impl Live {
    pub fn new(p: &Problem, round_minutes: f64) -> Self {
        Live {
            telemetry: vec![None; p.uavs.len()],
            readiness: vec![None; p.sinks.len()],
            assignment: vec![None; p.uavs.len()],
            drain: false,
            ledger: None,
            delivered: None,
            summary: None,
            restarts: 0,
            refused: 0,
            round_minutes,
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
    /// has `ended`, its summary.
    pub fn read_files(&mut self, dir: &RunDir, ended: bool) {
        if self.ledger.is_none() {
            self.ledger = ledger::open_read_only(&dir.ledger_db()).ok();
        }
        if let Some(n) = self.ledger.as_ref().and_then(|db| ledger::row_count(db).ok()) {
            self.delivered = Some(n);
        }
        if ended && self.summary.is_none() {
            self.summary = read_json::<Summary>(&dir.summary()).ok();
        }
        if let Some(c) = ChildrenFile::read(dir) {
            self.restarts = c.children.iter().map(|c| c.incarnation as u64).sum();
        }
    }

    /// The page's state at scenario time `now`, the run's clock at
    /// monotonic instant `mono_ns`. Once the run has ended and its summary
    /// is read, the counters are the summary's (`final`).
    pub fn state(&self, p: &Problem, now: f64, mono_ns: u64, live: bool) -> Value {
        let uavs: Vec<Value> = heard(&self.telemetry)
            .map(|(u, t)| {
                let uav = &p.uavs[u];
                let a = self.assignment[u].as_deref();
                json!({
                    "uav": u, "id": uav.id, "x": t.pos[0], "y": t.pos[1], "phase": phase_name(t.phase),
                    "status": uav_status(p, t, a, now, self.round_minutes),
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
                let colour = palette::sink(u64::from(r.pending), age, p.sinks[s].revisit).hex();
                json!({"sink": s, "pending": r.pending, "pending_bytes": r.pending_bytes, "age": age, "colour": colour})
            })
            .collect();
        let counters = match &self.summary {
            Some(s) => {
                let t = &s.totals;
                json!({"produced": t.produced, "delivered": t.delivered, "buffered": t.buffered, "carried": t.carried,
                       "dropped": t.dropped, "lost": t.lost, "restarts": s.restarts.get("total").copied().unwrap_or(0),
                       "refused": self.refused, "final": true})
            }
            None => {
                let sum = |f: fn(&Readiness) -> u64| self.readiness.iter().flatten().map(f).sum::<u64>();
                let carried: u64 = self.telemetry.iter().flatten().map(|t| t.carried_readings as u64).sum();
                json!({"produced": sum(|r| r.produced), "delivered": self.delivered, "buffered": sum(|r| r.buffered),
                       "carried": carried, "dropped": sum(|r| r.dropped), "lost": null, "restarts": self.restarts,
                       "refused": self.refused, "final": false})
            }
        };
        json!({
            "now": now, "mono_ns": mono_ns, "live": live, "phase": if self.drain { "drain" } else { "run" },
            "uavs": uavs, "sinks": sinks, "counters": counters,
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
                (Member::uav(u), Some(t.header.incarnation))
            }
            Message::Readiness(r) => {
                let k = r.header.sender as usize;
                if r.sink as usize >= self.sinks || !r.from_its_host(self.per_proc) {
                    return false;
                }
                (Member::sink(k), Some(r.header.incarnation))
            }
            Message::Assignment(a) => {
                if a.uav as usize >= self.uavs {
                    return false;
                }
                (Member::ALLOCATOR, Some(a.header.incarnation))
            }
            Message::Control(_) => (Member::SUPERVISOR, None),
            Message::Watermark(w) => (Member::LEDGER, Some(w.header.incarnation)),
        };
        self.roster.allows(node, role, incarnation)
    }
}

/// What UAV `t` does, in words, and when idle why: from its assignment
/// `a` (if it flies that epoch), at scenario time `now`.
fn uav_status(p: &Problem, t: &Telemetry, a: Option<&Assignment>, now: f64, round_minutes: f64) -> String {
    let id = |w| node_from_wire(p, w).map_or("?", |n| p.node_id(n));
    let plan = a.filter(|a| a.epoch == t.epoch && t.epoch != 0);
    match UavPhase::from_wire(t.phase) {
        Some(UavPhase::Flying) => format!("flying to {}", id(t.leg_to)),
        Some(UavPhase::Waiting) if t.busy_until > now => {
            format!("at {} until t = {:.1} min (data maturing, transfer)", id(t.at), t.busy_until)
        }
        Some(UavPhase::Waiting) => format!("collecting at {}", id(t.at)),
        Some(UavPhase::Delivering) => format!("delivering at {}", id(t.at)),
        None => "unknown state".to_owned(),
        Some(UavPhase::Idle) => {
            let Some(a) = plan else {
                return match a {
                    Some(_) => "idle: its new plan is on the way".to_owned(),
                    None => "idle: no plan heard for it yet".to_owned(),
                };
            };
            let next_round = (f64::from(a.round) + 1.0) * round_minutes;
            if a.n_collect == 0 {
                return format!(
                    "idle: round {}'s plan gives it no sinks; next round at t = {next_round:.1} min",
                    a.round
                );
            }
            let from = usize::try_from(t.path_index).ok();
            let next = from.and_then(|k| {
                a.stops().iter().skip(k).find(|s| StopAction::from_wire(s.action) == Some(StopAction::Collect))
            });
            match (from, next) {
                (None, _) => "idle: off its plan, waiting for a new one".to_owned(),
                (Some(_), Some(s)) if t.busy_until > now => format!(
                    "idle: leaves at t = {:.1} min; next collection at t = {:.1} min ({})",
                    t.busy_until,
                    s.arrive,
                    id(s.node)
                ),
                (Some(_), Some(s)) => format!("idle: next collection at t = {:.1} min ({})", s.arrive, id(s.node)),
                (Some(_), None) => {
                    format!("idle: round {} flown; next round at t = {next_round:.1} min", a.round)
                }
            }
        }
    }
}

/// Follow the run at `dir`, calling `publish` with the page's state: while
/// it starts, at each change of what it waits for; then every
/// [`PUBLISH_EVERY`] while it runs and once more when it ends; then wait.
/// Returns when the process is asked to stop (SIGINT or SIGTERM, which
/// iceoryx2's handler turns into a failed wait).
pub fn follow(dir: &RunDir, p: &Problem, mut publish: impl FnMut(Value)) -> Result<(), ProbeError> {
    let (info, time): (_, RunTime) = start::wait_for_start(dir, |w| publish(starting(w)))?;
    let node = node_of(dir, &info)?;
    let taps = ["telemetry", "readiness", "assignment", "control"]
        .iter()
        .map(|t| Tap::open(&node, &info, t))
        .collect::<Result<Vec<_>, _>>()?;
    let mut live = Live::new(p, info.round_minutes);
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
        let running = start::run_alive(dir, &info);
        if files_at.elapsed() >= FILES_EVERY || !running {
            files_at = Instant::now();
            live.read_files(dir, !running);
        }
        if published.elapsed() >= PUBLISH_EVERY || !running {
            published = Instant::now();
            let m = mono_ns();
            publish(live.state(p, time.minutes_at(m), m, running));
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

#[cfg(test)]
mod tests {
    use datamule_abi::allocator_to_uav::Stop;
    use datamule_planner::Scenario;
    use datamule_wire::nodes::node_to_wire;

    use super::*;

    fn problem() -> Problem {
        let text = r#"
name = "status"
[[base]]
id = "B1"
pos = [0.0, 0.0, 0.0]
[[sink]]
id = "S1"
pos = [300.0, 0.0, 0.0]
revisit = 2.0
energy = 1.0
[[uav]]
id = "D1"
base = "B1"
speed = 300.0
"#;
        Scenario::parse(text, "status.toml", datamule_planner::scenario::Format::Toml).unwrap().problem
    }

    fn idle(epoch: u64, path_index: i32, busy_until: f64) -> Telemetry {
        Telemetry { phase: UavPhase::Idle as u32, epoch, path_index, busy_until, ..Telemetry::default() }
    }

    #[test]
    fn an_idle_uav_says_why_from_its_assignment() {
        let p = problem();
        let (b1, s1) = (node_to_wire(&p, Node::Base(0)), node_to_wire(&p, Node::Sink(0)));
        assert_eq!(uav_status(&p, &idle(0, -1, -1.0), None, 1.0, 4.0), "idle: no plan heard for it yet");
        // A plan without sinks for it: the model's choice, said as such.
        let mut a = Assignment { epoch: 7, round: 2, ..Assignment::default() };
        let s = uav_status(&p, &idle(7, 0, -1.0), Some(&a), 9.0, 4.0);
        assert_eq!(s, "idle: round 2's plan gives it no sinks; next round at t = 12.0 min");
        // A plan that leaves later: when, and for which sink.
        a.n_stops = 2;
        a.n_collect = 1;
        a.path[0] = Stop { node: s1, action: StopAction::Collect as u32, arrive: 3.5, ..Stop::default() };
        a.path[1] = Stop { node: b1, action: StopAction::Land as u32, arrive: 5.0, ..Stop::default() };
        let s = uav_status(&p, &idle(7, 0, 2.5), Some(&a), 1.0, 4.0);
        assert_eq!(s, "idle: leaves at t = 2.5 min; next collection at t = 3.5 min (S1)");
        // Flown, back at a base.
        let s = uav_status(&p, &idle(7, 2, -1.0), Some(&a), 6.0, 4.0);
        assert_eq!(s, "idle: round 2 flown; next round at t = 12.0 min");
        // An older plan than the one heard for it.
        assert_eq!(uav_status(&p, &idle(6, 0, -1.0), Some(&a), 1.0, 4.0), "idle: its new plan is on the way");
        let flying = Telemetry { phase: UavPhase::Flying as u32, leg_to: s1, ..Telemetry::default() };
        assert_eq!(uav_status(&p, &flying, None, 1.0, 4.0), "flying to S1");
    }

    #[test]
    fn before_the_start_the_page_has_no_clock() {
        let s = starting(Waiting::Starting { ready: 2, children: 5 });
        assert!(s["now"].is_null());
        assert_eq!(s["phase"], "starting");
        assert_eq!(s["starting"]["text"], "waiting for the run to start: 2 of 5 processes ready");
    }
}
