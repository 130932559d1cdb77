//! The durable buffer of one sink process (SQLite in the run directory):
//! every reading a hosted sink produced and the ledger's watermark has not
//! passed yet, the overflow record, and each sink's counters. Production is
//! a function of scenario time (reading n of a sink is produced at n / rate
//! minutes), so a restarted process first produces what came due while it
//! was down. Readers for the summary and the soak are here too, so the
//! schema is written down once.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use datamule_wire::abi::Reading;
use rusqlite::{params, Connection, OpenFlags};

/// One hosted sink's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counters {
    pub produced: u64,
    pub dropped: u64,
    pub last_collected_at: f64,
    pub last_collected_by: i32,
}

/// The durable buffer of one sink process.
#[derive(Debug)]
pub struct SinkStore {
    db: Connection,
    pub capacity: usize,
    pub counters: HashMap<u32, Counters>,
}

impl SinkStore {
    /// Open the store and load the counters of `sinks`.
    pub fn open(path: &Path, sinks: &[u32], capacity: usize) -> Result<Self, rusqlite::Error> {
        let db = Connection::open(path)?;
        db.pragma_update(None, "journal_mode", "WAL")?;
        db.pragma_update(None, "synchronous", "NORMAL")?;
        db.execute_batch(
            "CREATE TABLE IF NOT EXISTS buffer (sink INTEGER NOT NULL, seq INTEGER NOT NULL,
                 produced_at REAL NOT NULL, bytes INTEGER NOT NULL, handed_at REAL,
                 PRIMARY KEY (sink, seq));
             CREATE TABLE IF NOT EXISTS counters (sink INTEGER PRIMARY KEY, produced INTEGER NOT NULL,
                 dropped INTEGER NOT NULL, last_collected_at REAL NOT NULL, last_collected_by INTEGER NOT NULL);
             CREATE TABLE IF NOT EXISTS dropped (sink INTEGER NOT NULL, seq INTEGER NOT NULL, PRIMARY KEY (sink, seq));",
        )?;
        let mut counters = HashMap::new();
        for &s in sinks {
            db.execute("INSERT OR IGNORE INTO counters VALUES (?1, 0, 0, -1.0, -1)", params![s])?;
            let c = db.query_row(
                "SELECT produced, dropped, last_collected_at, last_collected_by FROM counters WHERE sink = ?1",
                params![s],
                |r| {
                    Ok(Counters {
                        produced: r.get(0)?,
                        dropped: r.get(1)?,
                        last_collected_at: r.get(2)?,
                        last_collected_by: r.get(3)?,
                    })
                },
            )?;
            counters.insert(s, c);
        }
        Ok(SinkStore { db, capacity, counters })
    }

    /// Produce every reading of `sink` due by `now` (reading n at n / rate).
    /// Returns how many were produced.
    pub fn produce(&mut self, sink: u32, now: f64, rate: f64, bytes: u32) -> Result<u64, rusqlite::Error> {
        self.produce_all(&[sink], now, rate, bytes)
    }

    /// Produce what is due for each of `sinks`, in one transaction (one
    /// commit per tick for a process's sinks, not one per sink: a UAV's
    /// hand-over request waits behind the tick). Returns how many were
    /// produced.
    pub fn produce_all(&mut self, sinks: &[u32], now: f64, rate: f64, bytes: u32) -> Result<u64, rusqlite::Error> {
        let due = (now * rate).floor().max(0.0) as u64;
        let todo: Vec<(u32, Counters)> = sinks
            .iter()
            .map(|&s| (s, self.counters.get(&s).copied().unwrap_or_default()))
            .filter(|(_, c)| due > c.produced)
            .collect();
        if todo.is_empty() {
            return Ok(0);
        }
        let tx = self.db.unchecked_transaction()?;
        let mut done = Vec::with_capacity(todo.len());
        {
            let mut ins = tx.prepare_cached("INSERT OR IGNORE INTO buffer VALUES (?1, ?2, ?3, ?4, NULL)")?;
            for &(sink, c) in &todo {
                let mut dropped = c.dropped;
                for seq in c.produced + 1..=due {
                    ins.execute(params![sink, seq as i64, seq as f64 / rate, bytes])?;
                }
                let held: i64 =
                    tx.query_row("SELECT COUNT(*) FROM buffer WHERE sink = ?1", params![sink], |r| r.get(0))?;
                let over = held - self.capacity as i64;
                if over > 0 {
                    tx.execute(
                        "INSERT OR IGNORE INTO dropped SELECT sink, seq FROM buffer WHERE sink = ?1 ORDER BY seq LIMIT ?2",
                        params![sink, over],
                    )?;
                    tx.execute(
                        "DELETE FROM buffer WHERE sink = ?1 AND seq IN (SELECT seq FROM buffer WHERE sink = ?1 ORDER BY seq LIMIT ?2)",
                        params![sink, over],
                    )?;
                    dropped += over as u64;
                }
                tx.execute(
                    "UPDATE counters SET produced = ?2, dropped = ?3 WHERE sink = ?1",
                    params![sink, due as i64, dropped as i64],
                )?;
                done.push((sink, due - c.produced, dropped));
            }
        }
        tx.commit()?;
        let mut made = 0;
        for (sink, n, dropped) in done {
            let entry = self.counters.entry(sink).or_default();
            entry.produced = due;
            entry.dropped = dropped;
            made += n;
        }
        Ok(made)
    }

    /// Free readings at or below each (sink, watermark), in one transaction.
    pub fn release_all(&mut self, marks: &[(u32, u64)]) -> Result<usize, rusqlite::Error> {
        if marks.is_empty() {
            return Ok(0);
        }
        let tx = self.db.unchecked_transaction()?;
        let mut freed = 0;
        {
            let mut del = tx.prepare_cached("DELETE FROM buffer WHERE sink = ?1 AND seq <= ?2")?;
            for &(sink, upto) in marks {
                freed += del.execute(params![sink, upto as i64])?;
            }
        }
        tx.commit()?;
        Ok(freed)
    }

    /// Hand readings to a UAV: those never handed, or handed longer ago
    /// than the lease; at most `max_bytes` and `limit` of them.
    pub fn hand_over(
        &mut self,
        sink: u32,
        uav: u32,
        now: f64,
        lease: f64,
        max_bytes: u64,
        limit: usize,
    ) -> Result<Vec<Reading>, rusqlite::Error> {
        let tx = self.db.unchecked_transaction()?;
        let mut out = Vec::new();
        {
            let mut q = tx.prepare_cached(
                "SELECT seq, produced_at, bytes FROM buffer WHERE sink = ?1 AND (handed_at IS NULL OR handed_at < ?2)
                 ORDER BY seq LIMIT ?3",
            )?;
            let rows = q.query_map(params![sink, now - lease, limit as i64], |r| {
                Ok(Reading {
                    sink,
                    seq: r.get::<_, i64>(0)? as u64,
                    produced_at: r.get(1)?,
                    bytes: r.get(2)?,
                    _reserved: 0,
                })
            })?;
            let mut total = 0u64;
            for r in rows {
                let r = r?;
                if total + r.bytes as u64 > max_bytes {
                    break;
                }
                total += r.bytes as u64;
                out.push(r);
            }
            let mut upd = tx.prepare_cached("UPDATE buffer SET handed_at = ?3 WHERE sink = ?1 AND seq = ?2")?;
            for r in &out {
                upd.execute(params![sink, r.seq as i64, now])?;
            }
            tx.execute(
                "UPDATE counters SET last_collected_at = ?2, last_collected_by = ?3 WHERE sink = ?1",
                params![sink, now, uav],
            )?;
        }
        tx.commit()?;
        let c = self.counters.entry(sink).or_default();
        c.last_collected_at = now;
        c.last_collected_by = uav as i32;
        Ok(out)
    }

    /// (pending not yet handed out, their bytes, held in all, oldest pending time).
    pub fn pending(&self, sink: u32, now: f64, lease: f64) -> Result<(u32, u64, u64, f64), rusqlite::Error> {
        let (n, bytes, oldest): (i64, i64, Option<f64>) = self.db.query_row(
            "SELECT COUNT(*), COALESCE(SUM(bytes), 0), MIN(produced_at) FROM buffer
             WHERE sink = ?1 AND (handed_at IS NULL OR handed_at < ?2)",
            params![sink, now - lease],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
        )?;
        let held: i64 =
            self.db.query_row("SELECT COUNT(*) FROM buffer WHERE sink = ?1", params![sink], |r| r.get(0))?;
        Ok((n as u32, bytes as u64, held as u64, oldest.unwrap_or(f64::NAN)))
    }
}

