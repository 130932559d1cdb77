//! The skeleton every child process of a run shares: read the run
//! directory, make its node, say it is ready, wait for the start, then
//! wait on a WaitSet (its own wake-up event and an interval) and hand each
//! wake-up to the process's state machine, until SIGTERM. Between steps it
//! beats (the supervisor's watchdog) and writes the refusal counts that
//! changed; it believes run control only from the supervisor, and gives
//! the process the same check for its own inputs ([`Child::believe`]).
//!
//! What a process does when woken is its own (a `Picture`, a `SinkStore`,
//! an `Agent`); this module only waits. It does not retry, restart or log
//! on the process's behalf: errors go back to the caller, which exits, and
//! the supervisor restarts it.

use std::cell::{Cell, RefCell, RefMut};
use std::time::{Duration, Instant};

use datamule_planner::Scenario;
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::prelude::*;
use thiserror::Error;

use crate::authority::{self, Member, Roster};
use crate::clock::{mono_ns, SimClock};
use crate::config::RuntimeConfig;
use crate::ipc::{self, topic, Ipc, IpcError, Listener, Publisher, Subscriber};
use crate::refusals::{Refusals, MALFORMED, UNAUTHORISED};
use crate::rundir::{ChildrenFile, RunDir, RunDirError, RunInfo};
use datamule_abi::child_to_supervisor::Heartbeat;
use datamule_abi::supervisor_to_all::{Control, Phase};
use datamule_abi::{Header, Sealed};

use crate::seal::Keyring;

/// Why a child could not set itself up from its run directory.
#[derive(Debug, Error)]
pub enum ChildSetupError {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Key(#[from] crate::seal::KeyError),
    #[error("children.json does not list this process as {name} (incarnation {incarnation}) within {waited_ms} ms: started by hand, or by another supervisor?")]
    NotListed { name: String, incarnation: u32, waited_ms: u64 },
    #[error("the supervisor is not one of its own children")]
    NotAChild,
    #[error("the keys on standard input are {given}'s, not {role}'s")]
    OtherKeys { given: Member, role: Member },
}

/// What the supervisor's start tells a child.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start {
    pub clock: SimClock,
    pub phase: Phase,
}

/// Why the process was woken: its wake-up event, its interval, the time
/// its last step asked for ([`Child::serve_until`]), or more than one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Wake {
    pub woken: bool,
    pub ticked: bool,
    pub due: bool,
}

/// A child of a run, set up and not yet started.
#[derive(Debug)]
pub struct Child {
    pub dir: RunDir,
    pub info: RunInfo,
    pub scenario: Scenario,
    pub cfg: RuntimeConfig,
    pub incarnation: u32,
    pub role: Member,
    name: String,
    node: Node<Ipc>,
    control: Subscriber<Control>,
    wake: Listener,
    heartbeat: Publisher<Heartbeat>,
    beat_every: Duration,
    last_beat: Cell<Option<Instant>>,
    beats: Cell<u64>,
    /// The run's clock, once started (heartbeats before it say 0).
    clock: Cell<Option<SimClock>>,
    roster: RefCell<Roster>,
    refusals: RefCell<Refusals>,
    /// Its keys, from the supervisor: to seal what it sends and check the
    /// seals of what it hears.
    keys: Keyring,
    /// The seq of the newest run control believed.
    control_seq: Cell<u64>,
}

/// Make this process non-dumpable: nothing of its memory (the keys it is
/// given) is readable through `/proc/PID/mem` by another process of the
/// same user (root still can), and no core file is written. The flag does
/// not survive `exec`: each child sets it itself.
pub fn private_memory() -> nix::Result<()> {
    nix::sys::prctl::set_dumpable(false)
}

/// Run `f`, which should not wait; if it has not returned within `limit`
/// (iceoryx2's node creation waits for ever on a management segment
/// another process broke), say so on standard error, where the
/// supervisor quotes it, and exit 2, instead of hanging.
pub fn bounded<T>(limit: Duration, what: &str, f: impl FnOnce() -> T) -> T {
    let (done, timer) = std::sync::mpsc::channel::<()>();
    let what = what.to_owned();
    std::thread::spawn(move || {
        if let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = timer.recv_timeout(limit) {
            eprintln!("datamule: {what} did not finish within {} ms; giving up", limit.as_millis());
            std::process::exit(2);
        }
    });
    let out = f();
    let _ = done.send(());
    out
}

