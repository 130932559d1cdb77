//! `child::bounded`: a step that does not return in time ends the process
//! with exit 2 and says what it was doing, on standard error (where the
//! supervisor quotes a child's last line); one that returns in time is
//! left alone. The hang runs in a child process: this test binary again.

use std::process::Command;
use std::time::Duration;

use datamule_wire::child::bounded;

const HANG: &str = "DATAMULE_TEST_BOUNDED_HANG";

#[test]
fn a_step_that_hangs_ends_the_process_and_says_so() {
    if std::env::var_os(HANG).is_some() {
        // The child: a step that never returns (it waits on a channel no
        // one sends on), bounded by 200 ms.
        let (_tx, rx) = std::sync::mpsc::channel::<()>();
        bounded(Duration::from_millis(200), "waiting for nothing", || rx.recv().ok());
        unreachable!("bounded returned from a step that hangs");
    }
    let out = Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "a_step_that_hangs_ends_the_process_and_says_so", "--nocapture"])
        .env(HANG, "1")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("datamule: waiting for nothing did not finish within 200 ms"), "{err}");
}

#[test]
fn a_step_in_time_returns_its_value() {
    assert_eq!(bounded(Duration::from_secs(60), "adding", || 2 + 2), 4);
}
