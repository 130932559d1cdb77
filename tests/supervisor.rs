//! The supervisor's policy with purpose-built misbehaving children (the
//! testkit's `datamule-fixture`, started in a child's place with
//! `--launch-prefix`): one that crashes at once, one that ignores SIGTERM,
//! one that never reports ready.

use crate::common;

use std::process::{Command, Output};

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn run_dir(tag: &str) -> common::Scratch {
    common::Scratch::new(&format!("policy-{tag}"))
}

fn run_with(kind: &str, tag: &str) -> (Output, String, common::Scratch) {
    let dir = run_dir(tag);
    let out = Command::new(env!("CARGO_BIN_EXE_datamule"))
        .args(["run", &fixture("policy.toml"), "--duration", "2s", "--quiet", "--launch-prefix"])
        .arg(format!("sink-1={} {kind}", common::testkit_bin("datamule-fixture").display()))
        .arg("--run-dir")
        .arg(&*dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    (out, stderr, dir)
}

/// `datamule run` of fixture `scenario` for `duration` into `dir`, in the
/// background, its stderr kept.
fn spawn_run(scenario: &str, duration: &str, dir: &std::path::Path) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_datamule"))
        .args(["run", &fixture(scenario), "--duration", duration, "--quiet", "--run-dir"])
        .arg(dir)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap()
}

/// A run of fixture `scenario` for `duration` whose allocator the rogue
/// kills once the run has started, taking its one publisher of UAV 0's
/// assignments: the run's output, the rogue's, and the run directory.
fn squatted(scenario: &str, duration: &str, tag: &str) -> (Output, Output, common::Scratch) {
    let dir = run_dir(tag);
    let run = spawn_run(scenario, duration, &dir);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    common::wait_on_files(&dir, deadline, "the run's start", || {
        let info: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("run.json")).ok()?).ok()?;
        (info["epoch_ns"].as_u64()? > 0).then_some(())
    });
    let mut rogue = Command::new(common::testkit_bin("datamule-rogue"))
        .args(["--run-dir", dir.to_str().unwrap(), "--attack", "squat"])
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let out = run.wait_with_output().unwrap();
    drop(rogue.stdin.take());
    let r = rogue.wait_with_output().unwrap();
    (out, r, dir)
}

/// The delays of "restart N in D ms" lines, in order.
fn backoffs(stderr: &str) -> Vec<u64> {
    stderr.lines().filter_map(|l| l.split(" in ").last()?.strip_suffix(" ms")?.parse().ok()).collect()
}

fn no_fixture_left(dir: &std::path::Path) {
    let children: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("children.json")).unwrap()).unwrap();
    for c in children["children"].as_array().unwrap() {
        if let Some(pid) = c["pid"].as_u64() {
            let ours = datamule_wire::authority::is_datamule_process(pid as u32);
            assert!(!ours, "{} (pid {pid}) outlived the run", c["name"]);
        }
    }
}

#[test]
fn a_child_that_crashes_at_once_backs_off_then_stops_the_run() {
    let (out, stderr, dir) = run_with("crash", "crash");
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("restart intensity exceeded: 5 restarts within 60 s"), "{stderr}");
    assert!(stderr.contains("sink-1, which exited with exit status: 3 before it was ready"), "{stderr}");
    // 50 ms, doubling, capped at 1 s by the scenario's policy.
    assert_eq!(backoffs(&stderr), vec![50, 100, 200, 400], "{stderr}");
    no_fixture_left(&dir);
}

#[test]
fn a_child_that_never_reports_ready_fails_after_the_start_deadline() {
    let (out, stderr, dir) = run_with("hang", "hang");
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("sink-1 did not report ready within 1500 ms"), "{stderr}");
    assert!(stderr.contains("restart intensity exceeded"), "{stderr}");
    let b = backoffs(&stderr);
    assert!(b.windows(2).all(|w| w[1] > w[0]), "backoff grows: {b:?}");
    no_fixture_left(&dir);
}

#[test]
fn a_child_that_ignores_sigterm_is_killed_after_the_timeout() {
    let (out, stderr, dir) = run_with("ignore-term", "ignore");
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("sink-1 ignored SIGTERM; killing it"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["accounting_holds"], true);
    no_fixture_left(&dir);
}

