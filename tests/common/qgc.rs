//! QGroundControl's rules for loading a `.plan` file, as its own loader
//! applies them (read from QGroundControl's sources, mavlink/qgroundcontrol,
//! `src/MissionManager` and `src/Utilities/JsonHelper.cc`), written here
//! independently of datamule's writer so a test can hold every exported
//! mission to them. Each rule names the function it comes from.
//!
//! Not here: what QGC does after loading (its terrain queries, its flight
//! time estimate); and complex items (surveys, landing patterns), which
//! datamule never writes and this checker refuses.

use serde_json::{Map, Value};

/// The JSON types QGC's `JsonHelper::validateKeys` distinguishes.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Ty {
    Str,
    Double,
    Bool,
    Array,
    Object,
    Null,
}

/// `JsonHelper::validateKeys`: each required key present, and every key
/// present of its type, where null stands for NaN in a Double
/// (`validateKeyTypes`).
fn keys(obj: &Map<String, Value>, what: &str, rules: &[(&str, Ty, bool)]) -> Result<(), String> {
    for &(key, ty, required) in rules {
        match obj.get(key) {
            None if required => return Err(format!("{what}: the following required keys are missing: {key}")),
            None => {}
            Some(v) => {
                let ok = match ty {
                    Ty::Str => v.is_string(),
                    Ty::Double => v.is_number() || v.is_null(),
                    Ty::Bool => v.is_boolean(),
                    Ty::Array => v.is_array(),
                    Ty::Object => v.is_object(),
                    Ty::Null => v.is_null(),
                };
                if !ok {
                    return Err(format!("{what}: incorrect value type - key:type:expected {key}:{v}:{ty:?}"));
                }
            }
        }
    }
    Ok(())
}

fn object<'a>(v: &'a Value, what: &str) -> Result<&'a Map<String, Value>, String> {
    v.as_object().ok_or_else(|| format!("{what} is not an object"))
}

/// `JsonHelper::loadGeoCoordinate` (altitude required): an array of
/// exactly 3 values, each a number or null.
fn coordinate(v: &Value, what: &str) -> Result<(), String> {
    let a = v.as_array().ok_or_else(|| format!("{what}: value for coordinate is not array"))?;
    if a.len() != 3 {
        return Err(format!("{what}: coordinate array must contain 3 values"));
    }
    if a.iter().any(|x| !(x.is_number() || x.is_null())) {
        return Err(format!("{what}: coordinate array may only contain double values"));
    }
    Ok(())
}

/// MAV_FRAME values QGC's `SimpleMissionItem` offers (`_rgMavFrameInfo`).
const FRAMES: [u64; 11] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10];

/// Check a `.plan` document against QGC's loader; Err names the first rule
/// broken, in QGC's words where it has them.
pub fn check_plan(doc: &Value) -> Result<(), String> {
    let root = object(doc, "the plan")?;
    // JsonHelper::validateExternalQGCJsonFile, then
    // validateInternalQGCJsonFile(json, "Plan", 1, 1).
    keys(root, "plan", &[("groundStation", Ty::Str, true)])?;
    keys(root, "plan", &[("fileType", Ty::Str, true), ("version", Ty::Double, true)])?;
    if root["fileType"] != "Plan" {
        return Err(format!("incorrect file type key expected:Plan actual:{}", root["fileType"]));
    }
    if root["version"].as_f64() != Some(1.0) {
        return Err(format!("plan file version {} is not supported (1)", root["version"]));
    }
    // PlanMasterController::loadFromFile.
    keys(
        root,
        "plan",
        &[("mission", Ty::Object, true), ("geoFence", Ty::Object, true), ("rallyPoints", Ty::Object, true)],
    )?;
    let mission = object(&root["mission"], "mission")?;
    // MissionController::_loadJsonMissionFileV2: the root keys.
    keys(
        mission,
        "mission",
        &[
            ("plannedHomePosition", Ty::Array, true),
            ("items", Ty::Array, true),
            ("firmwareType", Ty::Double, true),
            ("vehicleType", Ty::Double, false),
            ("cruiseSpeed", Ty::Double, false),
            ("hoverSpeed", Ty::Double, false),
            ("globalPlanAltitudeMode", Ty::Double, false),
        ],
    )?;
    // QGC writes mission version 2 and reads it as V2.
    if mission.get("version").and_then(Value::as_f64) != Some(2.0) {
        return Err(format!("mission version {:?} is not 2", mission.get("version")));
    }
    coordinate(&mission["plannedHomePosition"], "plannedHomePosition")?;
    let mut jump_ids = std::collections::HashSet::new();
    for (i, item) in mission["items"].as_array().expect("checked above").iter().enumerate() {
        let what = format!("mission item {i}");
        let obj = item.as_object().ok_or_else(|| format!("mission item {i} is not an object"))?;
        keys(obj, &what, &[("type", Ty::Str, true)])?;
        if obj["type"] != "SimpleItem" {
            return Err(format!("{what}: item type {} (datamule writes only SimpleItem)", obj["type"]));
        }
        // MissionItem::load (V3: params 5-7 in the params array).
        keys(
            obj,
            &what,
            &[
                ("type", Ty::Str, true),
                ("frame", Ty::Double, true),
                ("command", Ty::Double, true),
                ("params", Ty::Array, true),
                ("autoContinue", Ty::Bool, true),
                ("doJumpId", Ty::Double, false),
            ],
        )?;
        let params = obj["params"].as_array().expect("checked above");
        if params.len() != 7 {
            return Err(format!("{what}: params key must contains 7 values"));
        }
        for (k, p) in params.iter().enumerate() {
            // Params 1-4 "must be double or null"; 5-7 are read through
            // possibleNaNJsonValue, which takes the same.
            if !(p.is_number() || p.is_null()) {
                return Err(format!("{what}: param {} incorrect type, must be double or null", k + 1));
            }
        }
        let frame =
            obj["frame"].as_u64().ok_or_else(|| format!("{what}: frame {} is not a MAV_FRAME", obj["frame"]))?;
        if !FRAMES.contains(&frame) {
            return Err(format!("{what}: frame {frame} is not a MAV_FRAME QGC offers"));
        }
        // SimpleMissionItem::load: the altitude keys come together, and
        // AMSLAltAboveTerrain is null.
        if ["AltitudeMode", "Altitude", "AMSLAltAboveTerrain"].iter().any(|k| obj.contains_key(*k)) {
            keys(
                obj,
                &what,
                &[
                    ("AltitudeMode", Ty::Double, true),
                    ("Altitude", Ty::Double, true),
                    ("AMSLAltAboveTerrain", Ty::Null, true),
                ],
            )?;
        }
        // MissionController resolves a DO_JUMP by the first item with its
        // doJumpId: ids must be unique to mean one item.
        if let Some(id) = obj.get("doJumpId").and_then(Value::as_i64) {
            if !jump_ids.insert(id) {
                return Err(format!("{what}: doJumpId {id} is not unique"));
            }
        }
        // MissionItem::coordinate: a coordinate item is valid only with a
        // latitude and longitude on Earth.
        if frame == 3 || frame == 0 {
            let (lat, lon) = (params[4].as_f64(), params[5].as_f64());
            match (lat, lon) {
                (Some(lat), Some(lon)) if (-90.0..=90.0).contains(&lat) && (-180.0..=180.0).contains(&lon) => {}
                _ => return Err(format!("{what}: coordinate ({}, {}) is invalid", params[4], params[5])),
            }
        }
    }
    Ok(())
}
