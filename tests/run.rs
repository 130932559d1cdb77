//! The runtime end to end: the real supervisor, real child processes over
//! iceoryx2, real SIGKILLs, the ledger on disk.

use crate::common;

use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn run_dir(tag: &str) -> common::Scratch {
    common::Scratch::new(&format!("run-{tag}"))
}

/// `datamule run` of the small fixture for `duration` into `dir`.
fn start_small(dir: &Path, duration: &str) -> Child {
    start(&["run", &fixture("small-run.toml"), "--duration", duration, "--run-dir", dir.to_str().unwrap(), "--quiet"])
}

fn start(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_datamule"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts datamule")
}

fn finish(child: Child) -> Output {
    child.wait_with_output().expect("datamule finishes")
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// The checks every finished run must pass.
fn check_run(dir: &Path, out: &Output) -> serde_json::Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "run failed:\n{stdout}\n{stderr}");
    let s = json(&dir.join("summary.json"));
    let t = &s["totals"];
    let n = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"));
    assert!(n(t, "produced") > 0, "{s}");
    assert!(n(t, "delivered") > 0, "{s}");
    assert_eq!(n(t, "lost"), 0, "{s}");
    assert_eq!(
        n(t, "produced"),
        n(t, "delivered") + n(t, "buffered") + n(t, "carried") + n(t, "dropped"),
        "accounting: {s}"
    );
    assert_eq!(s["accounting_holds"], true);
    let b = &s["bytes"];
    assert_eq!(n(b, "lost"), 0, "{s}");
    assert_eq!(n(b, "produced"), n(b, "delivered") + n(b, "buffered") + n(b, "carried") + n(b, "dropped"), "{s}");
    assert_eq!(verify_ledger(dir), n(t, "delivered"), "every row's MAC verifies");
    let verified = Command::new(env!("CARGO_BIN_EXE_datamule")).args(["ledger", "verify"]).arg(dir).output().unwrap();
    let said = String::from_utf8_lossy(&verified.stdout);
    assert!(verified.status.success() && said.contains("every MAC verifies"), "{said}");
    assert_eq!((s["ledger_never_produced"].as_u64(), s["ledger_conflicts"].as_u64()), (Some(0), Some(0)), "{s}");
    // Each arrival has its deviation and the flight model's lag behind the
    // clock, which is never negative.
    let c = &s["conformance"];
    assert_eq!(c["model_lag_min"]["count"], c["arrival_deviation_min"]["count"], "{s}");
    assert!(n(&c["model_lag_min"], "count") > 0 && c["model_lag_min"]["p50"].as_f64().unwrap() >= 0.0, "{s}");
    for (id, c) in s["sinks"].as_object().unwrap() {
        assert_eq!(
            n(c, "produced"),
            n(c, "delivered") + n(c, "buffered") + n(c, "carried") + n(c, "dropped"),
            "sink {id}"
        );
    }
    // The ledger on disk: no duplicate, as many rows as delivered.
    let db = rusqlite::Connection::open(dir.join("ledger.sqlite")).unwrap();
    let rows: i64 = db.query_row("SELECT COUNT(*) FROM readings", [], |r| r.get(0)).unwrap();
    let distinct: i64 =
        db.query_row("SELECT COUNT(*) FROM (SELECT DISTINCT sink, seq FROM readings)", [], |r| r.get(0)).unwrap();
    assert_eq!(rows, distinct);
    assert_eq!(rows as u64, n(t, "delivered"));
    assert_eq!(rows as u64, n(&s, "ledger_rows"));
    // Nothing left behind: no child process, no shared memory of the run.
    let children = json(&dir.join("children.json"));
    for c in children["children"].as_array().unwrap() {
        if let Some(pid) = c["pid"].as_u64() {
            assert!(is_gone(pid), "{} still running", c["name"]);
        }
    }
    let left = common::shm_of(dir);
    assert!(left.is_empty(), "shared memory left: {left:?}");
    assert!(stdout.contains("summary of"), "{stdout}");
    s
}