impl Child {
    /// Read the run directory and its scenario, make the node of `role` on
    /// the run's prefix, subscribe to run control, listen on the role's own
    /// wake-up service. Fails unless `children.json` lists this process
    /// for the role: receivers believe only processes the supervisor
    /// started ([`crate::authority`]).
    pub fn open(dir: &RunDir, role: Member, incarnation: u32) -> Result<Child, ChildSetupError> {
        let Some((wake_topic, wake_key)) = role.wake() else { return Err(ChildSetupError::NotAChild) };
        if let Err(e) = private_memory() {
            tracing::warn!("cannot make this process non-dumpable: {e}");
        }
        let keys = Keyring::from_stdin()?;
        if keys.me() != role {
            return Err(ChildSetupError::OtherKeys { given: keys.me(), role });
        }
        let node_name = role.node_name(incarnation);
        let child_name = role.name();
        let info = dir.read_info()?;
        let (scenario, cfg) = dir.scenario(&info)?;
        await_listed(dir, &child_name, incarnation, Duration::from_millis(cfg.start_timeout_ms))?;
        let config = dir.ipc_config(&info)?;
        let node = bounded(Duration::from_millis(cfg.start_timeout_ms), "creating its iceoryx2 node", || {
            ipc::node(&config, &node_name)
        })?;
        let control = ipc::subscriber(&node, &topic::CONTROL, 0)?;
        let wake = ipc::listener(&node, wake_topic, wake_key)?;
        let heartbeat = ipc::publisher(&node, &topic::HEARTBEAT, 0)?;
        Ok(Child {
            dir: dir.clone(),
            roster: RefCell::new(Roster::new(dir, info.supervisor_pid)),
            refusals: RefCell::new(Refusals::open(dir, &child_name)),
            beat_every: Duration::from_millis(cfg.watchdog_ms / 4),
            info,
            scenario,
            cfg,
            incarnation,
            role,
            name: node_name,
            node,
            control,
            wake,
            heartbeat,
            last_beat: Cell::new(None),
            beats: Cell::new(0),
            clock: Cell::new(None),
            keys,
            control_seq: Cell::new(0),
        })
    }

    /// Its keys (the readings' key for a sink or the ledger among them).
    pub fn keys(&self) -> &Keyring {
        &self.keys
    }

    /// `m`, sealed as this process.
    pub fn sealed<M: Sealed>(&self, m: M) -> M {
        self.keys.sealed(m)
    }

    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// The process's own wake-up listener (to block on it while waiting
    /// for an answer, say).
    pub fn wake(&self) -> &Listener {
        &self.wake
    }

    /// Whether `msg` (copied out of shared memory), from `node`, claiming
    /// to come from `role` at `incarnation`, is from the process the
    /// supervisor started for it: first its node's pid (a cheap filter,
    /// which a raw write into the sample's header can forge), then its
    /// seal, made with that process's key. One that is not is counted as
    /// unauthorised.
    pub fn believe<M: Sealed>(&self, node: &UniqueNodeId, role: Member, msg: &M, incarnation: Option<u32>) -> bool {
        if !self.roster.borrow_mut().allows(node, role, incarnation) {
            self.refuse_because(UNAUTHORISED, || {
                format!("a message in the name of {role} from a process the supervisor did not start as it")
            });
            return false;
        }
        if let Err(e) = self.keys.check(role, msg) {
            self.refuse_because(UNAUTHORISED, || format!("a {} in the name of {role}: {e}", M::NAME));
            return false;
        }
        true
    }

    /// Count one refused message of `kind`, for the reason `why` gives;
    /// said in the log at most once per [`crate::refusals::SAY_EVERY`]
    /// with the counts since, never once per message.
    pub fn refuse_because(&self, kind: &str, why: impl FnOnce() -> String) {
        self.refusals.borrow_mut().add_because(kind, why);
    }

