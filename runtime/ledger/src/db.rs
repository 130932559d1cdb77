//! The ledger's database: the `readings` table (one row per delivered
//! reading, keyed by (sink, seq), with its payload and the MAC it was
//! sealed with at its sink, verified before the row is written) and its
//! counters, and the contiguous
//! delivered prefix per sink that the watermarks publish. The schema and
//! the readers of the summary, the soak and `datamule ledger` are
//! [`datamule_wire::files::ledger`]'s, so they are written down once.
//!
//! SQLite runs in WAL mode with `synchronous = NORMAL`: a commit survives
//! the death of any process; a power failure may lose the last commits.

use std::collections::BTreeSet;

use datamule_abi::uav_to_ledger::{Delivery, DeliveryAck};
use datamule_planner::Problem;
use datamule_wire::files::ledger as ledger_file;
use datamule_wire::seal::Key;
use rusqlite::{params, Connection};

/// Open (or create) the ledger database with its schema.
pub fn open_db(path: &std::path::Path) -> Result<Connection, rusqlite::Error> {
    let db = Connection::open(path)?;
    // Large pages for payloads (a new database only; see the sinks' store).
    db.pragma_update(None, "page_size", 65_536)?;
    db.pragma_update(None, "journal_mode", "WAL")?;
    // A short write-ahead log (64 pages, 4 MiB), as in the sinks' buffers:
    // a stopping ledger checkpoints it within its stop timeout.
    db.pragma_update(None, "wal_autocheckpoint", 64)?;
    db.pragma_update(None, "synchronous", "NORMAL")?;
    db.execute_batch(ledger_file::SCHEMA)?;
    Ok(db)
}

/// Per-sink contiguous delivered prefix.
#[derive(Debug, Default)]
pub struct Mark {
    pub upto: u64,
    above: BTreeSet<u64>,
}

impl Mark {
    pub fn add(&mut self, seq: u64) {
        if seq <= self.upto {
            return;
        }
        self.above.insert(seq);
        while self.above.remove(&(self.upto + 1)) {
            self.upto += 1;
        }
    }
}

/// A delivery copied out of shared memory: its header and payload slice.
pub type Copied = (Delivery, Vec<u8>);

/// What one delivery came to: its ack and the (sink, seq) newly stored.
pub type Answer = (DeliveryAck, Vec<(usize, u64)>);

/// Commit deliveries (each copied out of shared memory) in one
/// transaction; returns each one's ack and the (sink, seq) it newly
/// stored. A reading is stored only if its MAC verifies under `key`; one
/// delivered twice (in two deliveries, even of one transaction) is a
/// duplicate the second time if it is the stored one byte for byte (time,
/// payload, MAC), and forged otherwise: two readings under one (sink, seq)
/// that both verify mean the key has leaked, and the stored one is in
/// doubt, so it is also counted as a conflict (`counters.conflicts`),
/// which the summary raises.
pub fn commit_all(
    db: &Connection,
    p: &Problem,
    key: &Key,
    deliveries: &[Copied],
    now: f64,
) -> Result<Vec<Answer>, rusqlite::Error> {
    let tx = db.unchecked_transaction()?;
    let mut out = Vec::with_capacity(deliveries.len());
    {
        let mut ins = tx.prepare_cached(
            "INSERT OR IGNORE INTO readings (sink, seq, produced_at, delivered_at, uav, base, payload, mac)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
        )?;
        let mut stored_row =
            tx.prepare_cached("SELECT produced_at, payload, mac FROM readings WHERE sink = ?1 AND seq = ?2")?;
        let mut total = DeliveryAck::default();
        let mut conflicts = 0u32;
        for (d, slice) in deliveries {
            let stored = store(&mut ins, &mut stored_row, p, key, d, slice, now, &mut conflicts)?;
            total.duplicates += stored.0.duplicates;
            total.rejected += stored.0.rejected;
            total.forged += stored.0.forged;
            out.push(stored);
        }
        let counts = [
            ("duplicates", total.duplicates),
            ("rejected", total.rejected),
            ("forged", total.forged),
            ("conflicts", conflicts),
        ];
        for (name, v) in counts {
            if v > 0 {
                tx.execute(
                    "INSERT INTO counters (name, value) VALUES (?1, ?2) ON CONFLICT(name) DO UPDATE SET value = value + ?2",
                    params![name, v],
                )?;
            }
        }
    }
    tx.commit()?;
    Ok(out)
}

