//! `probe record FILE`: the allocator's journal (see
//! `datamule_allocator::journal`) written to a file (format in
//! `datamule_allocator::codec`), headed by the run's `run.json` and
//! scenario. It records a run that has started (the caller waits for the
//! start: the header's `run.json` then holds the epoch pair every time in
//! the file is mapped through), starts at the allocator's next snapshot,
//! follows allocator restarts (each new incarnation snapshots again) and
//! ends when the run ends, at `--seconds`, or on Ctrl-C. A recording that
//! got nothing leaves no file. And reading such a file back.

use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use datamule_abi::topic;
use datamule_abi::ABI_VERSION;
use datamule_allocator::codec::{self, CodecError};
use datamule_allocator::journal::{Assembled, Reassembler};
use datamule_allocator::record::{Record, RecordingHeader};
use datamule_wire::clock::wall_ns;
use datamule_wire::ipc::{self, IpcError};
use datamule_wire::rundir::{RunDir, RunDirError, RunInfo};
use datamule_wire::start;
use serde::Serialize;
use thiserror::Error;

use crate::{node_of, started, ProbeError};

#[derive(Debug, Error)]
pub enum RecordingError {
    #[error(transparent)]
    Probe(#[from] ProbeError),
    #[error(transparent)]
    RunDir(#[from] RunDirError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: {source}")]
    Codec { path: PathBuf, source: CodecError },
    #[error("{path}: recorded with wire ABI {found}, this build speaks {ABI_VERSION}")]
    Abi { path: PathBuf, found: u32 },
    #[error("{path}: no allocator snapshot in the recording: nothing to replay from")]
    NoSnapshot { path: PathBuf },
    #[error("{path}: the recording's run.json: {source}")]
    Info { path: PathBuf, source: serde_json::Error },
    #[error("replay allocator: {0}")]
    Allocator(String),
    #[error("{path}: the recording's scenario: {source}")]
    Scenario { path: PathBuf, source: datamule_planner::ScenarioLoadError },
    #[error(
        "{path}: recorded before its run started (its run.json has no start), by a datamule older than this one: \
         its times cannot be placed on the run's clock; record the run again"
    )]
    NotStarted { path: PathBuf },
    #[error("nothing recorded ({why}), so no {path} was written")]
    Nothing { path: PathBuf, why: String },
}

/// Why a recording ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RecordEnd {
    /// The run ended (its summary is written, or its supervisor is gone).
    #[default]
    RunEnded,
    /// `--seconds` passed.
    Seconds,
    /// The recorder was asked to stop (SIGINT, SIGTERM).
    Stopped,
}

pub(crate) fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RecordingError + '_ {
    move |source| RecordingError::Io { path: path.to_owned(), source }
}

/// What a recording holds.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct RecordStats {
    pub records: u64,
    pub snapshots: u64,
    pub inputs: u64,
    pub steps: u64,
    pub decisions: u64,
    /// Chunks the recorder lost (it fell behind); replay stops there.
    pub lost_chunks: u64,
    /// Records seen before the first snapshot, not kept.
    pub skipped: u64,
    pub allocator_restarts: u64,
    pub bytes: u64,
    pub seconds: f64,
    pub ended: RecordEnd,
}

impl RecordStats {
    fn count(&mut self, r: &Record) {
        self.records += 1;
        match r {
            Record::Snapshot(_) => self.snapshots += 1,
            Record::Control(_) | Record::Readiness { .. } | Record::Telemetry { .. } => self.inputs += 1,
            Record::Step { .. } => self.steps += 1,
            Record::Decision(_) => self.decisions += 1,
            Record::Gap { lost_chunks } => self.lost_chunks += lost_chunks,
            Record::End => {}
        }
    }
}

/// `probe record FILE`: record the allocator's journal of the started run
/// at `dir` until the run ends, `seconds` pass, or SIGINT. `progress` is
/// called about once a second. Nothing recorded is an error, and leaves
/// no file.
pub fn record(
    dir: &RunDir,
    out: &Path,
    seconds: Option<f64>,
    progress: impl FnMut(&RecordStats),
) -> Result<RecordStats, RecordingError> {
    // A failure keeps what was written (`probe export` reads it later).
    let s = record_into(dir, out, seconds, progress)?;
    if s.records > 0 {
        return Ok(s);
    }
    // Nothing: no file that looks like a recording and holds none.
    std::fs::remove_file(out).map_err(io(out))?;
    let why = match s.ended {
        RecordEnd::RunEnded => format!("the run ended after {:.1} s before the allocator sent a snapshot", s.seconds),
        RecordEnd::Seconds => format!("no allocator snapshot came in the {:.1} s given", s.seconds),
        RecordEnd::Stopped => format!("stopped after {:.1} s, before the allocator sent a snapshot", s.seconds),
    };
    Err(RecordingError::Nothing { path: out.to_owned(), why })
}

