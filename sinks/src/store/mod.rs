//! The durable buffer of one sink process (SQLite in the run directory):
//! every reading a hosted sink produced and has not both handed over and
//! seen passed by the ledger's watermark, payload and MAC included; the
//! overflow record; and each sink's counters. Production is a function of
//! scenario time (reading n of a sink is produced at n / rate minutes,
//! its payload by [`seal::generate_payload`], sealed with the run's key),
//! so a restarted process first produces what came due while it was down.
//! The schema, and the reader the summary and the soak use, are
//! [`datamule_wire::files::sink`]'s, so they are written down once.

use std::collections::{BTreeMap, HashMap};
use std::mem::MaybeUninit;
use std::path::Path;

use datamule_abi::{starts_new_message, Reading, MAC_LEN};
use datamule_wire::files::sink as sink_file;
use datamule_wire::seal::{self, Key};

use crate::checkpoint::{self, Checkpointer};
use rusqlite::{params, Connection, MAIN_DB};

/// A hosted sink: its scenario id (sealed into each MAC) and the payload
/// size of its readings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Hosted {
    pub index: u32,
    pub id: String,
    pub reading_bytes: u32,
}

/// Pages of write-ahead log before SQLite checkpoints it (64 KiB each).
pub const WAL_PAGES: i64 = 64;

/// How a hand-over is cut into messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchLimits {
    /// Readings per message.
    pub readings: usize,
    /// Payload bytes per message (a reading larger than this gets one of
    /// its own; the configuration keeps readings within it).
    pub bytes: u64,
    /// Messages per hand-over.
    pub batches: usize,
}

/// A reading handed over: its metadata (offset still 0); its payload is
/// in the buffer ([`SinkStore::read_payload`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Handed {
    pub reading: Reading,
}

/// One hosted sink's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Counters {
    pub produced: u64,
    pub dropped: u64,
    pub last_collected_at: f64,
    pub last_collected_by: i32,
    /// Payload bytes produced and dropped.
    pub produced_bytes: u64,
    pub dropped_bytes: u64,
}

/// A buffered reading as the store keeps it in memory beside its row.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Entry {
    produced_at: f64,
    bytes: u64,
    handed_at: Option<f64>,
    mac: [u8; MAC_LEN],
}

/// The durable buffer of one sink process.
///
/// Beside the database it keeps each hosted sink's buffered readings in
/// memory (seq, time, size, when handed, MAC), loaded when it opens and changed
/// only after the transaction that changes the rows commits: counting a
/// sink's readings and what is pending (every tick and every readiness)
/// used to be SQL aggregates over the sink's rows, and at 1,000 sinks a
/// UAV's hand-over request waited behind them. A hand-over is chosen from
/// memory too: a query for it cost a staged 4 MiB hand-over most of its
/// time (`datamule bench --only handover`).
#[derive(Debug)]
pub struct SinkStore {
    /// Checkpoints `db`'s log; neither connection checkpoints on close.
    checkpointer: Option<Checkpointer>,
    db: Connection,
    key: Key,
    hosted: HashMap<u32, Hosted>,
    /// Readings one sink's buffer holds at most.
    pub capacity: usize,
    /// Payload bytes one sink's buffer holds at most ([`SinkStore::with_max_bytes`]).
    pub max_bytes: u64,
    /// Readings were freed or dropped since the last [`SinkStore::reclaim`]
    /// that left no free page: there may be pages to give back.
    reclaimable: bool,
    pub counters: HashMap<u32, Counters>,
    buffered: HashMap<u32, BTreeMap<u64, Entry>>,
}

