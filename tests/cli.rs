//! End-to-end tests of the `datamule` binary.

use std::process::{Command, Output};

use crate::common;

fn datamule(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_datamule")).args(args).output().expect("runs the binary")
}

fn scenario(name: &str) -> String {
    format!("{}/scenarios/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A test's own scratch directory, removed when it passes.
fn scratch(test: &str) -> common::Scratch {
    let dir = common::Scratch::new(&format!("cli-{test}"));
    std::fs::create_dir_all(&*dir).unwrap();
    dir
}

#[test]
fn plan_without_a_scenario_uses_the_paper_network() {
    let o = datamule(&["plan"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.starts_with("paper-random: 30 sinks, 5 bases, 4 UAVs; solver cooperative"), "{out}");
    for head in ["UAV", "speed", "source", "collection path", "returning path"] {
        assert!(out.contains(head), "{out}");
    }
    for d in ["Drone1", "Drone2", "Drone3", "Drone4"] {
        assert!(out.contains(d));
    }
    assert!(out.contains("unvisited: none"));
}

#[test]
fn plan_json_is_the_scenario_md_contract() {
    let o = datamule(&["plan", "--json", "--rounds", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is JSON");
    assert_eq!(v["scenario"], "paper-random");
    assert_eq!(v["solver"], "cooperative");
    assert!(v["elapsed_us"].is_u64());
    let rounds = v["rounds"].as_array().unwrap();
    assert_eq!(rounds.len(), 3);
    let mut visited = 0;
    for (i, r) in rounds.iter().enumerate() {
        assert_eq!(r["round"], i);
        assert!(r["unvisited"].is_array());
        let mut sum = 0.0;
        for route in r["routes"].as_array().unwrap() {
            for key in ["uav", "start", "end"] {
                assert!(route[key].is_string(), "{key}");
            }
            let collect = route["collect"].as_array().unwrap();
            assert_eq!(collect.len(), route["arrivals"].as_array().unwrap().len());
            assert!(route["deliver_via"].is_array());
            let c = &route["cost"];
            let parts: f64 =
                ["travel", "wait", "late", "transfer", "delivery"].iter().map(|k| c[k].as_f64().unwrap()).sum();
            assert!((parts - c["total"].as_f64().unwrap()).abs() < 1e-6);
            sum += c["total"].as_f64().unwrap();
            if i == 0 {
                visited += collect.len();
            }
        }
        assert!((sum - r["cost"]["total"].as_f64().unwrap()).abs() < 1e-6);
    }
    assert_eq!(visited, 30);
    // Later rounds start where the previous ones ended.
    let ends: Vec<&str> = rounds[0]["routes"].as_array().unwrap().iter().map(|r| r["end"].as_str().unwrap()).collect();
    let starts: Vec<&str> =
        rounds[1]["routes"].as_array().unwrap().iter().map(|r| r["start"].as_str().unwrap()).collect();
    assert_eq!(ends, starts);
}

#[test]
fn rounds_report_the_period() {
    let o = datamule(&["plan", "--rounds", "20"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = stdout(&o);
    assert!(out.contains("paths repeat from round"), "{out}");
    let o = datamule(&["plan", "--rounds", "20", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let p = &v["period"];
    let (start, len) = (p["start_round"].as_u64().unwrap() as usize, p["length"].as_u64().unwrap() as usize);
    let rounds = v["rounds"].as_array().unwrap();
    let paths = |r: &serde_json::Value| {
        r["routes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| (x["start"].clone(), x["collect"].clone(), x["deliver_via"].clone(), x["end"].clone()))
            .collect::<Vec<_>>()
    };
    for i in start..rounds.len() - len {
        assert_eq!(paths(&rounds[i]), paths(&rounds[i + len]), "round {i}");
    }
}

#[test]
fn svg_map_is_written() {
    let dir = scratch("svg");
    let path = dir.join("map.svg");
    let o = datamule(&["plan", &scenario("cape-town.toml"), "--svg", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("Drone4") && svg.contains("B5") && svg.contains("stroke-dasharray"));
}

#[test]
fn exact_solver_on_a_small_scenario_and_refused_on_a_large_one() {
    let o = datamule(&["plan", &scenario("tiny.toml"), "--solver", "exact", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let exact: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let o = datamule(&["plan", &scenario("tiny.toml"), "--json"]);
    let coop: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let total = |v: &serde_json::Value| v["rounds"][0]["cost"]["total"].as_f64().unwrap();
    assert!(total(&exact) <= total(&coop) + 1e-9);
    let o = datamule(&["plan", "--solver", "exact"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("the exact solver handles at most 8"), "{}", stderr(&o));
}

#[test]
fn a_malformed_scenario_is_refused_with_a_clear_error() {
    let dir = scratch("malformed");
    let path = dir.join("bad.toml");
    std::fs::write(
        &path,
        "[[base]]\nid = \"B1\"\npos = [0.0, 0.0, 0.0]\n[[uav]]\nid = \"U\"\nbase = \"B1\"\nspeed = -1.0\n",
    )
    .unwrap();
    let o = datamule(&["plan", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains(&format!("{}:7:9: field `uav[0].speed`", path.display())), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(o.stdout.is_empty());
}

#[test]
fn bad_arguments_are_refused() {
    let o = datamule(&["plan", "--solver", "magic"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown solver `magic`"));
    let o = datamule(&["plan", "--rounds", "0"]);
    assert!(!o.status.success());
}

#[test]
fn experiment_list_and_one_experiment_writes_csv_svg_and_png() {
    let o = datamule(&["experiment", "list"]);
    assert!(o.status.success());
    let out = stdout(&o);
    for name in ["paths", "speed-distribution", "parameters", "late-threshold", "waiting-threshold", "persistent"] {
        assert!(out.contains(name), "{out}");
    }
    let scratch = scratch("experiment");
    let dir = scratch.join("exp");
    let o = datamule(&["experiment", "late-threshold", "--out", dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(dir.join("late-threshold.csv")).unwrap();
    assert!(csv.starts_with("threshold_min,unvisited\n"));
    assert!(std::fs::read_to_string(dir.join("late-threshold.svg")).unwrap().starts_with("<svg"));
    let png = std::fs::read(dir.join("late-threshold.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let o = datamule(&["experiment", "persistent", "--out", dir.to_str().unwrap()]);
    assert!(stdout(&o).lines().any(|l| l.contains("period")), "{}", stdout(&o));
    let o = datamule(&["experiment", "bogus"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown experiment `bogus`"));
}

#[test]
fn replay_refuses_a_file_that_is_not_a_whole_recording() {
    let dir = scratch("replay");
    let junk = dir.join("junk.rec");
    std::fs::write(&junk, "this is not a recording").unwrap();
    let o = datamule(&["probe", "replay", junk.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("junk.rec: not a datamule recording"), "{}", stderr(&o));

    // Magic and a header frame that stops short.
    let cut = dir.join("cut.rec");
    std::fs::write(&cut, b"datamule-rec\n\x40\x00\x00\x00abc").unwrap();
    let o = datamule(&["probe", "replay", cut.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("truncated"), "{}", stderr(&o));
}

/// `plan --json` without its elapsed time (the only part that may differ
/// between two identical runs).
fn plan_json(args: &[&str]) -> serde_json::Value {
    let o = datamule(args);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is JSON");
    v.as_object_mut().unwrap().remove("elapsed_us");
    v
}

#[test]
fn search_with_iterations_is_reproducible_and_beats_the_greedy() {
    let args = ["plan", "--solver", "search", "--iterations", "300", "--seed", "4", "--json"];
    let a = plan_json(&args);
    assert_eq!(a, plan_json(&args), "same seed and iterations, same plan");
    assert_eq!(a["solver"], "search");
    let greedy = plan_json(&["plan", "--json"]);
    let total = |v: &serde_json::Value| v["rounds"][0]["cost"]["total"].as_f64().unwrap();
    let unvisited = |v: &serde_json::Value| v["rounds"][0]["unvisited"].as_array().unwrap().len();
    assert!(unvisited(&a) <= unvisited(&greedy));
    assert!(total(&a) < total(&greedy), "search {} against the greedy's {}", total(&a), total(&greedy));
    // Options of the search are refused for other solvers.
    let o = datamule(&["plan", "--iterations", "10"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("options of --solver search"), "{}", stderr(&o));
}

#[test]
fn evaluate_costs_routes_from_elsewhere_and_search_starts_from_them() {
    // The search's own routes, written as another solver would.
    let plan = plan_json(&["plan", "--solver", "search", "--iterations", "200", "--json"]);
    let round = &plan["rounds"][0];
    let mut routes = serde_json::Map::new();
    for r in round["routes"].as_array().unwrap() {
        routes.insert(r["uav"].as_str().unwrap().to_string(), r["collect"].clone());
    }
    let dir = scratch("evaluate");
    let file = dir.join("routes.json");
    std::fs::write(&file, serde_json::json!({ "routes": routes, "solver": "elsewhere" }).to_string()).unwrap();
    let net = scenario("paper-random.toml");
    let evaluated = plan_json(&["evaluate", &net, file.to_str().unwrap(), "--json"]);
    let total = |v: &serde_json::Value| v["rounds"][0]["cost"]["total"].as_f64().unwrap();
    assert!(
        (total(&evaluated) - total(&plan)).abs() <= 1e-6 * total(&plan),
        "{} vs {}",
        total(&evaluated),
        total(&plan)
    );
    // A warm start from them is no worse.
    let warm = plan_json(&[
        "plan",
        &net,
        "--solver",
        "search",
        "--iterations",
        "100",
        "--start",
        file.to_str().unwrap(),
        "--json",
    ]);
    assert!(total(&warm) <= total(&plan) * (1.0 + 1e-9));
    // A routes file naming an unknown sink is refused, naming it.
    std::fs::write(&file, r#"{"routes": {"Drone1": ["999"]}}"#).unwrap();
    let o = datamule(&["evaluate", &net, file.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown sink `999`"), "{}", stderr(&o));
    // The model export is JSON naming every sink.
    let o = datamule(&["model", &net]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m: serde_json::Value = serde_json::from_slice(&o.stdout).expect("model is JSON");
    assert_eq!(m["sinks"].as_array().map(Vec::len), Some(30), "{m}");
}

#[test]
fn a_recorder_of_a_run_that_never_starts_says_so_and_leaves_no_file() {
    // A run set up (run.json with no start yet) whose supervisor is gone:
    // a recorder waiting for its start must stop, say why, and write
    // nothing (it used to leave an empty file and blame the allocator).
    let dir = scratch("record-never");
    let run = dir.join("run");
    let rd = datamule_wire::rundir::RunDir::new(&run);
    rd.create().unwrap();
    let mut gone = Command::new("true").spawn().unwrap();
    let pid = gone.id();
    gone.wait().unwrap();
    let info = datamule_wire::rundir::RunInfo::example(pid);
    datamule_wire::rundir::write_json(&rd.info_path(), &info).unwrap();
    let out = dir.join("x.mcap");
    let o = datamule(&["probe", "record", out.to_str().unwrap(), "--run-dir", run.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("ended before it started"), "{}", stderr(&o));
    assert!(!out.exists() && !out.with_extension("mcap.native").exists(), "no file left");
}