    /// Count `n` refused messages of `kind` ([`crate::refusals`]); written
    /// to disk after the step.
    pub fn refuse(&self, kind: &str, n: u64) {
        self.refusals.borrow_mut().add(kind, n);
    }

    /// The refusal counts (to follow a count kept elsewhere).
    pub fn refusals(&self) -> RefMut<'_, Refusals> {
        self.refusals.borrow_mut()
    }

    /// Run control received since the last call, from the supervisor only,
    /// copied out of shared memory; the rest is counted and dropped.
    pub fn controls(&self) -> Vec<Control> {
        let mut out = Vec::new();
        while let Ok(Some(c)) = self.control.receive() {
            let msg: Control = *c.payload();
            if !self.believe(&c.header().node_id(), Member::SUPERVISOR, &msg, None) {
                continue;
            }
            // Sealed, so it is the supervisor's; but a genuine older
            // sample's bytes written again into its segment would say an
            // older phase: only a newer seq than the last one heard counts.
            if msg.header.seq <= self.control_seq.get() {
                self.refuse_because(MALFORMED, || {
                    format!("run control with seq {}, not after {}", msg.header.seq, self.control_seq.get())
                });
                continue;
            }
            self.control_seq.set(msg.header.seq);
            if msg.epoch_ns == 0 || !(msg.scale.is_finite() && msg.scale > 0.0) {
                self.refuse_because(MALFORMED, || {
                    format!("run control with epoch {} and scale {}", msg.epoch_ns, msg.scale)
                });
                continue;
            }
            out.push(msg);
        }
        out
    }

    /// The phase of the newest control message received since the last
    /// call, if any.
    pub fn phase_change(&self) -> Option<Phase> {
        self.controls().last().map(Phase::of)
    }

    /// Send a heartbeat if one is due (every quarter of the watchdog).
    /// [`Child::serve`] beats between steps; a step that waits long (a
    /// UAV waiting for an answer) calls this as it waits.
    pub fn beat(&self) {
        if self.last_beat.get().is_some_and(|t| t.elapsed() < self.beat_every) {
            return;
        }
        self.beats.set(self.beats.get() + 1);
        let now = self.clock.get().map_or(0.0, |c| c.now());
        let beat = Heartbeat {
            header: Header {
                sender: self.role.index as u32,
                incarnation: self.incarnation,
                seq: self.beats.get(),
                sim_time: now,
                mono_ns: mono_ns(),
                ..Default::default()
            },
        };
        let _ = self.heartbeat.send_copy(self.sealed(beat));
        self.last_beat.set(Some(Instant::now()));
    }

    /// Tell the supervisor this process is ready: its ports are open.
    pub fn report_ready(&self) {
        println!("{}", crate::READY_LINE);
    }

    /// Report ready, then wait for the run's start (a restarted child
    /// finds it in the control service's history). None: SIGTERM first.
    pub fn start(&self) -> Option<Start> {
        self.report_ready();
        let c = ipc::await_start(&self.node, &self.wake, || self.controls())?;
        let start = Start { clock: SimClock { epoch_ns: c.epoch_ns, scale: c.scale }, phase: Phase::of(&c) };
        self.clock.set(Some(start.clock));
        tracing::info!("{} started at t = {:.2} min ({:?})", self.name, start.clock.now(), start.phase);
        Some(start)
    }

    /// Wait on the wake-up event and every `tick`, and call `step` once per
    /// wait with what woke the process, until SIGTERM or SIGINT (Ok) or an
    /// error from `step` (returned). The wake-up's pending notifications
    /// are consumed before `step` runs, so a notification that arrives
    /// during `step` wakes the next wait.
    pub fn serve<E: From<IpcError>>(
        &self,
        tick: Duration,
        mut step: impl FnMut(Wake) -> Result<(), E>,
    ) -> Result<(), E> {
        self.serve_until(tick, |wake| step(wake).map(|()| None))
    }

    /// [`Child::serve`], where `step` also says how soon it wants to run
    /// again without an event (None: at its tick): the wait ends then, and
    /// the next `step` has [`Wake::due`]. A UAV so reaches its next stop
    /// on the clock rather than at its next tick. (The wait's resolution
    /// is a millisecond, rounded up; so it waits the whole milliseconds and
    /// sleeps the rest, under one, to wake at the time.)
    pub fn serve_until<E: From<IpcError>>(
        &self,
        tick: Duration,
        mut step: impl FnMut(Wake) -> Result<Option<Duration>, E>,
    ) -> Result<(), E> {
        let waitset = WaitSetBuilder::new().create::<Ipc>().map_err(ipc::wait_error)?;
        let woken_by = waitset.attach_notification(&self.wake).map_err(ipc::wait_error)?;
        let ticked_by = waitset.attach_interval(tick).map_err(ipc::wait_error)?;
        let _beat_by = waitset.attach_interval(self.beat_every).map_err(ipc::wait_error)?;
        let mut due: Option<Instant> = None;
        loop {
            self.beat();
            let mut wake = Wake::default();
            // Drained before every wait, not only after a wake-up. iceoryx2
            // 0.10's listener can be left marked as notified with nothing in
            // its socket (a notification sent while it drains is drained with
            // it); notifiers then send nothing, and a process that drains only
            // when woken is never woken again: it ran on its tick alone (the
            // allocator at 1,000 x 50 answered readiness 0 to 50 ms late in
            // some runs). Draining resets the mark; whatever it finds is a
            // wake-up, so the wait does not block.
            let pending = self.wake.try_wait(|_| {}).is_ok_and(|n| n > 0);
            let timeout = if pending {
                Duration::ZERO
            } else {
                due.map_or(Duration::MAX, |d| {
                    Duration::from_millis(d.saturating_duration_since(Instant::now()).as_millis() as u64)
                })
            };
            let result = waitset.wait_and_process_once_with_timeout(
                |id| {
                    wake.woken |= id.has_event_from(&woken_by);
                    wake.ticked |= id.has_event_from(&ticked_by);
                    CallbackProgression::Continue
                },
                timeout,
            );
            match result {
                Ok(r) if ipc::should_stop(&self.node, &r) => {
                    tracing::info!("{} stopping: termination requested", self.name);
                    return Ok(());
                }
                Ok(_) => {}
                Err(e) => return Err(ipc::wait_error(e).into()),
            }
            if wake.woken {
                let _ = self.wake.try_wait(|_| {});
            }
            wake.woken |= pending;
            if let (false, false, Some(d)) = (wake.woken, wake.ticked, due) {
                // Within the last millisecond (the wait's end, or the
                // heartbeat's): the rest.
                let left = d.saturating_duration_since(Instant::now());
                if left < Duration::from_millis(1) {
                    std::thread::sleep(left);
                }
            }
            wake.due = due.is_some_and(|d| Instant::now() >= d);
            if wake == Wake::default() {
                // Only the heartbeat's interval: beat at the loop's top.
                continue;
            }
            let result = step(wake);
            self.refusals.borrow_mut().flush();
            due = result?.map(|within| Instant::now() + within);
        }
    }
}

/// Wait until `children.json` lists this process as `name` at
/// `incarnation`. The supervisor rewrites it just after the fork, so it is
/// usually there at the first look (in one `cargo test --workspace`, 2 of
/// 125 child starts needed a second look, 2 ms later; a start that needs
/// more than one logs how many). The file is looked at again every
/// millisecond up to `timeout`: a bounded start-up check, not a message
/// wait.
fn await_listed(dir: &RunDir, name: &str, incarnation: u32, timeout: Duration) -> Result<(), ChildSetupError> {
    let start = Instant::now();
    let mut looks = 0u32;
    loop {
        looks += 1;
        if ChildrenFile::read(dir).is_some_and(|f| authority::lists_me(&f, name, incarnation)) {
            if looks > 1 {
                tracing::info!("children.json listed {name} after {looks} looks, {:?}", start.elapsed());
            }
            return Ok(());
        }
        if start.elapsed() >= timeout {
            return Err(ChildSetupError::NotListed {
                name: name.to_owned(),
                incarnation,
                waited_ms: timeout.as_millis() as u64,
            });
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn private_memory_makes_the_process_non_dumpable() {
        super::private_memory().unwrap();
        assert!(!nix::sys::prctl::get_dumpable().unwrap());
    }
}
