//! Misbehaving children for the supervisor's own tests: each stands in for
//! a real child and breaks one rule the supervisor must handle. Started as
//! a child's launch prefix (`datamule run --launch-prefix
//! 'sink-1=datamule-fixture crash'`), so it receives the real child's
//! command line after its kind, and ignores it.
//!
//! - `crash`: exits with status 3 at once, before reporting ready.
//! - `ignore-term`: reports ready, then ignores SIGTERM (only SIGKILL ends it).
//! - `hang`: starts and never reports ready.

use std::time::Duration;

use nix::sys::signal::{signal, SigHandler, Signal};

/// The kinds, for help and validation.
pub const KINDS: [&str; 3] = ["crash", "ignore-term", "hang"];

/// Run a fixture; returns only for `crash` (with the exit code to use) or
/// an unknown kind.
pub fn run(kind: &str) -> i32 {
    match kind {
        "crash" => 3,
        "ignore-term" => {
            // SAFETY: installing SIG_IGN runs no handler code of ours; it is
            // done before any thread is started by this process.
            #[allow(unsafe_code)]
            unsafe {
                let _ = signal(Signal::SIGTERM, SigHandler::SigIgn);
            }
            println!("{}", datamule_wire::READY_LINE);
            park()
        }
        "hang" => park(),
        other => {
            eprintln!("datamule-fixture: unknown kind `{other}` (one of {})", KINDS.join(", "));
            2
        }
    }
}

fn park() -> ! {
    loop {
        std::thread::sleep(Duration::from_secs(3600));
    }
}
