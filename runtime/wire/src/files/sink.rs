//! A sink process's buffer (`sink-K.sqlite`, SQLite): its schema, which
//! the sink's store (`datamule-sinks`) writes, and a reader that never
//! writes, for the summary and the soak's checks.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use rusqlite::{Connection, OpenFlags};

/// The tables: `buffer` (a reading held: its metadata, when handed, MAC),
/// `payloads` (apart: marking a reading handed must not rewrite it),
/// `counters` (per sink) and `dropped` (the overflow record).
pub const SCHEMA: &str = "CREATE TABLE IF NOT EXISTS buffer (sink INTEGER NOT NULL, seq INTEGER NOT NULL,
        produced_at REAL NOT NULL, bytes INTEGER NOT NULL, handed_at REAL,
        mac BLOB NOT NULL, PRIMARY KEY (sink, seq));
    -- Payloads apart: marking a reading handed must not rewrite it.
    CREATE TABLE IF NOT EXISTS payloads (sink INTEGER NOT NULL, seq INTEGER NOT NULL,
        payload BLOB NOT NULL, PRIMARY KEY (sink, seq));
    CREATE TRIGGER IF NOT EXISTS free_payload AFTER DELETE ON buffer BEGIN
        DELETE FROM payloads WHERE sink = old.sink AND seq = old.seq; END;
    CREATE TABLE IF NOT EXISTS counters (sink INTEGER PRIMARY KEY, produced INTEGER NOT NULL,
        dropped INTEGER NOT NULL, last_collected_at REAL NOT NULL, last_collected_by INTEGER NOT NULL,
        produced_bytes INTEGER NOT NULL, dropped_bytes INTEGER NOT NULL,
        handed INTEGER NOT NULL, handed_staged INTEGER NOT NULL);
    CREATE TABLE IF NOT EXISTS dropped (sink INTEGER NOT NULL, seq INTEGER NOT NULL, bytes INTEGER NOT NULL,
        PRIMARY KEY (sink, seq));";

/// What a sink process's store holds for one sink, read by the summary
/// and the soak's checks.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Held {
    pub produced: u64,
    pub buffered: HashSet<u64>,
    pub dropped: HashSet<u64>,
    /// Payload bytes produced, and of each reading buffered and dropped.
    pub produced_bytes: u64,
    pub buffered_bytes: HashMap<u64, u64>,
    pub dropped_bytes: HashMap<u64, u64>,
    /// Readings handed over (each time: a reading handed again after its
    /// lease counts again), and those of them handed as staged samples.
    pub handed: u64,
    pub handed_staged: u64,
}

/// Read a store without writing to it: every sink's counters and the
/// sequence numbers buffered and dropped, in one read transaction (a
/// reading freed meanwhile by a watermark is then consistently absent).
pub fn read_held(path: &Path) -> Result<HashMap<u32, Held>, rusqlite::Error> {
    let db = Connection::open_with_flags(path, OpenFlags::SQLITE_OPEN_READ_ONLY)?;
    let tx = db.unchecked_transaction()?;
    let mut out: HashMap<u32, Held> = HashMap::new();
    {
        let mut q = tx.prepare("SELECT sink, produced, produced_bytes, handed, handed_staged FROM counters")?;
        let int = |r: &rusqlite::Row<'_>, i| r.get::<_, i64>(i).map(|v| v as u64);
        for row in q.query_map([], |r| Ok([int(r, 0)?, int(r, 1)?, int(r, 2)?, int(r, 3)?, int(r, 4)?]))? {
            let [s, n, b, handed, staged] = row?;
            let held = out.entry(s as u32).or_default();
            held.produced = n;
            held.produced_bytes = b;
            held.handed = handed;
            held.handed_staged = staged;
        }
        for table in ["buffer", "dropped"] {
            let mut q = tx.prepare(&format!("SELECT sink, seq, bytes FROM {table}"))?;
            for row in q.query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?, r.get::<_, i64>(2)?)))? {
                let (s, seq, bytes) = row?;
                let held = out.entry(s as u32).or_default();
                let (set, sizes) = if table == "buffer" {
                    (&mut held.buffered, &mut held.buffered_bytes)
                } else {
                    (&mut held.dropped, &mut held.dropped_bytes)
                };
                set.insert(seq as u64);
                sizes.insert(seq as u64, bytes as u64);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_buffer_is_read_per_sink_with_its_counters_held_and_dropped() {
        let dir = std::env::temp_dir().join(format!("datamule-sinkfile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sink-0.sqlite");
        let _ = std::fs::remove_file(&path);
        let db = Connection::open(&path).unwrap();
        db.execute_batch(SCHEMA).unwrap();
        db.execute_batch(
            "INSERT INTO counters VALUES (3, 5, 1, 0.0, -1, 500, 100, 4, 1), (4, 0, 0, 0.0, -1, 0, 0, 0, 0);
             INSERT INTO buffer VALUES (3, 4, 1.0, 100, NULL, x'00'), (3, 5, 2.0, 100, 2.5, x'00');
             INSERT INTO dropped VALUES (3, 1, 100);",
        )
        .unwrap();
        drop(db);
        let held = read_held(&path).unwrap();
        let h = &held[&3];
        assert_eq!((h.produced, h.produced_bytes, h.handed, h.handed_staged), (5, 500, 4, 1));
        assert_eq!(h.buffered, HashSet::from([4, 5]));
        assert_eq!(h.dropped, HashSet::from([1]));
        assert_eq!((h.buffered_bytes[&5], h.dropped_bytes[&1]), (100, 100));
        assert_eq!(held[&4], Held::default(), "a sink with nothing yet is there, empty");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