/// What a sink process's store holds for one sink, read by the summary
/// and the soak's checks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Held {
    pub produced: u64,
    pub buffered: HashSet<u64>,
    pub dropped: HashSet<u64>,
}

/// Read a store without writing to it: every sink's counters and the
/// sequence numbers buffered and dropped, in one read transaction (a
/// reading freed meanwhile by a watermark is then consistently absent).
pub fn read_held(path: &Path) -> Result<HashMap<u32, Held>, rusqlite::Error> {
    let db = Connection::open_with_flags(path, OpenFlags::SQLITE_OPEN_READ_ONLY)?;
    let tx = db.unchecked_transaction()?;
    let mut out: HashMap<u32, Held> = HashMap::new();
    {
        let mut q = tx.prepare("SELECT sink, produced FROM counters")?;
        for row in q.query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?)))? {
            let (s, n) = row?;
            out.entry(s as u32).or_default().produced = n as u64;
        }
        for table in ["buffer", "dropped"] {
            let mut q = tx.prepare(&format!("SELECT sink, seq FROM {table}"))?;
            for row in q.query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?)))? {
                let (s, seq) = row?;
                let held = out.entry(s as u32).or_default();
                let set = if table == "buffer" { &mut held.buffered } else { &mut held.dropped };
                set.insert(seq as u64);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A directory of its own and the path of a database not there yet.
    fn fresh_db(name: &str) -> (std::path::PathBuf, std::path::PathBuf) {
        let dir = std::env::temp_dir().join(format!("datamule-sink-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.sqlite");
        let _ = std::fs::remove_file(&path);
        (dir, path)
    }

    #[test]
    fn a_tick_produces_and_releases_for_every_sink_in_one_go() {
        let (dir, path) = fresh_db("tick");
        let mut st = SinkStore::open(&path, &[1, 2, 3], 5).unwrap();
        // Sink 2 is ahead (a hand-over produced for it alone).
        assert_eq!(st.produce(2, 1.0, 2.0, 10).unwrap(), 2);
        assert_eq!(st.produce_all(&[1, 2, 3], 2.0, 2.0, 10).unwrap(), 4 + 2 + 4);
        // 4 more each: 8 held > 5, the 3 oldest of each dropped and counted.
        assert_eq!(st.produce_all(&[1, 2, 3], 4.0, 2.0, 10).unwrap(), 12);
        for s in [1, 2, 3] {
            assert_eq!((st.counters[&s].produced, st.counters[&s].dropped), (8, 3), "sink {s}");
        }
        // Held are 4..=8: the watermarks free 4, 5 of sink 1 and 4 of sink 3.
        assert_eq!(st.release_all(&[(1, 5), (3, 4)]).unwrap(), 3);
        for (s, held) in [(1, 3), (2, 5), (3, 4)] {
            assert_eq!(st.pending(s, 4.0, 1.0).unwrap().2, held, "sink {s}");
        }
        drop(st);
        let st = SinkStore::open(&path, &[1, 2, 3], 5).unwrap();
        assert!([1, 2, 3].iter().all(|s| st.counters[s].produced == 8), "durable");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn buffer_produces_hands_over_releases_and_drops_oldest() {
        let (dir, path) = fresh_db("test");
        let mut st = SinkStore::open(&path, &[3], 5).unwrap();
        assert_eq!(st.produce(3, 2.0, 2.0, 10).unwrap(), 4);
        let got = st.hand_over(3, 1, 2.0, 1.0, u64::MAX, 100).unwrap();
        assert_eq!(got.iter().map(|r| r.seq).collect::<Vec<_>>(), vec![1, 2, 3, 4]);
        // Handed and within the lease: not handed again.
        assert!(st.hand_over(3, 2, 2.5, 1.0, u64::MAX, 100).unwrap().is_empty());
        // Past the lease: handed again (the first UAV may be dead).
        assert_eq!(st.hand_over(3, 2, 3.5, 1.0, u64::MAX, 100).unwrap().len(), 4);
        st.release_all(&[(3, 2)]).unwrap();
        // 4 more due: 6 held > 5, the oldest (3) is dropped and counted.
        assert_eq!(st.produce(3, 4.0, 2.0, 10).unwrap(), 4);
        assert_eq!(st.counters[&3].dropped, 1);
        let (_, _, held, _) = st.pending(3, 4.0, 1.0).unwrap();
        assert_eq!(held, 5);
        // Durable: a reopened store has the same counters.
        drop(st);
        let st = SinkStore::open(&path, &[3], 5).unwrap();
        assert_eq!((st.counters[&3].produced, st.counters[&3].dropped), (8, 1));
        drop(st);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
