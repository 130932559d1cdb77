//! The children of a run: starting each one and waiting for its ready
//! line, reaping and restarting the dead ones with exponential backoff
//! within the restart intensity, stopping them all, and `children.json`
//! (their pids, for tests and tools).

use datamule_abi::child_to_supervisor::Heartbeat;
use datamule_wire::authority::{Member, SeqMark, SeqVerdict};
use datamule_wire::clock::mono_ns;
use datamule_wire::ipc::RunSize;
use datamule_wire::seal::{Key, Keyring};
use std::path::PathBuf;
use std::process::Child;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{unbounded, Receiver, Sender};
use datamule_wire::config::RuntimeConfig;
use datamule_wire::rundir::{write_json, ChildrenFile, RunDir};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

use crate::child::{backoff, ReadyMsg, Role, Supervised};
use crate::console::Console;
use crate::SupervisorError;

/// The children of a run and their restart policy.
pub(crate) struct Children {
    dir: RunDir,
    exe: PathBuf,
    cfg: RuntimeConfig,
    pub(crate) list: Vec<Supervised>,
    ready_rx: Receiver<ReadyMsg>,
    ready_tx: Sender<ReadyMsg>,
    console: Option<Arc<dyn Console>>,
    /// When each restart within the intensity window happened.
    restart_times: Vec<Instant>,
    /// The run's iceoryx2 configuration: a dead child's ports are removed
    /// before its replacement starts.
    ipc_config: iceoryx2::config::Config,
    /// The watchdog watches ready children from the run's start on.
    watch_from: Option<Instant>,
}

/// A run's secrets, in the supervisor's memory only: the readings' MAC
/// key (on disk once the run ends, for `datamule ledger verify`) and the
/// master key every process's own key is derived from (never written).
#[derive(Debug)]
pub(crate) struct RunKeys {
    pub readings: Key,
    pub master: Key,
}

impl RunKeys {
    pub fn generate() -> Result<RunKeys, datamule_wire::seal::KeyError> {
        Ok(RunKeys { readings: Key::generate()?, master: Key::generate()? })
    }
}

