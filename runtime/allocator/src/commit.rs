//! The committed prefix of a UAV's route: what a UAV flying its assignment
//! on time will have flown before a new plan can reach it.
//!
//! A UAV flies its path exactly in scenario time, so while its telemetry
//! says it is on plan (the index of its next stop, its arrivals the planned
//! ones) the allocator knows where it will be at any time without asking.
//! A new plan starts where the UAV will be once the plan can have reached
//! it (now plus the dispatch lead): at the first stop of the current path
//! it leaves after that time. The stops up to there are the prefix: they
//! are copied into the new assignment unchanged, and the UAV joins the new
//! path at the stop it is at, so what it flies is a planned path with its
//! planned times whichever assignment it heard last. Without a prefix (a
//! UAV off plan, or none yet), the UAV is planned from its telemetry.
//!
//! A route of an earlier round is flown to its landing before the new
//! round's: the prefix then runs through the landing, on plan or off (see
//! [`commit`]), and the new route starts at that base. Without this a UAV
//! caught in flight by each round's plan had the new round's sinks put
//! before its landing, round after round, and could carry what it
//! collected to the end of the run.

use datamule_abi::allocator_to_uav::{Assignment, Stop, StopAction};
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_planner::model::{Node, Problem};
use datamule_planner::Location;
use datamule_wire::nodes::node_from_wire;

use crate::state::UavView;

/// A UAV's committed prefix and where the new route starts.
#[derive(Debug, Clone, PartialEq)]
pub struct Commit {
    /// The epoch whose path the prefix comes from, and the prefix's first
    /// stop in it.
    pub epoch: u64,
    pub from: u32,
    /// The stops, as planned.
    pub stops: Vec<Stop>,
    /// Where and until when the UAV stands at the prefix's end
    /// ([`Location::Busy`]).
    pub at: Location,
    /// Flight energy used and bytes on board at the prefix's end.
    pub energy_used: f64,
    pub carried_bytes: u64,
    /// The sinks the prefix collects.
    pub sinks: Vec<usize>,
    /// What flying the prefix from the UAV's report costs (Eq. 1 terms:
    /// flight energy, waiting, lateness and transfer energy of the
    /// collections still to do), so a plan's Z can count it.
    pub cost: f64,
}

/// UAV `u`'s prefix of `cur` past `horizon` (scenario minutes), from its
/// view (its last telemetry, the assignments sent to it), for a plan of
/// round `round`; `bytes(s)`: what collecting
/// sink `s` puts on board. None when it is not flying `cur` on time (but
/// see below), is not heard from or not found on `cur`, or still stands where it is at `horizon` (then it is planned from its
/// telemetry).
///
/// A route begun is finished through its landing first when it is of an
/// earlier round (each round starts from the base where the last one
/// ended, so what was collected is delivered before more is) or its
/// landing is committed already (in `cur`'s prefix). Then the prefix runs
/// to the landing even off plan: timed from the telemetry as the UAV will
/// fly it ([`late_times`]).
pub fn commit(
    p: &Problem,
    u: usize,
    cur: &Assignment,
    view: &UavView,
    horizon: f64,
    round: u32,
    bytes: impl Fn(usize) -> u64,
) -> Option<Commit> {
    let t = view.last.as_ref()?;
    let on_plan = t.path_index >= 0;
    let index = usize::try_from(if on_plan { t.path_index } else { t.stop_index }).ok()?;
    // Where it is on `cur`: it flies it, or an epoch whose stops from there
    // on each assignment since has carried over (it will join `cur` when
    // it hears of it, before this plan).
    let j = view.position(cur, t.epoch, index)?;
    let stops = cur.stops();
    let first = stops.get(j)?;
    let uav = &p.uavs[u];
    let standing = node_from_wire(p, t.at);
    // (Standing at a base with nothing on board, it has no route begun.)
    let begun = !matches!(standing, Some(Node::Base(_))) || t.carried_readings > 0;
    let landing = (j..stops.len()).find(|&i| stops[i].action == StopAction::Land as u32);
    let land_first = begun && landing.is_some_and(|l| cur.round < round || l < cur.n_prefix as usize);
    if !on_plan && !land_first {
        return None;
    }
    // Standing somewhere before the leg to stop j (where it started): it
    // leaves when the plan says.
    let before = standing.is_some_and(|n| node_from_wire(p, first.node) != Some(n));
    if before && !land_first && first.arrive - first.leg_m / uav.speed >= horizon {
        return None;
    }
    let k = match (on_plan, landing.filter(|_| land_first)) {
        (true, l) => {
            let k = (j..stops.len()).find(|&i| leaves(stops, i, uav.speed) >= horizon);
            k.max(l)?
        }
        (false, l) => l?,
    };
    let timed = if on_plan {
        (j..=k)
            .map(|i| {
                let s = &stops[i];
                let start = if s.action == StopAction::Collect as u32 { s.departure() - s.service } else { s.arrive };
                Timed { arrive: s.arrive, start, leave: leaves(stops, i, uav.speed) }
            })
            .collect()
    } else {
        late_times(stops, j, k, t, uav.speed, standing.map(|_| before))
    };
    let to_first = match standing {
        None => t.leg_remaining_m,
        Some(_) if before => first.leg_m,
        Some(_) => 0.0,
    };
    let w = &p.weights;
    let mut energy_used = t.energy_used + uav.energy_per_m * to_first;
    let mut cost = uav.energy_per_m * to_first;
    let mut carried_bytes = t.carried_bytes;
    let mut sinks = Vec::new();
    for (i, (s, tm)) in stops[j..=k].iter().zip(&timed).enumerate() {
        if i > 0 {
            energy_used += uav.energy_per_m * s.leg_m;
            cost += uav.energy_per_m * s.leg_m;
        }
        match (StopAction::from_wire(s.action), node_from_wire(p, s.node)) {
            (Some(StopAction::Collect), Some(Node::Sink(x))) => {
                // The stop it stands at may be collected already.
                if i > 0 || before || standing.is_none() || t.last_collected != x as i32 {
                    carried_bytes += bytes(x);
                    let late = (tm.arrive - s.ready_at).max(0.0);
                    cost += w.alpha * (tm.start - tm.arrive) + w.beta * late + w.gamma * p.sinks[x].energy;
                }
                sinks.push(x);
            }
            (Some(StopAction::Land), _) => {
                energy_used = 0.0;
                carried_bytes = 0;
            }
            _ => {}
        }
    }
    let (end, tm) = (&stops[k], timed.last()?);
    let until = if end.action == StopAction::Land as u32 { tm.arrive.max(horizon) } else { tm.leave };
    Some(Commit {
        epoch: cur.epoch,
        from: j as u32,
        stops: stops[j..=k].to_vec(),
        at: Location::Busy { at: node_from_wire(p, end.node)?, until },
        energy_used,
        carried_bytes,
        sinks,
        cost,
    })
}

