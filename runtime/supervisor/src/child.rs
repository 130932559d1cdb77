//! One supervised child: its command line, its process, its log, its
//! restart history.
//!
//! Each child is `datamule <role> --run-dir DIR --index I --incarnation N`
//! from the current executable, in its own process group (a Ctrl-C at the
//! terminal reaches only the supervisor, which then stops children in
//! order), with the parent-death signal set to SIGKILL so that no child
//! outlives a killed supervisor. Its stdout and stderr go, line by line, to
//! `logs/<name>.log` and to the run's [`Console`]; the line
//! [`READY_LINE`] on stdout marks it started.
//!
//! A child may be started under a launch prefix (a program and its
//! arguments put before the child's own command line, as ROS launch
//! files do: `valgrind`, `strace -f -o FILE`, `perf record --`). The
//! supervisor's own tests use it to start misbehaving stand-ins.

use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::Sender;
use datamule_wire::seal::Keyring;
use datamule_wire::READY_LINE;

use crate::console::Console;
use crate::liveness::{host_pressure, judge, Look, Silence, PROBE, STARVED_GRACE};

pub use datamule_wire::authority::{Member, Role};

/// A message from a child's output reader.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadyMsg {
    pub slot: usize,
    pub incarnation: u32,
}

/// A supervised child.
#[derive(Debug)]
pub struct Supervised {
    pub role: Role,
    pub index: usize,
    pub name: String,
    pub incarnation: u32,
    pub process: Option<Child>,
    pub ready: bool,
    pub spawned_at: Instant,
    /// When to start it again (after a death and its backoff).
    pub restart_at: Option<Instant>,
    pub restarts: u32,
    /// Failures in a row: the backoff's exponent. A child that ran for a
    /// whole intensity window before failing starts again at the first step.
    pub streak: u32,
    /// Starts in a row that failed before the child was ready.
    pub failed_starts: u32,
    /// The last line it wrote on its standard error (what a child that
    /// cannot start says: the port it could not make, say).
    pub last_error: Arc<parking_lot::Mutex<Option<String>>>,
    /// A program and its arguments to start the child under (its own
    /// command line follows them); empty: the child is started directly.
    pub launch_prefix: Vec<String>,
    /// Arguments after the usual ones (`--replay` for a replay's allocator).
    pub extra_args: Vec<String>,
    /// Written to the child's standard input at each start: its own key,
    /// those of the processes it hears from, and the readings' key for
    /// sinks and the ledger ([`Keyring::encode`]); None: stdin is /dev/null.
    pub keys: Option<Keyring>,
    /// When it last beat (or became ready): the watchdog's reference.
    pub last_beat: Option<Instant>,
    /// Its latest heartbeat's (incarnation, seq): a replayed or pushed
    /// one does not count.
    pub beat_mark: Option<datamule_wire::authority::SeqMark>,
    /// Times the watchdog killed it (counted in `restarts` too).
    pub watchdog_kills: u32,
    /// Looks the watchdog found it starved, not hung (and let it be).
    pub starved: u32,
    /// Whether that was said in the log (once a run).
    pub starved_said: bool,
    /// The watchdog's first look at it while it is silent.
    pub probe: Option<(Instant, Look)>,
    /// Its earlier processes, (pid, incarnation), latest last.
    pub former: Vec<datamule_wire::rundir::Former>,
}

impl Supervised {
    pub fn new(role: Role, index: usize) -> Self {
        let name = Member { role, index }.name();
        Supervised {
            role,
            index,
            name,
            incarnation: 0,
            process: None,
            ready: false,
            spawned_at: Instant::now(),
            restart_at: None,
            restarts: 0,
            streak: 0,
            launch_prefix: Vec::new(),
            extra_args: Vec::new(),
            keys: None,
            last_beat: None,
            beat_mark: None,
            failed_starts: 0,
            starved: 0,
            starved_said: false,
            probe: None,
            last_error: Arc::default(),
            watchdog_kills: 0,
            former: Vec::new(),
        }
    }

    /// Its line in `children.json`.
    pub fn record(&self) -> datamule_wire::rundir::ChildRecord {
        datamule_wire::rundir::ChildRecord {
            name: self.name.clone(),
            role: self.role.name().to_owned(),
            pid: self.pid(),
            incarnation: self.incarnation,
            ready: self.ready,
            former: self.former.clone(),
        }
    }

    /// Why a child that has not reported ready failed to start, if it did:
    /// it exited, or it is still silent `timeout` after its spawn (then it
    /// is killed and reaped).
    pub fn start_failure(&mut self, timeout: Duration) -> Option<String> {
        if self.ready {
            return None;
        }
        let p = self.process.as_mut()?;
        if let Ok(Some(status)) = p.try_wait() {
            return Some(format!("exited with {status} before it was ready (see logs/{}.log)", self.name));
        }
        if self.spawned_at.elapsed() > timeout {
            let _ = p.kill();
            let _ = p.wait();
            return Some(format!("did not report ready within {} ms", timeout.as_millis()));
        }
        None
    }

