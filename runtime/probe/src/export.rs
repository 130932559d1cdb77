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
//! step's time) mapped to wall time through the run's epoch pair in
//! `run.json`; a record without a time of its own (control, decision,
//! snapshot, gap) takes the last time before it. For a geographic scenario
//! each telemetry also goes to `/uav/<id>/fix` as `foxglove.LocationFix`,
//! and the network is on `/network` as `foxglove.GeoJSON`, once, so
//! Foxglove's Map panel shows the fleet over its sinks and bases.

use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::Path;

use datamule_allocator::record::Record;
use datamule_planner::scenario::{Format, GeoFrame};
use datamule_planner::{Scenario, ScenarioLoadError};
use datamule_report::export::geojson;
use datamule_wire::abi::uav_to_allocator::Telemetry;
use datamule_wire::rundir::RunInfo;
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
    let scenario = scenario_of(&r).map_err(|source| RecordingError::Scenario { path: rec.to_owned(), source })?;
    write(&r, &scenario, out)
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

/// Write `r`, made on `scenario`, to `out` as MCAP.
pub fn write(r: &Recording, scenario: &Scenario, out: &Path) -> Result<ExportStats, RecordingError> {
    let file = std::fs::File::create(out).map_err(io(out))?;
    let opts = mcap::WriteOptions::new().compression(None).profile("").library("datamule");
    let mut w = opts.create(BufWriter::new(file)).map_err(mcap_err(out))?;
    let mut channels = Channels::default();
    let mut stats = ExportStats { geo: scenario.geo.is_some(), ..ExportStats::default() };
    let mut clock = LogClock::new(&r.info);
    let problem = &scenario.problem;
    // The network once, at the first record's time.
    if let (Some(frame), Some(first)) = (&scenario.geo, r.records.first()) {
        let fc = geojson::network(problem, frame);
        let msg = json!({ "geojson": serde_json::to_string(&fc).expect("GeoJSON serialises") });
        let t = LogClock::new(&r.info).at(first);
        channels.put(&mut w, "/network", &FOXGLOVE_GEOJSON, &msg, t, &mut stats).map_err(mcap_err(out))?;
    }
    for rec in &r.records {
        let t = clock.at(rec);
        let (topic, schema, msg) = topic_of(rec);
        channels.put(&mut w, topic, schema, &msg, t, &mut stats).map_err(mcap_err(out))?;
        if let (Record::Telemetry { msg, .. }, Some(frame)) = (rec, &scenario.geo) {
            if let Some(uav) = problem.uavs.get(msg.uav as usize) {
                let fix = location_fix(frame, msg, t, &uav.id);
                channels
                    .put(&mut w, &format!("/uav/{}/fix", uav.id), &FOXGLOVE_LOCATION_FIX, &fix, t, &mut stats)
                    .map_err(mcap_err(out))?;
            }
        }
    }
    w.finish().map_err(mcap_err(out))?;
    Ok(stats)
}

/// Log times: monotonic record times mapped to wall time, never going back.
struct LogClock {
    offset: i128,
    last: u64,
}

impl LogClock {
    fn new(info: &RunInfo) -> Self {
        let offset = if info.epoch_wall_ns > 0 { info.epoch_wall_ns as i128 - info.epoch_ns as i128 } else { 0 };
        LogClock { offset, last: 0 }
    }

    fn at(&mut self, r: &Record) -> u64 {
        let own = match r {
            Record::Readiness { recv_wall, .. } | Record::Telemetry { recv_wall, .. } => Some(*recv_wall),
            Record::Step { wall, .. } => Some(*wall),
            _ => None,
        };
        if let Some(mono) = own {
            let wall = (mono as i128 + self.offset).clamp(0, u64::MAX as i128) as u64;
            self.last = self.last.max(wall);
        }
        self.last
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

fn location_fix(frame: &GeoFrame, t: &Telemetry, log_time: u64, id: &str) -> Value {
    let g = frame.to_geo(datamule_planner::node::Pos::new(t.pos[0], t.pos[1], t.pos[2]));
    json!({
        "timestamp": { "sec": log_time / 1_000_000_000, "nsec": log_time % 1_000_000_000 },
        "frame_id": id,
        "latitude": g[0], "longitude": g[1], "altitude": g[2],
        "position_covariance": ([0.0f64; 9]),
        "position_covariance_type": 0,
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

/// Foxglove's well-known schemas, as Foxglove publishes them for JSON.
static FOXGLOVE_LOCATION_FIX: SchemaDef = SchemaDef {
    name: "foxglove.LocationFix",
    fields: || {
        vec![
            ("timestamp", object("time", &[("sec", int()), ("nsec", int())])),
            ("frame_id", string()),
            ("latitude", num()),
            ("longitude", num()),
            ("altitude", num()),
            ("position_covariance", array(num(), Some(9))),
            ("position_covariance_type", json!({ "type": "integer", "enum": [0, 1, 2, 3] })),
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
