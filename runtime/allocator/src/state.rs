//! What the allocator knows besides the problem: everything a journal
//! snapshot carries, so a replay can start in the middle of a run. Plain
//! data, shared by the picture (which updates it), the journal records
//! (which carry it) and the codec (which encodes it).

use datamule_abi::allocator_to_uav::{Assignment, StopAction};
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::supervisor_to_all::Phase;
use datamule_abi::uav_to_allocator::Telemetry;

/// What the allocator knows of one UAV.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct UavView {
    pub last: Option<Telemetry>,
    pub seen_wall: u64,
    pub alive: bool,
    /// Last base it was known to stand at (where a dead UAV is planned).
    pub base: usize,
    /// The last assignments sent to it (at most [`CHAIN`], oldest first),
    /// each as where its prefix comes from: so a UAV several epochs behind
    /// is found on the newest ([`UavView::position`]).
    pub chain: Vec<Link>,
}

/// Assignments a UAV may be behind by and still be found on the newest.
pub const CHAIN: usize = 32;

/// An assignment sent, by its epoch and its prefix: the stops
/// `prefix_from..prefix_from + n_prefix` of epoch `commit_from` are its
/// first `n_prefix` stops.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Link {
    pub epoch: u64,
    pub commit_from: u64,
    pub prefix_from: u32,
    pub n_prefix: u32,
}

impl Link {
    pub fn of(a: &Assignment) -> Self {
        Link { epoch: a.epoch, commit_from: a.commit_from, prefix_from: a.prefix_from, n_prefix: a.n_prefix }
    }
}

impl UavView {
    /// An assignment was sent.
    pub fn sent(&mut self, a: &Assignment) {
        if self.chain.len() == CHAIN {
            self.chain.remove(0);
        }
        self.chain.push(Link::of(a));
    }

    /// Where a UAV at stop `index` of the path of `epoch` is on `cur` (the
    /// newest assignment sent to it): the same stop, if each assignment
    /// since carried it over in its prefix; None otherwise.
    pub fn position(&self, cur: &Assignment, epoch: u64, index: usize) -> Option<usize> {
        if epoch == cur.epoch {
            return Some(index);
        }
        let from = self.chain.iter().rposition(|l| l.epoch == epoch)?;
        let mut at = (epoch, index);
        for l in &self.chain[from + 1..] {
            let i = at.1.checked_sub(l.prefix_from as usize).filter(|&i| i < l.n_prefix as usize);
            at = (l.epoch, i.filter(|_| l.commit_from == at.0)?);
        }
        (at.0 == cur.epoch).then_some(at.1)
    }

    /// Collections of `a` (the newest assignment sent to it) it has done,
    /// from its last telemetry: those it says if it flies `a`; if it flies
    /// an earlier epoch whose stops `a`'s prefix carries, those of the
    /// prefix it has passed (on plan or off); otherwise none.
    pub fn done_under(&self, a: &Assignment) -> usize {
        let Some(t) = &self.last else { return 0 };
        if t.epoch == a.epoch {
            return t.done as usize;
        }
        let passed = usize::try_from(t.stop_index).ok().and_then(|i| self.position(a, t.epoch, i)).unwrap_or(0);
        a.stops()[..passed.min(a.stops().len())].iter().filter(|s| s.action == StopAction::Collect as u32).count()
    }
}

/// What an event re-plan answers, for timing it: the first event that made
/// the picture dirty since the last plan.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Trigger {
    pub kind: TriggerKind,
    /// When the allocator took it in (wall, [`datamule_wire::clock::mono_ns`]).
    pub received: u64,
    /// When it happened: a message's publish time (its header's wall
    /// clock); for the clock's events, the wall time they were due.
    pub published: u64,
}

/// What kind of event a re-plan answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u32)]
pub enum TriggerKind {
    /// A sink's readiness: a collection done.
    Readiness = 0,
    /// A UAV's telemetry: a stop reached, a phase or bound changed, a
    /// restart.
    Telemetry = 1,
    /// The clock: a round's start, a UAV silent past its deadline.
    Clock = 2,
    /// The supervisor's control: the drain.
    Control = 3,
}