/// Store one delivery's readings with `ins` (inside the caller's
/// transaction); a repeat is compared with its row (`stored_row`), and one
/// that differs is counted in `conflicts`.
#[allow(clippy::too_many_arguments)]
fn store(
    ins: &mut rusqlite::CachedStatement<'_>,
    stored_row: &mut rusqlite::CachedStatement<'_>,
    p: &Problem,
    key: &Key,
    d: &Delivery,
    slice: &[u8],
    now: f64,
    conflicts: &mut u32,
) -> Result<Answer, rusqlite::Error> {
    let uav = p.uavs.get(d.uav as usize).map_or("?", |u| u.id.as_str());
    let base = p.bases.get(d.base as usize).map_or("?", |b| b.id.as_str());
    let mut ack = DeliveryAck::default();
    let mut stored = Vec::new();
    let n = (d.count as usize).min(d.readings.len());
    for r in &d.readings[..n] {
        let Some(sink) = p.sinks.get(r.sink as usize) else {
            ack.rejected += 1;
            continue;
        };
        // Nothing is produced in the future: sinks and ledger share the
        // run's clock.
        let from_the_future = r.produced_at > now + 1e-6;
        let payload = r.payload_in(slice);
        if r.seq == 0 || !r.produced_at.is_finite() || from_the_future || d.uav as usize >= p.uavs.len() {
            ack.rejected += 1;
            continue;
        }
        // A payload outside the message (truncated) is malformed.
        let Some(payload) = payload else {
            ack.rejected += 1;
            continue;
        };
        if !key.verify(&sink.id, r.seq, r.produced_at, payload, &r.mac) {
            ack.forged += 1;
            continue;
        }
        let row = params![sink.id, r.seq as i64, r.produced_at, now, uav, base, payload, &r.mac[..]];
        if ins.execute(row)? == 1 {
            ack.accepted += 1;
            stored.push((r.sink as usize, r.seq));
            continue;
        }
        let (at, held, mac): (f64, Option<Vec<u8>>, Option<Vec<u8>>) =
            stored_row.query_row(params![sink.id, r.seq as i64], |row| Ok((row.get(0)?, row.get(1)?, row.get(2)?)))?;
        let same = at.to_bits() == r.produced_at.to_bits()
            && held.as_deref().unwrap_or_default() == payload
            && mac.as_deref() == Some(&r.mac[..]);
        if same {
            ack.duplicates += 1;
        } else {
            tracing::warn!(sink = %sink.id, seq = r.seq, "a repeat that differs from the stored reading: counted as forged");
            ack.forged += 1;
            *conflicts += 1;
        }
    }
    Ok((ack, stored))
}

/// The delivered prefix of every sink, from the table (a restarted ledger
/// starts from it).
pub fn marks(db: &Connection, p: &Problem) -> Result<Vec<Mark>, rusqlite::Error> {
    let sink_index: std::collections::HashMap<&str, usize> =
        p.sinks.iter().enumerate().map(|(i, s)| (s.id.as_str(), i)).collect();
    let mut marks: Vec<Mark> = (0..p.sinks.len()).map(|_| Mark::default()).collect();
    let mut stmt = db.prepare("SELECT sink, seq FROM readings ORDER BY sink, seq")?;
    let rows = stmt.query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, u64>(1)?)))?;
    for row in rows {
        let (sink, seq) = row?;
        if let Some(&i) = sink_index.get(sink.as_str()) {
            marks[i].add(seq);
        }
    }
    Ok(marks)
}

#[cfg(test)]
mod tests {
    use super::*;
    use datamule_wire::files::ledger::counter;

