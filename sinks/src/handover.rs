//! The sink process's protocol, without IPC: which hand-over requests it
//! serves, which watermarks it takes, how a hand-over is cut into
//! messages, and what its readiness says. The loop ([`crate::process`])
//! reads the messages, asks here, and sends what this decides.

use std::collections::HashSet;

use datamule_abi::ledger_to_sink::Watermarks;
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::uav_to_sink::{CollectRequest, CollectStatus};
use datamule_abi::{starts_new_message, Header, ReadingKey};

use crate::store::{BatchLimits, Counters, Handed, Pending};

/// How to answer a hand-over request.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Verdict {
    /// Hand the sink's readings over.
    Serve,
    /// Refuse with this status; `why` is counted as malformed (a request
    /// from another process than the UAV it names is not: anyone can ask,
    /// only its answer says no).
    Refuse { status: CollectStatus, why: Option<String> },
}

/// The verdict on request `r`, sent by the process the supervisor started
/// for the UAV it names (`from_its_uav`), to a process hosting `hosted`.
/// Only that UAV may take a sink's readings: anyone else would have them
/// marked handed over for the whole lease.
pub fn judge(r: &CollectRequest, from_its_uav: bool, hosted: &[u32]) -> Verdict {
    if !from_its_uav {
        return Verdict::Refuse { status: CollectStatus::Refused, why: None };
    }
    if !hosted.contains(&r.sink) {
        let why = format!("a hand-over request of UAV {} for sink {}, not hosted here", r.uav, r.sink);
        return Verdict::Refuse { status: CollectStatus::NotHosted, why: Some(why) };
    }
    Verdict::Serve
}

/// What a watermark message frees, and what in it is a lie.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Marks {
    /// (sink, every reading up to this seq delivered).
    pub free: Vec<(u32, u64)>,
    /// Why each refused entry was refused (counted as malformed).
    pub refused: Vec<String>,
}

/// The entries of `w` (its count kept within its arrays) for the sinks
/// hosted here (`produced`: how many a hosted sink has produced, None
/// for a sink hosted elsewhere), of `n_sinks` in all. A watermark past
/// what was produced, or of no such sink, is refused.
pub fn marks(w: &Watermarks, produced: impl Fn(u32) -> Option<u64>, n_sinks: usize) -> Marks {
    let mut out = Marks::default();
    let n = (w.count as usize).min(w.sink.len());
    for (&sink, &upto) in w.sink[..n].iter().zip(&w.upto[..n]) {
        match produced(sink) {
            Some(p) if upto > p => {
                out.refused.push(format!("a watermark of sink {sink} at {upto}, past the {p} produced"))
            }
            Some(_) => out.free.push((sink, upto)),
            None if sink as usize >= n_sinks => out.refused.push(format!("a watermark of sink {sink}, no such sink")),
            None => {}
        }
    }
    out
}

/// A hand-over of `handed` cut into messages within `limits`, in order;
/// a staged reading takes no room (its sample goes apart). An empty
/// hand-over is one empty message (the UAV waits for the last).
pub fn cut<'h>(handed: &'h [Handed], staged: &HashSet<ReadingKey>, limits: BatchLimits) -> Vec<&'h [Handed]> {
    let mut parts: Vec<&[Handed]> = Vec::new();
    let (mut from, mut bytes) = (0, 0u64);
    for (i, h) in handed.iter().enumerate() {
        let b = if staged.contains(&h.reading.key()) { 0 } else { h.reading.bytes as u64 };
        if starts_new_message(i - from, bytes, b, limits.readings, limits.bytes) {
            parts.push(&handed[from..i]);
            (from, bytes) = (i, 0);
        }
        bytes += b;
    }
    parts.push(&handed[from..]);
    parts
}

