//! The live accounting check: nothing a sink produced is missing from the
//! ledger, the sinks' buffers and the overflow records, and the ledger
//! holds no reading twice. A UAV's copy is never the only one (sinks keep
//! theirs until the watermark passes them), so a reading in none of these
//! places is lost. The sinks' stores are read first, then the ledger: a
//! reading freed in between was committed before it was freed.

use std::collections::{HashMap, HashSet};

use datamule_wire::files::ledger;
use datamule_wire::files::sink::{self as sink_file, Held};
use datamule_wire::rundir::RunDir;

/// The violations found now (none where a store or the ledger cannot be
/// read yet, as while a process restarts).
pub fn accounting(dir: &RunDir, sink_procs: usize, sink_ids: &[String]) -> Vec<String> {
    let mut held: HashMap<u32, Held> = HashMap::new();
    for k in 0..sink_procs {
        if let Ok(h) = sink_file::read_held(&dir.sink_db(k)) {
            held.extend(h);
        }
    }
    let Ok(rows) = ledger::open_read_only(&dir.ledger_db()).and_then(|db| ledger::rows(&db)) else {
        return Vec::new();
    };
    let ids: HashMap<&str, usize> = sink_ids.iter().enumerate().map(|(i, s)| (s.as_str(), i)).collect();
    let mut delivered: Vec<HashSet<u64>> = vec![HashSet::new(); sink_ids.len()];
    for row in &rows {
        if let Some(&i) = ids.get(row.sink.as_str()) {
            delivered[i].insert(row.seq);
        }
    }
    let mut out = Vec::new();
    let distinct: usize = delivered.iter().map(HashSet::len).sum();
    if distinct != rows.len() {
        out.push(format!("ledger has {} duplicate rows", rows.len() - distinct));
    }
    let mut sinks: Vec<(&u32, &Held)> = held.iter().filter(|(s, _)| (**s as usize) < sink_ids.len()).collect();
    sinks.sort_by_key(|(s, _)| **s);
    for (&sink, h) in sinks {
        let d = &delivered[sink as usize];
        let missing =
            (1..=h.produced).filter(|q| !h.buffered.contains(q) && !h.dropped.contains(q) && !d.contains(q)).count();
        if missing > 0 {
            out.push(format!(
                "sink {}: {missing} produced readings in neither ledger, buffer nor overflow record",
                sink_ids[sink as usize]
            ));
        }
    }
    out
}
