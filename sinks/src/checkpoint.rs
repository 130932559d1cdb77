//! The store's write-ahead log, checkpointed by a thread of its own.
//!
//! In WAL mode with `synchronous = NORMAL` a commit writes to the log and
//! does not sync; a checkpoint copies the log into the database and syncs
//! it. Left to SQLite, the checkpoint runs inside the commit that fills the
//! log, on the sink process's loop; at 1,000 sinks on a loaded disk a sink
//! process was seen in that sync for seconds, answering no hand-over and
//! sending no heartbeat. Here a thread with its own connection checkpoints
//! the log every [`EVERY`], passively (it never waits for the loop's
//! transactions), so the loop mostly only appends to the log. What a
//! process kill leaves is unchanged: a commit is in the log either way.
//!
//! The log must also be *reset*, or it grows without end: SQLite starts it
//! over only when a writer begins and finds every frame copied, and the
//! loop writes during nearly every passive checkpoint (at 1,000 x 50 each
//! sink process's log reached 400 MB in 73 s, 5.7 GB in all). So when a
//! checkpoint finds the log longer than [`LONG_LOG_FRAMES`], the thread
//! asks the loop ([`Checkpointer::finish_if_asked`], at the loop's tick)
//! to checkpoint the rest itself: it is the only writer, so that
//! checkpoint completes (the thread has copied most of it already), and
//! its next write starts the log over, truncated to [`LOG_LIMIT_BYTES`].

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{bounded, RecvTimeoutError, Sender};
use rusqlite::Connection;

/// How often the log is checkpointed.
pub const EVERY: Duration = Duration::from_millis(250);
/// A log of more frames than this is finished by the loop (16 MiB of
/// 64 KiB pages).
pub const LONG_LOG_FRAMES: i64 = 256;
/// What a log is truncated to when it starts over (`journal_size_limit`).
pub const LOG_LIMIT_BYTES: i64 = 16 << 20;

/// The checkpointing thread; dropping it stops it without waiting (a
/// checkpoint under way is left to finish or to die with the process: it
/// is safe either way).
#[derive(Debug)]
pub struct Checkpointer {
    stop: Option<Sender<()>>,
    thread: Option<JoinHandle<u64>>,
    /// Set by the thread: the log is long, the loop should finish it.
    asked: Arc<AtomicBool>,
}

impl Checkpointer {
    /// Start checkpointing the database at `path` (in WAL mode) every
    /// `every`. Err: no connection or no thread (the caller then leaves
    /// checkpoints to SQLite).
    pub fn spawn(path: &Path, every: Duration) -> Result<Self, String> {
        Self::spawn_with(path, every, LONG_LOG_FRAMES)
    }

    /// [`Checkpointer::spawn`], asking the loop to finish a log longer than
    /// `long` frames.
    pub fn spawn_with(path: &Path, every: Duration, long: i64) -> Result<Self, String> {
        let db = Connection::open(path).map_err(|e| e.to_string())?;
        db.busy_timeout(Duration::from_secs(5)).map_err(|e| e.to_string())?;
        no_checkpoint_on_close(&db).map_err(|e| e.to_string())?;
        let (stop, stopped) = bounded::<()>(0);
        let asked = Arc::new(AtomicBool::new(false));
        let ask = asked.clone();
        let thread = std::thread::Builder::new()
            .name("wal-checkpoint".into())
            .spawn(move || {
                let mut done = 0u64;
                while let Err(RecvTimeoutError::Timeout) = stopped.recv_timeout(every) {
                    // (busy, frames in the log, frames copied)
                    match db.query_row("PRAGMA wal_checkpoint(PASSIVE)", [], |r| r.get::<_, i64>(1)) {
                        Ok(frames) => {
                            done += 1;
                            if frames > long {
                                ask.store(true, Ordering::Release);
                            }
                        }
                        Err(e) => tracing::warn!("cannot checkpoint the write-ahead log: {e}"),
                    }
                }
                done
            })
            .map_err(|e| e.to_string())?;
        Ok(Checkpointer { stop: Some(stop), thread: Some(thread), asked })
    }

