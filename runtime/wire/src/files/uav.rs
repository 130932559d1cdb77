//! What a UAV leaves in the run directory: its saved state
//! (`state/uav-U.json`, rewritten as it flies; a restarted UAV resumes
//! from it) and its arrivals (`state/uav-U-arrivals.txt`, one line
//! appended per collection and landing). The UAV writes both; the
//! summary and the soak read them through here.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::resident::Resident;
use crate::rundir::{read_json, write_json, RunDir, RunDirError};

/// A UAV's saved state.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UavSaved {
    /// Last node it stood at (wire encoding).
    pub at: i32,
    pub energy_used: f64,
    /// Readings on board when it stopped (written on SIGTERM).
    pub carried: Vec<CarriedReading>,
    pub delivered: u64,
    pub duplicates: u64,
    /// Assignments refused (a past epoch, unknown nodes, non-finite times,
    /// a path that does not follow P); those addressed to another UAV are
    /// simply not ours.
    #[serde(default)]
    pub dropped_messages: u64,
    #[serde(default)]
    pub conformance: Conformance,
    #[serde(default)]
    pub memory: MemoryPeak,
}

impl UavSaved {
    /// UAV `u`'s saved state in `dir` (None: it saved none yet).
    pub fn read(dir: &RunDir, u: usize) -> Option<UavSaved> {
        read_json(&dir.uav_state(u)).ok()
    }

    /// Write it to `path` (atomically: a reader never sees half a file).
    pub fn write(&self, path: &Path) -> Result<(), RunDirError> {
        write_json(path, self)
    }
}

/// A reading on board, as the saved state keeps it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CarriedReading {
    pub sink: u32,
    pub seq: u64,
    /// Its payload's length.
    pub bytes: u64,
}

/// Flown against planned, kept across restarts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Conformance {
    /// Flight energy of the legs flown, as planned (each leg's planned
    /// length times the UAV's rate) and as flown.
    pub energy_planned: f64,
    pub energy_flown: f64,
    /// Flown minus planned arrival at each collection and landing this
    /// incarnation, scenario minutes (in memory; every one is also appended
    /// to the arrivals file, [`Arrivals`], which the summary reads, so the
    /// saved state does not grow with the run).
    #[serde(skip)]
    pub arrival_deviation: Vec<f64>,
    /// Bounds not kept: waiting, lateness, battery, memory.
    pub violations: [u64; 4],
    /// Realised cost (Eq. 1 terms of what was flown: flight energy, alpha
    /// times waiting, beta times lateness, gamma times e_i) per round.
    pub realised: BTreeMap<u32, f64>,
}

impl Conformance {
    /// What the state file keeps: all but the deviations, which have a
    /// file of their own.
    pub fn on_disk(&self) -> Conformance {
        Conformance { arrival_deviation: Vec::new(), realised: self.realised.clone(), ..*self }
    }
}

/// A UAV's memory at its highest, over its incarnations: sampled from
/// `/proc/PID/status` at each start and after each collection and
/// delivery, where what it holds changes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryPeak {
    /// Resident memory at the highest sample.
    pub rss: Resident,
    /// The most of its own (anonymous) memory in any sample, KiB.
    pub anon_peak_kb: f64,
    /// The most payload bytes it had on board at once.
    pub payload_peak_bytes: u64,
}

impl MemoryPeak {
    /// Take in a sample `now`, with `carried` payload bytes on board.
    pub fn note(&mut self, now: Resident, carried: u64) {
        if now.total_kb > self.rss.total_kb {
            self.rss = now;
        }
        self.anon_peak_kb = self.anon_peak_kb.max(now.anon_kb);
        self.payload_peak_bytes = self.payload_peak_bytes.max(carried);
    }
}

/// One arrival at a collection or a landing: how far from its planned
/// time, and how far the flight model was behind the clock, minutes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arrival {
    pub deviation: f64,
    /// None: a line cut short (the UAV was killed as it wrote it).
    pub lag: Option<f64>,
}

/// A UAV's arrivals file, appended to one `deviation lag` line at a time
/// (opened at first use; a directory without `state/`, as in unit tests,
/// records none).
#[derive(Debug)]
pub struct Arrivals {
    path: std::path::PathBuf,
    file: Option<std::fs::File>,
}

impl Arrivals {
    pub fn of(dir: &RunDir, u: usize) -> Self {
        Arrivals { path: dir.uav_arrivals(u), file: None }
    }

    /// Append one arrival.
    pub fn append(&mut self, a: Arrival) -> std::io::Result<()> {
        if self.file.is_none() {
            self.file = std::fs::OpenOptions::new().create(true).append(true).open(&self.path).ok();
        }
        match &mut self.file {
            Some(f) => match a.lag {
                Some(lag) => writeln!(f, "{} {lag}", a.deviation),
                None => writeln!(f, "{}", a.deviation),
            },
            None => Ok(()),
        }
    }

    /// Every arrival UAV `u` recorded in `dir` (a line it could not finish
    /// is skipped).
    pub fn read(dir: &RunDir, u: usize) -> Vec<Arrival> {
        let text = std::fs::read_to_string(dir.uav_arrivals(u)).unwrap_or_default();
        text.lines()
            .filter_map(|line| {
                let mut it = line.split_whitespace().map(str::parse::<f64>);
                let deviation = it.next()?.ok()?;
                let lag = it.next().and_then(Result::ok);
                Some(Arrival { deviation, lag })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saved_state_and_arrivals_read_back_as_written() {
        let root = std::env::temp_dir().join(format!("datamule-files-uav-{}", std::process::id()));
        let dir = RunDir::new(&root);
        dir.create().unwrap();
        let saved = UavSaved {
            at: 3,
            carried: vec![CarriedReading { sink: 1, seq: 99, bytes: 256 }],
            delivered: 7,
            ..UavSaved::default()
        };
        saved.write(&dir.uav_state(2)).unwrap();
        assert_eq!(UavSaved::read(&dir, 2), Some(saved));
        assert_eq!(UavSaved::read(&dir, 0), None);
        let mut a = Arrivals::of(&dir, 2);
        a.append(Arrival { deviation: 0.5, lag: Some(0.01) }).unwrap();
        a.append(Arrival { deviation: -0.25, lag: Some(0.0) }).unwrap();
        std::fs::OpenOptions::new().append(true).open(dir.uav_arrivals(2)).unwrap().write_all(b"0.7").unwrap();
        let read = Arrivals::read(&dir, 2);
        assert_eq!(read.len(), 3);
        assert_eq!((read[0].deviation, read[0].lag), (0.5, Some(0.01)));
        assert_eq!(read[1].deviation, -0.25);
        assert_eq!((read[2].deviation, read[2].lag), (0.7, None), "a line cut short keeps its deviation");
        let _ = std::fs::remove_dir_all(&root);
    }
}
