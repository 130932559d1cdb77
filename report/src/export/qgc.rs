//! QGroundControl missions: one `.plan` file (JSON, QGC's plan format
//! version 1, mission version 2) per UAV that flies in the round.
//!
//! The mission is the flown path: a takeoff (MAV_CMD_NAV_TAKEOFF, 22) at
//! the start base, the UAV's planned speed (MAV_CMD_DO_CHANGE_SPEED, 178:
//! ground speed, in m/s; a UAV flies one speed, so once, right after the
//! takeoff: without it a PX4 multirotor flies its default 5 m/s and every
//! arrival after the first leg is late), a waypoint (MAV_CMD_NAV_WAYPOINT,
//! 16) at every node of the path (intermediates over P included, the
//! delivery base last), a loiter (MAV_CMD_NAV_LOITER_TIME, 19) after a
//! collected sink for its transfer time s_i where that is not 0, and a
//! landing (MAV_CMD_NAV_LAND, 21) at the delivery base. A waypoint's hold
//! time (param 1) is the plan's wait for the data to mature there (0: it
//! flies on). Altitudes are relative to home (MAV_FRAME_GLOBAL_RELATIVE_ALT,
//! 3) at `[export] altitude_m`; scenario speeds (m/min) become QGC's m/s
//! and minutes become seconds. Coordinates are rounded to 1e-7 degrees
//! (1.1 cm; MAVLink's own integer resolution), altitudes to 0.01 m and
//! times to 0.01 s. A UAV that stays at its base gets no mission (QGC
//! wants at least one item, and there is nothing to fly).
//!
//! Each item is as QGroundControl's loader (`MissionItem::load`,
//! `SimpleMissionItem::load`) reads it: `type`, `frame`, `command`,
//! `autoContinue`, 7 `params` and a unique `doJumpId`; items that fly to a
//! coordinate also carry `AltitudeMode`, `Altitude` and
//! `AMSLAltAboveTerrain` (null), which QGC takes only together.

use datamule_planner::flight::Action;
use datamule_planner::model::{Node, Problem};
use datamule_planner::scenario::GeoFrame;
use datamule_planner::PlanState;
use serde_json::{json, Value};

use super::{geo_of, Flight};

/// MAV_CMD values used.
pub const TAKEOFF: u32 = 22;
pub const WAYPOINT: u32 = 16;
pub const LOITER_TIME: u32 = 19;
pub const LAND: u32 = 21;
pub const CHANGE_SPEED: u32 = 178;
/// MAV_FRAME_GLOBAL_RELATIVE_ALT: coordinates with an altitude above home.
const FRAME_RELATIVE_ALT: u32 = 3;
/// MAV_FRAME_MISSION: a command without a position (QGC writes DO_
/// commands so).
const FRAME_MISSION: u32 = 2;
/// DO_CHANGE_SPEED's speed type: ground speed (QGC's choice for a
/// multirotor; airspeed, 0, for a fixed wing).
const SPEED_TYPE_GROUND: f64 = 1.0;
/// MAV_AUTOPILOT_PX4 and MAV_TYPE_QUADROTOR: QGC's defaults for a multirotor.
const FIRMWARE_PX4: u32 = 12;
const VEHICLE_QUADROTOR: u32 = 2;

/// One `.plan` document per flying UAV: (UAV index, document).
pub fn missions(
    problem: &Problem,
    state: &PlanState,
    flights: &[Flight],
    frame: &GeoFrame,
    altitude_m: f64,
) -> Vec<(usize, Value)> {
    flights
        .iter()
        .filter(|f| !f.path.is_empty())
        .map(|f| (f.uav, mission(problem, state, f, frame, altitude_m)))
        .collect()
}

fn mission(problem: &Problem, state: &PlanState, f: &Flight, frame: &GeoFrame, alt: f64) -> Value {
    let uav = &problem.uavs[f.uav];
    let speed_m_s = uav.speed / 60.0;
    let home = geo_of(problem, frame, f.start);
    let alt = metres(alt);
    let mut items = Vec::new();
    // An item that flies to `at` at altitude `alt` above home.
    let to = |items: &mut Vec<Value>, command: u32, p1: f64, at: [f64; 3], alt: f64| {
        let params = json!([p1, 0, 0, null, degrees(at[0]), degrees(at[1]), alt]);
        item(items, command, FRAME_RELATIVE_ALT, params, Some(alt));
    };
    to(&mut items, TAKEOFF, 0.0, home, alt);
    item(&mut items, CHANGE_SPEED, FRAME_MISSION, json!([SPEED_TYPE_GROUND, speed_m_s, -1, 0, 0, 0, 0]), None);
    for w in &f.path {
        let at = geo_of(problem, frame, w.node);
        match (w.action, w.node) {
            (Action::Collect, Node::Sink(s)) => {
                let wait_min = (state.sinks[s].ready_at - w.arrive).max(0.0);
                to(&mut items, WAYPOINT, seconds(wait_min), at, alt);
                let service = problem.sinks[s].service;
                if service > 0.0 {
                    to(&mut items, LOITER_TIME, seconds(service), at, alt);
                }
            }
            _ => to(&mut items, WAYPOINT, 0.0, at, alt),
        }
    }
    if let Some(last) = f.path.last().filter(|w| w.action == Action::Land) {
        to(&mut items, LAND, 0.0, geo_of(problem, frame, last.node), 0.0);
    }
    json!({
        "fileType": "Plan",
        "version": 1,
        "groundStation": "datamule",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_PX4,
            "vehicleType": VEHICLE_QUADROTOR,
            "cruiseSpeed": speed_m_s,
            "hoverSpeed": speed_m_s,
            "globalPlanAltitudeMode": 1,
            "plannedHomePosition": [degrees(home[0]), degrees(home[1]), metres(home[2])],
            "items": items,
        },
        "geoFence": { "version": 2, "circles": [], "polygons": [] },
        "rallyPoints": { "version": 2, "points": [] },
    })
}

/// Append a SimpleItem with the next `doJumpId`; one that flies to a
/// coordinate carries its altitude keys (QGC takes them only together).
fn item(items: &mut Vec<Value>, command: u32, frame: u32, params: Value, altitude: Option<f64>) {
    let mut it = json!({
        "type": "SimpleItem",
        "autoContinue": true,
        "command": command,
        "doJumpId": items.len() + 1,
        "frame": frame,
        "params": params,
    });
    if let Some(alt) = altitude {
        it["Altitude"] = json!(alt);
        it["AltitudeMode"] = json!(1);
        it["AMSLAltAboveTerrain"] = Value::Null;
    }
    items.push(it);
}

/// Degrees to 1e-7 (MAVLink's `int32` degE7: 1.1 cm).
fn degrees(d: f64) -> f64 {
    round_to(d, 1e7)
}

/// Metres to 0.01 m.
fn metres(m: f64) -> f64 {
    round_to(m, 100.0)
}

/// Scenario minutes as seconds, to 0.01 s.
fn seconds(minutes: f64) -> f64 {
    round_to(minutes * 60.0, 100.0)
}

/// `x` rounded to `1 / per`; never -0 (which JSON would show as `-0.0`).
fn round_to(x: f64, per: f64) -> f64 {
    (x * per).round() / per + 0.0
}

/// A UAV id as a file name: characters other than letters, digits, `-`,
/// `_` and `.` become `_`.
pub fn file_stem(id: &str) -> String {
    id.chars().map(|c| if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') { c } else { '_' }).collect()
}