impl SinkStore {
    /// Open the store and load the counters of the `hosted` sinks; `key`
    /// seals what they produce.
    pub fn open(path: &Path, hosted: &[Hosted], capacity: usize, key: Key) -> Result<Self, rusqlite::Error> {
        let db = Connection::open(path)?;
        // Large pages: a payload is read and written in 64 KiB pages, not
        // 4 KiB ones (takes effect in a new database only).
        db.pragma_update(None, "page_size", 65_536)?;
        // The pages of freed readings go back to the file system
        // ([`SinkStore::reclaim`]), so the file shrinks as the buffer does
        // (a new database only, like the page size).
        db.pragma_update(None, "auto_vacuum", "INCREMENTAL")?;
        db.pragma_update(None, "journal_mode", "WAL")?;
        db.pragma_update(None, "synchronous", "NORMAL")?;
        // The write-ahead log is checkpointed by a thread of its own
        // ([`crate::checkpoint`]), so the loop never waits for a sync, and
        // closing leaves the log for the next connection. If no thread can
        // start, SQLite checkpoints at a short log (4 MiB of pages), which
        // closing checkpoints too (with payloads a default one, 64 MiB at
        // this page size, made a stopping sink overrun its stop timeout).
        let checkpointer = match Checkpointer::spawn(path, checkpoint::EVERY) {
            Ok(c) => {
                db.pragma_update(None, "wal_autocheckpoint", 0)?;
                // A log that starts over is cut back to this.
                db.pragma_update(None, "journal_size_limit", checkpoint::LOG_LIMIT_BYTES)?;
                checkpoint::no_checkpoint_on_close(&db)?;
                Some(c)
            }
            Err(e) => {
                tracing::warn!("no checkpointing thread ({e}); SQLite checkpoints on the loop");
                db.pragma_update(None, "wal_autocheckpoint", WAL_PAGES)?;
                None
            }
        };
        db.execute_batch(sink_file::SCHEMA)?;
        let mut counters = HashMap::new();
        for h in hosted {
            let s = h.index;
            db.execute("INSERT OR IGNORE INTO counters VALUES (?1, 0, 0, -1.0, -1, 0, 0, 0, 0)", params![s])?;
            let c = db.query_row(
                "SELECT produced, dropped, last_collected_at, last_collected_by, produced_bytes, dropped_bytes
                 FROM counters WHERE sink = ?1",
                params![s],
                |r| {
                    Ok(Counters {
                        produced: r.get(0)?,
                        dropped: r.get(1)?,
                        last_collected_at: r.get(2)?,
                        last_collected_by: r.get(3)?,
                        produced_bytes: r.get(4)?,
                        dropped_bytes: r.get(5)?,
                    })
                },
            )?;
            counters.insert(s, c);
        }
        let mut buffered: HashMap<u32, BTreeMap<u64, Entry>> =
            hosted.iter().map(|h| (h.index, BTreeMap::new())).collect();
        {
            let mut q = db.prepare("SELECT sink, seq, produced_at, bytes, handed_at, mac FROM buffer")?;
            let rows = q.query_map([], |r| {
                let mut entry = Entry {
                    produced_at: r.get(2)?,
                    bytes: r.get::<_, i64>(3)? as u64,
                    handed_at: r.get(4)?,
                    mac: [0; MAC_LEN],
                };
                let mac: Vec<u8> = r.get(5)?;
                if mac.len() == MAC_LEN {
                    entry.mac.copy_from_slice(&mac);
                }
                Ok((r.get::<_, u32>(0)?, r.get::<_, i64>(1)? as u64, entry))
            })?;
            for row in rows {
                let (sink, seq, entry) = row?;
                if let Some(b) = buffered.get_mut(&sink) {
                    b.insert(seq, entry);
                }
            }
        }
        let hosted = hosted.iter().map(|h| (h.index, h.clone())).collect();
        Ok(SinkStore {
            checkpointer,
            db,
            key,
            hosted,
            capacity,
            max_bytes: u64::MAX,
            reclaimable: true,
            counters,
            buffered,
        })
    }

    /// At the loop's tick: finish the log's checkpoint if the thread found
    /// it long, so it starts over ([`Checkpointer::finish_if_asked`]).
    pub fn finish_checkpoint(&self) -> bool {
        self.checkpointer.as_ref().is_some_and(|c| c.finish_if_asked(&self.db))
    }

    /// Produce every reading of `sink` due by `now` (reading n at n / rate).
    /// Returns how many were produced.
    pub fn produce(&mut self, sink: u32, now: f64, rate: f64) -> Result<u64, rusqlite::Error> {
        self.produce_all(&[sink], now, rate)
    }

    /// Produce what is due for each of `sinks`, in one transaction (one
    /// commit per tick for a process's sinks, not one per sink: a UAV's
    /// hand-over request waits behind the tick). Returns how many were
    /// produced.
    pub fn produce_all(&mut self, sinks: &[u32], now: f64, rate: f64) -> Result<u64, rusqlite::Error> {
        self.produce_staged(sinks, now, rate, &mut |_, _| None::<()>).map(|(made, _)| made)
    }

