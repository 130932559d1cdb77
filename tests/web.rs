//! The live map (`probe web`) in headless Chromium against a live run,
//! and an MCAP recording of the same geographic run read back with the
//! `mcap` crate's reader. Both are started before `datamule run` is (the
//! README's sequence, where a user's probe is often first), so both must
//! wait for the run's start and show only the run's own time.
//!
//! The page must load with no errors (exceptions, console errors, failed
//! loads), show the three UAVs, show them move (two screenshots differ),
//! and show exactly what the UAVs sent: every position on the page is the
//! one `probe echo telemetry` received in the telemetry sample of the
//! same sender, incarnation and sequence number, and none of a rogue's
//! forgeries. Its clock is the run's clock at the instant its state was
//! made; its labels never overlap; its screenshots show what its state
//! says (each UAV marker and each legend swatch in its colour); after the
//! end its counters are the summary's. The recording's every log time lies
//! within the run's wall interval, with no null in a LocationFix and the
//! flight altitude while airborne.

use crate::common;

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::cdp::{chromium, hex, same_colour, Browser, Picture};
use datamule_wire::clock::mono_ns;
use serde_json::Value;

fn datamule() -> Command {
    Command::new(env!("CARGO_BIN_EXE_datamule"))
}

/// A child stopped when the test ends, passed or failed (SIGTERM: a run
/// drains and cleans up).
struct Stopped(Child);

impl Drop for Stopped {
    fn drop(&mut self) {
        let pid = nix::unistd::Pid::from_raw(self.0.id() as i32);
        if matches!(self.0.try_wait(), Ok(None)) {
            let _ = nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM);
        }
        let _ = self.0.wait();
    }
}

/// Lines of a child's stdout, as they come.
fn lines_of(child: &mut Child) -> mpsc::Receiver<String> {
    let out = child.stdout.take().expect("piped stdout");
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

fn next_line(rx: &mpsc::Receiver<String>, deadline: Instant, what: &str) -> String {
    rx.recv_timeout(deadline.saturating_duration_since(Instant::now())).unwrap_or_else(|e| panic!("{what}: {e}"))
}

/// The UAV markers on the page: (uav, incarnation, seq) -> (x, y).
type Markers = HashMap<(u64, u64, u64), (f64, f64)>;

fn markers(v: &Value) -> Markers {
    v.as_array()
        .expect("an array of markers")
        .iter()
        .map(|m| {
            let n = |k: &str| m[k].as_str().unwrap().parse::<f64>().unwrap();
            ((n("uav") as u64, n("incarnation") as u64, n("seq") as u64), (n("x"), n("y")))
        })
        .collect()
}

const MARKERS: &str = "JSON.parse(JSON.stringify([...document.querySelectorAll('.uav-marker')].map(g => g.dataset)))";
const UAVS: usize = 3;

/// A promise that resolves with `value` once `cond` holds, looked at on
/// every change of the page (its own mutations: no polling).
fn when(cond: &str, value: &str) -> String {
    format!(
        "new Promise(done => {{ const ok = () => {{ if ({cond}) done({value}); }};
           ok(); new MutationObserver(ok).observe(document.body,
             {{subtree: true, childList: true, attributes: true, characterData: true}}); }})"
    )
}

/// What the page drew, to compare with a screenshot: every UAV marker (its
/// colour, the centre of its triangle, whether it is on top there) and
/// every filled legend swatch (its colour as the network gives it).
const DRAWN: &str = "(async () => {
  const net = await (await fetch('/network.json')).json();
  const centre = e => { const r = e.getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; };
  const marks = [...document.querySelectorAll('.uav-marker polygon')].map(p => {
    const [x, y] = centre(p);
    return { what: 'UAV ' + p.parentNode.dataset.id, colour: p.parentNode.dataset.colour,
             want: net.uavs[Number(p.parentNode.dataset.uav)].colour, x, y, top: document.elementFromPoint(x, y) === p };
  });
  const c = net.colours;
  const legend = { base: c.base, 'sink-idle': c.sink_idle, 'sink-fresh': c.sink_fresh, 'sink-old': c.sink_old,
                   uav: net.uavs[0].colour };
  for (const [key, want] of Object.entries(legend)) {
    const s = document.querySelector(`#legend tr[data-legend='${key}'] svg > *`);
    const [x, y] = centre(s);
    marks.push({ what: 'legend ' + key, colour: want, want, x, y, top: document.elementFromPoint(x, y) === s });
  }
  return marks;
})()";

