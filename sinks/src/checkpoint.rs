//! The store's write-ahead log, checkpointed by a thread of its own.
//!
//! In WAL mode with `synchronous = NORMAL` a commit writes to the log and
//! does not sync; a checkpoint copies the log into the database and syncs
//! it. Left to SQLite, the checkpoint runs inside the commit that fills the
//! log, on the sink process's loop; at 1,000 sinks on a loaded disk a sink
//! process was seen in that sync for seconds, answering no hand-over and
//! sending no heartbeat. Here a thread with its own connection checkpoints
//! the log every [`EVERY`], passively (it never waits for the loop's
//! transactions), so the loop only ever appends to the log. What a process
//! kill leaves is unchanged: a commit is in the log either way.

use std::path::Path;
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{bounded, RecvTimeoutError, Sender};
use rusqlite::Connection;

/// How often the log is checkpointed.
pub const EVERY: Duration = Duration::from_millis(250);

/// The checkpointing thread; dropping it stops it without waiting (a
/// checkpoint under way is left to finish or to die with the process: it
/// is safe either way).
#[derive(Debug)]
pub struct Checkpointer {
    stop: Option<Sender<()>>,
    thread: Option<JoinHandle<u64>>,
}

impl Checkpointer {
    /// Start checkpointing the database at `path` (in WAL mode) every
    /// `every`. Err: no connection or no thread (the caller then leaves
    /// checkpoints to SQLite).
    pub fn spawn(path: &Path, every: Duration) -> Result<Self, String> {
        let db = Connection::open(path).map_err(|e| e.to_string())?;
        db.busy_timeout(Duration::from_secs(5)).map_err(|e| e.to_string())?;
        no_checkpoint_on_close(&db).map_err(|e| e.to_string())?;
        let (stop, stopped) = bounded::<()>(0);
        let thread = std::thread::Builder::new()
            .name("wal-checkpoint".into())
            .spawn(move || {
                let mut done = 0u64;
                while let Err(RecvTimeoutError::Timeout) = stopped.recv_timeout(every) {
                    match db.query_row("PRAGMA wal_checkpoint(PASSIVE)", [], |_| Ok(())) {
                        Ok(()) => done += 1,
                        Err(e) => tracing::warn!("cannot checkpoint the write-ahead log: {e}"),
                    }
                }
                done
            })
            .map_err(|e| e.to_string())?;
        Ok(Checkpointer { stop: Some(stop), thread: Some(thread) })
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

    #[test]
    fn the_log_is_copied_into_the_database_by_the_thread_not_the_writer() {
        let dir = std::env::temp_dir().join(format!("datamule-checkpoint-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.sqlite");
        let db = Connection::open(&path).unwrap();
        db.pragma_update(None, "journal_mode", "WAL").unwrap();
        db.pragma_update(None, "wal_autocheckpoint", 0).unwrap();
        db.execute_batch("CREATE TABLE t (x BLOB)").unwrap();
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
}