    /// [`SinkStore::produce_all`], offering each new reading and its
    /// payload to `stage` (which may copy it, [`crate::stage`]); returns
    /// what `stage` made of the readings committed.
    pub fn produce_staged<T>(
        &mut self,
        sinks: &[u32],
        now: f64,
        rate: f64,
        stage: &mut impl FnMut(&Reading, &[u8]) -> Option<T>,
    ) -> Result<(u64, Vec<T>), rusqlite::Error> {
        let due = (now * rate).floor().max(0.0) as u64;
        let todo: Vec<(u32, Counters)> = sinks
            .iter()
            .map(|&s| (s, self.counters.get(&s).copied().unwrap_or_default()))
            .filter(|(_, c)| due > c.produced)
            .collect();
        if todo.is_empty() {
            return Ok((0, Vec::new()));
        }
        let tx = self.db.unchecked_transaction()?;
        let mut done = Vec::with_capacity(todo.len());
        let mut staged = Vec::new();
        // Rows inserted, and how many of the oldest each sink dropped:
        // applied to the memory once committed.
        let mut inserted = Vec::new();
        let mut dropped = Vec::new();
        let mut payload = Vec::new();
        {
            let mut ins = tx.prepare_cached("INSERT OR IGNORE INTO buffer VALUES (?1, ?2, ?3, ?4, NULL, ?5)")?;
            let mut put = tx.prepare_cached("INSERT OR IGNORE INTO payloads VALUES (?1, ?2, ?3)")?;
            for &(sink, mut c) in &todo {
                let Some(h) = self.hosted.get(&sink) else { continue };
                let first_new = inserted.len();
                for seq in c.produced + 1..=due {
                    let at = seq as f64 / rate;
                    payload.resize(h.reading_bytes as usize, 0);
                    seal::generate_payload(&h.id, seq, &mut payload);
                    let mac = self.key.mac(&h.id, seq, at, &payload);
                    if ins.execute(params![sink, seq as i64, at, payload.len() as i64, &mac[..]])? == 1 {
                        let entry = Entry { produced_at: at, bytes: payload.len() as u64, handed_at: None, mac };
                        inserted.push((sink, seq, entry));
                        let r = Reading { sink, seq, produced_at: at, bytes: payload.len() as u32, mac, offset: 0 };
                        staged.extend(stage(&r, &payload));
                    }
                    put.execute(params![sink, seq as i64, &payload[..]])?;
                    c.produced_bytes += payload.len() as u64;
                }
                let mine = self.buffered.get(&sink);
                let new = &inserted[first_new..];
                let held = mine.map_or(0, BTreeMap::len) + new.len();
                // A sink's readings have one size: its bytes bound is a
                // count too (at least one reading).
                let by_bytes = (self.max_bytes / u64::from(h.reading_bytes.max(1))).max(1);
                let room = self.capacity.min(usize::try_from(by_bytes).unwrap_or(usize::MAX));
                let over = held as i64 - room as i64;
                if over > 0 {
                    // The oldest `over`: those buffered first, then the new.
                    let older = mine.into_iter().flat_map(|b| b.values().map(|e| e.bytes));
                    let newer = new.iter().map(|(_, _, e)| e.bytes);
                    let bytes: u64 = older.chain(newer).take(over as usize).sum();
                    tx.execute(
                        "INSERT OR IGNORE INTO dropped SELECT sink, seq, bytes FROM buffer WHERE sink = ?1 ORDER BY seq LIMIT ?2",
                        params![sink, over],
                    )?;
                    tx.execute(
                        "DELETE FROM buffer WHERE sink = ?1 AND seq IN (SELECT seq FROM buffer WHERE sink = ?1 ORDER BY seq LIMIT ?2)",
                        params![sink, over],
                    )?;
                    c.dropped += over as u64;
                    c.dropped_bytes += bytes;
                    dropped.push((sink, over as usize));
                }
                let made = due - c.produced;
                c.produced = due;
                tx.execute(
                    "UPDATE counters SET produced = ?2, dropped = ?3, produced_bytes = ?4, dropped_bytes = ?5 WHERE sink = ?1",
                    params![sink, due as i64, c.dropped as i64, c.produced_bytes as i64, c.dropped_bytes as i64],
                )?;
                done.push((sink, made, c));
            }
        }
        tx.commit()?;
        for (sink, seq, entry) in inserted {
            self.buffered.entry(sink).or_default().insert(seq, entry);
        }
        self.reclaimable |= !dropped.is_empty();
        for (sink, over) in dropped {
            let b = self.buffered.entry(sink).or_default();
            for _ in 0..over {
                b.pop_first();
            }
        }
        let mut made = 0;
        for (sink, n, c) in done {
            self.counters.insert(sink, c);
            made += n;
        }
        Ok((made, staged))
    }

