//! The live map (`probe web`) in headless Chromium against a live run,
//! and an MCAP recording of the same geographic run read back with the
//! `mcap` crate's reader.
//!
//! The page must load with no errors (exceptions, console errors, failed
//! loads), show both UAVs, show them move (two screenshots differ), and
//! show exactly what the UAVs sent: every position on the page is the one
//! `probe echo telemetry` received in the telemetry sample of the same
//! sender, incarnation and sequence number, and none of a rogue's forgeries.

mod common;

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::cdp::{chromium, Browser};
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

#[test]
fn the_live_map_shows_the_fleet_as_it_flies_and_mcap_reads_back() {
    if chromium().is_none() {
        // .ci/run installs it first; on a machine without it, the test does.
        let script = format!("{}/scripts/install-chromium.sh", env!("CARGO_MANIFEST_DIR"));
        let ok = Command::new(&script).status().is_ok_and(|s| s.success());
        assert!(ok && chromium().is_some(), "chromium is not installed and {script} could not install it");
    }
    let deadline = Instant::now() + Duration::from_secs(120);
    let dir = common::Scratch::new("web");
    let fixture = format!("{}/tests/fixtures/small-geo.toml", env!("CARGO_MANIFEST_DIR"));
    let mut run = Stopped(
        datamule()
            .args(["run", &fixture, "--duration", "25s", "--quiet", "--run-dir", dir.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    common::wait_on_files(&dir, deadline, "the run's start", || {
        let info = std::fs::read_to_string(dir.join("run.json")).unwrap_or_default();
        (info.contains("epoch_ns") && !info.contains("\"epoch_ns\": 0")).then_some(())
    });
    let d = dir.to_str().unwrap();
    let mcap_file = dir.with_extension("mcap");
    let _ = std::fs::remove_file(&mcap_file);
    let recorder = datamule()
        .args(["probe", "record", mcap_file.to_str().unwrap(), "--seconds", "6", "--run-dir", d])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();

    let mut web = Stopped(
        datamule().args(["probe", "web", "--port", "0", "--run-dir", d]).stdout(Stdio::piped()).spawn().unwrap(),
    );
    let web_lines = lines_of(&mut web.0);
    let banner = next_line(&web_lines, deadline, "probe web's address");
    let url =
        banner.split_whitespace().find(|w| w.starts_with("http://127.0.0.1:")).expect("a loopback URL").to_owned();

    // The echo subscribes first, so every sample the page shows later is
    // one it receives too.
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
    // Both UAVs drawn (the page's own mutations resolve the promise).
    b.eval(
        "new Promise(done => { const ok = () => document.querySelectorAll('.uav-marker').length === 2 && done(true);
           ok(); new MutationObserver(ok).observe(document.body, {subtree: true, childList: true}); })",
        deadline,
    );
    let first = markers(&b.eval(MARKERS, deadline));
    let shot1 = b.screenshot(&work.join("live-1.png"), deadline);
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
        "new Promise(done => { const ok = () => { const td = document.querySelector('tr[data-counter=refused] td.num');
           if (td && Number(td.textContent) >= 2) done(true); };
           ok(); new MutationObserver(ok).observe(document.body, {subtree: true, childList: true, characterData: true}); })",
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
             if (t >= t0 + 1 && now.length === 2 && now.some(m => start.some(s => s.uav === m.uav &&
                 Math.hypot(m.x - s.x, m.y - s.y) > 1))) done(true); }};
           new MutationObserver(ok).observe(document.body, {{subtree: true, childList: true, attributes: true}}); }})"
    );
    b.eval(&moved, deadline);
    let second = markers(&b.eval(MARKERS, deadline));
    let shot2 = b.screenshot(&work.join("live-2.png"), deadline);
    assert_ne!(shot1, shot2, "the second screenshot shows the fleet elsewhere");
    assert!(shot1.starts_with(b"\x89PNG"));
    let uavs = |m: &Markers| {
        let mut u: Vec<u64> = m.keys().map(|k| k.0).collect();
        u.sort();
        u
    };
    assert_eq!(uavs(&first), vec![0, 1]);
    assert_eq!(uavs(&second), vec![0, 1]);
    assert!(second.keys().all(|k| k.1 == 0), "only the UAVs' own telemetry (incarnation 0) is drawn: {second:?}");
    let pos_of = |m: &Markers, u: u64| *m.iter().find(|(k, _)| k.0 == u).unwrap().1;
    assert!((0..2).any(|u| {
        let (a, c) = (pos_of(&first, u), pos_of(&second, u));
        (a.0 - c.0).hypot(a.1 - c.1) > 1.0
    }));

    // Counters: the ledger's rows are shown and grow from 0.
    let delivered = b.eval(
        "new Promise(done => { const ok = () => { const td = document.querySelector('tr[data-counter=delivered] td.num');
           if (td && /^[0-9]+$/.test(td.textContent)) done(td.textContent); };
           ok(); new MutationObserver(ok).observe(document.body, {subtree: true, childList: true, characterData: true}); })",
        deadline,
    );
    assert!(delivered.as_str().unwrap().parse::<u64>().is_ok());
    let page_errors = b.eval("window.__errors", deadline);
    assert_eq!(page_errors, serde_json::json!([]), "errors the page caught");
    assert!(b.errors.is_empty(), "errors chromium reported: {:?}", b.errors);
    drop(b);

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
    drop(web);

    // The MCAP recording of the same run, read back.
    let rec = recorder.wait_with_output().unwrap();
    let out = String::from_utf8_lossy(&rec.stdout);
    assert!(rec.status.success(), "{out}{}", String::from_utf8_lossy(&rec.stderr));
    assert!(!mcap_file.with_extension("mcap.native").exists(), "the native recording is removed");
    let bytes = std::fs::read(&mcap_file).unwrap();
    let mut per_topic: HashMap<String, u64> = HashMap::new();
    let mut fixes = 0;
    for m in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = m.expect("a whole message");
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
            let (lat, lon) = (v["latitude"].as_f64().unwrap(), v["longitude"].as_f64().unwrap());
            assert!((lat + 33.92).abs() < 0.01 && (lon - 18.42).abs() < 0.01, "in central Cape Town: {lat}, {lon}");
        }
        *per_topic.entry(m.channel.topic.clone()).or_default() += 1;
    }
    assert_eq!(per_topic.get("/network"), Some(&1), "{per_topic:?}");
    assert!(per_topic.contains_key("/uav/U1/fix") && per_topic.contains_key("/uav/U2/fix"), "{per_topic:?}");
    assert_eq!(fixes, per_topic["/telemetry"], "a fix per telemetry");
    // What the exporter said it wrote is what the reader read.
    let line = out.lines().find(|l| l.starts_with("MCAP written to")).unwrap_or_else(|| panic!("{out}"));
    for part in line.split(" messages (").nth(1).unwrap().trim_end_matches(')').split(", ") {
        let (topic, n) = part.rsplit_once(' ').unwrap();
        assert_eq!(per_topic.get(topic), Some(&n.parse().unwrap()), "{topic}");
    }

    assert!(run.0.wait().unwrap().success());
    // A run that has ended has nothing to follow: refused, exit 1.
    let after = datamule().args(["probe", "web", "--port", "0", "--run-dir", d]).output().unwrap();
    assert_eq!(after.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&after.stderr).contains("is not running"), "{after:?}");
    let _ = std::fs::remove_dir_all(&dir);
    // DATAMULE_SCREENSHOTS=DIR keeps the two screenshots (the README's picture).
    if let Some(keep) = std::env::var_os("DATAMULE_SCREENSHOTS") {
        for f in ["live-1.png", "live-2.png"] {
            std::fs::copy(work.join(f), std::path::Path::new(&keep).join(f)).unwrap();
        }
    }
    let _ = std::fs::remove_dir_all(&work);
    let _ = std::fs::remove_file(&mcap_file);
}
