//! A recording as MCAP, for Foxglove and any MCAP reader: `probe export
//! REC OUT.mcap`, and `probe record FILE.mcap` (which records natively
//! beside it, then exports).
//!
//! One channel per topic, JSON messages (`json` encoding) each with a JSON
//! Schema (`jsonschema` encoding) that describes it exactly (every field,
//! no others), in recording order:
//! - `/telemetry`, `/readiness`, `/control`: the messages the allocator
//!   received, as `probe echo --json` prints them;
//! - `/assignment`: the allocator's decisions (header cleared: the journal
//!   keeps what was decided, not the transport);
//! - `/allocator/step`, `/allocator/snapshot`, `/allocator/gap`,
//!   `/allocator/end`: the journal's own records.
//!
//! Log time is the record's own monotonic time (a message's receipt, a
//! step's time) mapped to wall time through the run's start
//! ([`datamule_wire::start::RunTime`], the epoch pair in the recording's
//! `run.json`), never before the start; a record without a time of its
//! own (control, decision, snapshot, gap) takes the last time before it,
//! and those first in the file (the snapshot a recording opens with) the
//! first time after them. A recording whose `run.json` has no start is
//! refused: its times cannot be placed. For a geographic scenario each
//! telemetry also goes to `/uav/<id>/fix` as `foxglove.LocationFix` (at
//! the flight altitude while airborne, in the UAV's colour), and the
//! network is on `/network` as `foxglove.GeoJSON`, once, at the first log
//! time, so Foxglove's Map panel shows the fleet over its sinks and bases.
//!
//! Chunks are LZ4-compressed, a compression the MCAP format defines and
//! Foxglove reads (LZ4, not zstd: liblz4 builds in a few seconds, libzstd
//! took 51 s of a 2-core release build); the tests read them back with
//! the Rust and the Python `mcap` readers.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

use datamule_abi::uav_to_allocator::{Telemetry, UavPhase};
use datamule_allocator::record::Record;
use datamule_planner::scenario::{Format, GeoFrame};
use datamule_planner::{Scenario, ScenarioLoadError};
use datamule_report::export::geojson;
use datamule_report::palette;
use datamule_wire::start::RunTime;
use mcap::records::MessageHeader;
use serde::Serialize;
use serde_json::{json, Value};

use crate::message::Message;
use crate::record::{io, read, Recording, RecordingError};

/// What an export wrote.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ExportStats {
    /// Messages per topic.
    pub topics: BTreeMap<String, u64>,
    pub messages: u64,
    /// Whether the positions are also on the map (a geographic scenario).
    pub geo: bool,
}

/// Export the recording at `rec` to `out` (MCAP).
pub fn export(rec: &Path, out: &Path) -> Result<ExportStats, RecordingError> {
    let r = read(rec)?;
    let clock = LogClock::new(&r).ok_or_else(|| RecordingError::NotStarted { path: rec.to_owned() })?;
    let scenario = scenario_of(&r).map_err(|source| RecordingError::Scenario { path: rec.to_owned(), source })?;
    write(&r, &scenario, clock, out)
}

fn mcap_err(out: &Path) -> impl Fn(mcap::McapError) -> RecordingError + '_ {
    move |e| RecordingError::Io { path: out.to_owned(), source: std::io::Error::other(e) }
}

/// The scenario the recording was made on (its text is in the header; the
/// run directory names it `scenario.toml` or `scenario.json`).
pub fn scenario_of(r: &Recording) -> Result<Scenario, ScenarioLoadError> {
    let format = Format::of(Path::new(&r.info.scenario_file)).unwrap_or(Format::Toml);
    Scenario::parse(&r.header.scenario_text, &r.info.scenario_file, format)
}