/// Every mark the page says it drew has its colour in the screenshot.
fn check_drawn(png: &[u8], drawn: &Value) {
    let pic = Picture::of(png);
    let marks = drawn.as_array().expect("marks");
    assert!(marks.len() >= UAVS + 5, "{drawn}");
    for m in marks {
        let what = m["what"].as_str().unwrap();
        assert_eq!(m["colour"], m["want"], "{what}: drawn in the network's colour");
        assert_eq!(m["top"], true, "{what}: nothing drawn over its centre");
        let (x, y) = (m["x"].as_f64().unwrap(), m["y"].as_f64().unwrap());
        let (got, want) = (pic.at(x, y), hex(m["want"].as_str().unwrap()));
        assert!(
            same_colour(got, want),
            "{what}: the screenshot has {got:?} at ({x:.0}, {y:.0}), the page drew {want:?}"
        );
    }
}

/// Labels of UAVs that overlap each other or a base's label.
const LABEL_OVERLAPS: &str = "(() => {
  const box = e => e.getBoundingClientRect();
  const hit = (a, b) => a.left < b.right && b.left < a.right && a.top < b.bottom && b.top < a.bottom;
  const uavs = [...document.querySelectorAll('.uav-label')], bases = [...document.querySelectorAll('.base-label')];
  const out = [];
  uavs.forEach((a, i) => {
    uavs.slice(i + 1).forEach(b => { if (hit(box(a), box(b))) out.push(a.textContent + '/' + b.textContent); });
    bases.forEach(b => { if (hit(box(a), box(b))) out.push(a.textContent + '/' + b.textContent); });
  });
  return out;
})()";

/// Chromium, installed if it is not (.ci/run installs it first).
fn ensure_chromium() {
    if chromium().is_none() {
        let script = format!("{}/scripts/install-chromium.sh", env!("CARGO_MANIFEST_DIR"));
        let ok = Command::new(&script).status().is_ok_and(|s| s.success());
        assert!(ok && chromium().is_some(), "chromium is not installed and {script} could not install it");
    }
}

/// `probe web` on the run at `d` (which need not exist yet), and the lines
/// it prints.
fn web(d: &str) -> (Stopped, mpsc::Receiver<String>) {
    let mut web = Stopped(
        datamule().args(["probe", "web", "--port", "0", "--run-dir", d]).stdout(Stdio::piped()).spawn().unwrap(),
    );
    let lines = lines_of(&mut web.0);
    (web, lines)
}

/// The page's address, from `probe web`'s first line.
fn url_of(lines: &mpsc::Receiver<String>, deadline: Instant) -> String {
    let banner = next_line(lines, deadline, "probe web's address");
    banner.split_whitespace().find(|w| w.starts_with("http://127.0.0.1:")).expect("a loopback URL").to_owned()
}

fn run_json(dir: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap()
}

