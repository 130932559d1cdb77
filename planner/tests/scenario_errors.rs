//! Every scenario rule has a test that checks its message: the file, the
//! line and column where the format gives them, the field and the rule.

mod common;

use common::refused;
use datamule_planner::scenario::Format;
use datamule_planner::Scenario;

const BASE: &str = "[[base]]\nid = \"B1\"\npos = [0.0, 0.0, 0.0]\n";
const SINK: &str = "[[sink]]\nid = \"1\"\npos = [10.0, 0.0, 0.0]\n";
const UAV: &str = "[[uav]]\nid = \"U\"\nbase = \"B1\"\nspeed = 100.0\n";

/// A valid scenario with `extra` appended.
fn with(extra: &str) -> String {
    format!("{BASE}{SINK}{UAV}{extra}")
}

fn expect(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "expected {p:?} in:\n{msg}");
    }
}

#[test]
fn the_valid_base_case_loads() {
    common::toml(&with(""));
}

#[test]
fn duplicate_id() {
    let m = refused(&with("[[sink]]\nid = \"1\"\npos = [5.0, 5.0, 0.0]\n"));
    expect(&m, &["bad.toml:", "sink[1].id", "duplicate sink id \"1\""]);
    // Line 12 is `id = "1"` of the second sink; column 6 is its value.
    expect(&m, &["bad.toml:12:6:"]);
}

#[test]
fn id_shared_by_two_kinds() {
    let m = refused(&with("[[uav]]\nid = \"1\"\nbase = \"B1\"\nspeed = 1.0\n"));
    expect(&m, &["uav[1].id", "id \"1\" is used by a sink", "unique across bases, sinks and UAVs"]);
}

#[test]
fn unknown_id_in_a_uav_base() {
    let m = refused(&format!("{BASE}{SINK}[[uav]]\nid = \"U\"\nbase = \"B9\"\nspeed = 1.0\n"));
    expect(&m, &["bad.toml:9:8:", "uav[0].base", "base \"B9\" is not a known base id"]);
}

#[test]
fn a_uav_based_at_a_sink() {
    let m = refused(&format!("{BASE}{SINK}[[uav]]\nid = \"U\"\nbase = \"1\"\nspeed = 1.0\n"));
    expect(&m, &["uav[0].base", "is a sink, not a base"]);
}

#[test]
fn unknown_id_in_an_extra_link() {
    let m = refused(&with("[links]\nextra = [[\"B1\", \"42\"]]\n"));
    expect(&m, &["links.extra[0]", "\"42\", which is not a known base or sink id"]);
}

#[test]
fn base_to_base_link() {
    let m = refused(&with("[[base]]\nid = \"B2\"\npos = [1.0, 1.0, 0.0]\n[links]\nextra = [[\"B1\", \"B2\"]]\n"));
    expect(&m, &["links.extra[0]", "joins two bases"]);
}

#[test]
fn nan_and_infinite_numbers() {
    let m = refused(&format!("{BASE}[[sink]]\nid = \"1\"\npos = [nan, 0.0, 0.0]\nenergy = inf\n{UAV}"));
    expect(&m, &["bad.toml:6:8:", "sink[0].pos[0]", "finite", "sink[0].energy", "got inf"]);
}

#[test]
fn non_positive_speed() {
    for speed in ["0.0", "-5.0"] {
        let m = refused(&format!("{BASE}{SINK}[[uav]]\nid = \"U\"\nbase = \"B1\"\nspeed = {speed}\n"));
        expect(&m, &["bad.toml:10:9:", "uav[0].speed", "speed must be greater than 0"]);
    }
}

#[test]
fn negative_revisit_energy_and_weights() {
    let m = refused(&format!(
        "[cost]\nalpha = -0.1\nbeta = -1.0\ngamma = -2.0\n{BASE}[[sink]]\nid = \"1\"\npos = [1.0, 0.0, 0.0]\nrevisit = -1.0\nenergy = -3.0\n{UAV}"
    ));
    expect(
        &m,
        &[
            "bad.toml:2:9: field `cost.alpha`: alpha must be at least 0, got -0.1",
            "bad.toml:3:8: field `cost.beta`",
            "bad.toml:4:9: field `cost.gamma`",
            "bad.toml:11:11: field `sink[0].revisit`",
            "bad.toml:12:10: field `sink[0].energy`",
            "5 problems",
        ],
    );
}

#[test]
fn negative_bounds() {
    let m = refused(&with("[bounds]\nmax_wait = -1.0\nmax_late = -2.0\n"));
    expect(&m, &["bounds.max_wait", "bounds.max_late", "at least 0"]);
}

#[test]
fn no_uavs() {
    let m = refused(&format!("{BASE}{SINK}"));
    expect(&m, &["field `uav`", "no UAVs"]);
}

#[test]
fn sink_no_uav_can_reach() {
    // The second base has the only link to sink 2, and no UAV starts there.
    let m = refused(&format!(
        "{BASE}[[base]]\nid = \"B2\"\npos = [100.0, 0.0, 0.0]\ncapacity = 0\n{SINK}[[sink]]\nid = \"2\"\npos = [90.0, 0.0, 0.0]\n{UAV}[links]\nsink_sink = \"none\"\nbase_sink = {{ nearest = 1 }}\n"
    ));
    expect(&m, &["sink[1]", "sink \"2\" cannot be reached over P from any UAV's base"]);
    assert!(!m.contains("sink \"1\" cannot"), "{m}");
}

