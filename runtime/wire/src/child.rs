//! The skeleton every child process of a run shares: read the run
//! directory, make its node, say it is ready, wait for the start, then
//! wait on a WaitSet (its own wake-up event and an interval) and hand each
//! wake-up to the process's state machine, until SIGTERM.
//!
//! What a process does when woken is its own (a `Picture`, a `SinkStore`,
//! an `Agent`); this module only waits. It does not retry, restart or log
//! on the process's behalf: errors go back to the caller, which exits, and
//! the supervisor restarts it.

use std::time::Duration;

use datamule_planner::Scenario;
use iceoryx2::prelude::*;
use thiserror::Error;

use crate::abi::supervisor_to_all::{Control, Phase};
use crate::clock::SimClock;
use crate::config::RuntimeConfig;
use crate::ipc::{self, Ipc, IpcError, Listener, Subscriber};
use crate::rundir::{RunDir, RunDirError, RunInfo};

/// Why a child could not set itself up from its run directory.
#[derive(Debug, Error)]
pub enum ChildSetupError {
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Key(#[from] crate::seal::KeyError),
}

/// What the supervisor's start tells a child.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Start {
    pub clock: SimClock,
    pub phase: Phase,
}

/// Why the process was woken: its wake-up event, its interval, or both.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Wake {
    pub woken: bool,
    pub ticked: bool,
}

/// A child of a run, set up and not yet started.
#[derive(Debug)]
pub struct Child {
    pub dir: RunDir,
    pub info: RunInfo,
    pub scenario: Scenario,
    pub cfg: RuntimeConfig,
    pub incarnation: u32,
    name: String,
    node: Node<Ipc>,
    control: Subscriber<Control>,
    wake: Listener,
}

impl Child {
    /// Read the run directory and its scenario, make node `node_name` on
    /// the run's prefix, subscribe to run control and listen on the
    /// process's own wake-up service `wake`.
    pub fn open(dir: &RunDir, node_name: &str, wake: &str, incarnation: u32) -> Result<Child, ChildSetupError> {
        let info = dir.read_info()?;
        let (scenario, cfg) = dir.scenario(&info)?;
        let node = ipc::node(&ipc::run_config(&info.prefix)?, node_name)?;
        let control = ipc::subscriber(&ipc::open_pubsub::<Control>(&node, ipc::CONTROL)?, ipc::CONTROL)?;
        let wake = ipc::listener(&node, wake)?;
        Ok(Child {
            dir: dir.clone(),
            info,
            scenario,
            cfg,
            incarnation,
            name: node_name.to_owned(),
            node,
            control,
            wake,
        })
    }

    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }

    /// The process's own wake-up listener (to block on it while waiting
    /// for an answer, say).
    pub fn wake(&self) -> &Listener {
        &self.wake
    }

    /// Run control: the run's phase, as published since the last call.
    pub fn control(&self) -> &Subscriber<Control> {
        &self.control
    }

    /// The phase of the newest control message received since the last
    /// call, if any.
    pub fn phase_change(&self) -> Option<Phase> {
        let mut last = None;
        while let Ok(Some(c)) = self.control.receive() {
            last = Some(Phase::of(c.payload()));
        }
        last
    }

    /// Tell the supervisor this process is ready: its ports are open.
    pub fn report_ready(&self) {
        println!("{}", crate::READY_LINE);
    }

    /// Report ready, then wait for the run's start (a restarted child
    /// finds it in the control service's history). None: SIGTERM first.
    pub fn start(&self) -> Option<Start> {
        self.report_ready();
        let c = ipc::await_start(&self.node, &self.control, &self.wake)?;
        let start = Start { clock: SimClock { epoch_ns: c.epoch_ns, scale: c.scale }, phase: Phase::of(&c) };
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
        let waitset = WaitSetBuilder::new().create::<Ipc>().map_err(|e| ipc::wait_error(&e))?;
        let woken_by = waitset.attach_notification(&self.wake).map_err(|e| ipc::wait_error(&e))?;
        let ticked_by = waitset.attach_interval(tick).map_err(|e| ipc::wait_error(&e))?;
        loop {
            let mut wake = Wake::default();
            let result = waitset.wait_and_process_once(|id| {
                wake.woken |= id.has_event_from(&woken_by);
                wake.ticked |= id.has_event_from(&ticked_by);
                CallbackProgression::Continue
            });
            match result {
                Ok(r) if ipc::should_stop(&self.node, &r) => {
                    tracing::info!("{} stopping: termination requested", self.name);
                    return Ok(());
                }
                Ok(_) => {}
                Err(e) => return Err(ipc::wait_error(&e).into()),
            }
            if wake.woken {
                let _ = self.wake.try_wait(|_| {});
            }
            step(wake)?;
        }
    }
}