    /// Bound each sink's buffer in payload bytes as well as readings: past
    /// it the oldest readings are dropped and counted, as past the count.
    pub fn with_max_bytes(mut self, bytes: u64) -> Self {
        self.max_bytes = bytes;
        self
    }

    /// Give the pages of freed and dropped readings back to the file
    /// system, at most `pages` (64 KiB each) at a time, so the buffer's
    /// file need not stay at its peak (nothing to do, and no statement,
    /// unless readings went since the last call left none). Returns the
    /// pages still free in the file.
    pub fn reclaim(&mut self, pages: u32) -> Result<u64, rusqlite::Error> {
        if !self.reclaimable {
            return Ok(0);
        }
        // Each step of the pragma frees a page: stepped to its end.
        let mut q = self.db.prepare_cached(&format!("PRAGMA incremental_vacuum({})", pages.min(i32::MAX as u32)))?;
        let mut steps = q.query([])?;
        while steps.next()?.is_some() {}
        let left = self.db.query_row("PRAGMA freelist_count", [], |r| r.get::<_, i64>(0)).map(|n| n as u64)?;
        self.reclaimable = left > 0;
        Ok(left)
    }

    /// Whether reading `seq` of `sink` is in the buffer.
    pub fn holds(&self, sink: u32, seq: u64) -> bool {
        self.buffered.get(&sink).is_some_and(|b| b.contains_key(&seq))
    }

    /// Free the readings at or below each (sink, watermark) that were
    /// handed over, in one transaction. A reading never handed over stays,
    /// whatever the watermark says: only a UAV that had it can have
    /// delivered it.
    pub fn release_all(&mut self, marks: &[(u32, u64)]) -> Result<usize, rusqlite::Error> {
        if marks.is_empty() {
            return Ok(0);
        }
        let tx = self.db.unchecked_transaction()?;
        let mut freed = 0;
        {
            let mut del =
                tx.prepare_cached("DELETE FROM buffer WHERE sink = ?1 AND seq <= ?2 AND handed_at IS NOT NULL")?;
            for &(sink, upto) in marks {
                freed += del.execute(params![sink, upto as i64])?;
            }
        }
        tx.commit()?;
        self.reclaimable |= freed > 0;
        for &(sink, upto) in marks {
            if let Some(b) = self.buffered.get_mut(&sink) {
                let gone: Vec<u64> =
                    b.range(..=upto).filter(|(_, e)| e.handed_at.is_some()).map(|(&seq, _)| seq).collect();
                for seq in gone {
                    b.remove(&seq);
                }
            }
        }
        Ok(freed)
    }

    /// Hand readings to a UAV: [`SinkStore::choose`], then
    /// [`SinkStore::mark_handed`] (which notes them too).
    pub fn hand_over(
        &mut self,
        sink: u32,
        uav: u32,
        now: f64,
        lease: f64,
        max_bytes: u64,
        limits: BatchLimits,
    ) -> Result<Vec<Vec<Handed>>, rusqlite::Error> {
        let out = self.choose(sink, now, lease, max_bytes, limits);
        self.mark_handed(sink, uav, now, out.iter().flatten(), 0)?;
        Ok(out)
    }

    /// The readings to hand to a UAV: those never handed, or handed longer
    /// ago than the lease, oldest first, at most `max_bytes` of payload,
    /// packed into batches within `limits` (chosen from memory). Their
    /// payloads are read afterwards, straight into each batch's message
    /// ([`SinkStore::read_payload`]).
    pub fn choose(&self, sink: u32, now: f64, lease: f64, max_bytes: u64, limits: BatchLimits) -> Vec<Vec<Handed>> {
        let mut out: Vec<Vec<Handed>> = Vec::new();
        let Some(b) = self.buffered.get(&sink) else { return out };
        let pending = b.iter().filter(|(_, e)| e.handed_at.is_none_or(|h| h < now - lease)).map(|(&seq, e)| {
            let reading =
                Reading { sink, seq, produced_at: e.produced_at, bytes: e.bytes as u32, mac: e.mac, offset: 0 };
            Handed { reading }
        });
        let (mut total, mut batch_bytes) = (0u64, 0u64);
        for h in pending {
            let b = h.reading.bytes as u64;
            if total + b > max_bytes {
                break;
            }
            let count = out.last().map_or(0, Vec::len);
            if out.is_empty() || starts_new_message(count, batch_bytes, b, limits.readings, limits.bytes) {
                if out.len() >= limits.batches {
                    break;
                }
                out.push(Vec::new());
                batch_bytes = 0;
            }
            total += b;
            batch_bytes += b;
            out.last_mut().expect("a batch was just opened").push(h);
        }
        out
    }

