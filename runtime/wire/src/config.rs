//! The runtime's own table in a scenario file, `[runtime]` (docs/scenario.md
//! leaves its fields to the runtime). Every field has a default; unknown
//! fields are refused like the rest of a scenario.

use std::collections::BTreeMap;

use datamule_planner::{Problem, Scenario, SolverName};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use datamule_abi::MAX_READING_BYTES;

/// The shortest watchdog: a child's slowest tick (the ledger's, 500 ms)
/// fits it twice.
pub const MIN_WATCHDOG_MS: u64 = 1_000;

/// How a child is restarted (policy as data).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RestartPolicy {
    /// First delay before a restart; doubles with each restart of the child.
    pub initial_backoff_ms: u64,
    pub max_backoff_ms: u64,
    /// More than this many restarts (all children) within `window_s`
    /// stops the run with an error.
    pub max_restarts: u32,
    pub window_s: u64,
    /// A child that fails this many starts in a row (it exits or stays
    /// silent before it is ready, as one whose port is squatted does)
    /// stops the run with an error, however slowly the failures come.
    pub start_attempts: u32,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        RestartPolicy {
            initial_backoff_ms: 100,
            max_backoff_ms: 3_000,
            max_restarts: 20,
            window_s: 30,
            start_attempts: 6,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RuntimeConfig {
    /// Scenario minutes per wall second (the CLI's `--time-scale`).
    pub time_scale: f64,
    /// UAV telemetry rate, per wall second.
    pub telemetry_hz: f64,
    /// UAV kinematics tick, wall milliseconds.
    pub tick_ms: u64,
    /// Sinks hosted by one sink process.
    pub sinks_per_process: usize,
    /// Readings each sink produces per scenario minute.
    pub readings_per_min: f64,
    /// Payload of one reading, bytes (0 up to 16 MiB).
    pub reading_bytes: u32,
    /// Per-sink payload sizes by sink id, where they differ from
    /// `reading_bytes`: `sink_reading_bytes = { "7" = 1048576 }`.
    pub sink_reading_bytes: BTreeMap<String, u32>,
    /// Readings a sink holds at most; beyond, the oldest is dropped (counted).
    pub buffer_capacity: usize,
    /// Payload bytes one sink's buffer holds at most: past it the oldest
    /// readings are dropped and counted, so a run never fills the disk.
    pub buffer_bytes: u64,
    /// Length of a round, scenario minutes (default: 1.5 x the first
    /// round's planned makespan, rounded up).
    pub round_minutes: Option<f64>,
    /// A reading handed to a UAV and not in the ledger after this many
    /// scenario minutes is handed out again (its UAV may have died).
    pub handover_lease_min: Option<f64>,
    /// A UAV silent for this long (wall ms) is presumed dead; its sinks go
    /// to others.
    pub uav_silence_ms: u64,
    /// SIGTERM, then SIGKILL after this long (wall ms).
    pub stop_timeout_ms: u64,
    /// A child that has not reported ready after this long has failed.
    pub start_timeout_ms: u64,
    /// A child that is ready and sends no heartbeat for this long (wall
    /// ms: hung, deadlocked, stopped) is killed and restarted like a dead
    /// one. Each child beats four times per watchdog period.
    pub watchdog_ms: u64,
    /// Give up waiting for the final drain after this long with no
    /// reading collected or delivered (wall ms; default: the longer of 30 s and 4
    /// rounds), and after ten times it in all.
    pub drain_timeout_ms: Option<u64>,
    pub restart: RestartPolicy,
    /// What the allocator plans with (the CLI's `run --solver`).
    pub solver: SolverName,
    /// `search`: ruin-and-recreate iterations per event (deterministic, so
    /// a recording replays to the same decisions), capped at
    /// `replan_budget_ms` of wall time (0: no cap).
    pub replan_iterations: u64,
    pub replan_budget_ms: f64,
    /// `search`: iterations of background improvement per idle allocator
    /// tick (0: none); an improved route is sent only if the plan gets
    /// cheaper by more than `resend_margin` (a share of Z).
    pub improve_iterations: u64,
    pub resend_margin: f64,
    /// A UAV standing free is planned to leave this long (wall ms) after
    /// the plan is made, and waits until then: the plan's times hold if it
    /// arrives within the lead.
    pub dispatch_lead_ms: f64,
    /// The allocator asks for `SCHED_FIFO` at this priority (1 to 99; 0:
    /// normal scheduling), so a re-plan does not wait for a core on a
    /// loaded host; refused without the right, and then said so
    /// ([`crate::sched`]).
    pub allocator_rt_priority: u32,
    /// Each UAV asks for `SCHED_FIFO` at this priority (0: normal
    /// scheduling), so an assignment does not wait for a core; below the
    /// allocator's, so a UAV never delays a re-plan.
    pub uav_rt_priority: u32,
}

impl Default for RuntimeConfig {
    fn default() -> Self {
        RuntimeConfig {
            time_scale: 10.0,
            telemetry_hz: 10.0,
            tick_ms: 20,
            sinks_per_process: 1,
            readings_per_min: 2.0,
            reading_bytes: 256,
            sink_reading_bytes: BTreeMap::new(),
            buffer_capacity: 100_000,
            buffer_bytes: 256 << 20,
            round_minutes: None,
            handover_lease_min: None,
            uav_silence_ms: 1_500,
            stop_timeout_ms: 3_000,
            start_timeout_ms: 15_000,
            watchdog_ms: 3_000,
            drain_timeout_ms: None,
            restart: RestartPolicy::default(),
            solver: SolverName::Search,
            replan_iterations: 8,
            replan_budget_ms: 0.0,
            improve_iterations: 200,
            resend_margin: 0.005,
            dispatch_lead_ms: 10.0,
            allocator_rt_priority: 10,
            uav_rt_priority: 5,
        }
    }
}

/// A value of `[runtime]` that breaks a rule: the field, and the rule.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rule {
    pub field: &'static str,
    pub rule: String,
}