/// The fixture's large readings went as staged samples, its small ones
/// in batches: both hand-over paths carried readings.
fn check_both_paths(s: &serde_json::Value) {
    let h = &s["handed_over"];
    let (all, staged) = (h["readings"].as_u64().unwrap(), h["staged"].as_u64().unwrap());
    assert!(staged > 0 && all > staged, "{h}");
}

/// A pid that exists but is not ours any more (reused by another program)
/// counts as gone; one of ours, running or a zombie nobody reaped, does
/// not.
fn is_gone(pid: u64) -> bool {
    !datamule_wire::authority::is_datamule_process(pid as u32)
}

#[test]
fn a_run_flies_rounds_and_accounts_for_every_reading() {
    let dir = run_dir("e2e");
    let out = finish(start(&[
        "run",
        &fixture("small-run.toml"),
        "--rounds",
        "3",
        "--run-dir",
        dir.to_str().unwrap(),
        "--quiet",
    ]));
    let s = check_run(&dir, &out);
    assert!(s["rounds"].as_u64().unwrap() >= 3);
    assert_eq!(s["restarts"]["total"], 0);
    assert_eq!(s["drained"], true);
    assert!(s["age_of_information_min"]["max"].as_f64().unwrap() > 0.0);
    assert!(s["replan_latency_us"]["count"].as_u64().unwrap() > 0);
    // The allocator says how it was scheduled: real-time where the host
    // allows it, else normal and why.
    let sched = s["allocator_scheduling"].as_str().unwrap_or_default();
    assert!(sched.starts_with("SCHED_FIFO ") || sched.starts_with("normal"), "{sched:?}");
    // And so does each of the fixture's 2 UAVs (none "unknown").
    let uav_sched = s["uav_scheduling"].as_object().expect("uav_scheduling");
    assert_eq!(uav_sched.values().map(|n| n.as_u64().unwrap()).sum::<u64>(), 2, "{uav_sched:?}");
    assert!(uav_sched.keys().all(|k| k.starts_with("SCHED_FIFO ") || k.starts_with("normal")), "{uav_sched:?}");
    // Each UAV's memory at its highest: sampled; some UAV carried
    // something. (Its own memory need not hold what it carried: a staged
    // reading stays in its sink's segment until it is delivered.)
    let mem = s["uav_memory"].as_object().expect("uav_memory");
    assert_eq!(mem.len(), 2, "{mem:?}");
    for m in mem.values() {
        let (rss, anon) = (m["rss"]["total_kb"].as_f64().unwrap(), m["anon_peak_kb"].as_f64().unwrap());
        assert!(rss > 0.0 && anon > 0.0 && anon <= rss, "{m}");
    }
    assert!(mem.values().any(|m| m["payload_peak_bytes"].as_u64().unwrap() > 0), "{mem:?}");
    check_both_paths(&s);
    // A second run into the same directory is refused.
    let again =
        finish(start(&["run", &fixture("small-run.toml"), "--rounds", "1", "--run-dir", dir.to_str().unwrap()]));
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("already used"));
}

/// Check every ledger row's MAC as an independent script would, from the
/// documented layout alone (docs/scenario.md, `seal`): BLAKE3 keyed with the 32
/// bytes of RUN_DIR/key over sink id, a zero byte, seq and produced_at
/// little-endian, then the payload. Returns how many rows verify; panics on
/// one that does not.
fn verify_ledger(dir: &Path) -> u64 {
    let key: [u8; 32] = std::fs::read(dir.join("key")).unwrap().try_into().expect("a 32-byte key");
    let db = rusqlite::Connection::open(dir.join("ledger.sqlite")).unwrap();
    let mut q = db.prepare("SELECT sink, seq, produced_at, payload, mac FROM readings").unwrap();
    let rows = q
        .query_map([], |r| {
            Ok((
                r.get::<_, String>(0)?,
                r.get::<_, i64>(1)?,
                r.get::<_, f64>(2)?,
                r.get::<_, Vec<u8>>(3)?,
                r.get::<_, Vec<u8>>(4)?,
            ))
        })
        .unwrap();
    let mut n = 0;
    for row in rows {
        let (sink, seq, at, payload, mac) = row.unwrap();
        let mut msg = sink.as_bytes().to_vec();
        msg.push(0);
        msg.extend_from_slice(&(seq as u64).to_le_bytes());
        msg.extend_from_slice(&at.to_le_bytes());
        msg.extend_from_slice(&payload);
        assert_eq!(blake3::keyed_hash(&key, &msg).as_bytes()[..], mac[..], "sink {sink} seq {seq}");
        n += 1;
    }
    n
}