    /// At the loop's tick: if the thread found the log long, checkpoint
    /// what is left of it on `db` (the loop's own connection, the only
    /// writer), so the next write starts the log over. Whether it did.
    pub fn finish_if_asked(&self, db: &Connection) -> bool {
        if !self.asked.load(Ordering::Acquire) {
            return false;
        }
        // (busy: the thread is checkpointing now; asked again next tick.)
        match db.query_row("PRAGMA wal_checkpoint(PASSIVE)", [], |r| r.get::<_, i64>(0)) {
            Ok(0) => {
                self.asked.store(false, Ordering::Release);
                true
            }
            Ok(_) => false,
            Err(e) => {
                tracing::warn!("cannot finish the write-ahead log's checkpoint: {e}");
                false
            }
        }
    }

    /// Stop the thread and wait for it; how many checkpoints it made.
    pub fn stop(&mut self) -> u64 {
        self.stop.take();
        self.thread.take().map_or(0, |t| t.join().unwrap_or(0))
    }
}

impl Drop for Checkpointer {
    fn drop(&mut self) {
        self.stop.take();
    }
}

/// Closing `db` leaves the write-ahead log as it is instead of copying it
/// into the database: a stopping process does not wait for the disk (the
/// next connection reads the log, as after a kill).
pub fn no_checkpoint_on_close(db: &Connection) -> rusqlite::Result<bool> {
    db.set_db_config(rusqlite::config::DbConfig::SQLITE_DBCONFIG_NO_CKPT_ON_CLOSE, true)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh database `t.sqlite` with one table, in WAL mode, whose
    /// connection never checkpoints: (its directory, its path, the writer).
    fn writer(name: &str) -> (std::path::PathBuf, std::path::PathBuf, Connection) {
        let dir = std::env::temp_dir().join(format!("datamule-checkpoint-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.sqlite");
        let db = Connection::open(&path).unwrap();
        db.pragma_update(None, "journal_mode", "WAL").unwrap();
        db.pragma_update(None, "wal_autocheckpoint", 0).unwrap();
        db.execute_batch("CREATE TABLE t (x BLOB)").unwrap();
        (dir, path, db)
    }

    #[test]
    fn the_log_is_copied_into_the_database_by_the_thread_not_the_writer() {
        let (dir, path, db) = writer("copy");
        for _ in 0..100 {
            db.execute("INSERT INTO t VALUES (zeroblob(4096))", []).unwrap();
        }
        // The writer never checkpoints: the rows are in the log only.
        let size = || std::fs::metadata(&path).map_or(0, |m| m.len());
        assert!(size() < 100 * 4096, "nothing copied yet: {} bytes", size());
        let mut c = Checkpointer::spawn(&path, Duration::from_millis(5)).unwrap();
        // Wait (bounded) for the database file to hold the rows.
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        while size() < 100 * 4096 && std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
        }
        assert!(size() >= 100 * 4096, "the thread copied the log into the database: {} bytes", size());
        assert!(c.stop() > 0, "and says it checkpointed");
        let rows: i64 = db.query_row("SELECT COUNT(*) FROM t", [], |r| r.get(0)).unwrap();
        assert_eq!(rows, 100);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn a_long_log_is_finished_by_the_writer_and_starts_over() {
        let (dir, path, db) = writer("long");
        db.pragma_update(None, "journal_size_limit", 64 * 4096).unwrap();
        let wal = || std::fs::metadata(dir.join("t.sqlite-wal")).map_or(0, |m| m.len());
        let c = Checkpointer::spawn_with(&path, Duration::from_millis(2), 50).unwrap();
        // The writer writes on, and at each of its "ticks" finishes the log
        // if asked, until it has been asked (bounded).
        let deadline = std::time::Instant::now() + Duration::from_secs(30);
        let mut finished = false;
        while !finished && std::time::Instant::now() < deadline {
            db.execute("INSERT INTO t VALUES (zeroblob(16384))", []).unwrap();
            finished = c.finish_if_asked(&db);
        }
        assert!(finished, "the thread asked, the writer finished the log");
        let long = wal();
        assert!(long > 50 * 4096, "the log was long: {long} bytes");
        // The next write starts the log over, truncated to the limit.
        db.execute("INSERT INTO t VALUES (zeroblob(16384))", []).unwrap();
        db.execute("INSERT INTO t VALUES (zeroblob(16384))", []).unwrap();
        assert!(wal() <= 64 * 4096, "the log started over: {} bytes (was {long})", wal());
        let _ = std::fs::remove_dir_all(dir);
    }
}