/// Where a `[runtime]` problem is: the file, with the line and column of
/// the field when the file is TOML; or the command line's flag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Place(String);

impl Place {
    /// A file without a line (one written by the runtime, `run.json`).
    pub fn named(file: String) -> Place {
        Place(file)
    }

    fn of(scenario: &Scenario, field: Option<&str>) -> Place {
        let keys: Vec<&str> = std::iter::once("runtime").chain(field).collect();
        match scenario.locate(&keys) {
            Some((line, column)) => Place(format!("{}:{line}:{column}", scenario.source)),
            None => Place(scenario.source.clone()),
        }
    }
}

impl std::fmt::Display for Place {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// A `[runtime]` table that cannot be read or breaks a rule.
#[derive(Debug, Error)]
pub enum RuntimeConfigError {
    #[error("{at}: table `runtime`: {source}")]
    Parse { at: Place, source: serde_json::Error },
    #[error("{at}: field `runtime.{field}`: {rule}")]
    Invalid { at: Place, field: &'static str, rule: String },
    #[error("command line: {flag}: {rule}")]
    Flag { flag: &'static str, rule: String },
}

/// What `datamule run` and `soak` set over the scenario's `[runtime]`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Overrides {
    pub time_scale: Option<f64>,
    pub sinks_per_process: Option<usize>,
    pub solver: Option<SolverName>,
    /// Every sink's reading size (the scenario's per-sink sizes dropped).
    pub reading_bytes: Option<u32>,
}

impl RuntimeConfig {
    /// The `[runtime]` table of `scenario`, read and checked: every
    /// problem names the file, the line and column (TOML) and the field.
    pub fn of(scenario: &Scenario) -> Result<Self, RuntimeConfigError> {
        let cfg = Self::parse(scenario.raw.runtime.as_ref()).map_err(|source| {
            // serde names an unknown field in its message alone.
            let msg = source.to_string();
            let unknown = msg.strip_prefix("unknown field `").and_then(|m| m.split('`').next());
            RuntimeConfigError::Parse { at: Place::of(scenario, unknown), source }
        })?;
        cfg.validate().and_then(|()| cfg.check_sinks(&scenario.problem)).map_err(|Rule { field, rule }| {
            RuntimeConfigError::Invalid { at: Place::of(scenario, Some(field)), field, rule }
        })?;
        Ok(cfg)
    }

    /// The table's values over the defaults (None: all defaults); not
    /// checked ([`RuntimeConfig::validate`]).
    pub fn parse(table: Option<&serde_json::Value>) -> Result<Self, serde_json::Error> {
        match table {
            None => Ok(RuntimeConfig::default()),
            Some(v) => RuntimeConfig::deserialize(v),
        }
    }

    /// `o` over this configuration, checked again; a value that breaks a
    /// rule names its flag.
    pub fn with(mut self, o: &Overrides) -> Result<Self, RuntimeConfigError> {
        self.time_scale = o.time_scale.unwrap_or(self.time_scale);
        self.sinks_per_process = o.sinks_per_process.unwrap_or(self.sinks_per_process);
        self.solver = o.solver.unwrap_or(self.solver);
        if let Some(b) = o.reading_bytes {
            self.reading_bytes = b;
            self.sink_reading_bytes.clear();
        }
        self.validate().map_err(|Rule { field, rule }| RuntimeConfigError::Flag { flag: flag_of(field), rule })?;
        Ok(self)
    }