#[test]
fn the_live_map_shows_the_fleet_as_it_flies_and_mcap_reads_back() {
    ensure_chromium();
    let deadline = Instant::now() + Duration::from_secs(150);
    let dir = common::Scratch::new("web");
    let d = dir.to_str().unwrap();
    let fixture = format!("{}/tests/fixtures/small-geo.toml", env!("CARGO_MANIFEST_DIR"));
    let mcap_file = dir.with_extension("mcap");
    let _ = std::fs::remove_file(&mcap_file);
    // The recorder and the map first: the run directory does not exist yet.
    let recorder = datamule()
        .args(["probe", "record", mcap_file.to_str().unwrap(), "--seconds", "6", "--run-dir", d])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (web, web_lines) = web(d);
    let mut run = Stopped(
        datamule()
            .args(["run", &fixture, "--duration", "25s", "--quiet", "--run-dir", d])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let url = url_of(&web_lines, deadline);

    // The echo subscribes (once the run has started: it waits too) before
    // the page shows anything, so every sample the page shows later is one
    // it receives too.
    let mut echo = Stopped(
        datamule()
            .args(["probe", "echo", "telemetry", "--count", "100000", "--json", "--run-dir", d])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let echo_lines = lines_of(&mut echo.0);
    let mut echoed: Vec<Value> =
        vec![serde_json::from_str(&next_line(&echo_lines, deadline, "the first telemetry")).unwrap()];

    let work = dir.with_extension("browser");
    std::fs::create_dir_all(&work).unwrap();
    let mut b = Browser::start(&work, 1280, 800, deadline);
    b.open(&url, deadline);
    // Every UAV drawn (the page's own mutations resolve the promise).
    b.eval(&when(&format!("document.querySelectorAll('.uav-marker').length === {UAVS}"), "true"), deadline);

    // The page's clock is the run's: a state made after `before` shows the
    // run's scenario time at the instant it was made (never machine uptime
    // times the time scale, as it did when the page attached before the
    // start), and that instant is no later than `after`.
    let before = mono_ns();
    let clock = b.eval(
        &when(
            &format!("document.getElementById('clock').dataset.mono && BigInt(document.getElementById('clock').dataset.mono) >= {before}n"),
            "({now: Number(document.getElementById('clock').dataset.now), mono: document.getElementById('clock').dataset.mono})",
        ),
        deadline,
    );
    let after = mono_ns();
    let info = run_json(&dir);
    let (epoch, scale) = (info["epoch_ns"].as_u64().unwrap(), info["time_scale"].as_f64().unwrap());
    let shown_at: u64 = clock["mono"].as_str().unwrap().parse().unwrap();
    let now = clock["now"].as_f64().unwrap();
    assert!(epoch > 0 && shown_at >= before && shown_at <= after, "{clock} between {before} and {after}");
    let run_clock = (shown_at - epoch) as f64 / 1e9 * scale;
    assert!((now - run_clock).abs() < 1e-6, "the page says t = {now} min, the run's clock {run_clock} min");
    assert!(now >= 0.0);

    let overlaps = b.eval(LABEL_OVERLAPS, deadline);
    assert_eq!(overlaps, serde_json::json!([]), "UAV labels that overlap");
    let first = markers(&b.eval(MARKERS, deadline));
    let drawn = b.eval(DRAWN, deadline);
    let shot1 = b.screenshot(&work.join("live-1.png"), deadline);
    check_drawn(&shot1, &drawn);
    // A rogue process of the same user sends forged telemetry (UAV 0 at an
    // incarnation never started, and out of range) and other forgeries:
    // the map counts them as refused and never draws them.
    let mut rogue = Command::new(common::testkit_bin("datamule-rogue"))
        .args(["--run-dir", d, "--attack", "messages"])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    b.eval(
        &when(
            "(() => { const td = document.querySelector('tr[data-counter=refused] td.num'); return td && Number(td.textContent) >= 2; })()",
            "true",
        ),
        deadline,
    );
    drop(rogue.stdin.take());
    assert!(rogue.wait().unwrap().success());
    // Then a few seconds later (one scenario minute on the page's own
    // clock: 3 s at the fixture's time scale), once one of them has moved
    // by more than a metre.
    let moved = format!(
        "new Promise(done => {{ const start = {MARKERS};
           const t0 = Number(document.getElementById('clock').dataset.now);
           const ok = () => {{ const now = {MARKERS};
             const t = Number(document.getElementById('clock').dataset.now);
             if (t >= t0 + 1 && now.length === {UAVS} && now.some(m => start.some(s => s.uav === m.uav &&
                 Math.hypot(m.x - s.x, m.y - s.y) > 1))) done(true); }};
           new MutationObserver(ok).observe(document.body, {{subtree: true, childList: true, attributes: true}}); }})"
    );
    b.eval(&moved, deadline);
    let second = markers(&b.eval(MARKERS, deadline));
    let drawn = b.eval(DRAWN, deadline);
    let shot2 = b.screenshot(&work.join("live-2.png"), deadline);
    check_drawn(&shot2, &drawn);
    assert_ne!(shot1, shot2, "the second screenshot shows the fleet elsewhere");
    assert!(shot1.starts_with(b"\x89PNG"));
    let uavs = |m: &Markers| {
        let mut u: Vec<u64> = m.keys().map(|k| k.0).collect();
        u.sort();
        u
    };
    assert_eq!(uavs(&first), vec![0, 1, 2]);
    assert_eq!(uavs(&second), vec![0, 1, 2]);
    assert!(second.keys().all(|k| k.1 == 0), "only the UAVs' own telemetry (incarnation 0) is drawn: {second:?}");
    let pos_of = |m: &Markers, u: u64| *m.iter().find(|(k, _)| k.0 == u).unwrap().1;
    assert!((0..UAVS as u64).any(|u| {
        let (a, c) = (pos_of(&first, u), pos_of(&second, u));
        (a.0 - c.0).hypot(a.1 - c.1) > 1.0
    }));
    // Every UAV says what it does; an idle one says why.
    let statuses =
        b.eval("[...document.querySelectorAll('#uavs tbody td.status')].map(td => td.textContent)", deadline);
    let statuses: Vec<&str> = statuses.as_array().unwrap().iter().map(|s| s.as_str().unwrap()).collect();
    assert_eq!(statuses.len(), UAVS, "{statuses:?}");
    for s in &statuses {
        assert!(!s.is_empty() && (!s.starts_with("idle") || s.starts_with("idle: ")), "{statuses:?}");
    }

    // Counters: the ledger's rows are shown and grow from 0.
    let delivered = b.eval(
        &when(
            "/^[0-9]+$/.test((document.querySelector('tr[data-counter=delivered] td.num') || {}).textContent)",
            "document.querySelector('tr[data-counter=delivered] td.num').textContent",
        ),
        deadline,
    );
    assert!(delivered.as_str().unwrap().parse::<u64>().is_ok());
    // A legend row for every kind of mark.
    let legend = b.eval("[...document.querySelectorAll('#legend tr')].map(tr => tr.dataset.legend)", deadline);
    assert_eq!(
        legend,
        serde_json::json!(["base", "sink-idle", "sink-fresh", "sink-old", "uav", "route", "link", "scale"]),
        "the legend"
    );
    let scale = b.eval("document.getElementById('scale-bar').dataset.metres", deadline);
    assert!(scale.as_str().unwrap().parse::<f64>().unwrap() > 0.0, "a scale bar: {scale}");
    let corners = b.eval("[...document.querySelectorAll('#corners text')].map(t => t.textContent)", deadline);
    assert!(corners.to_string().contains("° S") && corners.to_string().contains("° E"), "coordinates: {corners}");

    // Every position on the page is the one its telemetry sample carried.
    let mut wanted: Markers = first.clone();
    wanted.extend(second.clone());
    let mut found = 0;
    let mut pending: Vec<_> = wanted.keys().copied().collect();
    while !pending.is_empty() {
        pending.retain(|key| {
            let hit = echoed
                .iter()
                .find(|t| t["uav"] == key.0 && t["header"]["incarnation"] == key.1 && t["header"]["seq"] == key.2);
            match hit {
                Some(t) => {
                    let (x, y) = wanted[key];
                    // The same number (to a micrometre: serde_json's default
                    // float parsing may differ from JavaScript's in the last bit).
                    let (ex, ey) = (t["pos"][0].as_f64().unwrap(), t["pos"][1].as_f64().unwrap());
                    assert!(
                        (ex - x).abs() < 1e-6 && (ey - y).abs() < 1e-6,
                        "{key:?}: page ({x}, {y}), echo ({ex}, {ey})"
                    );
                    found += 1;
                    false
                }
                None => true,
            }
        });
        if pending.is_empty() {
            break;
        }
        match echo_lines.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            Ok(line) => echoed.push(serde_json::from_str(&line).unwrap()),
            Err(_) => panic!("samples shown on the page but never echoed: {pending:?}"),
        }
    }
    assert_eq!(found, wanted.len());
    drop(echo);

    // The run ends: the page says so, and its counters are the summary's.
    assert!(run.0.wait().unwrap().success());
    let run_ended_wall = datamule_wire::clock::wall_ns();
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    let counters = b.eval(
        &when(
            "document.getElementById('counters-title').dataset.final === 'true' && document.getElementById('run-state').textContent === 'ended'",
            "Object.fromEntries([...document.querySelectorAll('#counters tr')].map(tr => [tr.dataset.counter, tr.querySelector('td.num').textContent]))",
        ),
        deadline,
    );
    for (row, key) in [
        ("produced", "produced"),
        ("delivered", "delivered"),
        ("buffered", "buffered"),
        ("carried", "carried"),
        ("dropped", "dropped"),
        ("lost", "lost"),
    ] {
        assert_eq!(counters[row].as_str().unwrap(), summary["totals"][key].to_string(), "{row}: {counters}");
    }
    assert_eq!(counters["restarts"].as_str().unwrap(), summary["restarts"]["total"].to_string());
    let drawn = b.eval(DRAWN, deadline);
    let shot3 = b.screenshot(&work.join("live-ended.png"), deadline);
    check_drawn(&shot3, &drawn);
    let page_errors = b.eval("window.__errors", deadline);
    assert_eq!(page_errors, serde_json::json!([]), "errors the page caught");
    assert!(b.errors.is_empty(), "errors chromium reported: {:?}", b.errors);
    drop(b);
    drop(web);

    // The MCAP recording of the same run, read back: every log time within
    // the run's wall interval (the start, written in run.json, to its end).
    let rec = recorder.wait_with_output().unwrap();
    let out = String::from_utf8_lossy(&rec.stdout);
    let err = String::from_utf8_lossy(&rec.stderr);
    assert!(rec.status.success(), "{out}{err}");
    assert!(err.contains("waiting for the run"), "the recorder said it waited: {err}");
    assert!(!mcap_file.with_extension("mcap.native").exists(), "the native recording is removed");
    let started_wall = run_json(&dir)["epoch_wall_ns"].as_u64().unwrap();
    let bytes = std::fs::read(&mcap_file).unwrap();
    let mut per_topic: HashMap<String, u64> = HashMap::new();
    let (mut fixes, mut airborne) = (0, 0);
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("a whole message");
        assert!(
            (started_wall..=run_ended_wall).contains(&m.log_time),
            "{}: log time {} outside the run [{started_wall}, {run_ended_wall}]",
            m.channel.topic,
            m.log_time
        );
        assert_eq!(m.channel.message_encoding, "json");
        let schema = m.channel.schema.as_ref().expect("every channel has a schema");
        assert_eq!(schema.encoding, "jsonschema");
        let s: Value = serde_json::from_slice(&schema.data).expect("the schema is JSON");
        assert_eq!(s["type"], "object", "{}", schema.name);
        let v: Value = serde_json::from_slice(&m.data).expect("the message is JSON");
        for key in v.as_object().unwrap().keys() {
            assert!(s["properties"].get(key).is_some(), "{}: {key} is not in its schema", m.channel.topic);
        }
        if schema.name == "foxglove.LocationFix" {
            fixes += 1;
            assert!(!v.to_string().contains("null"), "Foxglove's LocationFix has no nulls: {v}");
            let (lat, lon) = (v["latitude"].as_f64().unwrap(), v["longitude"].as_f64().unwrap());
            assert!((lat + 33.92).abs() < 0.01 && (lon - 18.42).abs() < 0.01, "in central Cape Town: {lat}, {lon}");
            let ts = v["timestamp"]["sec"].as_u64().unwrap() * 1_000_000_000 + v["timestamp"]["nsec"].as_u64().unwrap();
            assert_eq!(ts, m.log_time, "a fix's timestamp is its log time");
            // The fixture's ground is at 0 m, and it flies at the default
            // [export] altitude_m, 30 m.
            let alt = v["altitude"].as_f64().unwrap();
            assert!(alt.abs() < 0.5 || (alt - 30.0).abs() < 0.5, "on the ground or at 30 m: {alt}");
            airborne += usize::from(alt > 15.0);
            assert!(v["color"]["r"].is_number(), "in its UAV's colour: {v}");
        }
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
    }
    assert!(airborne > 0, "some fixes in flight");
    assert_eq!(per_topic.get("/network"), Some(&1), "{per_topic:?}");
    for u in ["U1", "U2", "U3"] {
        assert!(per_topic.contains_key(&format!("/uav/{u}/fix")), "{per_topic:?}");
    }
    assert_eq!(fixes, per_topic["/telemetry"], "a fix per telemetry");
    // What the exporter said it wrote is what the reader read.
    let line = out.lines().find(|l| l.starts_with("MCAP written to")).unwrap_or_else(|| panic!("{out}"));
    for part in line.split(" messages (").nth(1).unwrap().trim_end_matches(')').split(", ") {
        let (topic, n) = part.rsplit_once(' ').unwrap();
        assert_eq!(per_topic.get(topic), Some(&n.parse().unwrap()), "{topic}");
    }

    // A run that has ended has nothing to follow: refused, exit 1.
    let after = datamule().args(["probe", "web", "--port", "0", "--run-dir", d]).output().unwrap();
    assert_eq!(after.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&after.stderr).contains("is not running"), "{after:?}");
    // DATAMULE_SCREENSHOTS=DIR keeps the screenshots.
    if let Some(keep) = std::env::var_os("DATAMULE_SCREENSHOTS") {
        for f in ["live-1.png", "live-2.png", "live-ended.png"] {
            std::fs::copy(work.join(f), std::path::Path::new(&keep).join(f)).unwrap();
        }
    }
    let _ = std::fs::remove_dir_all(&work);
    let _ = std::fs::remove_file(&mcap_file);
}

