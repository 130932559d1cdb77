use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn hosted(sinks: &[u32], bytes: u32) -> Vec<Hosted> {
    sinks.iter().map(|&index| Hosted { index, id: format!("S{index}"), reading_bytes: bytes }).collect()
}

const LIMITS: BatchLimits = BatchLimits { readings: 2, bytes: 7000, batches: 1 };
const ALL: BatchLimits = BatchLimits { readings: 100, bytes: u64::MAX, batches: 1 };

fn key() -> Key {
    Key::from_bytes([7; MAC_LEN])
}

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
    let mut st = SinkStore::open(&path, &hosted(&[1, 2, 3], 10), 5, key()).unwrap();
    // Sink 2 is ahead (a hand-over produced for it alone).
    assert_eq!(st.produce(2, 1.0, 2.0).unwrap(), 2);
    assert_eq!(st.produce_all(&[1, 2, 3], 2.0, 2.0).unwrap(), 4 + 2 + 4);
    // 4 more each: 8 held > 5, the 3 oldest of each dropped and counted.
    assert_eq!(st.produce_all(&[1, 2, 3], 4.0, 2.0).unwrap(), 12);
    for s in [1, 2, 3] {
        assert_eq!((st.counters[&s].produced, st.counters[&s].dropped), (8, 3), "sink {s}");
    }
    // Held are 4..=8. Nothing was handed over: no watermark frees any.
    assert_eq!(st.release_all(&[(1, 5), (3, 4)]).unwrap(), 0);
    for s in [1, 3] {
        assert_eq!(st.hand_over(s, 0, 4.0, 1.0, u64::MAX, LIMITS).unwrap().concat().len(), 2);
    }
    // 4, 5 handed: the watermarks free 4, 5 of sink 1 and 4 of sink 3.
    assert_eq!(st.release_all(&[(1, 5), (3, 4)]).unwrap(), 3);
    for (s, held) in [(1, 3), (2, 5), (3, 4)] {
        assert_eq!(st.pending(s, 4.0, 1.0).held, held, "sink {s}");
    }
    drop(st);
    let st = SinkStore::open(&path, &hosted(&[1, 2, 3], 10), 5, key()).unwrap();
    assert!([1, 2, 3].iter().all(|s| st.counters[s].produced == 8), "durable");
    let _ = std::fs::remove_dir_all(&dir);
}

/// What the buffer holds for `sink`, asked of the database: pending
/// (count, bytes, oldest), and held.
fn pending_in_sql(st: &SinkStore, sink: u32, now: f64, lease: f64) -> Pending {
    let (n, bytes, oldest): (i64, i64, Option<f64>) = st
        .db
        .query_row(
            "SELECT COUNT(*), COALESCE(SUM(bytes), 0), MIN(produced_at) FROM buffer
             WHERE sink = ?1 AND (handed_at IS NULL OR handed_at < ?2)",
            params![sink, now - lease],
            |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
        )
        .unwrap();
    let held: i64 =
        st.db.query_row("SELECT COUNT(*) FROM buffer WHERE sink = ?1", params![sink], |r| r.get(0)).unwrap();
    Pending { readings: n as u32, bytes: bytes as u64, held: held as u64, oldest_at: oldest.unwrap_or(f64::NAN) }
}

fn same(a: Pending, b: Pending) -> bool {
    (a.readings, a.bytes, a.held) == (b.readings, b.bytes, b.held)
        && (a.oldest_at == b.oldest_at || (a.oldest_at.is_nan() && b.oldest_at.is_nan()))
}

