//! The exports of `datamule plan`: QGroundControl missions and GeoJSON,
//! read back as the tools that open them would (JSON with the fields QGC
//! needs; the `geojson` crate's parser) and checked against the planner's
//! own flown path.

use std::path::Path;
use std::process::{Command, Output};

mod common;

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
        assert_eq!(doc["fileType"], "Plan");
        assert_eq!(doc["version"], 1);
        assert!(doc["geoFence"].is_object() && doc["rallyPoints"].is_object());
        let m = &doc["mission"];
        assert_eq!(m["version"], 2);
        for key in ["firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed"] {
            assert!(m[key].is_number(), "{key} in {m}");
        }
        assert!((m["cruiseSpeed"].as_f64().unwrap() - uav.speed / 60.0).abs() < 1e-9, "m/s");
        let home = m["plannedHomePosition"].as_array().unwrap();
        assert_eq!(home.len(), 3);
        let items = m["items"].as_array().unwrap();
        for (k, it) in items.iter().enumerate() {
            assert_eq!(it["type"], "SimpleItem");
            assert_eq!(it["doJumpId"], k + 1);
            assert_eq!(it["params"].as_array().unwrap().len(), 7);
            assert!(it["frame"].is_number() && it["autoContinue"].is_boolean());
        }
        let commands: Vec<u64> = items.iter().map(|it| it["command"].as_u64().unwrap()).collect();
        assert_eq!(commands.first(), Some(&22), "takeoff first: {commands:?}");
        assert_eq!(commands.last(), Some(&21), "land last: {commands:?}");

        let path = flown_path(p, &state, route).unwrap();
        intermediates += path.iter().filter(|w| w.action == Action::Pass).count();
        let latlon = |it: &serde_json::Value| {
            let v = it["params"].as_array().unwrap();
            (v[4].as_f64().unwrap(), v[5].as_f64().unwrap())
        };
        let waypoints: Vec<(f64, f64)> = items.iter().filter(|it| it["command"] == 16).map(latlon).collect();
        assert_eq!(waypoints.len(), path.len(), "a waypoint per node of the flown path");
        for ((lat, lon), w) in waypoints.iter().zip(&path) {
            // Round trip: the waypoint projected back is the node, and it is
            // the scenario's own coordinate, within 1 m.
            let back = frame.to_local([*lat, *lon, 0.0]);
            let node = p.pos(w.node);
            let d = ((back.x - node.x).powi(2) + (back.y - node.y).powi(2)).sqrt();
            assert!(d < 1.0, "{} is {d} m from its node", uav.id);
            let g = raw_of(w.node);
            let written = frame.to_local([g[0], g[1], 0.0]);
            assert!(((back.x - written.x).powi(2) + (back.y - written.y).powi(2)).sqrt() < 1.0);
        }
        // A loiter after each collected sink, for its transfer time.
        let loiters: Vec<f64> =
            items.iter().filter(|it| it["command"] == 19).map(|it| it["params"][0].as_f64().unwrap()).collect();
        let services: Vec<f64> = route.collect.iter().map(|&s| p.sinks[s].service * 60.0).collect();
        assert_eq!(loiters, services);
        let land = latlon(items.last().unwrap());
        assert_eq!(Some(&land), waypoints.last(), "lands at the delivery base");
        let start = frame.to_geo(p.pos(route.start));
        assert!(
            (home[0].as_f64().unwrap() - start[0]).abs() < 1e-9 && (home[1].as_f64().unwrap() - start[1]).abs() < 1e-9
        );
        assert_eq!(items[0]["params"][6], 30.0, "the default altitude");
    }
    assert!(intermediates > 0, "the test covers legs routed through other sinks");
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
    let visited = fc
        .features
        .iter()
        .filter(|f| {
            f.properties.as_ref().unwrap()["kind"] == "sink" && f.properties.as_ref().unwrap()["visited"] == true
        })
        .count();
    assert_eq!(visited, p.sinks.len() - plan.unvisited.len());
    // Points are [lon, lat]: Cape Town is at about 18.5 E, 34 S.
    let first = fc.features[0].geometry.as_ref().unwrap();
    let geojson::GeometryValue::Point { coordinates } = &first.value else { panic!("a point") };
    assert!((coordinates[0] - 18.5).abs() < 0.5 && (coordinates[1] + 34.0).abs() < 0.5, "{coordinates:?}");
}