    /// Whether a ready child watched since `from` has been silent for
    /// `watchdog` and is hung, not starved ([`crate::liveness`]): then it is
    /// killed and reaped (a stopped process dies of SIGKILL too) and the
    /// reason is returned. A starved child is let be, up to
    /// [`STARVED_GRACE`] watchdogs of silence.
    pub fn hung(&mut self, from: Instant, watchdog: Duration) -> Option<String> {
        let since = self.last_beat.map_or(from, |b| b.max(from));
        let silent = since.elapsed();
        if silent <= watchdog {
            self.probe = None;
            return None;
        }
        let pid = self.pid()?;
        let why = if silent > watchdog * STARVED_GRACE {
            "silent past the grace a starved child gets"
        } else {
            match self.probe {
                None => {
                    self.probe = Look::of(pid).map(|l| (Instant::now(), l));
                    return None;
                }
                Some((at, _)) if at.elapsed() < PROBE => return None,
                Some((_, ref first)) => {
                    let then = Look::of(pid)?;
                    match judge(first, &then, host_pressure()) {
                        Silence::Hung(why) => why,
                        Silence::Starved(why) => {
                            if !self.starved_said {
                                tracing::warn!(
                                    "{} sent no heartbeat for {} ms (watchdog {} ms) but is {why}: not killed",
                                    self.name,
                                    silent.as_millis(),
                                    watchdog.as_millis()
                                );
                                self.starved_said = true;
                            }
                            self.starved += 1;
                            self.probe = Some((Instant::now(), then));
                            return None;
                        }
                    }
                }
            }
        };
        let p = self.process.as_mut()?;
        let _ = p.kill();
        let _ = p.wait();
        self.watchdog_kills += 1;
        self.probe = None;
        Some(format!(
            "sent no heartbeat for {} ms (watchdog {} ms): {why}; killed",
            silent.as_millis(),
            watchdog.as_millis()
        ))
    }

    /// It has died (or been killed, and reaped): its process becomes a
    /// former one.
    pub fn gone(&mut self) {
        if let Some(p) = self.process.take() {
            self.former.push(datamule_wire::rundir::Former { pid: p.id(), incarnation: self.incarnation });
            let n = self.former.len();
            self.former.drain(..n.saturating_sub(datamule_wire::rundir::FORMER_KEPT));
        }
        self.ready = false;
    }

    pub fn pid(&self) -> Option<u32> {
        self.process.as_ref().map(Child::id)
    }

    /// Start (or restart) the child.
    pub fn spawn(
        &mut self,
        slot: usize,
        exe: &Path,
        run_dir: &Path,
        console: Option<Arc<dyn Console>>,
        ready_tx: &Sender<ReadyMsg>,
    ) -> std::io::Result<()> {
        let mut cmd = match self.launch_prefix.split_first() {
            Some((program, args)) => {
                let mut cmd = Command::new(program);
                cmd.args(args).arg(exe);
                cmd
            }
            None => Command::new(exe),
        };
        cmd.arg(self.role.name())
            .arg("--run-dir")
            .arg(run_dir)
            .arg("--index")
            .arg(self.index.to_string())
            .arg("--incarnation")
            .arg(self.incarnation.to_string())
            .args(&self.extra_args)
            .stdin(if self.keys.is_some() { Stdio::piped() } else { Stdio::null() })
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        isolate(&mut cmd);
        let mut child = cmd.spawn()?;
        if let (Some(keys), Some(mut stdin)) = (&self.keys, child.stdin.take()) {
            // A keyring is 40 bytes a peer (3 KB for 72 processes): within
            // a pipe's buffer, so this does not wait on the child; a child
            // that died at once makes it fail, and the restart follows.
            // Dropping `stdin` closes it: the child reads to its end.
            let _ = stdin.write_all(&keys.encode());
        }
        let log_path = run_dir.join("logs").join(format!("{}.log", self.name));
        let log = Arc::new(open_log(&log_path)?);
        let out = child.stdout.take().expect("stdout is piped");
        let err = child.stderr.take().expect("stderr is piped");
        for (stream, is_out) in [(Box::new(out) as Box<dyn std::io::Read + Send>, true), (Box::new(err), false)] {
            let log = log.clone();
            let tx = ready_tx.clone();
            let console = console.clone();
            let (name, incarnation) = (self.name.clone(), self.incarnation);
            let last_error = self.last_error.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(stream).lines() {
                    let Ok(line) = line else { break };
                    if is_out && line.trim() == READY_LINE {
                        let _ = tx.send(ReadyMsg { slot, incarnation });
                    }
                    if !is_out && !line.trim().is_empty() {
                        *last_error.lock() = Some(line.clone());
                    }
                    let _ = writeln!(log.lock(), "{line}");
                    if let Some(c) = &console {
                        c.child_line(&name, incarnation, &line);
                    }
                }
            });
        }
        self.process = Some(child);
        self.ready = false;
        self.spawned_at = Instant::now();
        self.restart_at = None;
        self.last_beat = None;
        self.beat_mark = None;
        self.probe = None;
        Ok(())
    }
}

fn open_log(path: &Path) -> std::io::Result<parking_lot::Mutex<std::fs::File>> {
    let f = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
    Ok(parking_lot::Mutex::new(f))
}

/// Own process group, and SIGKILL when the supervisor dies.
#[allow(unsafe_code)]
fn isolate(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    cmd.process_group(0);
    // SAFETY: the closure runs in the child between fork and exec and only
    // calls prctl(2), which is async-signal-safe; it touches no memory of
    // the parent and allocates nothing.
    unsafe {
        cmd.pre_exec(|| {
            nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGKILL).map_err(std::io::Error::from)
        });
    }
}

/// Exponential backoff: `initial * 2^(restarts - 1)`, capped.
pub fn backoff(initial_ms: u64, max_ms: u64, restarts: u32) -> Duration {
    let factor = 1u64 << restarts.saturating_sub(1).min(20);
    Duration::from_millis(initial_ms.saturating_mul(factor).min(max_ms))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_the_cap() {
        let b: Vec<u64> = (1..=6).map(|n| backoff(100, 1_000, n).as_millis() as u64).collect();
        assert_eq!(b, vec![100, 200, 400, 800, 1_000, 1_000]);
    }
}