/// The README's picture: the live map of `scenarios/cape-town.toml` a
/// while after its start, taken the way the test above takes its own
/// (every UAV drawn, no page error). Not run by default (a picture is
/// looked at); run it with
/// `DATAMULE_SCREENSHOTS=docs/exports cargo test --test e2e web:: -- --ignored`
/// (it writes `live-map.png` there).
#[test]
#[ignore = "makes the README's picture"]
fn the_live_map_of_cape_town_for_the_readme() {
    ensure_chromium();
    let deadline = Instant::now() + Duration::from_secs(180);
    let dir = common::Scratch::new("web-cape-town");
    let d = dir.to_str().unwrap();
    let scenario = format!("{}/scenarios/cape-town.toml", env!("CARGO_MANIFEST_DIR"));
    let (_web, web_lines) = web(d);
    let _run = Stopped(
        datamule()
            .args(["run", &scenario, "--duration", "90s", "--quiet", "--run-dir", d])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let url = url_of(&web_lines, deadline);
    let work = dir.with_extension("browser");
    std::fs::create_dir_all(&work).unwrap();
    let mut b = Browser::start(&work, 1400, 900, deadline);
    b.open(&url, deadline);
    // Every UAV drawn, some scenario minutes in, with the plan of each.
    let minutes = 40;
    b.eval(
        &when(
            &format!(
                "document.querySelectorAll('.uav-marker').length === 4 && Number(document.getElementById('clock').dataset.now) >= {minutes}"
            ),
            "true",
        ),
        deadline,
    );
    let drawn = b.eval(DRAWN, deadline);
    let shot = b.screenshot(&work.join("live-map.png"), deadline);
    check_drawn(&shot, &drawn);
    assert_eq!(b.eval("window.__errors", deadline), serde_json::json!([]));
    if let Some(keep) = std::env::var_os("DATAMULE_SCREENSHOTS") {
        std::fs::copy(work.join("live-map.png"), std::path::Path::new(&keep).join("live-map.png")).unwrap();
    }
    drop(b);
    let _ = std::fs::remove_dir_all(&work);
}
