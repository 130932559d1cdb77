//! From a planned route to what a UAV flies, on the wire: the planner's
//! flown path ([`datamule_planner::flight`]) as assignment stops, each
//! collection with the sink's maturity, transfer time and bounds.

use datamule_abi::allocator_to_uav::{Stop, StopAction};
use datamule_planner::flight::{flown_path, Action};
use datamule_planner::model::{Node, Problem};
use datamule_planner::plan::Route;
use datamule_planner::PlanState;
use datamule_wire::nodes::node_to_wire;

/// The path of `route` from `state` as stops (empty for a UAV that stays).
/// None if P does not connect two consecutive nodes (a plan never asks that).
pub fn route_path(p: &Problem, state: &PlanState, route: &Route) -> Option<Vec<Stop>> {
    let path = flown_path(p, state, route)?;
    Some(
        path.into_iter()
            .map(|w| {
                let stop = Stop { node: node_to_wire(p, w.node), leg_m: w.leg_m, arrive: w.arrive, ..Stop::default() };
                match (w.action, w.node) {
                    (Action::Collect, Node::Sink(s)) => {
                        let sink = &p.sinks[s];
                        let ready_at = state.sinks[s].ready_at;
                        Stop {
                            action: StopAction::Collect as u32,
                            ready_at,
                            service: sink.service,
                            max_wait: sink.max_wait.unwrap_or(-1.0),
                            latest: sink.max_late.map_or(-1.0, |l| ready_at + l),
                            ..stop
                        }
                    }
                    (Action::Land, _) => Stop { action: StopAction::Land as u32, ..stop },
                    _ => Stop { action: StopAction::Pass as u32, ..stop },
                }
            })
            .collect(),
    )
}