fn pid_of(dir: &Path, name: &str) -> Option<i32> {
    let c = json(&dir.join("children.json"));
    c["children"].as_array()?.iter().find(|c| c["name"] == name && c["ready"] == true)?["pid"]
        .as_i64()
        .map(|p| p as i32)
}

fn wait_ready(dir: &Path, name: &str, deadline: Instant) -> i32 {
    common::wait_on_files(dir, deadline, &format!("{name} ready"), || {
        let pid = dir.join("children.json").exists().then(|| pid_of(dir, name)).flatten()?;
        let started =
            dir.join("run.json").exists() && json(&dir.join("run.json"))["epoch_ns"].as_u64().unwrap_or(0) > 0;
        started.then_some(pid)
    })
}

#[test]
fn killed_children_are_restarted_and_nothing_is_lost() {
    kill_each_role("search");
}

#[test]
fn killed_children_are_restarted_and_nothing_is_lost_with_the_greedy() {
    kill_each_role("cooperative");
}

fn ledger_rows(dir: &Path) -> i64 {
    rusqlite::Connection::open_with_flags(dir.join("ledger.sqlite"), rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
        .and_then(|db| db.query_row("SELECT COUNT(*) FROM readings", [], |r| r.get::<_, i64>(0)))
        .unwrap_or(0)
}

/// Wait until `name` runs as another process than `old` and is ready.
fn wait_replaced(dir: &Path, name: &str, old: i32, deadline: Instant) -> i32 {
    common::wait_on_files(dir, deadline, &format!("{name} restarted"), || pid_of(dir, name).filter(|&p| p != old))
}

/// SIGKILL a UAV, the allocator, a sink process and the ledger in turn while
/// the allocator plans with `solver`; each is restarted and nothing is lost.
/// Each kill waits for a delivery since the last one (the run is doing its
/// work), and for the replacement to be ready: events, not sleeps.
fn kill_each_role(solver: &str) {
    let dir = run_dir(&format!("faults-{solver}"));
    let child = start(&[
        "run",
        &fixture("small-run.toml"),
        "--solver",
        solver,
        "--duration",
        "15s",
        "--run-dir",
        dir.to_str().unwrap(),
        "--quiet",
    ]);
    let deadline = Instant::now() + Duration::from_secs(60);
    let mut rows = 0;
    for name in ["uav-0", "allocator", "sink-2", "ledger"] {
        let pid = wait_ready(&dir, name, deadline);
        rows = common::wait_on_files(&dir, deadline, "a delivery since the last kill", || {
            let now = ledger_rows(&dir);
            (now > rows).then_some(now)
        });
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL).unwrap();
        wait_replaced(&dir, name, pid, deadline);
    }
    let s = check_run(&dir, &finish(child));
    for role in ["uav", "allocator", "sink", "ledger"] {
        assert!(s["restarts"][role].as_u64().unwrap() >= 1, "{role}: {s}");
    }
    // Deliveries went on after the last restart.
    assert!(s["totals"]["delivered"].as_i64().unwrap() > rows, "{s}");
    assert_eq!(s["watchdog_restarts"]["total"], 0, "{s}");
    // Honest traffic is all believed (stale messages of a killed process
    // are its receivers' to drop, as malformed or old).
    for (who, kinds) in s["messages_refused"].as_object().unwrap() {
        assert_eq!(kinds.get("unauthorised"), None, "{who}: {s}");
    }
    assert_eq!(s["conformance"]["solver"], solver, "{s}");
    check_both_paths(&s);
}