#[test]
fn what_it_keeps_in_memory_is_what_the_database_holds() {
    let (dir, path) = fresh_db("mirror");
    let sinks = [1u32, 2, 3];
    // Sink 2's readings are larger: bytes must add up per reading.
    let mut hosted = hosted(&sinks, 10);
    hosted[1].reading_bytes = 33;
    let mut st = SinkStore::open(&path, &hosted, 6, key()).unwrap();
    let (rate, lease) = (3.0, 0.5);
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut next = move |n: u64| rng.random_range(0..n);
    let (mut now, mut handed, mut freed) = (0.0, 0, 0);
    for step in 0..400 {
        now += 0.05 * (1 + next(4)) as f64;
        let sink = sinks[next(3) as usize];
        match next(5) {
            0 | 1 => {
                st.produce_all(&sinks, now, rate).unwrap();
            }
            2 => {
                let room = 10 * (1 + next(6));
                handed += st.hand_over(sink, 0, now, lease, room, LIMITS).unwrap().concat().len();
            }
            3 => {
                let upto = st.counters[&sink].produced.saturating_sub(next(4));
                freed += st.release_all(&[(sink, upto)]).unwrap();
            }
            _ => {
                drop(st);
                st = SinkStore::open(&path, &hosted, 6, key()).unwrap();
            }
        }
        for s in sinks {
            let (mem, sql) = (st.pending(s, now, lease), pending_in_sql(&st, s, now, lease));
            assert!(same(mem, sql), "step {step}, sink {s}: memory {mem:?}, database {sql:?}");
        }
    }
    // The run went through overflow, hand-overs and releases.
    assert!(sinks.iter().all(|s| st.counters[s].dropped > 0), "every sink overflowed");
    assert!(handed > 0 && freed > 0, "handed {handed}, freed {freed}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn buffer_produces_hands_over_releases_and_drops_oldest() {
    let (dir, path) = fresh_db("test");
    let mut st = SinkStore::open(&path, &hosted(&[3], 10), 5, key()).unwrap();
    assert_eq!(st.produce(3, 2.0, 2.0).unwrap(), 4);
    let got = st.hand_over(3, 1, 2.0, 1.0, u64::MAX, ALL).unwrap().concat();
    assert_eq!(got.iter().map(|h| h.reading.seq).collect::<Vec<_>>(), vec![1, 2, 3, 4]);
    // Handed and within the lease: not handed again.
    assert!(st.hand_over(3, 2, 2.5, 1.0, u64::MAX, ALL).unwrap().is_empty());
    // Past the lease: handed again (the first UAV may be dead).
    assert_eq!(st.hand_over(3, 2, 3.5, 1.0, u64::MAX, ALL).unwrap().concat().len(), 4);
    st.release_all(&[(3, 2)]).unwrap();
    // 1 and 2 handed and passed: freed.
    assert_eq!(st.pending(3, 3.5, 1.0).held, 2);
    // 4 more due: 6 held > 5, the oldest (3) is dropped and counted.
    assert_eq!(st.produce(3, 4.0, 2.0).unwrap(), 4);
    assert_eq!(st.counters[&3].dropped, 1);
    let held = st.pending(3, 4.0, 1.0).held;
    assert_eq!(held, 5);
    // Durable: a reopened store has the same counters.
    drop(st);
    let st = SinkStore::open(&path, &hosted(&[3], 10), 5, key()).unwrap();
    assert_eq!((st.counters[&3].produced, st.counters[&3].dropped), (8, 1));
    drop(st);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_handed_reading_carries_its_sealed_payload() {
    let (dir, path) = fresh_db("seal");
    let mut st = SinkStore::open(&path, &hosted(&[4], 3000), 100, key()).unwrap();
    st.produce(4, 1.5, 2.0).unwrap();
    assert_eq!(st.counters[&4].produced_bytes, 3 * 3000);
    // Memory for two readings and a bit: two are handed.
    let got = st.hand_over(4, 0, 1.5, 1.0, 7000, ALL).unwrap().concat();
    assert_eq!(got.len(), 2);
    // Batches of at most 2 readings and 7000 bytes: 3 readings of 3000
    // bytes (all that is left after a lease) go in 2 messages.
    let cut = st.hand_over(4, 0, 9.0, 1.0, u64::MAX, BatchLimits { batches: 5, ..LIMITS }).unwrap();
    assert_eq!(cut.iter().map(Vec::len).collect::<Vec<_>>(), vec![2, 1]);
    // Room for one message only: the rest is not handed (nor marked).
    st.produce(4, 3.0, 2.0).unwrap();
    let one = st.hand_over(4, 0, 9.0, 1.0, u64::MAX, BatchLimits { batches: 1, ..LIMITS }).unwrap();
    assert_eq!(one.concat().iter().map(|h| h.reading.seq).collect::<Vec<_>>(), vec![4, 5]);
    assert_eq!(st.pending(4, 9.0, 1.0).readings, 1, "reading 6 is still pending");
    for h in &got {
        let r = h.reading;
        let mut out = vec![MaybeUninit::uninit(); r.bytes as usize];
        let bytes = st.read_payload(h, &mut out).unwrap().to_vec();
        let mut expected = vec![0; 3000];
        seal::generate_payload("S4", r.seq, &mut expected);
        assert_eq!(bytes, expected, "reading {}", r.seq);
        assert!(key().verify("S4", r.seq, r.produced_at, &bytes, &r.mac));
        assert!(!Key::from_bytes([8; MAC_LEN]).verify("S4", r.seq, r.produced_at, &bytes, &r.mac));
        // A wrong-sized destination is refused, not half-filled.
        assert!(st.read_payload(h, &mut [MaybeUninit::uninit(); 10]).is_err());
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_buffer_is_bounded_in_bytes_and_gives_its_pages_back() {
    let (dir, path) = fresh_db("bytes");
    // 100 KiB readings, at most 300 KiB a sink: three readings, whatever
    // the count allows.
    let mut st = SinkStore::open(&path, &hosted(&[1], 100 << 10), 1_000, key()).unwrap().with_max_bytes(300 << 10);
    assert_eq!(st.produce(1, 10.0, 1.0).unwrap(), 10);
    let c = st.counters[&1];
    assert_eq!((c.produced, c.dropped, c.dropped_bytes), (10, 7, 7 * (100 << 10)), "the 7 oldest dropped, counted");
    assert_eq!(st.pending(1, 10.0, 1.0).held, 3);
    assert!(st.holds(1, 8) && st.holds(1, 10) && !st.holds(1, 7));
    // Handed over and delivered: freed, and their pages go back.
    assert_eq!(st.hand_over(1, 0, 10.0, 1.0, u64::MAX, ALL).unwrap().concat().len(), 3);
    assert_eq!(st.release_all(&[(1, 10)]).unwrap(), 3);
    let free_before: i64 = st.db.query_row("PRAGMA freelist_count", [], |r| r.get(0)).unwrap();
    assert!(free_before > 0, "freed readings leave free pages");
    let checkpointed_size = |st: &SinkStore| {
        st.db.query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |_| Ok(())).unwrap();
        std::fs::metadata(&path).unwrap().len()
    };
    let before = checkpointed_size(&st);
    assert_eq!(st.reclaim(u32::MAX).unwrap(), 0, "every free page given back");
    let after = checkpointed_size(&st);
    assert!(after + free_before as u64 * 65_536 <= before, "the file shrank by the pages: {before} -> {after}");
    assert_eq!(st.reclaim(u32::MAX).unwrap(), 0, "nothing more to give");
    let _ = std::fs::remove_dir_all(&dir);
}
