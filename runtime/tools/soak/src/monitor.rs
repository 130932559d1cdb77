//! The soak's fault injector and live observer, run inside the
//! supervisor's loop: SIGKILLs on a seeded schedule, roles in turn; one
//! freeze at a time; the assignments, telemetry, readiness and watermarks
//! it sees (for the one-UAV-per-sink check and the recovery times); the
//! accounting check and RSS every second.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use datamule_abi::allocator_to_uav::{Assignment, StopAction};
use datamule_abi::ledger_to_sink::Watermarks;
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::topic;
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_supervisor::{Role, Supervised, SupervisorError, Watch, Watcher};
use datamule_wire::ipc::{self, Subscriber};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

use crate::rss::rss_by_pid;
use crate::{check, SoakOptions};
use datamule_wire::rundir::RunDir;

/// Live checks run this often.
const CHECK_EVERY: Duration = Duration::from_secs(1);
/// A child is sampled for the warm-up's RSS only once it has run this long
/// ([`rss_by_pid`]).
const RSS_SETTLE: Duration = Duration::from_secs(3);

/// One SIGKILL and when its victim's replacement was first heard from.
#[derive(Debug)]
pub(crate) struct Kill {
    pub(crate) role: Role,
    index: usize,
    incarnation: u32,
    at: Instant,
    pub(crate) recovered_ms: Option<f64>,
}

struct Ports {
    /// Every UAV's assignment service.
    assignment: Vec<Subscriber<Assignment>>,
    telemetry: Subscriber<Telemetry>,
    readiness: Subscriber<Readiness>,
    watermark: Subscriber<Watermarks>,
}

/// A child stopped with SIGSTOP.
#[derive(Debug, Clone)]
struct Frozen {
    pid: i32,
    name: String,
    since: Instant,
    length: Duration,
    /// Past the watchdog: the supervisor must have killed it by the end.
    long: bool,
}

/// The soak's fault injector and live checks.
pub(crate) struct Monitor {
    rng: u64,
    kill_every: Duration,
    freeze_every: Option<Duration>,
    /// Short freezes: past the UAV silence deadline, within the watchdog
    /// (the child resumes); long ones: past the watchdog (it is killed and
    /// restarted). They alternate.
    freeze_short: Duration,
    freeze_long: Duration,
    /// Faults stop after this share of the run, so recovery can be checked.
    faults_until: Duration,
    next_kill: Duration,
    next_freeze: Duration,
    frozen: Option<Frozen>,
    pub(crate) kills: Vec<Kill>,
    pub(crate) freezes: u64,
    pub(crate) long_freezes: u64,
    role_turn: usize,
    ports: Option<Ports>,
    /// Each UAV's latest assignment: its epoch and its collections (sink,
    /// planned arrival).
    routes: HashMap<u32, (u64, Vec<(i32, f64)>)>,
    /// Sinks planned ahead for two UAVs at once, and how many checks in a
    /// row they have been: a plan's routes are sent in one step, so a
    /// conflict that outlives two checks is not a half-read plan.
    suspects: HashMap<(i32, u32, u64, u32, u64), u32>,
    /// When each UAV's telemetry was last seen: a UAV silent past the
    /// deadline is presumed dead (by the allocator too), and its route void.
    heard: HashMap<u32, Instant>,
    /// The most payload bytes each UAV incarnation has reported carrying
    /// in its own memory (telemetry, sent after each collection: carried
    /// less staged): what its RSS may grow by.
    payload_peak: HashMap<(u32, u32), u64>,
    silence: Duration,
    pub(crate) violations: Vec<String>,
    last_check: Option<Instant>,
    pub(crate) checks: u64,
    pub(crate) last_fault_min: f64,
    rss_warm: Option<HashMap<u32, (&'static str, crate::rss::Rss)>>,
    rss_end: HashMap<u32, (&'static str, crate::rss::Rss)>,
    warm_after: Duration,
    sink_procs: usize,
    uavs: usize,
    pub(crate) sink_ids: Vec<String>,
}

impl std::fmt::Debug for Monitor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Monitor").field("kills", &self.kills.len()).field("violations", &self.violations).finish()
    }
}