#[test]
fn a_stopped_child_is_killed_by_the_watchdog_and_nothing_is_lost() {
    let dir = run_dir("watchdog");
    let child = start_small(&dir, "12s");
    let deadline = Instant::now() + Duration::from_secs(60);
    let pid = wait_ready(&dir, "uav-0", deadline);
    common::wait_on_files(&dir, deadline, "a delivery", || (ledger_rows(&dir) > 0).then_some(()));
    // Stopped, it neither exits nor beats: only the watchdog can tell.
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGSTOP).unwrap();
    let replacement = wait_replaced(&dir, "uav-0", pid, deadline);
    assert!(is_gone(pid as u64), "the stopped UAV was reaped");
    let s = check_run(&dir, &finish(child));
    assert_ne!(replacement, pid);
    assert_eq!(s["watchdog_restarts"]["uav"], 1, "{s}");
    assert_eq!(s["watchdog_restarts"]["total"], 1, "{s}");
    assert_eq!(s["restarts"]["uav"], 1, "{s}");
    assert_eq!(s["drained"], true, "{s}");
}

#[test]
fn two_runs_at_once_do_not_see_each_other() {
    let (a, b) = (run_dir("iso-a"), run_dir("iso-b"));
    let ra = start(&["run", &fixture("small-run.toml"), "--rounds", "2", "--run-dir", a.to_str().unwrap(), "--quiet"]);
    let rb = start(&["run", &fixture("other-run.json"), "--rounds", "2", "--run-dir", b.to_str().unwrap(), "--quiet"]);
    let (sa, sb) = (check_run(&a, &finish(ra)), check_run(&b, &finish(rb)));
    assert_ne!(json(&a.join("run.json"))["prefix"], json(&b.join("run.json"))["prefix"]);
    let ids = |dir: &Path| -> Vec<String> {
        let db = rusqlite::Connection::open(dir.join("ledger.sqlite")).unwrap();
        let mut q = db.prepare("SELECT DISTINCT sink FROM readings ORDER BY sink").unwrap();
        q.query_map([], |r| r.get(0)).unwrap().map(Result::unwrap).collect()
    };
    assert!(ids(&a).iter().all(|id| id.parse::<u32>().is_ok()), "{:?}", ids(&a));
    assert_eq!(ids(&b), vec!["east".to_owned(), "north".to_owned()]);
    assert_eq!(sa["scenario"], "small-run");
    assert_eq!(sb["scenario"], "other-run");
}

fn refused(dir: &Path, child: &str, kind: &str) -> u64 {
    std::fs::read_to_string(dir.join("state").join(format!("refused-{child}.json")))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v[kind].as_u64())
        .unwrap_or(0)
}