fn record_into(
    dir: &RunDir,
    out: &Path,
    seconds: Option<f64>,
    mut progress: impl FnMut(&RecordStats),
) -> Result<RecordStats, RecordingError> {
    let (info, _) = started(dir)?;
    let node = node_of(dir, &info)?;
    let header = RecordingHeader {
        format: codec::FORMAT_VERSION,
        abi: ABI_VERSION,
        info_json: std::fs::read_to_string(dir.info_path()).map_err(io(&dir.info_path()))?,
        scenario_text: {
            let p = dir.root.join(&info.scenario_file);
            std::fs::read_to_string(&p).map_err(io(&p))?
        },
        source: dir.root.display().to_string(),
        started_wall_ns: wall_ns(),
    };
    let sub = ipc::subscriber(&node, &topic::JOURNAL, 0)?;
    let mut file = BufWriter::new(std::fs::File::create(out).map_err(io(out))?);
    codec::write_header(&mut file, &header).map_err(io(out))?;
    let mut stats = RecordStats::default();
    let mut reassembler = Reassembler::default();
    let mut pieces = Vec::new();
    let mut synced = false;
    let start = Instant::now();
    let mut last_report = Instant::now();
    let mut ended = false;
    loop {
        // An observer has no key: it records what it sees (a replay checks
        // what it feeds and is answered under its own keys).
        reassembler.receive_all(&sub, &mut pieces, |_| true);
        for piece in pieces.drain(..) {
            let (r, bytes) = match piece {
                Assembled::Record(bytes) => match codec::decode_record(&bytes) {
                    Ok(r) => (r, bytes),
                    Err(_) => {
                        stats.skipped += 1;
                        continue;
                    }
                },
                Assembled::Gap { lost_chunks } => {
                    let r = Record::Gap { lost_chunks };
                    let bytes = codec::encode_record(&r);
                    (r, bytes)
                }
                Assembled::Restart => {
                    stats.allocator_restarts += 1;
                    synced = false;
                    continue;
                }
            };
            synced |= matches!(r, Record::Snapshot(_));
            if !synced {
                stats.skipped += 1;
                continue;
            }
            codec::write_record_bytes(&mut file, &bytes).map_err(io(out))?;
            stats.bytes += bytes.len() as u64 + 4;
            stats.count(&r);
        }
        if ended {
            break;
        }
        if last_report.elapsed() >= Duration::from_secs(1) {
            last_report = Instant::now();
            stats.seconds = start.elapsed().as_secs_f64();
            progress(&stats);
            // One more pass after the run ends, for what is in flight.
            if !start::run_alive(dir, &info) {
                (ended, stats.ended) = (true, RecordEnd::RunEnded);
            }
        }
        if seconds.is_some_and(|s| start.elapsed().as_secs_f64() >= s) {
            (ended, stats.ended) = (true, RecordEnd::Seconds);
        }
        if node.wait(Duration::from_millis(2)).is_err() {
            (ended, stats.ended) = (true, RecordEnd::Stopped);
        }
    }
    file.flush().map_err(io(out))?;
    stats.seconds = start.elapsed().as_secs_f64();
    Ok(stats)
}

/// A recording read back.
#[derive(Debug)]
pub struct Recording {
    pub header: RecordingHeader,
    pub info: RunInfo,
    pub records: Vec<Record>,
}

/// Read a whole recording file.
pub fn read(path: &Path) -> Result<Recording, RecordingError> {
    let codec_err = |source| RecordingError::Codec { path: path.to_owned(), source };
    let mut r = BufReader::new(std::fs::File::open(path).map_err(io(path))?);
    let header = codec::read_header(&mut r).map_err(codec_err)?;
    if header.abi != ABI_VERSION {
        return Err(RecordingError::Abi { path: path.to_owned(), found: header.abi });
    }
    let info = serde_json::from_str(&header.info_json)
        .map_err(|source| RecordingError::Info { path: path.to_owned(), source })?;
    let mut records = Vec::new();
    while let Some(rec) = codec::read_record(&mut r).map_err(codec_err)? {
        records.push(rec);
    }
    if !records.iter().any(|r| matches!(r, Record::Snapshot(_))) {
        return Err(RecordingError::NoSnapshot { path: path.to_owned() });
    }
    Ok(Recording { header, info, records })
}