/// splitmix64: a seeded, dependency-free schedule; the same seed gives the
/// same sequence of victims on every machine.
fn next(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

impl Monitor {
    pub(crate) fn new(
        o: &SoakOptions,
        silence_ms: u64,
        watchdog_ms: u64,
        sink_procs: usize,
        uavs: usize,
        sink_ids: Vec<String>,
    ) -> Self {
        let mut rng = o.seed;
        let jitter = |rng: &mut u64, every: Duration| every.mul_f64(0.5 + (next(rng) % 1000) as f64 / 1000.0);
        let next_kill = jitter(&mut rng, o.kill_every);
        let next_freeze = o.freeze_every.map_or(Duration::MAX, |f| jitter(&mut rng, f));
        Monitor {
            rng,
            kill_every: o.kill_every,
            freeze_every: o.freeze_every,
            // Between the silence deadline and the watchdog (half the
            // watchdog if the deadline is past it).
            freeze_short: Duration::from_millis(if silence_ms < watchdog_ms {
                (silence_ms + watchdog_ms) / 2
            } else {
                watchdog_ms / 2
            }),
            freeze_long: Duration::from_millis(watchdog_ms * 3 / 2),
            faults_until: o.duration.mul_f64(0.7),
            next_kill,
            next_freeze,
            frozen: None,
            kills: Vec::new(),
            freezes: 0,
            long_freezes: 0,
            role_turn: (o.seed % 4) as usize,
            ports: None,
            routes: HashMap::new(),
            suspects: HashMap::new(),
            heard: HashMap::new(),
            payload_peak: HashMap::new(),
            silence: Duration::from_millis(silence_ms),
            violations: Vec::new(),
            last_check: None,
            checks: 0,
            last_fault_min: 0.0,
            rss_warm: None,
            rss_end: HashMap::new(),
            warm_after: o.duration.mul_f64(0.3),
            sink_procs,
            uavs,
            sink_ids,
        }
    }

    pub(crate) fn violation(&mut self, v: String) {
        if !self.violations.contains(&v) {
            tracing::error!("VIOLATION: {v}");
            self.violations.push(v);
        }
    }

    /// The live accounting check.
    pub(crate) fn check(&mut self, dir: &RunDir) {
        self.checks += 1;
        for v in check::accounting(dir, self.sink_procs, &self.sink_ids) {
            self.violation(v);
        }
    }

    /// The processes whose RSS is compared, warm-up to end.
    pub(crate) fn rss_pairs(&self) -> Vec<crate::rss::RssPair> {
        crate::rss::pairs(self.rss_warm.as_ref().unwrap_or(&HashMap::new()), &self.rss_end)
    }

    fn open_ports(&mut self, w: &Watch<'_>) -> Result<(), SupervisorError> {
        if self.ports.is_none() {
            let n = w.node;
            self.ports = Some(Ports {
                assignment: ipc::assignment_subscribers(n, self.uavs)?,
                telemetry: ipc::subscriber(n, &topic::TELEMETRY, 0)?,
                readiness: ipc::subscriber(n, &topic::READINESS, 0)?,
                watermark: ipc::subscriber(n, &topic::WATERMARK, 0)?,
            });
        }
        Ok(())
    }

    /// Messages since the last tick: one UAV per sink, and recoveries.
    fn observe(&mut self, now_min: f64) {
        let Some(ports) = &self.ports else { return };
        let mut seen: Vec<(Role, usize, u32)> = Vec::new();
        for a in ports.assignment.iter().flat_map(|s| std::iter::from_fn(|| s.receive().ok().flatten())) {
            let a: Assignment = *a.payload();
            seen.push((Role::Allocator, 0, a.header.incarnation));
            let newer = self.routes.get(&a.uav).is_none_or(|(e, _)| a.epoch > *e);
            if newer {
                let stops = a
                    .stops()
                    .iter()
                    .filter(|s| s.action == StopAction::Collect as u32)
                    .map(|s| (s.node, s.arrive))
                    .collect();
                self.routes.insert(a.uav, (a.epoch, stops));
            }
        }
        while let Ok(Some(t)) = ports.telemetry.receive() {
            let t: Telemetry = *t.payload();
            seen.push((Role::Uav, t.uav as usize, t.header.incarnation));
            self.heard.insert(t.uav, Instant::now());
            let peak = self.payload_peak.entry((t.uav, t.header.incarnation)).or_default();
            // Copies in its own memory: staged readings stay in their sinks'.
            *peak = (*peak).max(t.carried_bytes.saturating_sub(t.carried_staged_bytes));
        }
        while let Ok(Some(r)) = ports.readiness.receive() {
            seen.push((Role::Sink, r.payload().header.sender as usize, r.payload().header.incarnation));
        }
        while let Ok(Some(m)) = ports.watermark.receive() {
            seen.push((Role::Ledger, 0, m.payload().header.incarnation));
        }
        self.one_uav_per_sink(now_min);
        for k in self.kills.iter_mut().filter(|k| k.recovered_ms.is_none()) {
            if seen.iter().any(|&(r, i, inc)| r == k.role && i == k.index && inc > k.incarnation) {
                k.recovered_ms = Some(k.at.elapsed().as_secs_f64() * 1e3);
            }
        }
    }

    fn inject(&mut self, w: &Watch<'_>) {
        if w.draining || w.elapsed > self.faults_until {
            if let Some(f) = self.frozen.take() {
                let _ = kill(Pid::from_raw(f.pid), Signal::SIGCONT);
            }
            return;
        }
        if let Some(f) = self.frozen.clone() {
            if f.since.elapsed() >= f.length {
                // Past the watchdog, the supervisor has killed and reaped
                // it: its pid is gone (or another program's).
                if f.long && datamule_wire::authority::is_datamule_process(f.pid as u32) {
                    self.violation(format!(
                        "{} stayed stopped {} ms, past the watchdog, and was not restarted",
                        f.name,
                        f.since.elapsed().as_millis()
                    ));
                }
                let _ = kill(Pid::from_raw(f.pid), Signal::SIGCONT);
                self.frozen = None;
            }
        }
        if w.elapsed >= self.next_kill {
            // Roles in turn, so every role is hit; the child within a role
            // at random.
            let roles = [Role::Uav, Role::Sink, Role::Allocator, Role::Ledger];
            let role = roles[self.role_turn % roles.len()];
            self.role_turn += 1;
            let candidates: Vec<&Supervised> = w.children.iter().filter(|c| c.role == role && c.ready).collect();
            if !candidates.is_empty() {
                let c = candidates[(next(&mut self.rng) % candidates.len() as u64) as usize];
                if let Some(pid) = c.pid() {
                    if self.frozen.as_ref().is_some_and(|f| f.pid == pid as i32) {
                        self.frozen = None;
                    }
                    if kill(Pid::from_raw(pid as i32), Signal::SIGKILL).is_ok() {
                        self.kills.push(Kill {
                            role,
                            index: c.index,
                            incarnation: c.incarnation,
                            at: Instant::now(),
                            recovered_ms: None,
                        });
                        self.last_fault_min = w.now_min;
                    }
                }
            }
            self.next_kill = w.elapsed + self.kill_every.mul_f64(0.5 + (next(&mut self.rng) % 1000) as f64 / 1000.0);
        }
        if let Some(every) = self.freeze_every {
            if w.elapsed >= self.next_freeze && self.frozen.is_none() {
                let candidates: Vec<&Supervised> = w.children.iter().filter(|c| c.ready).collect();
                if !candidates.is_empty() {
                    let c = candidates[(next(&mut self.rng) % candidates.len() as u64) as usize];
                    if let Some(pid) = c.pid() {
                        if kill(Pid::from_raw(pid as i32), Signal::SIGSTOP).is_ok() {
                            let long = self.freezes % 2 == 0;
                            self.frozen = Some(Frozen {
                                pid: pid as i32,
                                name: c.name.clone(),
                                since: Instant::now(),
                                length: if long { self.freeze_long } else { self.freeze_short },
                                long,
                            });
                            self.freezes += 1;
                            self.long_freezes += u64::from(long);
                            self.last_fault_min = w.now_min;
                        }
                    }
                }
                self.next_freeze = w.elapsed + every.mul_f64(0.5 + (next(&mut self.rng) % 1000) as f64 / 1000.0);
            }
        }
    }
}

impl Monitor {
    /// No sink is still to be collected by two UAVs at once: for each live
    /// UAV's latest assignment, the collections planned after now.
    fn one_uav_per_sink(&mut self, now_min: f64) {
        let mut ahead: HashMap<i32, Vec<(u32, u64)>> = HashMap::new();
        let alive = |u: &u32| self.heard.get(u).is_some_and(|t| t.elapsed() <= self.silence);
        for (&u, (epoch, stops)) in self.routes.iter().filter(|(u, _)| alive(u)) {
            for &(sink, arrive) in stops {
                if arrive > now_min {
                    ahead.entry(sink).or_default().push((u, *epoch));
                }
            }
        }
        let mut still = HashMap::new();
        let mut found = Vec::new();
        for (sink, owners) in ahead {
            for (i, &(u, eu)) in owners.iter().enumerate() {
                for &(v, ev) in &owners[i + 1..] {
                    let key = if u < v { (sink, u, eu, v, ev) } else { (sink, v, ev, u, eu) };
                    let n = self.suspects.get(&key).copied().unwrap_or(0) + 1;
                    if n >= 3 {
                        let at = |uav: u32| {
                            self.routes.get(&uav).and_then(|(_, st)| st.iter().find(|(s, _)| *s == sink)).map(|x| x.1)
                        };
                        found.push(format!(
                            "node {sink} planned ahead (now {now_min:.2} min) for UAVs {} (epoch {}, at {:.2?}) and {} (epoch {}, at {:.2?}) at once",
                            key.1, key.2, at(key.1), key.3, key.4, at(key.3)
                        ));
                    }
                    still.insert(key, n);
                }
            }
        }
        self.suspects = still;
        for v in found {
            self.violation(v);
        }
    }
}

impl Watcher for Monitor {
    fn tick(&mut self, w: &Watch<'_>) -> Result<(), SupervisorError> {
        self.open_ports(w)?;
        self.observe(w.now_min);
        self.inject(w);
        if self.last_check.is_none_or(|t| t.elapsed() >= CHECK_EVERY) {
            // /proc is read at the check's 1 s cadence, not every tick.
            let peaks = &self.payload_peak;
            let peak = |c: &Supervised| match c.role {
                Role::Uav => peaks.get(&(c.index as u32, c.incarnation)).copied().unwrap_or(0),
                _ => 0,
            };
            if self.rss_warm.is_none() && w.elapsed >= self.warm_after {
                self.rss_warm = Some(rss_by_pid(w.children, RSS_SETTLE, peak));
            }
            if !w.draining {
                self.rss_end = rss_by_pid(w.children, Duration::ZERO, peak);
            }
            self.check(w.dir);
            self.last_check = Some(Instant::now());
        }
        Ok(())
    }

    fn before_stop(&mut self, _children: &[Supervised]) {
        if let Some(f) = self.frozen.take() {
            let _ = kill(Pid::from_raw(f.pid), Signal::SIGCONT);
        }
    }
}