#[test]
fn unknown_field() {
    let m = refused(&format!("{BASE}{SINK}[[uav]]\nid = \"U\"\nbase = \"B1\"\nsped = 1.0\n"));
    expect(&m, &["bad.toml:10:1:", "unknown field `sped`"]);
}

#[test]
fn toml_syntax_error() {
    let m = refused(&format!("{BASE}{SINK}[[uav]\n"));
    expect(&m, &["bad.toml:7:"]);
}

#[test]
fn json_errors_give_line_and_column() {
    let err = Scenario::parse("{\n  \"uav\": [\n    {\"id\": \"U\", \"base\": 3}\n  ]\n}", "bad.json", Format::Json)
        .unwrap_err();
    expect(&err.to_string(), &["bad.json:3:", "invalid type"]);
    // Semantic errors in JSON name the field (no line: JSON keeps none).
    let err =
        Scenario::parse(r#"{"uav": [{"id": "U", "base": "B1", "speed": 1.0}]}"#, "bad.json", Format::Json).unwrap_err();
    expect(&err.to_string(), &["bad.json: ", "field `uav[0].base`"]);
}

#[test]
fn generate_combined_with_explicit_nodes() {
    let m = refused(&with("[generate]\nseed = 1\nsinks = 3\nbases = 1\narea = [10.0, 10.0]\n"));
    expect(&m, &["bad.toml:11:2:", "field `generate`", "cannot be combined"]);
}

#[test]
fn bad_generate_numbers() {
    let m = refused(&format!(
        "{UAV}[generate]\nseed = 1\nsinks = 0\nbases = 1\narea = [10.0, -1.0]\nenergy = [5.0, 1.0]\n"
    ));
    expect(&m, &["generate.sinks", "at least 1", "generate.area[1]", "generate.energy", "low <= high"]);
}

#[test]
fn more_uavs_at_a_base_than_its_capacity() {
    let m = refused(&with("[[uav]]\nid = \"V\"\nbase = \"B1\"\nspeed = 1.0\n[links]\nbase_sink = { nearest = 1 }\n"));
    expect(&m, &["base \"B1\" is the start of 2 UAVs but its capacity is 1", "its degree in P"]);
}

#[test]
fn mixed_position_kinds() {
    let m = refused(&format!("{BASE}[[sink]]\nid = \"1\"\ngeo = [-33.9, 18.5, 0.0]\n{UAV}"));
    expect(&m, &["sink[0].geo", "one scenario uses one kind of position"]);
}

#[test]
fn missing_and_double_positions() {
    let m = refused(&format!("{BASE}[[sink]]\nid = \"1\"\n{UAV}"));
    expect(&m, &["sink[0]", "has no position"]);
    let m = refused(&format!("{BASE}[[sink]]\nid = \"1\"\npos = [0.0, 1.0]\ngeo = [1.0, 2.0]\n{UAV}"));
    expect(&m, &["gives both `pos` and `geo`"]);
}

#[test]
fn bad_link_rules() {
    let m = refused(&with("[links]\nsink_sink = \"some\"\nbase_sink = \"most\"\n"));
    expect(&m, &["links.sink_sink", "\"complete\" or \"none\"", "links.base_sink", "got \"most\""]);
    let m = refused(&with("[links]\nbase_sink = { nearest = 0 }\n"));
    expect(&m, &["links.base_sink.nearest", "at least 1"]);
    let m = refused(&with("[links]\nbase_sink = { nearest = 1, radius = 3.0 }\n"));
    expect(&m, &["exactly one of `nearest` or `radius`"]);
}

#[test]
fn unknown_extension_and_missing_file() {
    let e = Scenario::load(std::path::Path::new("scenario.yaml")).unwrap_err();
    expect(&e.to_string(), &["scenario.yaml", "must end in .toml or .json"]);
    let e = Scenario::load(std::path::Path::new("/nonexistent/x.toml")).unwrap_err();
    expect(&e.to_string(), &["/nonexistent/x.toml", "cannot read"]);
}

#[test]
fn shipped_scenarios_load() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");
    for name in ["paper-random.toml", "cape-town.toml", "tiny.toml"] {
        let s = Scenario::load(&std::path::Path::new(dir).join(name)).unwrap_or_else(|e| panic!("{e}"));
        assert!(!s.problem.sinks.is_empty());
    }
    let ct = Scenario::load(&std::path::Path::new(dir).join("cape-town.toml")).unwrap();
    assert_eq!((ct.problem.sinks.len(), ct.problem.bases.len(), ct.problem.uavs.len()), (49, 5, 4));
    // Projected to metres: the city spans tens of kilometres.
    let span = ct.problem.sinks.iter().map(|s| s.pos.x).fold(f64::NEG_INFINITY, f64::max)
        - ct.problem.sinks.iter().map(|s| s.pos.x).fold(f64::INFINITY, f64::min);
    assert!((30_000.0..60_000.0).contains(&span), "{span}");
}
