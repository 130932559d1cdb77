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

use datamule_planner::model::{Node, Problem};
use datamule_planner::Location;
use datamule_wire::abi::allocator_to_uav::{Assignment, Stop, StopAction};
use datamule_wire::abi::uav_to_allocator::Telemetry;
use datamule_wire::nodes::node_from_wire;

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
/// telemetry `t`; `bytes(s)`: what collecting sink `s` puts on board. None
/// when it is not flying `cur` on time, or still stands where it is at
/// `horizon` (then it is planned from its telemetry).
pub fn commit(
    p: &Problem,
    u: usize,
    cur: &Assignment,
    t: &Telemetry,
    horizon: f64,
    bytes: impl Fn(usize) -> u64,
) -> Option<Commit> {
    if t.path_index < 0 {
        return None;
    }
    // Where it is on `cur`: it flies it, or the epoch `cur`'s prefix comes
    // from (it will join `cur` when it hears of it, before this plan).
    let j = if t.epoch == cur.epoch {
        t.path_index as usize
    } else if t.epoch == cur.commit_from && cur.commit_from > 0 {
        let j = (t.path_index as usize).checked_sub(cur.prefix_from as usize)?;
        if j >= cur.n_prefix as usize {
            return None;
        }
        j
    } else {
        return None;
    };
    let stops = cur.stops();
    let first = stops.get(j)?;
    let uav = &p.uavs[u];
    let standing = node_from_wire(p, t.at);
    // Standing somewhere before the leg to stop j (where it started): it
    // leaves when the plan says.
    let before = standing.is_some_and(|n| node_from_wire(p, first.node) != Some(n));
    if before && first.arrive - first.leg_m / uav.speed >= horizon {
        return None;
    }
    let k = (j..stops.len()).find(|&i| stops[i].departure() >= horizon)?;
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
    for (i, s) in stops[j..=k].iter().enumerate() {
        if i > 0 {
            energy_used += uav.energy_per_m * s.leg_m;
            cost += uav.energy_per_m * s.leg_m;
        }
        match (StopAction::from_wire(s.action), node_from_wire(p, s.node)) {
            (Some(StopAction::Collect), Some(Node::Sink(x))) => {
                // The stop it stands at may be collected already.
                if i > 0 || t.last_collected != x as i32 || standing.is_none() {
                    carried_bytes += bytes(x);
                    let wait = s.departure() - s.service - s.arrive;
                    let late = (s.arrive - s.ready_at).max(0.0);
                    cost += w.alpha * wait + w.beta * late + w.gamma * p.sinks[x].energy;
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
    let end = &stops[k];
    let until = if end.action == StopAction::Land as u32 { end.arrive.max(horizon) } else { end.departure() };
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