    /// Check every value against its rule; the first broken one.
    pub fn validate(&self) -> Result<(), Rule> {
        let bad = |field: &'static str, rule: String| Rule { field, rule };
        let cfg = self;
        let positive = [
            ("time_scale", cfg.time_scale),
            ("telemetry_hz", cfg.telemetry_hz),
            ("readings_per_min", cfg.readings_per_min),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, format!("must be a finite number greater than 0, got {v}")));
            }
        }
        if let Some(r) = cfg.round_minutes {
            if !(r.is_finite() && r > 0.0) {
                return Err(bad("round_minutes", format!("must be greater than 0, got {r}")));
            }
        }
        for (field, v) in [
            ("replan_budget_ms", cfg.replan_budget_ms),
            ("resend_margin", cfg.resend_margin),
            ("dispatch_lead_ms", cfg.dispatch_lead_ms),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, format!("must be a finite number of at least 0, got {v}")));
            }
        }
        if !cfg.solver.replans() {
            return Err(bad(
                "solver",
                format!("the allocator re-plans with cooperative or search, not {}", cfg.solver),
            ));
        }
        if cfg.sinks_per_process == 0 {
            return Err(bad("sinks_per_process", "must be at least 1".into()));
        }
        if cfg.tick_ms == 0 {
            return Err(bad("tick_ms", "must be at least 1".into()));
        }
        if cfg.watchdog_ms < MIN_WATCHDOG_MS {
            return Err(bad(
                "watchdog_ms",
                format!(
                    "must be at least {MIN_WATCHDOG_MS} (a child beats only between its steps), got {}",
                    cfg.watchdog_ms
                ),
            ));
        }
        for (field, priority) in
            [("allocator_rt_priority", cfg.allocator_rt_priority), ("uav_rt_priority", cfg.uav_rt_priority)]
        {
            if priority > 99 {
                return Err(bad(
                    field,
                    format!("must be 0 (normal scheduling) or a SCHED_FIFO priority 1 to 99, got {priority}"),
                ));
            }
        }
        if cfg.uav_rt_priority > 0 && cfg.uav_rt_priority >= cfg.allocator_rt_priority {
            return Err(bad(
                "uav_rt_priority",
                format!(
                    "must be below allocator_rt_priority ({}), so a UAV never delays a re-plan (0 for both: \
                     normal scheduling), got {}",
                    cfg.allocator_rt_priority, cfg.uav_rt_priority
                ),
            ));
        }
        if cfg.buffer_capacity == 0 {
            return Err(bad("buffer_capacity", "must be at least 1".into()));
        }
        let largest = cfg.sink_reading_bytes.values().copied().chain([cfg.reading_bytes]).max().unwrap_or(0);
        if cfg.buffer_bytes < u64::from(largest) {
            return Err(bad(
                "buffer_bytes",
                format!("must hold one reading of the largest size, {largest} bytes, got {}", cfg.buffer_bytes),
            ));
        }
        if cfg.restart.start_attempts == 0 {
            return Err(bad("restart", "start_attempts must be at least 1".into()));
        }
        let sizes = std::iter::once(("reading_bytes".to_owned(), cfg.reading_bytes))
            .chain(cfg.sink_reading_bytes.iter().map(|(id, &b)| (format!("sink_reading_bytes.{id}"), b)));
        for (what, b) in sizes {
            if b as usize > MAX_READING_BYTES {
                return Err(bad(
                    "reading_bytes",
                    format!("{what} = {b}: a reading is at most {MAX_READING_BYTES} bytes (16 MiB)"),
                ));
            }
        }
        Ok(())
    }

    /// Every sink named in `sink_reading_bytes` is one of `p`'s.
    pub fn check_sinks(&self, p: &Problem) -> Result<(), Rule> {
        for id in self.sink_reading_bytes.keys() {
            if !p.sinks.iter().any(|s| &s.id == id) {
                return Err(Rule { field: "sink_reading_bytes", rule: format!("no sink has id `{id}`") });
            }
        }
        Ok(())
    }

    /// The sinks (planner indices) sink process `k` hosts, of `n`.
    pub fn sinks_of_process(&self, k: usize, n: usize) -> std::ops::Range<usize> {
        let per = self.sinks_per_process;
        (k * per).min(n)..((k + 1) * per).min(n)
    }

    /// The payload size of each reading of sink `sink_id`.
    pub fn reading_bytes_of(&self, sink_id: &str) -> u32 {
        self.sink_reading_bytes.get(sink_id).copied().unwrap_or(self.reading_bytes)
    }
}