/// Sink `sink`'s readiness under `header`: what it holds (`pending`) and
/// its counters.
pub fn readiness(header: Header, sink: u32, pending: Pending, c: Counters) -> Readiness {
    Readiness {
        header,
        sink,
        pending: pending.readings,
        pending_bytes: pending.bytes,
        buffered: pending.held,
        produced: c.produced,
        dropped: c.dropped,
        oldest_pending_at: pending.oldest_at,
        last_collected_at: c.last_collected_at,
        last_collected_by: c.last_collected_by,
        _reserved: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use datamule_abi::Reading;

    fn request(uav: u32, sink: u32) -> CollectRequest {
        CollectRequest { uav, sink, ..CollectRequest::default() }
    }

    #[test]
    fn a_request_is_served_only_from_its_uav_for_a_sink_hosted_here() {
        let hosted = [4, 5];
        assert_eq!(judge(&request(1, 4), true, &hosted), Verdict::Serve);
        assert_eq!(
            judge(&request(1, 4), false, &hosted),
            Verdict::Refuse { status: CollectStatus::Refused, why: None },
            "not the UAV it names: refused, not counted (anyone may ask)"
        );
        let Verdict::Refuse { status, why: Some(why) } = judge(&request(1, 6), true, &hosted) else {
            panic!("a sink hosted elsewhere is refused and counted")
        };
        assert_eq!(status, CollectStatus::NotHosted);
        assert!(why.contains("sink 6"), "{why}");
    }

    #[test]
    fn watermarks_free_what_was_produced_and_refuse_what_cannot_be() {
        let mut w = Watermarks { count: 4, ..Watermarks::default() };
        let entries = [(4, 3), (5, 9), (7, 1), (900, 1)];
        for (k, (s, u)) in entries.into_iter().enumerate() {
            (w.sink[k], w.upto[k]) = (s, u);
        }
        let produced = |s| match s {
            4 => Some(3),
            5 => Some(8),
            _ => None,
        };
        let m = marks(&w, produced, 10);
        assert_eq!(m.free, vec![(4, 3)], "up to what was produced is freed; sink 7 is another process's");
        assert_eq!(m.refused.len(), 2, "{:?}", m.refused);
        assert!(m.refused[0].contains("past the 8 produced") && m.refused[1].contains("no such sink"));
        w.count = u32::MAX;
        let all = marks(&w, |_| Some(0), 10);
        assert_eq!(all.free.len() + all.refused.len(), w.sink.len(), "a count beyond the arrays reads the arrays only");
    }

    #[test]
    fn a_hand_over_is_cut_by_count_and_bytes_and_staged_readings_take_no_room() {
        let h = |seq, bytes| Handed { reading: Reading { sink: 1, seq, bytes, ..Reading::default() } };
        let limits = BatchLimits { readings: 3, bytes: 100, batches: 8 };
        let handed: Vec<Handed> = vec![h(1, 60), h(2, 60), h(3, 10), h(4, 10), h(5, 10), h(6, 10)];
        let lens = |parts: Vec<&[Handed]>| parts.iter().map(|p| p.len()).collect::<Vec<_>>();
        assert_eq!(lens(cut(&handed, &HashSet::new(), limits)), vec![1, 3, 2], "bytes, then count");
        let staged = HashSet::from([handed[1].reading.key()]);
        assert_eq!(lens(cut(&handed, &staged, limits)), vec![3, 3], "the staged one fits beside the first");
        assert_eq!(lens(cut(&[], &staged, limits)), vec![0], "an empty hand-over is one empty message");
    }

    #[test]
    fn readiness_says_what_the_store_holds() {
        let p = Pending { readings: 2, bytes: 20, held: 5, oldest_at: 1.5 };
        let c =
            Counters { produced: 9, dropped: 1, last_collected_at: 3.0, last_collected_by: 2, ..Counters::default() };
        let r = readiness(Header { seq: 7, ..Header::default() }, 4, p, c);
        assert_eq!((r.header.seq, r.sink, r.pending, r.pending_bytes, r.buffered), (7, 4, 2, 20, 5));
        assert_eq!((r.produced, r.dropped, r.oldest_pending_at, r.last_collected_by), (9, 1, 1.5, 2));
    }
}