/// Write `r`, made on `scenario`, to `out` as MCAP, its log times from
/// `clock`.
fn write(r: &Recording, scenario: &Scenario, mut clock: LogClock, out: &Path) -> Result<ExportStats, RecordingError> {
    let file = std::fs::File::create(out).map_err(io(out))?;
    let opts = mcap::WriteOptions::new().compression(Some(mcap::Compression::Lz4)).profile("").library("datamule");
    let mut w = opts.create(BufWriter::new(file)).map_err(mcap_err(out))?;
    let mut channels = Channels::default();
    let mut stats = ExportStats { geo: scenario.geo.is_some(), ..ExportStats::default() };
    let problem = &scenario.problem;
    // The network once, at the first log time.
    if let Some(frame) = &scenario.geo {
        let fc = geojson::network(problem, frame);
        let msg = json!({ "geojson": serde_json::to_string(&fc).expect("GeoJSON serialises") });
        channels.put(&mut w, "/network", &FOXGLOVE_GEOJSON, &msg, clock.first, &mut stats).map_err(mcap_err(out))?;
    }
    for rec in &r.records {
        let t = clock.at(rec);
        let (topic, schema, msg) = topic_of(rec);
        channels.put(&mut w, topic, schema, &msg, t, &mut stats).map_err(mcap_err(out))?;
        if let (Record::Telemetry { msg, .. }, Some(frame)) = (rec, &scenario.geo) {
            let Some(uav) = problem.uavs.get(msg.uav as usize) else { continue };
            // A position that is not one (the allocator journals what it
            // received) has no fix: Foxglove's schema wants numbers.
            if !msg.pos.iter().all(|x| x.is_finite()) {
                continue;
            }
            let air = Airborne { altitude_m: scenario.export.altitude_m, colour: palette::uav(msg.uav as usize) };
            let fix = location_fix(frame, msg, t, &uav.id, &air);
            channels
                .put(&mut w, &format!("/uav/{}/fix", uav.id), &FOXGLOVE_LOCATION_FIX, &fix, t, &mut stats)
                .map_err(mcap_err(out))?;
        }
    }
    w.finish().map_err(mcap_err(out))?;
    Ok(stats)
}

/// Log times: monotonic record times mapped to wall time through the
/// run's start, never before it and never going back.
struct LogClock {
    time: RunTime,
    /// The first record's time of its own (the start if none has one):
    /// what the records before it take.
    first: u64,
    last: u64,
}

impl LogClock {
    /// None for a recording of a run that had not started.
    fn new(r: &Recording) -> Option<Self> {
        let time = RunTime::of(&r.info)?;
        let first = r.records.iter().find_map(own_time).map_or(time.epoch_wall_ns, |m| time.wall_ns_at(m));
        Some(LogClock { time, first, last: first })
    }

    fn at(&mut self, r: &Record) -> u64 {
        if let Some(mono) = own_time(r) {
            self.last = self.last.max(self.time.wall_ns_at(mono));
        }
        self.last
    }
}

/// A record's own monotonic time, if it has one.
fn own_time(r: &Record) -> Option<u64> {
    match r {
        Record::Readiness { recv_wall, .. } | Record::Telemetry { recv_wall, .. } => Some(*recv_wall),
        Record::Step { wall, .. } => Some(*wall),
        _ => None,
    }
}