/// When a UAV on time leaves stop `i`: [`Stop::departure`], or for a
/// landing with more to fly, when the next leg starts.
fn leaves(stops: &[Stop], i: usize, speed: f64) -> f64 {
    match stops.get(i + 1) {
        Some(next) if stops[i].action == StopAction::Land as u32 => next.arrive - next.leg_m / speed,
        _ => stops[i].departure(),
    }
}

/// A stop as flown: arrival, start of the collection (the arrival for
/// other stops), departure.
#[derive(Debug, Clone, Copy)]
struct Timed {
    arrive: f64,
    start: f64,
    leave: f64,
}

/// Stops `j..=k` as a UAV off plan will fly them from its telemetry `t`, as
/// its flight model does: at its speed, leaving a node no earlier than the
/// plan says, a collection started when the data is mature (waiting no
/// longer than its bound) and lasting the transfer time. `standing`:
/// None in flight to stop j, else whether it stands before the leg to it
/// (true) or at it (false).
fn late_times(stops: &[Stop], j: usize, k: usize, t: &Telemetry, speed: f64, standing: Option<bool>) -> Vec<Timed> {
    let mut out: Vec<Timed> = Vec::with_capacity(k + 1 - j);
    for (i, s) in stops.iter().enumerate().take(k + 1).skip(j) {
        let leave_plan = s.arrive - s.leg_m / speed;
        let arrive = match (out.last(), standing) {
            (Some(prev), _) => prev.leave.max(leave_plan) + s.leg_m / speed,
            (None, None) => t.at_time + t.leg_remaining_m / speed,
            (None, Some(true)) => t.at_time.max(t.busy_until).max(leave_plan) + s.leg_m / speed,
            (None, Some(false)) => t.at_time,
        };
        let (start, leave) = if s.action == StopAction::Collect as u32 {
            let mut start = arrive.max(s.ready_at);
            if s.max_wait >= 0.0 {
                start = start.min(arrive + s.max_wait);
            }
            match (i == j, standing) {
                // Standing at it and committed there (collecting, or the
                // transfer time): it leaves when that ends.
                (true, Some(false)) if t.busy_until >= 0.0 => (start.min(t.busy_until), t.busy_until.max(t.at_time)),
                _ => (start, start + s.service),
            }
        } else {
            (arrive, arrive)
        };
        out.push(Timed { arrive, start, leave });
    }
    out
}
