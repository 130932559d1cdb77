//! The fixtures behave as their names say, as real processes: the
//! supervisor's tests (`tests/supervisor.rs` at the top of the workspace)
//! depend on it. This file is also what makes `cargo test --workspace`
//! build the fixture and rogue binaries before any test runs.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

const FIXTURE: &str = env!("CARGO_BIN_EXE_datamule-fixture");

#[test]
fn crash_exits_with_status_3_at_once() {
    let out = Command::new(FIXTURE).args(["crash", "/bin/datamule", "sink", "--index", "1"]).output().unwrap();
    assert_eq!(out.status.code(), Some(3));
    assert!(out.stdout.is_empty(), "it never reports ready");
}

#[test]
fn an_unknown_kind_is_refused() {
    let out = Command::new(FIXTURE).arg("dance").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown kind `dance`"));
}

#[test]
fn ignore_term_reports_ready_and_survives_sigterm() {
    use std::os::unix::process::ExitStatusExt;

    use nix::sys::signal::{kill, Signal};
    use nix::unistd::Pid;
    let mut child = Command::new(FIXTURE).arg("ignore-term").stdout(Stdio::piped()).spawn().unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    assert_eq!(line.trim(), datamule_wire::READY_LINE);
    let pid = Pid::from_raw(child.id() as i32);
    // An ignored signal is discarded when it is sent; a fatal one ends the
    // process with that signal. So the process ends by the SIGKILL sent
    // after it exactly when SIGTERM was ignored.
    kill(pid, Signal::SIGTERM).unwrap();
    kill(pid, Signal::SIGKILL).unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.signal(), Some(Signal::SIGKILL as i32), "{status}");
}