/// A schema: its name and JSON Schema.
struct SchemaDef {
    name: &'static str,
    /// Its fields, every one required (see [`object`]).
    fields: fn() -> Vec<(&'static str, Value)>,
}

impl SchemaDef {
    fn schema(&self) -> Value {
        object(self.name, &(self.fields)())
    }
}

/// The topic, schema and JSON of a record.
fn topic_of(r: &Record) -> (&'static str, &'static SchemaDef, Value) {
    match r {
        Record::Telemetry { msg, .. } => ("/telemetry", &TELEMETRY, Message::Telemetry(*msg).to_json()),
        Record::Readiness { msg, .. } => ("/readiness", &READINESS, Message::Readiness(*msg).to_json()),
        Record::Control(c) => ("/control", &CONTROL, Message::Control(*c).to_json()),
        Record::Decision(a) => ("/assignment", &ASSIGNMENT, Message::Assignment(a.clone()).to_json()),
        Record::Step { now, wall } => ("/allocator/step", &STEP, json!({ "now": now, "mono_ns": wall })),
        Record::Snapshot(s) => (
            "/allocator/snapshot",
            &SNAPSHOT,
            json!({
                "round": s.round, "phase": format!("{:?}", s.phase).to_lowercase(), "epoch": s.epoch,
                "uavs": s.uavs.len(), "sinks": s.readiness.len(),
                "collected_round": s.collected_round, "dropped": s.dropped,
                "current_epochs": s.current.iter().map(|a| a.as_ref().map(|a| a.epoch)).collect::<Vec<_>>(),
            }),
        ),
        Record::Gap { lost_chunks } => ("/allocator/gap", &GAP, json!({ "lost_chunks": lost_chunks })),
        Record::End => ("/allocator/end", &END, json!({})),
    }
}

/// How a fix is drawn: the flight altitude above the ground while
/// airborne, and the UAV's colour (the live map's and the GeoJSON's).
struct Airborne {
    altitude_m: f64,
    colour: palette::Rgb,
}

fn location_fix(frame: &GeoFrame, t: &Telemetry, log_time: u64, id: &str, air: &Airborne) -> Value {
    let g = frame.to_geo(datamule_planner::node::Pos::new(t.pos[0], t.pos[1], t.pos[2]));
    // Flying, or holding over a sink (as the QGroundControl mission does,
    // at [export] altitude_m above home); standing at a base, on the ground.
    let airborne = matches!(UavPhase::from_wire(t.phase), Some(UavPhase::Flying | UavPhase::Waiting));
    let altitude = g[2] + if airborne { air.altitude_m } else { 0.0 };
    let [r, g_, b] = air.colour.unit();
    json!({
        "timestamp": { "sec": log_time / 1_000_000_000, "nsec": log_time % 1_000_000_000 },
        "frame_id": id,
        "latitude": g[0], "longitude": g[1], "altitude": (altitude * 100.0).round() / 100.0,
        "position_covariance": ([0.0f64; 9]),
        "position_covariance_type": 0,
        "color": { "r": r, "g": g_, "b": b, "a": 1.0 },
    })
}

/// Schemas and channels added so far, and each channel's sequence.
#[derive(Default)]
struct Channels {
    schemas: BTreeMap<&'static str, u16>,
    channels: BTreeMap<String, (u16, u32)>,
}

impl Channels {
    fn put<W: std::io::Write + std::io::Seek>(
        &mut self,
        w: &mut mcap::Writer<W>,
        topic: &str,
        schema: &SchemaDef,
        msg: &Value,
        log_time: u64,
        stats: &mut ExportStats,
    ) -> Result<(), mcap::McapError> {
        let schema_id = match self.schemas.get(schema.name) {
            Some(&id) => id,
            None => {
                let text = serde_json::to_vec(&schema.schema()).expect("schemas serialise");
                let id = w.add_schema(schema.name, "jsonschema", &text)?;
                self.schemas.insert(schema.name, id);
                id
            }
        };
        if !self.channels.contains_key(topic) {
            let id = w.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
            self.channels.insert(topic.to_owned(), (id, 0));
        }
        let (id, seq) = self.channels.get_mut(topic).expect("added above");
        *seq += 1;
        let header = MessageHeader { channel_id: *id, sequence: *seq, log_time, publish_time: log_time };
        w.write_to_known_channel(&header, &serde_json::to_vec(msg).expect("messages serialise"))?;
        *stats.topics.entry(topic.to_owned()).or_default() += 1;
        stats.messages += 1;
        Ok(())
    }
}

// JSON Schemas (draft 2020-12), each exact: every field the message has is
// required, and no other is allowed. Numbers that can be non-finite (NaN
// becomes JSON null) allow null.

fn int() -> Value {
    json!({ "type": "integer" })
}
fn num() -> Value {
    json!({ "type": ["number", "null"] })
}
fn string() -> Value {
    json!({ "type": "string" })
}
fn array(items: Value, n: Option<usize>) -> Value {
    match n {
        Some(n) => json!({ "type": "array", "items": items, "minItems": n, "maxItems": n }),
        None => json!({ "type": "array", "items": items }),
    }
}
fn object(title: &str, fields: &[(&str, Value)]) -> Value {
    let props: serde_json::Map<String, Value> = fields.iter().map(|(k, v)| ((*k).to_owned(), v.clone())).collect();
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": props,
        "required": fields.iter().map(|(k, _)| *k).collect::<Vec<_>>(),
        "additionalProperties": false,
    })
}
fn header() -> Value {
    object(
        "header",
        &[("sender", int()), ("incarnation", int()), ("seq", int()), ("sim_time", num()), ("mono_ns", int())],
    )
}