#[test]
fn forgeries_from_another_process_are_refused_counted_and_change_nothing() {
    let dir = run_dir("rogue");
    let child = start_small(&dir, "6s");
    let deadline = Instant::now() + Duration::from_secs(60);
    for name in ["ledger", "allocator", "sink-0", "uav-0", "uav-1"] {
        wait_ready(&dir, name, deadline);
    }
    // (Children are non-dumpable: `datamule_wire::child::private_memory`'s
    // test; from root, as CI runs, /proc/PID/mem opens anyway.)
    assert!(!dir.join("key").exists(), "the readings' key is on disk during the run");
    let mut rogue = Command::new(common::testkit_bin("datamule-rogue"))
        .args(["--run-dir", dir.to_str().unwrap(), "--attack", "messages"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Each receiver has counted what it refused: two telemetry messages
    // and a readiness at the allocator, the telemetry and a heartbeat at
    // the supervisor, the collect request at sink 0, the delivery at the
    // ledger.
    let state = dir.join("state");
    common::wait_on_files(&state, deadline, "the refusals counted", || {
        (refused(&dir, "allocator", "unauthorised") >= 3
            && refused(&dir, "supervisor", "unauthorised") >= 3
            && refused(&dir, "sink-0", "unauthorised") >= 1
            && refused(&dir, "ledger", "unauthorised") >= 1)
            .then_some(())
    });
    drop(rogue.stdin.take());
    let out = rogue.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    for (case, verdict) in [
        ("assignment-epoch", "port refused"),
        ("control-drain", "port refused"),
        ("watermark", "port refused"),
        ("collect-as-uav", "status 2, 0 readings"),
        ("delivery-as-uav", "status 2, accepted 0"),
    ] {
        assert!(stdout.contains(&format!("{case}: {verdict}")), "{case}: {stdout}");
    }
    let abi = Command::new(common::testkit_bin("datamule-rogue"))
        .args(["--run-dir", dir.to_str().unwrap(), "--attack", "abi"])
        .output()
        .unwrap();
    assert!(!abi.status.success());
    let err = String::from_utf8_lossy(&abi.stderr);
    assert!(err.contains("incompatible message layout") && err.contains("datamule/telemetry"), "{err}");
    let s = check_run(&dir, &finish(child));
    // Nothing changed: no receiver crashed or restarted, no UAV was taken
    // for dead or restarted, the drain (not a forged one) ended the run.
    assert_eq!(s["restarts"]["total"], 0, "{s}");
    assert_eq!(s["rounds"].as_u64().map(|r| r >= 1), Some(true), "{s}");
    let r = &s["messages_refused"];
    assert!(r["allocator"]["unauthorised"].as_u64().unwrap() >= 3, "{s}");
    assert!(r["supervisor"]["unauthorised"].as_u64().unwrap() >= 3, "two telemetry and a heartbeat: {s}");
    assert!(r["sink-0"]["unauthorised"].as_u64().unwrap() >= 1, "{s}");
    assert!(r["ledger"]["unauthorised"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(s["ledger_rejected"], 0, "refused before the database: {s}");
    // UAV 0 took no forged assignment: its saved state refused none.
    assert_eq!(json(&dir.join("state/uav-0.json"))["dropped_messages"], 0, "{s}");
    // The ledger holds only real readings.
    let db = rusqlite::Connection::open(dir.join("ledger.sqlite")).unwrap();
    let bad: i64 = db
        .query_row(
            "SELECT COUNT(*) FROM readings WHERE sink NOT IN ('1','2','3','4','5','6') OR seq <= 0 OR seq > 1000000",
            [],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(bad, 0);
}

#[test]
fn messages_with_a_spoofed_node_id_are_refused_by_what_lies_behind_it() {
    let dir = run_dir("spoof");
    let child = start_small(&dir, "6s");
    let deadline = Instant::now() + Duration::from_secs(60);
    for name in ["ledger", "allocator", "sink-0", "uav-0", "uav-1"] {
        wait_ready(&dir, name, deadline);
    }
    // The allocator has UAV 0's genuine telemetry before the push.
    let state = dir.join("state");
    common::wait_on_files(&state, deadline, "UAV 0 saved", || state.join("uav-0.json").exists().then_some(()));
    let before = refused(&dir, "allocator", "unauthorised");
    let mut rogue = Command::new(common::testkit_bin("datamule-rogue"))
        .args(["--run-dir", dir.to_str().unwrap(), "--attack", "spoofed"])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Taken for UAV 0's by its node id, the pushed telemetry is refused
    // by its seal (the rogue has no key of UAV 0's), at the allocator and
    // at the supervisor; so is the replayed heartbeat (the rogue stays,
    // and its samples with it, until its stdin closes).
    common::wait_on_files(&state, deadline, "the pushed telemetry and heartbeats refused", || {
        (refused(&dir, "allocator", "unauthorised") > before && refused(&dir, "supervisor", "unauthorised") >= 3)
            .then_some(())
    });
    drop(rogue.stdin.take());
    let out = rogue.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    // Taken for UAV 0's by its node id, the delivery is refused by its
    // seal before the database (status 2), not even reaching the MAC.
    assert!(stdout.contains("delivery-spoofed: status 2, accepted 0, forged 0"), "{stdout}");
    let s = check_run(&dir, &finish(child));
    // The genuine telemetry went on: the drain ended on it, nothing
    // restarted, and the supervisor refused the push and the replayed
    // heartbeat.
    assert_eq!(s["drained"], true, "{s}");
    assert_eq!(s["restarts"]["total"], 0, "{s}");
    assert!(s["messages_refused"]["supervisor"]["unauthorised"].as_u64().unwrap() >= 3, "{s}");
    assert!(s["messages_refused"]["ledger"]["unauthorised"].as_u64().unwrap() >= 1, "{s}");
    assert_eq!(s["ledger_forged_refused"], 0, "{s}");
}

#[test]
fn deliveries_from_another_process_are_refused_counted_across_a_crash_and_nothing_is_lost() {
    let dir = run_dir("forge");
    let child = start_small(&dir, "6s");
    // The attack needs a delivered reading and a buffered one.
    let deadline = Instant::now() + Duration::from_secs(60);
    common::wait_on_files(&dir, deadline, "a delivery", || (ledger_rows(&dir) > 0).then_some(()));
    let out = Command::new(common::testkit_bin("datamule-rogue"))
        .args(["--run-dir", dir.to_str().unwrap(), "--attack", "deliveries"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}{}", String::from_utf8_lossy(&out.stderr));
    for case in ["forged", "replayed", "truncated", "bit-flipped", "stolen"] {
        let verdict = "status 2, accepted 0, duplicates 0, rejected 0, forged 0";
        assert!(stdout.contains(&format!("{case}: {verdict}")), "{case}: {stdout}");
    }
    // The ledger's counts are on disk as they happen: SIGKILLed once they
    // are, its refusals are still in the summary (its replacement goes on
    // from them).
    let state = dir.join("state");
    common::wait_on_files(&state, deadline, "the ledger's refusals written", || {
        (refused(&dir, "ledger", "unauthorised") == 5).then_some(())
    });
    let ledger = pid_of(&dir, "ledger").expect("the ledger runs");
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(ledger), nix::sys::signal::Signal::SIGKILL).unwrap();
    wait_replaced(&dir, "ledger", ledger, deadline);
    // Nothing lost (the stolen reading stayed at its sink, and was flown
    // in later or is still buffered), and every row is genuine.
    let s = check_run(&dir, &finish(child));
    assert_eq!(s["restarts"]["ledger"], 1, "{s}");
    assert_eq!(s["messages_refused"]["ledger"]["unauthorised"], 5, "{s}");
    assert_eq!(s["ledger_forged_refused"], 0, "{s}");
    assert_eq!(s["ledger_rejected"], 0, "{s}");
}

#[test]
fn the_run_directory_is_private_to_its_user() {
    use std::os::unix::fs::PermissionsExt;
    let dir = run_dir("perm");
    let child = start_small(&dir, "3s");
    let deadline = Instant::now() + Duration::from_secs(60);
    for name in ["ledger", "allocator", "sink-0", "uav-0", "uav-1"] {
        wait_ready(&dir, name, deadline);
    }
    // Every shared-memory entry of the run, while it runs, is the user's
    // alone: iceoryx2's node-management segment is made 0666.
    let open: Vec<_> = common::shm_of(&dir)
        .into_iter()
        .filter(|p| std::fs::metadata(p).is_ok_and(|m| m.permissions().mode() & 0o077 != 0))
        .collect();
    assert!(open.is_empty(), "readable by others: {open:?}");
    // Its iceoryx2 root is its own, in the run directory: the node and
    // service files of its prefix are there, and none under the host's
    // shared /tmp/iceoryx2 (whoever made that owns what is in it).
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).unwrap()).unwrap();
    let prefix = info["prefix"].as_str().unwrap().to_owned();
    let root = dir.join("iceoryx2");
    let ours = |d: &std::path::Path| -> Vec<String> {
        std::fs::read_dir(d)
            .map(|rd| {
                rd.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|n| n.starts_with(&prefix))
                    .collect()
            })
            .unwrap_or_default()
    };
    assert!(!ours(&root.join("services")).is_empty(), "no service files of {prefix} in {}", root.display());
    assert!(!ours(&root.join("nodes")).is_empty(), "no node files of {prefix} in {}", root.display());
    for shared in ["/tmp/iceoryx2/services", "/tmp/iceoryx2/nodes"] {
        assert!(ours(std::path::Path::new(shared)).is_empty(), "{prefix} files in {shared}");
    }
    let out = finish(child);
    check_run(&dir, &out);
    for path in [
        dir.to_path_buf(),
        dir.join("logs"),
        dir.join("state"),
        dir.join("ledger.sqlite"),
        dir.join("logs/ledger.log"),
        dir.join("summary.json"),
        dir.join("iceoryx2"),
    ] {
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode & 0o077, 0, "{} is mode {mode:o}", path.display());
    }
}
