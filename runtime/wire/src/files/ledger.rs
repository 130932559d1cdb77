//! The ledger's database (`ledger.sqlite`, SQLite): its schema, which the
//! ledger (`datamule-ledger`) writes, and readers that never write, for
//! the summary, the supervisor's progress line, the soak's checks, the
//! live map and `datamule ledger`.

use std::path::Path;

use rusqlite::{params, Connection, OpenFlags, OptionalExtension};

/// The tables: `readings` (one row per delivered reading, keyed by
/// (sink, seq), with its payload and MAC) and `counters` (refusals by
/// name).
pub const SCHEMA: &str = "CREATE TABLE IF NOT EXISTS readings (
        sink TEXT NOT NULL, seq INTEGER NOT NULL, produced_at REAL NOT NULL,
        delivered_at REAL NOT NULL, uav TEXT NOT NULL, base TEXT NOT NULL,
        payload BLOB, mac BLOB, PRIMARY KEY (sink, seq));
    CREATE TABLE IF NOT EXISTS counters (name TEXT PRIMARY KEY, value INTEGER NOT NULL);";

/// One row of the `readings` table (its payload's length, not the payload).
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub sink: String,
    pub seq: u64,
    pub produced_at: f64,
    pub delivered_at: f64,
    pub bytes: u64,
}

/// One reading as the ledger holds it, payload included.
#[derive(Debug, Clone, PartialEq)]
pub struct Stored {
    pub row: Row,
    pub uav: String,
    pub base: String,
    pub payload: Vec<u8>,
    pub mac: Vec<u8>,
}

/// Reading `seq` of sink `sink` (its scenario id), if delivered.
pub fn get(db: &Connection, sink: &str, seq: u64) -> Result<Option<Stored>, rusqlite::Error> {
    db.query_row(&format!("{STORED} WHERE sink = ?1 AND seq = ?2"), params![sink, seq as i64], stored).optional()
}

/// Every reading the ledger holds, payload included, one at a time
/// (`datamule ledger verify`); how many.
pub fn each_stored(db: &Connection, mut f: impl FnMut(Stored)) -> Result<u64, rusqlite::Error> {
    let mut q = db.prepare(STORED)?;
    let mut rows = q.query([])?;
    let mut n = 0;
    while let Some(r) = rows.next()? {
        f(stored(r)?);
        n += 1;
    }
    Ok(n)
}

/// The query of a whole reading, [`stored`]'s columns.
const STORED: &str = "SELECT sink, seq, produced_at, delivered_at, uav, base, payload, mac FROM readings";

/// A row of [`STORED`].
fn stored(r: &rusqlite::Row<'_>) -> Result<Stored, rusqlite::Error> {
    let payload: Vec<u8> = r.get::<_, Option<Vec<u8>>>(6)?.unwrap_or_default();
    Ok(Stored {
        row: Row {
            sink: r.get(0)?,
            seq: r.get::<_, i64>(1)? as u64,
            produced_at: r.get(2)?,
            delivered_at: r.get(3)?,
            bytes: payload.len() as u64,
        },
        uav: r.get(4)?,
        base: r.get(5)?,
        payload,
        mac: r.get::<_, Option<Vec<u8>>>(7)?.unwrap_or_default(),
    })
}

/// Open a ledger for reading only (the summary, the soak's checks, the
/// supervisor's progress line): it never takes a write lock.
pub fn open_read_only(path: &Path) -> Result<Connection, rusqlite::Error> {
    Connection::open_with_flags(path, OpenFlags::SQLITE_OPEN_READ_ONLY)
}

/// Every row of the ledger.
pub fn rows(db: &Connection) -> Result<Vec<Row>, rusqlite::Error> {
    let mut q =
        db.prepare("SELECT sink, seq, produced_at, delivered_at, COALESCE(length(payload), 0) FROM readings")?;
    let it = q.query_map([], |r| {
        Ok(Row {
            sink: r.get(0)?,
            seq: r.get::<_, i64>(1)? as u64,
            produced_at: r.get(2)?,
            delivered_at: r.get(3)?,
            bytes: r.get::<_, i64>(4)? as u64,
        })
    })?;
    it.collect()
}

/// How many rows the ledger has.
pub fn row_count(db: &Connection) -> Result<u64, rusqlite::Error> {
    db.query_row("SELECT COUNT(*) FROM readings", [], |r| r.get::<_, i64>(0)).map(|n| n as u64)
}

/// Rows of `sink` delivered after scenario time `after`.
pub fn delivered_after(db: &Connection, sink: &str, after: f64) -> Result<u64, rusqlite::Error> {
    db.query_row("SELECT COUNT(*) FROM readings WHERE sink = ?1 AND delivered_at > ?2", params![sink, after], |r| {
        r.get::<_, i64>(0)
    })
    .map(|n| n as u64)
}

/// A counter of refused readings: `duplicates`, `rejected` or `forged`
/// (0 if none).
pub fn counter(db: &Connection, name: &str) -> u64 {
    db.query_row("SELECT value FROM counters WHERE name = ?1", [name], |r| r.get::<_, i64>(0)).unwrap_or(0) as u64
}