static TELEMETRY: SchemaDef = SchemaDef {
    name: "datamule.Telemetry",
    fields: || {
        vec![
            ("header", header()),
            ("uav", int()),
            ("phase", json!({ "enum": ["idle", "flying", "waiting", "delivering", "?"] })),
            ("pos", array(num(), Some(3))),
            ("at", int()),
            ("leg", json!({ "type": "array", "prefixItems": [int(), int(), num()], "minItems": 3, "maxItems": 3 })),
            ("energy_used", num()),
            ("carried_readings", int()),
            ("carried_bytes", int()),
            ("carried_staged_bytes", int()),
            ("epoch", int()),
            ("done", int()),
            ("last_collected", int()),
            ("epoch_recv_ns", int()),
            ("path_index", int()),
            ("stop_index", int()),
            ("at_time", num()),
            ("busy_until", num()),
            ("violations", array(int(), Some(4))),
        ]
    },
};

static READINESS: SchemaDef = SchemaDef {
    name: "datamule.Readiness",
    fields: || {
        vec![
            ("header", header()),
            ("sink", int()),
            ("pending", int()),
            ("pending_bytes", int()),
            ("buffered", int()),
            ("produced", int()),
            ("dropped", int()),
            ("oldest_pending_at", num()),
            ("last_collected_at", num()),
            ("last_collected_by", int()),
        ]
    },
};

static CONTROL: SchemaDef = SchemaDef {
    name: "datamule.Control",
    fields: || {
        vec![
            ("header", header()),
            ("phase", json!({ "enum": ["run", "drain"] })),
            ("epoch_ns", int()),
            ("scale", num()),
        ]
    },
};

static ASSIGNMENT: SchemaDef = SchemaDef {
    name: "datamule.Assignment",
    fields: || {
        let stop = object(
            "stop",
            &[
                ("node", int()),
                ("action", int()),
                ("leg_m", num()),
                ("arrive", num()),
                ("ready_at", num()),
                ("service", num()),
                ("max_wait", num()),
                ("latest", num()),
            ],
        );
        vec![
            ("header", header()),
            ("epoch", int()),
            ("uav", int()),
            ("round", int()),
            ("collect", array(int(), None)),
            ("land", json!({ "type": ["integer", "null"] })),
            ("path", array(stop, None)),
            ("planned_cost", num()),
            ("planned_energy", num()),
            ("trigger_published_ns", int()),
            ("commit_from", int()),
            ("prefix_from", int()),
            ("n_prefix", int()),
        ]
    },
};

static STEP: SchemaDef =
    SchemaDef { name: "datamule.AllocatorStep", fields: || vec![("now", num()), ("mono_ns", int())] };

static SNAPSHOT: SchemaDef = SchemaDef {
    name: "datamule.AllocatorSnapshot",
    fields: || {
        let opt_int = json!({ "type": ["integer", "null"] });
        vec![
            ("round", opt_int.clone()),
            ("phase", json!({ "enum": ["run", "drain"] })),
            ("epoch", int()),
            ("uavs", int()),
            ("sinks", int()),
            ("collected_round", array(opt_int.clone(), None)),
            ("dropped", int()),
            ("current_epochs", array(opt_int, None)),
        ]
    },
};

static GAP: SchemaDef = SchemaDef { name: "datamule.JournalGap", fields: || vec![("lost_chunks", int())] };

static END: SchemaDef = SchemaDef { name: "datamule.JournalEnd", fields: || vec![] };