    /// Note `handed` (of `sink`) handed to `uav` at `now` in memory: they
    /// are no longer pending ([`SinkStore::pending`], what readiness says)
    /// and go out again only after the lease. [`SinkStore::mark_handed`]
    /// makes it durable.
    pub fn note_handed<'h>(&mut self, sink: u32, uav: u32, now: f64, handed: impl Iterator<Item = &'h Handed>) {
        if let Some(b) = self.buffered.get_mut(&sink) {
            for h in handed {
                if let Some(e) = b.get_mut(&h.reading.seq) {
                    e.handed_at = Some(now);
                }
            }
        }
        let c = self.counters.entry(sink).or_default();
        c.last_collected_at = now;
        c.last_collected_by = uav as i32;
    }

    /// Mark `handed` (of `sink`) handed to `uav` at `now`, `staged` of
    /// them as staged samples, in the buffer, in one transaction: from now
    /// on the watermark frees them. A sink process notes a hand-over
    /// ([`SinkStore::note_handed`]) before it answers and marks it once its
    /// answers are sent (the UAV does not wait for the commit); killed in
    /// between, it hands them again after its restart (the ledger counts
    /// the second delivery a duplicate), and nothing is freed that was not
    /// marked.
    pub fn mark_handed<'h>(
        &mut self,
        sink: u32,
        uav: u32,
        now: f64,
        handed: impl Iterator<Item = &'h Handed> + Clone,
        staged: usize,
    ) -> Result<(), rusqlite::Error> {
        let tx = self.db.unchecked_transaction()?;
        {
            let mut upd = tx.prepare_cached("UPDATE buffer SET handed_at = ?3 WHERE sink = ?1 AND seq = ?2")?;
            let mut n = 0i64;
            for h in handed.clone() {
                upd.execute(params![sink, h.reading.seq as i64, now])?;
                n += 1;
            }
            tx.execute(
                "UPDATE counters SET last_collected_at = ?2, last_collected_by = ?3,
                     handed = handed + ?4, handed_staged = handed_staged + ?5 WHERE sink = ?1",
                params![sink, now, uav, n, staged as i64],
            )?;
        }
        tx.commit()?;
        self.note_handed(sink, uav, now, handed);
        Ok(())
    }

    /// Read a handed reading's payload from the buffer straight into `out`
    /// (a message's loaned slice): SQLite copies it from its pages, nothing
    /// in between. `out` must be exactly the payload's length.
    pub fn read_payload<'o>(
        &self,
        h: &Handed,
        out: &'o mut [MaybeUninit<u8>],
    ) -> Result<&'o mut [u8], rusqlite::Error> {
        let rowid: i64 = self
            .db
            .prepare_cached("SELECT rowid FROM payloads WHERE sink = ?1 AND seq = ?2")?
            .query_row(params![h.reading.sink, h.reading.seq as i64], |r| r.get(0))?;
        let blob = self.db.blob_open(MAIN_DB, c"payloads", c"payload", rowid, true)?;
        if blob.len() != out.len() {
            return Err(rusqlite::Error::InvalidColumnType(6, "payload".into(), rusqlite::types::Type::Blob));
        }
        blob.raw_read_at_exact(out, 0)
    }

    /// What `sink` holds at `now`, with hand-overs older than `lease`
    /// pending again.
    pub fn pending(&self, sink: u32, now: f64, lease: f64) -> Pending {
        let Some(b) = self.buffered.get(&sink) else {
            return Pending { readings: 0, bytes: 0, held: 0, oldest_at: f64::NAN };
        };
        let (mut n, mut bytes, mut oldest) = (0u32, 0u64, f64::NAN);
        for e in b.values().filter(|e| e.handed_at.is_none_or(|h| h < now - lease)) {
            n += 1;
            bytes += e.bytes;
            // In seq order, so the first is the oldest.
            if oldest.is_nan() {
                oldest = e.produced_at;
            }
        }
        Pending { readings: n, bytes, held: b.len() as u64, oldest_at: oldest }
    }
}

/// What one sink holds, as its readiness says it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pending {
    /// Readings not handed out (or whose hand-over's lease ran out).
    pub readings: u32,
    /// Their payload bytes.
    pub bytes: u64,
    /// Readings held in all, handed or not.
    pub held: u64,
    /// When the oldest pending one was produced (NaN: none).
    pub oldest_at: f64,
}

#[cfg(test)]
mod tests;