#[test]
fn a_frozen_child_resumes_without_a_restart() {
    // Regression: SIGCONT after SIGSTOP interrupts the WaitSet's wait
    // (EINTR), which iceoryx2 reports as `Interrupt`; children took it for
    // SIGINT and exited cleanly.
    let dir = run_dir("freeze");
    let child = spawn_run("small-run.toml", "4s", &dir);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    let pid = common::wait_on_files(&dir, deadline, "every child ready", || {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("children.json")).ok()?).ok()?;
        let all = v["children"].as_array()?;
        let all_ready = all.iter().all(|c| c["ready"] == true);
        all_ready.then(|| all.iter().find(|c| c["name"] == "sink-0")?["pid"].as_i64()).flatten()
    });
    let pid = nix::unistd::Pid::from_raw(pid as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGSTOP).unwrap();
    // The fault: stopped for 600 ms, well within the watchdog (3 s). Not a
    // synchronisation: nothing waits for anything here.
    std::thread::sleep(std::time::Duration::from_millis(600));
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGCONT).unwrap();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["restarts"]["total"], 0, "{stderr}");
    assert_eq!(summary["watchdog_restarts"]["total"], 0, "{stderr}");
    assert_eq!(summary["accounting_holds"], true);
}

#[test]
fn a_squatter_on_a_one_publisher_service_makes_the_restart_fail_loudly() {
    let (out, r, dir) = squatted("policy.toml", "20s", "squat");
    let said = String::from_utf8_lossy(&r.stdout);
    assert!(said.contains("squat: holding the assignment publisher"), "{said}{}", String::from_utf8_lossy(&r.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("restart intensity exceeded") && stderr.contains("allocator"), "{stderr}");
    let log = std::fs::read_to_string(dir.join("logs/allocator.log")).unwrap();
    assert!(log.contains("cannot publish to `datamule/assignment/0`"), "{log}");
    no_fixture_left(&dir);
}

#[test]
fn a_child_whose_port_is_squatted_fails_its_starts_and_the_run_gives_up_naming_the_topic() {
    // The default restart policy (20 within 30 s): restarts backing off
    // to 3 s never reach it, so a squat would stall the run for ever; six
    // failed starts in a row stop it.
    let (out, _, dir) = squatted("small-run.toml", "60s", "squat-default");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("allocator failed 6 starts in a row"), "{stderr}");
    assert!(stderr.contains("datamule/assignment/0"), "the error names the topic: {stderr}");
    no_fixture_left(&dir);
}

#[test]
fn sigterm_during_the_start_stops_the_children_cleans_the_domain_and_says_what_was_done() {
    let dir = run_dir("term-at-start");
    // sink-1 never reports ready: the start waits for it.
    let run = Command::new(env!("CARGO_BIN_EXE_datamule"))
        .args(["run", &fixture("policy.toml"), "--duration", "30s", "--quiet", "--launch-prefix"])
        .arg(format!("sink-1={} hang", common::testkit_bin("datamule-fixture").display()))
        .arg("--run-dir")
        .arg(&*dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    // In the start: sink-1 spawned and not ready.
    common::wait_on_files(&dir, deadline, "sink-1 started, not ready", || {
        let text = std::fs::read_to_string(dir.join("children.json")).ok()?;
        let v: serde_json::Value = serde_json::from_str(&text).ok()?;
        v["children"]
            .as_array()?
            .iter()
            .any(|c| c["name"] == "sink-1" && c["pid"].is_u64() && c["ready"] == false)
            .then_some(())
    });
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(run.id() as i32), nix::sys::signal::Signal::SIGTERM).unwrap();
    let out = run.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // Not killed by the signal (exit 143): it stopped, and says so.
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("interrupted by a signal"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!((summary["interrupted"].as_bool(), summary["rounds"].as_u64()), (Some(true), Some(0)), "{summary}");
    assert_eq!(summary["accounting_holds"], true, "{summary}");
    no_fixture_left(&dir);
    let left = common::shm_of(&dir);
    assert!(left.is_empty(), "shared memory left: {left:?}");
}