    #[test]
    fn watermark_is_the_contiguous_prefix() {
        let mut m = Mark::default();
        for s in [2, 3, 5] {
            m.add(s);
        }
        assert_eq!(m.upto, 0);
        m.add(1);
        assert_eq!(m.upto, 3);
        m.add(4);
        assert_eq!(m.upto, 5);
        m.add(2);
        assert_eq!(m.upto, 5);
    }

    /// What the rogue's deliveries tried before the ledger refused
    /// strangers outright: a reading sealed with the run's key is stored
    /// once; forged, altered, truncated and replayed copies of it are
    /// refused and counted, in the database on disk.
    #[test]
    fn only_readings_sealed_with_the_key_are_stored() {
        use datamule_abi::Reading;
        let path = std::env::temp_dir().join(format!("datamule-ledger-mac-{}.sqlite", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let db = open_db(&path).unwrap();
        let scenario = datamule_planner::Scenario::default_scenario();
        let p = &scenario.problem;
        let key = Key::from_bytes([7; 32]);
        let sink = &p.sinks[0].id;
        let payload = b"reading".to_vec();
        let good = Reading {
            sink: 0,
            seq: 1,
            bytes: 7,
            produced_at: 1.0,
            mac: key.mac(sink, 1, 1.0, &payload),
            ..Reading::default()
        };
        let one = |r: Reading, slice: &[u8]| {
            let mut d = Delivery { count: 1, ..Delivery::default() };
            d.readings[0] = r;
            commit_all(&db, p, &key, &[(d, slice.to_vec())], 2.0).unwrap()[0].0
        };
        let mut flipped = payload.clone();
        flipped[0] ^= 1;
        let a = one(good, &payload);
        assert_eq!((a.accepted, a.forged), (1, 0));
        assert_eq!(one(good, &payload).duplicates, 1, "a replay");
        assert_eq!(one(good, &flipped).forged, 1, "a flipped bit");
        assert_eq!(one(Reading { seq: 2, ..good }, &payload).forged, 1, "another seq under the same MAC");
        assert_eq!(one(Reading { mac: [0xAB; 32], ..good }, &payload).forged, 1, "a made-up MAC");
        assert_eq!(one(Reading { bytes: 8, ..good }, &payload).rejected, 1, "truncated");
        assert_eq!(counter(&db, "forged"), 3);
        assert_eq!(counter(&db, "duplicates"), 1);
        assert_eq!(counter(&db, "rejected"), 1);
        // Three deliveries in one transaction: each gets its own ack, and
        // the reading in the second and third is stored once.
        let second = Reading { seq: 2, mac: key.mac(sink, 2, 1.0, &payload), ..good };
        let delivery = |r: Reading| {
            let mut d = Delivery { count: 1, ..Delivery::default() };
            d.readings[0] = r;
            (d, payload.clone())
        };
        let acks = commit_all(&db, p, &key, &[delivery(good), delivery(second), delivery(second)], 2.0).unwrap();
        let verdicts: Vec<(u32, u32)> = acks.iter().map(|(a, _)| (a.accepted, a.duplicates)).collect();
        assert_eq!(verdicts, vec![(0, 1), (1, 0), (0, 1)]);
        assert_eq!(acks[1].1, vec![(0, 2)], "what the second stored");
        assert_eq!(counter(&db, "duplicates"), 3);
        let rows: i64 = db.query_row("SELECT COUNT(*) FROM readings", [], |r| r.get(0)).unwrap();
        assert_eq!(rows, 2);
        // Sealed with the key, but not the stored reading: a forgery by
        // someone who has the key, not a duplicate.
        let other = b"another".to_vec();
        let twin = Reading { mac: key.mac(sink, 1, 1.0, &other), ..good };
        let a = one(twin, &other);
        assert_eq!((a.accepted, a.duplicates, a.forged), (0, 0, 1));
        let later = Reading { produced_at: 1.5, mac: key.mac(sink, 1, 1.5, &payload), ..good };
        assert_eq!(one(later, &payload).forged, 1, "the same bytes at another time");
        assert_eq!((counter(&db, "conflicts"), counter(&db, "forged")), (2, 5));
        assert_eq!(one(good, &payload).duplicates, 1, "the stored one is still a duplicate");
        drop(db);
        let _ = std::fs::remove_file(&path);
    }
}