/// The flag of `datamule run` that sets `field`.
fn flag_of(field: &'static str) -> &'static str {
    match field {
        "time_scale" => "--time-scale",
        "sinks_per_process" => "--sinks-per-process",
        "solver" => "--solver",
        "reading_bytes" => "--reading-bytes",
        other => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(table: serde_json::Value) -> String {
        match RuntimeConfig::parse(Some(&table)).map(|c| c.validate()) {
            Err(e) => e.to_string(),
            Ok(Err(Rule { field, rule })) => format!("`{field}`: {rule}"),
            Ok(Ok(())) => "accepted".into(),
        }
    }

    fn scenario(runtime: &str) -> Scenario {
        let text = format!("{}\n[runtime]\n{runtime}\n", datamule_planner::scenario::DEFAULT_SCENARIO);
        Scenario::parse(&text, "s.toml", datamule_planner::scenario::Format::Toml).unwrap()
    }

    #[test]
    fn a_broken_value_names_its_file_line_field_and_rule() {
        // Line and column of the value, as every scenario error gives.
        let lines = datamule_planner::scenario::DEFAULT_SCENARIO.lines().count();
        let e = RuntimeConfig::of(&scenario("tick_ms = 20\nwatchdog_ms = 10")).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "s.toml:{}:15: field `runtime.watchdog_ms`: must be at least 1000 (a child beats only between its steps), got 10",
                lines + 4
            )
        );
        let e = RuntimeConfig::of(&scenario("tick_ms = 20\nwachdog_ms = 10")).unwrap_err().to_string();
        assert!(e.starts_with(&format!("s.toml:{}:14: table `runtime`: unknown field `wachdog_ms`", lines + 4)), "{e}");
        let e = RuntimeConfig::of(&scenario("sink_reading_bytes = { nosuch = 4 }")).unwrap_err().to_string();
        assert!(e.starts_with(&format!("s.toml:{}:22: field `runtime.sink_reading_bytes`: no sink", lines + 3)), "{e}");
        assert!(RuntimeConfig::of(&scenario("tick_ms = 20")).is_ok());
    }

    #[test]
    fn overrides_are_checked_and_name_their_flag() {
        let cfg = RuntimeConfig::of(&scenario("time_scale = 4.0")).unwrap();
        let o = Overrides { time_scale: Some(0.0), ..Overrides::default() };
        assert_eq!(
            cfg.clone().with(&o).unwrap_err().to_string(),
            "command line: --time-scale: must be a finite number greater than 0, got 0"
        );
        let o = Overrides { sinks_per_process: Some(3), reading_bytes: Some(512), ..Overrides::default() };
        let with = cfg.with(&o).unwrap();
        assert_eq!((with.time_scale, with.sinks_per_process, with.reading_bytes), (4.0, 3, 512));
    }

    #[test]
    fn the_solver_is_one_the_allocator_can_fly() {
        assert_eq!(rule(serde_json::json!({"solver": "cooperative"})), "accepted");
        assert_eq!(rule(serde_json::json!({"solver": "search"})), "accepted");
        assert_eq!(
            rule(serde_json::json!({"solver": "exact"})),
            "`solver`: the allocator re-plans with cooperative or search, not exact"
        );
        assert!(rule(serde_json::json!({"solver": "greedy"})).contains("unknown variant `greedy`"));
    }

    #[test]
    fn real_time_priorities_are_checked_and_a_uav_stays_below_the_allocator() {
        assert_eq!(rule(serde_json::json!({"uav_rt_priority": 5})), "accepted");
        assert_eq!(rule(serde_json::json!({"uav_rt_priority": 0, "allocator_rt_priority": 0})), "accepted");
        assert!(
            rule(serde_json::json!({"allocator_rt_priority": 0})).contains("must be below"),
            "the default UAVs are real-time"
        );
        assert_eq!(
            rule(serde_json::json!({"allocator_rt_priority": 100})),
            "`allocator_rt_priority`: must be 0 (normal scheduling) or a SCHED_FIFO priority 1 to 99, got 100"
        );
        assert!(rule(serde_json::json!({"uav_rt_priority": 120})).contains("`uav_rt_priority`: must be 0"));
        assert_eq!(
            rule(serde_json::json!({"uav_rt_priority": 10})),
            "`uav_rt_priority`: must be below allocator_rt_priority (10), so a UAV never delays a re-plan (0 for both: normal scheduling), got 10"
        );
        assert!(rule(serde_json::json!({"uav_rt_priority": 1, "allocator_rt_priority": 0})).contains("must be below"));
    }
}
