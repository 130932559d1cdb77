//! Taking an assignment: its path checked against P, joined where the
//! UAV is in a committed prefix, and the flight model pointed at it.

use std::collections::VecDeque;

use datamule_abi::allocator_to_uav::{Assignment, Stop, StopAction};
use datamule_planner::model::Node;
use datamule_wire::clock::epoch_possible;
use datamule_wire::nodes::node_from_wire;

use super::{Agent, AtStop, OnBoard, Waypoint, EPS};

/// Where a UAV is in a committed prefix (`Assignment::n_prefix`) of the
/// path it flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Joined {
    /// At one of its stops (or landed at its end), this many passed.
    At(usize),
    /// Past it: late, the prefix is done.
    Past,
    /// The prefix is not of its path, or it is not on the path: it flies
    /// the whole new path.
    Off,
}

impl<B: OnBoard> Agent<'_, B> {
    /// Where it is in a committed prefix of `n` stops of `a`.
    fn joined(&self, a: &Assignment, n: usize) -> Joined {
        match self.join(a, n) {
            Some(Ok(passed)) => Joined::At(passed),
            Some(Err(())) => Joined::Past,
            None => Joined::Off,
        }
    }

    /// [`Agent::joined`]: `Some(Ok(passed))`, `Some(Err(()))` when past
    /// it, None when off it.
    fn join(&self, a: &Assignment, n: usize) -> Option<Result<usize, ()>> {
        if n == 0 {
            return None;
        }
        if a.commit_from != self.epoch {
            // A prefix of a later epoch it missed (assignments to a UAV busy
            // too long are dropped, not queued): its stops are copies of
            // the ones it flies, so the one it is at is found as is.
            let w = self.waypoints.front().filter(|w| w.index.is_some())?;
            let same = |s: &Stop| {
                node_from_wire(self.p, s.node) == Some(w.node)
                    && s.action == w.action as u32
                    && s.arrive.to_bits() == w.arrive.to_bits()
            };
            return a.stops()[..n].iter().position(same).map(Ok);
        }
        let here = match self.waypoints.front() {
            Some(w) => w.index? as usize,
            None => self.path_len as usize,
        };
        let passed = here.checked_sub(a.prefix_from as usize)?;
        // Landed at the end of its path, which the prefix ends with.
        let to_the_end = a.prefix_from as usize + n >= self.path_len as usize;
        Some(if passed < n || to_the_end { Ok(passed.min(n)) } else { Err(()) })
    }

    /// Check an assignment's path: known nodes, finite times, each hop a
    /// link of P (or the rest of the leg being flown), collections at
    /// sinks, landings at bases (one before the end is a committed landing:
    /// the UAV delivers there and goes on).
    fn checked_path(&self, a: &Assignment) -> Option<VecDeque<Waypoint>> {
        let mut out = VecDeque::with_capacity(a.stops().len());
        let stops = a.stops();
        // The first hop starts where the allocator last knew the UAV to be
        // (it may have moved on since): not checked; the rest must be
        // links of P.
        let mut prev = None;
        for (k, s) in stops.iter().enumerate() {
            let node = node_from_wire(self.p, s.node)?;
            let action = StopAction::from_wire(s.action)?;
            let times = [s.leg_m, s.arrive, s.ready_at, s.service, s.max_wait, s.latest];
            if !times.iter().all(|x| x.is_finite()) || s.leg_m < 0.0 || s.service < 0.0 {
                return None;
            }
            match (action, node) {
                (StopAction::Collect, Node::Sink(_)) | (StopAction::Pass, _) => {}
                (StopAction::Land, Node::Base(_)) => {}
                _ => return None,
            }
            // A hop flies straight: its planned length is the distance,
            // and that is the distance over P (a shortest path of its own).
            if let Some(from) = prev {
                let direct = (self.p.pos(node) - self.p.pos(from)).norm();
                let tol = 1e-6 * direct.max(1.0);
                if (direct - s.leg_m).abs() > tol || self.p.metric.dist(from, node) > direct + tol {
                    return None;
                }
            }
            prev = Some(node);
            out.push_back(Waypoint {
                node,
                action,
                leg_m: s.leg_m,
                arrive: s.arrive,
                ready_at: s.ready_at,
                service: s.service,
                max_wait: (s.max_wait >= 0.0).then_some(s.max_wait),
                latest: (s.latest >= 0.0).then_some(s.latest),
                planned: true,
                index: Some(k as u32),
            });
        }
        Some(out)
    }

    /// An assignment read at scenario time `now`, monotonic time
    /// `read_ns`, taken at [`Agent::take_heard`] (at once, or once the
    /// hand-over being answered ends). Another UAV's is refused.
    pub fn hear(&mut self, a: &Assignment, now: f64, read_ns: u64) {
        if a.uav as usize == self.u {
            self.heard.push_back((Box::new(*a), now, read_ns));
        } else {
            self.refused(1);
        }
    }

    /// Take the assignments heard, each at the time it was read: the flight
    /// model runs up to then under the plan it had (stopping at a hand-over
    /// due on the way), so the outcome is that of taking it at once.
    pub fn take_heard(&mut self) {
        while let Some((a, t, wall)) = self.heard.pop_front() {
            let _ = self.advance(t);
            self.assign(&a, t, wall);
        }
    }

    /// Take a newer assignment, read at scenario time `now` (the model has
    /// run up to about then), monotonic time `read_ns` (what its epoch is
    /// checked against: an epoch names when it was made).
    pub fn assign(&mut self, a: &Assignment, now: f64, read_ns: u64) {
        if a.uav as usize != self.u {
            return;
        }
        if a.epoch < self.epoch || !epoch_possible(a.epoch, read_ns) {
            self.saved.dropped_messages += 1;
            return;
        }
        if a.epoch == self.epoch {
            // A re-send of the assignment being flown.
            return;
        }
        let Some(mut path) = self.checked_path(a) else {
            self.saved.dropped_messages += 1;
            return;
        };
        // A committed prefix of the path it flies: it goes on from where it
        // is, exactly as planned (the prefix stops it has passed are done).
        // Late past the prefix, it skips it (done as well): what follows
        // was planned from its end, so it is off plan.
        let n_prefix = (a.n_prefix as usize).min(path.len());
        let joined = self.joined(a, n_prefix);
        let late = joined == Joined::Past;
        let skip = match joined {
            Joined::At(passed) => passed,
            Joined::Past => n_prefix,
            Joined::Off => 0,
        };
        let done = path.drain(..skip).filter(|w| w.action == StopAction::Collect).count() as u32;
        // Joined, it is as much on time as it was.
        if !matches!(joined, Joined::At(_)) {
            self.on_time = !late;
        }
        tracing::debug!(
            epoch = a.epoch,
            n_prefix,
            ?joined,
            late,
            was = self.epoch,
            commit_from = a.commit_from,
            at = ?self.at,
            front = ?self.waypoints.front().map(|w| w.index),
            "assignment"
        );
        // In flight, the leg is finished first: the plan starts at its end.
        if let (None, Some((_, to))) = (self.at, self.leg) {
            if path.front().is_none_or(|w| w.node != to) {
                let rest = (self.p.pos(to) - self.pos).norm();
                let arrive = self.t + rest / self.p.uavs[self.u].speed;
                path.push_front(Waypoint::hop(to, StopAction::Pass, rest, arrive, true));
            }
        }
        if let Some(here) = self.at {
            // Standing at a node: a path that starts there starts here (a
            // joined path's first stop is the one it is at).
            if !matches!(joined, Joined::At(_))
                && path.front().is_some_and(|w| w.node == here && w.action == StopAction::Pass)
            {
                path.pop_front();
            }
            // The transfer time of a collection is spent whatever comes next.
            if let Some(AtStop { served_at: Some(start), .. }) = self.stop {
                let service = self.waypoints.front().map_or(0.0, |w| w.service);
                self.hold_until = self.hold_until.max(start + service);
            }
            match path.front() {
                Some(first) if first.node != here => {
                    // Leaving, free: no earlier than it hears of the plan
                    // (a stop it stood at is left at once, the rest of its
                    // transfer time spent).
                    if self.busy_until() < 0.0 {
                        self.t = self.t.max(now);
                    }
                    self.stop = None;
                    // It leaves when the plan says ([`Agent::advance`]; it
                    // is planned to leave a little after the plan is made,
                    // so its times hold), unless it heard of it too late.
                    let leave = first.arrive - first.leg_m / self.p.uavs[self.u].speed;
                    if first.planned && leave < self.t - EPS {
                        self.on_time = false;
                    }
                }
                Some(_) => {}
                None => self.stop = None,
            }
        }
        self.epoch = a.epoch;
        self.round = a.round;
        self.path_len = a.n_stops;
        self.epoch_recv_ns = read_ns;
        self.done = done;
        self.waypoints = path;
    }
}
