//! Waiting: for the run's start, on a WaitSet, and briefly for an answer.

use iceoryx2::prelude::*;

use super::{Ipc, IpcError, Listener};
use datamule_abi::supervisor_to_all::Control;

/// Wait until the supervisor has published the run's start (the clock
/// epoch), or SIGTERM. Children call this once after reporting ready; a
/// restarted child finds the start in the control service's history.
/// `controls` gives the control messages received since its last call,
/// checked (the supervisor's, well-formed).
pub fn await_start(node: &Node<Ipc>, wake: &Listener, mut controls: impl FnMut() -> Vec<Control>) -> Option<Control> {
    loop {
        let last = controls().pop();
        if last.is_some() {
            return last;
        }
        if node.wait(std::time::Duration::ZERO).is_err() {
            return None;
        }
        let _ = wake.timed_wait(|_| {}, std::time::Duration::from_millis(100));
    }
}

/// A WaitSet failure as an [`IpcError`].
pub fn wait_error(e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
    IpcError::new("wait on", "waitset", e)
}

/// Whether a WaitSet result means "stop": SIGTERM, SIGINT or the callback
/// said so. `Interrupt` alone does not: any signal that interrupts the wait
/// (a SIGCONT after a SIGSTOP, say) reports it, so the node is asked whether
/// a termination was really requested.
pub fn should_stop(node: &Node<Ipc>, result: &iceoryx2::waitset::WaitSetRunResult) -> bool {
    use iceoryx2::waitset::WaitSetRunResult as R;
    match result {
        R::TerminationRequest | R::StopRequest => true,
        R::Interrupt => node.wait(std::time::Duration::ZERO).is_err(),
        R::AllEventsHandled => false,
    }
}

/// How long a request-response client spins for its answer before it
/// blocks on its wake-up (see `datamule bench`, "answer wait"): long enough
/// to catch a server that answers at once, short enough to cost little when
/// it does not. Only after a request: an idle process never spins.
pub const ANSWER_SPIN: std::time::Duration = std::time::Duration::from_micros(50);

/// Poll `ready` until it says yes or `budget` passes, spinning; whether it
/// said yes. The first half of an adaptive wait: the caller blocks on its
/// wake-up event afterwards.
pub fn spin_for(budget: std::time::Duration, mut ready: impl FnMut() -> bool) -> bool {
    let start = std::time::Instant::now();
    loop {
        if ready() {
            return true;
        }
        if start.elapsed() >= budget {
            return false;
        }
        std::hint::spin_loop();
    }
}
