//! The exports of `datamule plan`: QGroundControl missions and GeoJSON,
//! read back as the tools that open them would (QGroundControl's own
//! loader rules, `common::qgc`; the `geojson` crate's parser) and checked
//! against the planner's own flown path, speed, waits and costs.

use std::collections::HashMap;
use std::path::Path;
use std::process::{Command, Output};

use crate::common;

use datamule_planner::flight::{flown_path, Action};
use datamule_planner::model::Node;
use datamule_planner::{Cooperative, PlanState, Scenario, Solver};

fn datamule(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_datamule")).args(args).output().expect("runs the binary")
}

fn scenario(name: &str) -> String {
    format!("{}/scenarios/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// A test's own scratch directory, removed when it passes.
fn fresh_dir(name: &str) -> common::Scratch {
    let dir = common::Scratch::new(&format!("export-{name}"));
    std::fs::create_dir_all(&*dir).unwrap();
    dir
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Whether `x` has no residue finer than `1 / per` (1e7: a degree to
/// 1e-7; 100: a metre or a second to 0.01).
fn rounded(x: f64, per: f64) -> bool {
    ((x * per).round() - x * per).abs() < 1e-6
}

/// Every number of a mission item that is a coordinate, an altitude or a
/// time, rounded as the export promises.
fn assert_rounded(doc: &serde_json::Value) {
    let m = &doc["mission"];
    let home = m["plannedHomePosition"].as_array().unwrap();
    assert!(rounded(home[0].as_f64().unwrap(), 1e7) && rounded(home[1].as_f64().unwrap(), 1e7), "{home:?}");
    assert!(rounded(home[2].as_f64().unwrap(), 100.0), "home altitude {home:?}");
    assert_ne!(home[2].to_string(), "-0.0");
    for it in m["items"].as_array().unwrap().iter().filter(|it| it["frame"] == 3) {
        let p = it["params"].as_array().unwrap();
        assert!(rounded(p[4].as_f64().unwrap(), 1e7) && rounded(p[5].as_f64().unwrap(), 1e7), "{it}");
        assert!(rounded(p[6].as_f64().unwrap(), 100.0), "{it}");
        assert!(rounded(p[0].as_f64().unwrap(), 100.0), "a hold or loiter time to 0.01 s: {it}");
    }
}

#[test]
fn qgc_missions_fly_the_planned_node_path_at_the_scenario_coordinates() {
    let file = scenario("cape-town.toml");
    let dir = fresh_dir("qgc");
    let out = ok(&datamule(&["plan", &file, "--export-qgc", dir.to_str().unwrap()]));
    assert!(out.contains("4 QGroundControl missions written"), "{out}");

    // The same plan, by the library: the flown path the missions must follow.
    let sc = Scenario::load(Path::new(&file)).unwrap();
    let p = &sc.problem;
    let frame = sc.geo.expect("Cape Town is geographic");
    let state = PlanState::round_start(p);
    let plan = Cooperative.solve(p, &state).unwrap();
    let raw_geo: Vec<Vec<f64>> = sc
        .raw
        .base
        .iter()
        .map(|b| b.geo.clone().unwrap())
        .chain(sc.raw.sink.iter().map(|s| s.geo.clone().unwrap()))
        .collect();
    let raw_of = |n: Node| match n {
        Node::Base(b) => &raw_geo[b],
        Node::Sink(s) => &raw_geo[p.bases.len() + s],
    };
    let files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    assert_eq!(files.len(), p.uavs.len(), "one mission per UAV: {files:?}");
    let mut intermediates = 0;
    for route in &plan.routes {
        let uav = &p.uavs[route.uav];
        let doc = read_json(&dir.join(format!("{}.plan", uav.id)));
        common::qgc::check_plan(&doc)
            .unwrap_or_else(|e| panic!("{}.plan: QGroundControl would refuse it: {e}", uav.id));
        assert_rounded(&doc);
        let m = &doc["mission"];
        assert!((m["cruiseSpeed"].as_f64().unwrap() - uav.speed / 60.0).abs() < 1e-9, "m/s");
        let home = m["plannedHomePosition"].as_array().unwrap();
        let items = m["items"].as_array().unwrap();
        let commands: Vec<u64> = items.iter().map(|it| it["command"].as_u64().unwrap()).collect();
        assert_eq!(commands.first(), Some(&22), "takeoff first: {commands:?}");
        assert_eq!(commands.last(), Some(&21), "land last: {commands:?}");
        // The planned speed, commanded once, right after the takeoff (a PX4
        // quad flies its default 5 m/s otherwise).
        assert_eq!(commands[1], 178, "DO_CHANGE_SPEED after the takeoff: {commands:?}");
        assert_eq!(commands.iter().filter(|&&c| c == 178).count(), 1, "one speed: {commands:?}");
        let speed = &items[1]["params"];
        assert_eq!(speed[0], 1.0, "ground speed");
        assert!((speed[1].as_f64().unwrap() - uav.speed / 60.0).abs() < 1e-9, "the planned speed in m/s: {speed}");
        assert_eq!(speed[2], -1.0, "throttle unchanged");

        let path = flown_path(p, &state, route).unwrap();
        intermediates += path.iter().filter(|w| w.action == Action::Pass).count();
        let latlon = |it: &serde_json::Value| {
            let v = it["params"].as_array().unwrap();
            (v[4].as_f64().unwrap(), v[5].as_f64().unwrap())
        };
        let waypoints: Vec<&serde_json::Value> = items.iter().filter(|it| it["command"] == 16).collect();
        assert_eq!(waypoints.len(), path.len(), "a waypoint per node of the flown path");
        for (it, w) in waypoints.iter().zip(&path) {
            let (lat, lon) = latlon(it);
            // Round trip: the waypoint projected back is the node, and it is
            // the scenario's own coordinate, within 1 m.
            let back = frame.to_local([lat, lon, 0.0]);
            let node = p.pos(w.node);
            let d = ((back.x - node.x).powi(2) + (back.y - node.y).powi(2)).sqrt();
            assert!(d < 1.0, "{} is {d} m from its node", uav.id);
            let g = raw_of(w.node);
            let written = frame.to_local([g[0], g[1], 0.0]);
            assert!(((back.x - written.x).powi(2) + (back.y - written.y).powi(2)).sqrt() < 1.0);
            // A waypoint holds for the plan's wait there, and only there.
            let wait = match (w.action, w.node) {
                (Action::Collect, Node::Sink(s)) => (state.sinks[s].ready_at - w.arrive).max(0.0) * 60.0,
                _ => 0.0,
            };
            assert!(
                (it["params"][0].as_f64().unwrap() - wait).abs() < 0.006,
                "hold {} for wait {wait}",
                it["params"][0]
            );
        }
        // Cape Town's transfers take no time: no loiter at all.
        assert!(!commands.contains(&19), "no 0 s loiters: {commands:?}");
        let land = latlon(items.last().unwrap());
        assert_eq!(Some(land), waypoints.last().map(|w| latlon(w)), "lands at the delivery base");
        let start = frame.to_geo(p.pos(route.start));
        assert!(
            (home[0].as_f64().unwrap() - start[0]).abs() < 1e-7 && (home[1].as_f64().unwrap() - start[1]).abs() < 1e-7
        );
        assert_eq!(items[0]["params"][6], 30.0, "the default altitude");
    }
    assert!(intermediates > 0, "the test covers legs routed through other sinks");
}

#[test]
fn a_loiter_is_written_only_for_a_transfer_that_takes_time() {
    let dir = fresh_dir("loiter");
    let text = r#"
name = "loiter"
[[base]]
id = "B1"
pos = [0.0, 0.0, 0.0]
[[sink]]
id = "S1"
pos = [300.0, 0.0, 0.0]
revisit = 2.0
energy = 1.0
service = 0.5
[[sink]]
id = "S2"
pos = [300.0, 300.0, 0.0]
revisit = 0.0
energy = 1.0
[[uav]]
id = "D1"
base = "B1"
speed = 300.0
"#;
    let file = dir.join("loiter.toml");
    std::fs::write(&file, text).unwrap();
    let qgc = dir.join("qgc");
    ok(&datamule(&["plan", file.to_str().unwrap(), "--export-qgc", qgc.to_str().unwrap(), "--origin", "-33.92,18.42"]));
    let doc = read_json(&qgc.join("D1.plan"));
    common::qgc::check_plan(&doc).unwrap_or_else(|e| panic!("QGroundControl would refuse it: {e}"));
    assert_rounded(&doc);
    let items = doc["mission"]["items"].as_array().unwrap();
    let loiters: Vec<f64> =
        items.iter().filter(|it| it["command"] == 19).map(|it| it["params"][0].as_f64().unwrap()).collect();
    assert_eq!(loiters, vec![30.0], "one loiter, S1's half minute: {items:?}");
    // Whichever sink comes first, the one that waits holds for its wait.
    let holds: Vec<f64> =
        items.iter().filter(|it| it["command"] == 16).map(|it| it["params"][0].as_f64().unwrap()).collect();
    assert!(holds.iter().any(|&h| h > 0.0), "the plan waits for S1's data somewhere: {holds:?}");
}

/// One way to break a mission.
type Breaks = Box<dyn Fn(&mut serde_json::Value)>;

#[test]
fn the_qgc_rules_refuse_what_qgroundcontrol_refuses() {
    // A mission datamule wrote, then broken one rule at a time: the checker
    // the export tests rely on must see each.
    let dir = fresh_dir("qgc-rules");
    ok(&datamule(&["plan", &scenario("cape-town.toml"), "--export-qgc", dir.to_str().unwrap()]));
    let good = read_json(&dir.join("Drone1.plan"));
    common::qgc::check_plan(&good).unwrap();
    let broken: Vec<(&str, Breaks)> = vec![
        ("groundStation", Box::new(|d| drop(d.as_object_mut().unwrap().remove("groundStation")))),
        ("file type", Box::new(|d| d["fileType"] = "Mission".into())),
        ("rallyPoints", Box::new(|d| drop(d.as_object_mut().unwrap().remove("rallyPoints")))),
        ("firmwareType", Box::new(|d| drop(d["mission"].as_object_mut().unwrap().remove("firmwareType")))),
        ("home", Box::new(|d| d["mission"]["plannedHomePosition"] = serde_json::json!([1.0, 2.0]))),
        ("6 params", Box::new(|d| drop(d["mission"]["items"][2]["params"].as_array_mut().unwrap().pop()))),
        ("a string param", Box::new(|d| d["mission"]["items"][2]["params"][0] = "5".into())),
        ("autoContinue", Box::new(|d| d["mission"]["items"][2]["autoContinue"] = 1.into())),
        (
            "altitude keys apart",
            Box::new(|d| drop(d["mission"]["items"][2].as_object_mut().unwrap().remove("Altitude"))),
        ),
        ("AMSLAltAboveTerrain", Box::new(|d| d["mission"]["items"][2]["AMSLAltAboveTerrain"] = 30.0.into())),
        ("doJumpId", Box::new(|d| d["mission"]["items"][3]["doJumpId"] = d["mission"]["items"][2]["doJumpId"].clone())),
        ("frame", Box::new(|d| d["mission"]["items"][2]["frame"] = 99.into())),
        ("latitude", Box::new(|d| d["mission"]["items"][2]["params"][4] = 123.0.into())),
    ];
    for (rule, breaks) in broken {
        let mut d = good.clone();
        breaks(&mut d);
        assert!(common::qgc::check_plan(&d).is_err(), "{rule}: not refused");
    }
}

#[test]
fn a_scenario_in_metres_needs_an_origin_and_an_altitude_is_configurable() {
    let dir = fresh_dir("origin");
    let qgc = dir.join("qgc");
    let o = datamule(&["plan", "--export-qgc", qgc.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("positions are in metres") && err.contains("--origin LAT,LON"), "{err}");
    assert!(!qgc.exists(), "nothing written before the origin is known");
    let o = datamule(&["plan", &scenario("cape-town.toml"), "--geojson", "x.json", "--origin", "-33.9,18.4"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("already geographic"), "{o:?}");

    let text = std::fs::read_to_string(scenario("tiny.toml")).unwrap() + "\n[export]\naltitude_m = 55.5\n";
    let file = dir.join("tiny-alt.toml");
    std::fs::write(&file, text).unwrap();
    ok(&datamule(&["plan", file.to_str().unwrap(), "--export-qgc", qgc.to_str().unwrap(), "--origin", "-33.92,18.42"]));
    let first = std::fs::read_dir(&qgc).unwrap().next().unwrap().unwrap().path();
    let doc = read_json(&first);
    let takeoff = &doc["mission"]["items"][0];
    assert_eq!(takeoff["params"][6], 55.5);
    let lat = takeoff["params"][4].as_f64().unwrap();
    assert!((lat - -33.92).abs() < 0.1, "near the origin: {lat}");

    let bad = dir.join("tiny-bad.toml");
    std::fs::write(&bad, std::fs::read_to_string(scenario("tiny.toml")).unwrap() + "\n[export]\naltitude_m = -3\n")
        .unwrap();
    let o = datamule(&["plan", bad.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("export.altitude_m") && err.contains("greater than 0"), "{err}");
}

#[test]
fn geojson_parses_with_a_feature_per_node_and_per_route_leg() {
    let file = scenario("cape-town.toml");
    let dir = fresh_dir("geojson");
    let out_file = dir.join("cape-town.geojson");
    ok(&datamule(&["plan", &file, "--geojson", out_file.to_str().unwrap()]));
    let text = std::fs::read_to_string(&out_file).unwrap();
    let geojson::GeoJson::FeatureCollection(fc) = text.parse::<geojson::GeoJson>().expect("valid GeoJSON") else {
        panic!("a FeatureCollection");
    };
    let sc = Scenario::load(Path::new(&file)).unwrap();
    let p = &sc.problem;
    let plan = Cooperative.solve(p, &PlanState::round_start(p)).unwrap();
    let kind = |k: &str| fc.features.iter().filter(|f| f.properties.as_ref().unwrap()["kind"] == k).count();
    let flying = plan.routes.iter().filter(|r| !r.collect.is_empty()).count();
    assert_eq!(kind("base"), p.bases.len());
    assert_eq!(kind("sink"), p.sinks.len());
    assert_eq!(kind("collection"), flying);
    assert_eq!(kind("delivery"), plan.routes.iter().filter(|r| r.delivery.is_some()).count());
    assert_eq!(fc.features.len(), p.bases.len() + p.sinks.len() + kind("collection") + kind("delivery"));
    let sinks: Vec<_> =
        fc.features.iter().map(|f| f.properties.as_ref().unwrap()).filter(|p| p["kind"] == "sink").collect();
    let visited = sinks.iter().filter(|p| p["visited"] == true).count();
    assert_eq!(visited, p.sinks.len() - plan.unvisited.len());
    // `unvisited` on every sink, where a GIS shows it.
    assert_eq!(sinks.iter().filter(|p| p["unvisited"] == true).count(), plan.unvisited.len());
    assert!(sinks.iter().all(|p| p["unvisited"].is_boolean()));
    // Points are [lon, lat]: Cape Town is at about 18.5 E, 34 S.
    let first = fc.features[0].geometry.as_ref().unwrap();
    let geojson::GeometryValue::Point { coordinates } = &first.value else { panic!("a point") };
    assert!((coordinates[0] - 18.5).abs() < 0.5 && (coordinates[1] + 34.0).abs() < 0.5, "{coordinates:?}");
}

#[test]
fn geojson_route_costs_sum_to_the_plan_total_and_each_uav_has_its_colour() {
    let dir = fresh_dir("geojson-costs");
    // The embedded network (in metres, with an origin), Cape Town and a
    // small one, each planned once: the GeoJSON and the plan JSON of the
    // same command.
    for (name, args) in
        [("paper", vec!["--origin", "-33.92,18.42"]), ("cape-town", vec![]), ("tiny", vec!["--origin", "-33.92,18.42"])]
    {
        let out_file = dir.join(format!("{name}.geojson"));
        let mut cmd = vec!["plan".to_owned()];
        if name != "paper" {
            cmd.push(scenario(&format!("{name}.toml")));
        }
        cmd.extend(["--json", "--geojson", out_file.to_str().unwrap()].map(String::from));
        cmd.extend(args.iter().map(|a| a.to_string()));
        let out = ok(&datamule(&cmd.iter().map(String::as_str).collect::<Vec<_>>()));
        let plan: serde_json::Value = serde_json::from_str(&out).unwrap();
        let round = &plan["rounds"][0];
        let total = round["cost"]["total"].as_f64().unwrap();
        let fc = read_json(&out_file);
        let routes: Vec<&serde_json::Value> = fc["features"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| &f["properties"])
            .filter(|p| p["kind"] == "collection" || p["kind"] == "delivery")
            .collect();
        let sum: f64 = routes.iter().map(|p| p["cost"].as_f64().unwrap()).sum();
        assert!(
            (sum - total).abs() <= 1e-9 * total.abs().max(1.0),
            "{name}: features sum to {sum}, the plan to {total}"
        );
        // Per UAV too: its two parts are its route's cost.
        for r in round["routes"].as_array().unwrap() {
            let mine: f64 = routes.iter().filter(|p| p["uav"] == r["uav"]).map(|p| p["cost"].as_f64().unwrap()).sum();
            let want = r["cost"]["total"].as_f64().unwrap();
            assert!((mine - want).abs() <= 1e-9 * want.abs().max(1.0), "{name} {}: {mine} vs {want}", r["uav"]);
            let delivery: f64 = routes
                .iter()
                .filter(|p| p["uav"] == r["uav"] && p["kind"] == "delivery")
                .map(|p| p["cost"].as_f64().unwrap())
                .sum();
            assert!(
                (delivery - r["cost"]["delivery"].as_f64().unwrap()).abs() < 1e-9,
                "{name}: the delivery part is E(p)"
            );
        }
        // simplestyle: a colour per UAV, the same on both of its lines and on
        // the sinks it collects; different UAVs, different colours.
        let mut colour_of: HashMap<String, String> = HashMap::new();
        for p in &routes {
            let c = p["stroke"].as_str().expect("a stroke colour").to_owned();
            assert!(c.starts_with('#') && c.len() == 7, "{c}");
            assert!(p["stroke-width"].is_number() && p["style"]["color"] == c, "{p}");
            let prev = colour_of.insert(p["uav"].as_str().unwrap().to_owned(), c.clone());
            assert!(prev.is_none_or(|q| q == c), "one colour per UAV: {p}");
        }
        let distinct: std::collections::HashSet<_> = colour_of.values().collect();
        assert_eq!(distinct.len(), colour_of.len().min(8), "{name}: {colour_of:?}");
        for f in fc["features"].as_array().unwrap() {
            let p = &f["properties"];
            assert!(p["marker-color"].is_string() || p["stroke"].is_string(), "every feature styled: {p}");
            if p["kind"] == "sink" && !p["uav"].is_null() {
                assert_eq!(p["marker-color"].as_str(), colour_of.get(p["uav"].as_str().unwrap()).map(String::as_str));
            }
        }
    }
}