/// Foxglove's well-known schemas for JSON, with the fields datamule
/// writes, each as Foxglove's published schema types it (numbers, never
/// null: `@foxglove/schemas`' JSON Schema; `scripts/check_mcap.py`
/// validates every message against that published text too).
static FOXGLOVE_LOCATION_FIX: SchemaDef = SchemaDef {
    name: "foxglove.LocationFix",
    fields: || {
        let number = || json!({ "type": "number" });
        let colour = object("foxglove.Color", &[("r", number()), ("g", number()), ("b", number()), ("a", number())]);
        let nsec = json!({ "type": "integer", "minimum": 0, "maximum": 999_999_999 });
        vec![
            ("timestamp", object("time", &[("sec", json!({ "type": "integer", "minimum": 0 })), ("nsec", nsec)])),
            ("frame_id", string()),
            ("latitude", number()),
            ("longitude", number()),
            ("altitude", number()),
            ("position_covariance", array(number(), Some(9))),
            ("position_covariance_type", json!({ "type": "integer", "enum": [0, 1, 2, 3] })),
            ("color", colour),
        ]
    },
};

static FOXGLOVE_GEOJSON: SchemaDef = SchemaDef { name: "foxglove.GeoJSON", fields: || vec![("geojson", string())] };

/// Every schema this exporter writes, by name (for tests and docs).
pub fn schemas() -> Vec<(&'static str, Value)> {
    [
        &TELEMETRY,
        &READINESS,
        &CONTROL,
        &ASSIGNMENT,
        &STEP,
        &SNAPSHOT,
        &GAP,
        &END,
        &FOXGLOVE_LOCATION_FIX,
        &FOXGLOVE_GEOJSON,
    ]
    .iter()
    .map(|s| (s.name, s.schema()))
    .collect()
}

#[cfg(test)]
mod tests {
    use datamule_abi::uav_to_allocator::Telemetry;
    use datamule_allocator::record::RecordingHeader;

    use super::*;

    fn recording(epoch_ns: u64, epoch_wall_ns: u64, records: Vec<Record>) -> Recording {
        let info =
            datamule_wire::rundir::RunInfo { epoch_ns, epoch_wall_ns, ..datamule_wire::rundir::RunInfo::example(1) };
        let header = RecordingHeader {
            format: 0,
            abi: 0,
            info_json: String::new(),
            scenario_text: String::new(),
            source: String::new(),
            started_wall_ns: 0,
        };
        Recording { header, info, records }
    }

    const EPOCH: u64 = 5_000_000_000;
    const WALL: u64 = 1_800_000_000_000_000_000;

    #[test]
    fn records_without_a_time_of_their_own_take_the_first_one_not_zero() {
        // The snapshot a recording opens with has no time: it takes the
        // first step's, never 0 (Foxglove showed 1970 for it).
        let r = recording(
            EPOCH,
            WALL,
            vec![
                Record::Gap { lost_chunks: 0 },
                Record::Step { now: 1.0, wall: EPOCH + 2_000 },
                Record::Control(Default::default()),
            ],
        );
        let mut c = LogClock::new(&r).expect("started");
        assert_eq!(c.first, WALL + 2_000);
        let times: Vec<u64> = r.records.iter().map(|rec| c.at(rec)).collect();
        assert_eq!(times, vec![WALL + 2_000, WALL + 2_000, WALL + 2_000]);
    }

    #[test]
    fn a_record_before_the_start_is_placed_at_the_start_and_times_never_go_back() {
        let t = |recv: u64| Record::Telemetry { msg: Telemetry::default(), recv_wall: recv };
        let r = recording(EPOCH, WALL, vec![t(EPOCH - 1_000_000), t(EPOCH + 10), t(EPOCH + 5)]);
        let mut c = LogClock::new(&r).unwrap();
        let times: Vec<u64> = r.records.iter().map(|rec| c.at(rec)).collect();
        assert_eq!(times, vec![WALL, WALL + 10, WALL + 10]);
    }

    #[test]
    fn a_recording_of_a_run_not_started_has_no_clock() {
        assert!(LogClock::new(&recording(0, 0, vec![])).is_none());
    }
}