impl Children {
    /// The children of a run of `problem`: ledger, allocator, the sink
    /// processes, the UAVs, in start order. `launch_prefix`: programs to
    /// start named children (or every child of a role) under.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        dir: &RunDir,
        keys: &RunKeys,
        cfg: &RuntimeConfig,
        size: &RunSize,
        launch_prefix: &[(String, Vec<String>)],
        console: Option<Arc<dyn Console>>,
        ipc_config: &iceoryx2::config::Config,
    ) -> Result<Self, SupervisorError> {
        let mut list = vec![Supervised::new(Role::Ledger, 0), Supervised::new(Role::Allocator, 0)];
        list.extend((0..size.sink_procs).map(|k| Supervised::new(Role::Sink, k)));
        list.extend((0..size.uavs).map(|u| Supervised::new(Role::Uav, u)));
        // Each child its own key and those it hears from; only the sinks
        // (which seal readings) and the ledger (which verifies them) the
        // readings' key.
        for c in &mut list {
            let readings = matches!(c.role, Role::Sink | Role::Ledger).then_some(&keys.readings);
            let me = datamule_wire::authority::Member { role: c.role, index: c.index };
            c.keys = Some(Keyring::for_member(&keys.master, me, size, readings));
        }
        for (name, prefix) in launch_prefix {
            let mut matched = false;
            for c in list.iter_mut().filter(|c| &c.name == name || c.role.name() == name) {
                c.launch_prefix = prefix.clone();
                matched = true;
            }
            if !matched {
                let names: Vec<&str> = list.iter().map(|c| c.name.as_str()).collect();
                return Err(SupervisorError::NoSuchChild { name: name.clone(), children: names.join(", ") });
            }
        }
        let exe =
            std::env::current_exe().map_err(|source| SupervisorError::Spawn { name: "datamule".into(), source })?;
        let (ready_tx, ready_rx) = unbounded();
        Ok(Children {
            dir: dir.clone(),
            exe,
            cfg: cfg.clone(),
            list,
            ready_rx,
            ready_tx,
            console,
            restart_times: Vec::new(),
            ipc_config: ipc_config.clone(),
            watch_from: None,
        })
    }

    /// Start the watchdog (the run has started: every child beats).
    pub(crate) fn arm_watchdog(&mut self) {
        self.watch_from = Some(Instant::now());
    }

    /// A heartbeat from process `pid`; whether it is one of the children.
    pub(crate) fn beat(&mut self, pid: u32, beat: &Heartbeat, keys: &Keyring) -> bool {
        let now = mono_ns();
        let h = &beat.header;
        match self.slot_of(pid).map(|slot| &mut self.list[slot]) {
            // Sealed by that child, its own incarnation's, newer than its
            // last, and not pushed far ahead: a beat (a replayed one must
            // not keep a hung child alive).
            Some(c)
                if keys.check(Member { role: c.role, index: c.index }, beat).is_ok()
                    && h.incarnation == c.incarnation
                    && SeqMark::judge(c.beat_mark.as_ref(), h, now) == SeqVerdict::New =>
            {
                c.last_beat = Some(Instant::now());
                c.beat_mark = Some(SeqMark::of(h, now));
                true
            }
            _ => false,
        }
    }

    /// The child that process `pid` is (or runs under, with a launch
    /// prefix that forks).
    pub(crate) fn slot_of(&self, pid: u32) -> Option<usize> {
        datamule_wire::authority::by_pid_or_ancestor(pid, |p| self.list.iter().position(|c| c.pid() == Some(p)))
    }

    /// Whether process `pid` was a child that has since died (its last
    /// messages are stale, not forged).
    pub(crate) fn was_child(&self, pid: u32) -> bool {
        self.list.iter().any(|c| c.former.iter().any(|f| f.pid == pid))
    }

    /// Watchdog kills so far, by role name, and `total`.
    pub(crate) fn watchdog_kills(&self) -> std::collections::BTreeMap<String, u32> {
        self.by_role(|c| c.watchdog_kills)
    }

    /// Looks at which the watchdog found a silent child starved, not hung,
    /// and let it be, by role name, and `total`.
    pub(crate) fn watchdog_spared(&self) -> std::collections::BTreeMap<String, u32> {
        self.by_role(|c| c.starved)
    }

    fn by_role(&self, n: impl Fn(&Supervised) -> u32) -> std::collections::BTreeMap<String, u32> {
        let mut by = std::collections::BTreeMap::new();
        for c in &self.list {
            *by.entry(c.role.name().to_owned()).or_insert(0) += n(c);
        }
        by.insert("total".into(), self.list.iter().map(&n).sum());
        by
    }

    /// Restarts so far, all children.
    pub(crate) fn restarts(&self) -> u32 {
        self.list.iter().map(|c| c.restarts).sum()
    }

    /// Whether every child is running and has said it is ready.
    pub(crate) fn all_up(&self) -> bool {
        self.list.iter().all(|c| c.process.is_some() && c.ready)
    }

    fn write_children(&self) {
        let file = ChildrenFile { children: self.list.iter().map(Supervised::record).collect() };
        if let Err(e) = write_json(&self.dir.children(), &file) {
            // Receivers believe only the processes this file lists.
            tracing::error!("children.json not written: {e}");
        }
    }

    fn spawn(&mut self, slot: usize) -> Result<(), SupervisorError> {
        // A restart: what the dead predecessor left (its node, its ports)
        // goes first, so a service with one publisher takes the
        // replacement's, and a squatter on it makes the replacement fail to
        // start, loudly. (A first start has no predecessor.)
        if self.list[slot].incarnation > 0 {
            datamule_wire::ipc::remove_dead_nodes(&self.ipc_config);
        }
        let c = &mut self.list[slot];
        c.spawn(slot, &self.exe, &self.dir.root, self.console.clone(), &self.ready_tx)
            .map_err(|source| SupervisorError::Spawn { name: c.name.clone(), source })?;
        self.write_children();
        Ok(())
    }

    fn drain_ready(&mut self) {
        let mut changed = false;
        while let Ok(m) = self.ready_rx.try_recv() {
            let c = &mut self.list[m.slot];
            if c.incarnation == m.incarnation && c.process.is_some() && !c.ready {
                c.ready = true;
                c.last_beat = Some(Instant::now());
                changed = true;
            }
        }
        // Every spawn writes the file itself; here only a new ready flag.
        if changed {
            self.write_children();
        }
    }

    /// Count a failure of child `slot` against the restart policy; returns
    /// its backoff, or the intensity error.
    fn note_failure(&mut self, slot: usize, why: &str) -> Result<Duration, SupervisorError> {
        let policy = self.cfg.restart.clone();
        let now = Instant::now();
        let c = &mut self.list[slot];
        let window = Duration::from_secs(policy.window_s);
        if c.ready && now.duration_since(c.spawned_at) > window {
            c.streak = 0;
        }
        c.failed_starts = if c.ready { 0 } else { c.failed_starts + 1 };
        c.gone();
        c.restarts += 1;
        c.streak += 1;
        let delay = backoff(policy.initial_backoff_ms, policy.max_backoff_ms, c.streak);
        self.restart_times.push(now);
        self.restart_times.retain(|t| now.duration_since(*t) <= window);
        if self.restart_times.len() as u32 > policy.max_restarts {
            return Err(SupervisorError::Intensity {
                name: c.name.clone(),
                why: why.to_owned(),
                restarts: self.restart_times.len() as u32,
                window_s: policy.window_s,
            });
        }
        if c.failed_starts >= policy.start_attempts {
            let said = c.last_error.lock().take().unwrap_or_else(|| "nothing on its standard error".into());
            return Err(SupervisorError::CannotStart {
                name: c.name.clone(),
                attempts: c.failed_starts,
                why: why.to_owned(),
                said,
            });
        }
        tracing::warn!("{} {why}; restart {} in {} ms", c.name, c.restarts, delay.as_millis());
        Ok(delay)
    }

    /// Start one child and wait for its ready line. A child that exits
    /// first, or stays silent past the start deadline, has failed: it is
    /// started again after its backoff, within the restart intensity.
    pub(crate) fn start_and_wait(
        &mut self,
        slot: usize,
        interrupted: &dyn Fn() -> bool,
    ) -> Result<(), SupervisorError> {
        loop {
            self.spawn(slot)?;
            let timeout = Duration::from_millis(self.cfg.start_timeout_ms);
            let why = loop {
                if interrupted() {
                    return Err(SupervisorError::Interrupted);
                }
                if let Ok(m) = self.ready_rx.recv_timeout(Duration::from_millis(20)) {
                    let c = &mut self.list[m.slot];
                    if c.incarnation == m.incarnation {
                        c.ready = true;
                        c.last_beat = Some(Instant::now());
                    }
                }
                let c = &mut self.list[slot];
                if c.ready {
                    self.write_children();
                    return Ok(());
                }
                if let Some(why) = c.start_failure(timeout) {
                    break why;
                }
            };
            let delay = self.note_failure(slot, &why)?;
            // The backoff, in steps that a SIGTERM or SIGINT cuts short.
            let until = Instant::now() + delay;
            while Instant::now() < until {
                if interrupted() {
                    return Err(SupervisorError::Interrupted);
                }
                let _ = self
                    .ready_rx
                    .recv_timeout(until.saturating_duration_since(Instant::now()).min(Duration::from_millis(20)));
            }
            self.list[slot].incarnation += 1;
        }
    }

    /// Reap dead children, schedule and perform restarts.
    pub(crate) fn supervise(&mut self) -> Result<(), SupervisorError> {
        self.drain_ready();
        let now = Instant::now();
        let watchdog = Duration::from_millis(self.cfg.watchdog_ms);
        let watch_from = self.watch_from;
        for slot in 0..self.list.len() {
            let c = &mut self.list[slot];
            let failed = if c.ready {
                match c.process.as_mut().map(Child::try_wait) {
                    Some(Ok(Some(status))) => Some(format!("died ({status})")),
                    _ => watch_from.and_then(|from| c.hung(from, watchdog)),
                }
            } else {
                c.start_failure(Duration::from_millis(self.cfg.start_timeout_ms))
            };
            if let Some(why) = failed {
                let delay = self.note_failure(slot, &why)?;
                self.list[slot].restart_at = Some(now + delay);
            }
            let c = &mut self.list[slot];
            if c.process.is_none() && c.restart_at.is_some_and(|t| now >= t) {
                c.incarnation += 1;
                self.spawn(slot)?;
            }
        }
        Ok(())
    }

    /// SIGTERM every child, SIGKILL those still alive after the timeout,
    /// reap them all.
    pub(crate) fn stop(&mut self) {
        for c in self.list.iter().rev() {
            if let Some(pid) = c.pid() {
                let _ = kill(Pid::from_raw(pid as i32), Signal::SIGTERM);
            }
        }
        let deadline = Instant::now() + Duration::from_millis(self.cfg.stop_timeout_ms);
        loop {
            let mut alive = 0;
            for c in &mut self.list {
                if let Some(p) = c.process.as_mut() {
                    match p.try_wait() {
                        Ok(Some(_)) | Err(_) => c.process = None,
                        Ok(None) => alive += 1,
                    }
                }
            }
            if alive == 0 {
                break;
            }
            if Instant::now() > deadline {
                for c in &mut self.list {
                    if let Some(p) = c.process.as_mut() {
                        tracing::warn!("{} ignored SIGTERM; killing it", c.name);
                        let _ = p.kill();
                        let _ = p.wait();
                        c.process = None;
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        self.write_children();
    }
}