impl TriggerKind {
    pub const ALL: [TriggerKind; 4] =
        [TriggerKind::Readiness, TriggerKind::Telemetry, TriggerKind::Clock, TriggerKind::Control];

    /// Its name in the allocator's stats file and the summary.
    pub fn name(self) -> &'static str {
        match self {
            TriggerKind::Readiness => "readiness",
            TriggerKind::Telemetry => "telemetry",
            TriggerKind::Clock => "clock",
            TriggerKind::Control => "control",
        }
    }
}

/// Everything the allocator knows besides the problem: what a journal
/// snapshot carries, so a replay can start in the middle of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct PictureState {
    pub round: Option<u32>,
    pub phase: Phase,
    pub epoch: u64,
    pub uavs: Vec<UavView>,
    /// Round in which each sink was last collected.
    pub collected_round: Vec<Option<u32>>,
    pub readiness: Vec<Option<Readiness>>,
    pub current: Vec<Option<Assignment>>,
    pub sent_wall: Vec<u64>,
    pub dirty: bool,
    /// The first event that made the picture dirty since the last plan.
    pub trigger: Option<Trigger>,
    /// Malformed or stale messages dropped.
    pub dropped: u64,
    /// Wall time of the first planning attempt (the start waits to hear
    /// from every UAV) and of the last background improvement.
    pub started_wall: Option<u64>,
    pub improved_wall: u64,
    /// Recent time for an assignment to reach its UAV (decaying maximum,
    /// wall ns): a standing UAV is planned to leave no sooner.
    pub dispatch_ns: u64,
    /// The last re-plan answered the clock with the repair alone; the
    /// search's iterations refine it at the next step, as a background
    /// improvement.
    pub refine: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sent(epoch: u64, commit_from: u64, prefix_from: u32, n_prefix: u32) -> Assignment {
        Assignment { epoch, commit_from, prefix_from, n_prefix, ..Assignment::default() }
    }

    #[test]
    fn a_uav_epochs_behind_is_found_on_the_newest_through_each_prefix() {
        let mut v = UavView::default();
        // Epoch 1 fresh; 2 carries 1's stops 3..8; 3 carries 2's stops 1..5.
        let (a1, a2, a3) = (sent(1, 0, 0, 0), sent(2, 1, 3, 5), sent(3, 2, 1, 4));
        for a in [&a1, &a2, &a3] {
            v.sent(a);
        }
        assert_eq!(v.position(&a3, 3, 7), Some(7), "flying the newest");
        assert_eq!(v.position(&a3, 2, 2), Some(1), "one behind");
        assert_eq!(v.position(&a3, 1, 5), Some(1), "two behind: 1's stop 5 is 2's stop 2 is 3's stop 1");
        assert_eq!(v.position(&a3, 1, 3), None, "a stop 3 no longer carries");
        assert_eq!(v.position(&a3, 1, 9), None, "past 2's prefix");
        assert_eq!(v.position(&a3, 7, 0), None, "an epoch never sent");
        // A fresh plan (no prefix) in between breaks the chain.
        let a4 = sent(4, 0, 0, 0);
        let a5 = sent(5, 4, 0, 3);
        v.sent(&a4);
        v.sent(&a5);
        assert_eq!(v.position(&a5, 4, 1), Some(1));
        assert_eq!(v.position(&a5, 3, 1), None);
        // Only the last CHAIN assignments are kept.
        for e in 6..6 + CHAIN as u64 {
            v.sent(&sent(e, e - 1, 0, 10));
        }
        let last = sent(5 + CHAIN as u64, 4 + CHAIN as u64, 0, 10);
        assert_eq!(v.chain.len(), CHAIN);
        assert_eq!(v.position(&last, 6, 2), Some(2), "{} behind, within the chain", CHAIN - 1);
        assert_eq!(v.position(&last, 5, 2), None, "older than the chain");
    }
}
