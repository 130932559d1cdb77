//! QGroundControl missions: one `.plan` file (JSON, QGC's plan format
//! version 1, mission version 2) per UAV that flies in the round.
//!
//! The mission is the flown path: a takeoff (MAV_CMD_NAV_TAKEOFF, 22) at
//! the start base, a waypoint (MAV_CMD_NAV_WAYPOINT, 16) at every node of
//! the path (intermediates over P included, the delivery base last), a
//! loiter (MAV_CMD_NAV_LOITER_TIME, 19) after each collected sink for its
//! transfer time s_i, and a landing (MAV_CMD_NAV_LAND, 21) at the delivery
//! base. A waypoint's hold time (param 1) is the plan's wait for the data to
//! mature there. Altitudes are relative to home (MAV_FRAME_GLOBAL_RELATIVE_ALT,
//! 3) at `[export] altitude_m`; scenario speeds (m/min) become QGC's m/s and
//! minutes become seconds. A UAV that stays at its base gets no mission
//! (QGC wants at least one item, and there is nothing to fly).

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
/// MAV_FRAME_GLOBAL_RELATIVE_ALT.
const FRAME_RELATIVE_ALT: u32 = 3;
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
    let home = geo_of(problem, frame, f.start);
    let mut items = Vec::new();
    let mut item = |command: u32, p1: f64, at: [f64; 3], alt: f64| {
        items.push(json!({
            "type": "SimpleItem",
            "autoContinue": true,
            "command": command,
            "doJumpId": items.len() + 1,
            "frame": FRAME_RELATIVE_ALT,
            "params": [p1, 0, 0, null, at[0], at[1], alt],
            "Altitude": alt,
            "AltitudeMode": 1,
            "AMSLAltAboveTerrain": null,
        }));
    };
    item(TAKEOFF, 0.0, home, alt);
    for w in &f.path {
        let at = geo_of(problem, frame, w.node);
        match (w.action, w.node) {
            (Action::Collect, Node::Sink(s)) => {
                let wait_min = (state.sinks[s].ready_at - w.arrive).max(0.0);
                item(WAYPOINT, wait_min * 60.0, at, alt);
                item(LOITER_TIME, problem.sinks[s].service * 60.0, at, alt);
            }
            _ => item(WAYPOINT, 0.0, at, alt),
        }
    }
    if let Some(last) = f.path.last().filter(|w| w.action == Action::Land) {
        item(LAND, 0.0, geo_of(problem, frame, last.node), 0.0);
    }
    json!({
        "fileType": "Plan",
        "version": 1,
        "groundStation": "datamule",
        "mission": {
            "version": 2,
            "firmwareType": FIRMWARE_PX4,
            "vehicleType": VEHICLE_QUADROTOR,
            "cruiseSpeed": uav.speed / 60.0,
            "hoverSpeed": uav.speed / 60.0,
            "globalPlanAltitudeMode": 1,
            "plannedHomePosition": [home[0], home[1], home[2]],
            "items": items,
        },
        "geoFence": { "version": 2, "circles": [], "polygons": [] },
        "rallyPoints": { "version": 2, "points": [] },
    })
}

/// A UAV id as a file name: characters other than letters, digits, `-`,
/// `_` and `.` become `_`.
pub fn file_stem(id: &str) -> String {
    id.chars().map(|c| if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') { c } else { '_' }).collect()
}
