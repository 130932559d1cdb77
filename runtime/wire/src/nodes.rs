//! Planner nodes on the wire: bases `0..nb`, sinks `nb..`, and
//! [`NO_NODE`] for none. The one conversion every process uses.

use datamule_planner::model::Node;
use datamule_planner::Problem;

use datamule_abi::{WireNode, NO_NODE};

/// Decode a wire node; None for [`NO_NODE`] or out of range.
pub fn node_from_wire(p: &Problem, n: WireNode) -> Option<Node> {
    let nb = p.bases.len() as i32;
    match n {
        n if n < 0 => None,
        n if n < nb => Some(Node::Base(n as usize)),
        n if ((n - nb) as usize) < p.sinks.len() => Some(Node::Sink((n - nb) as usize)),
        _ => None,
    }
}

/// Encode a planner node.
pub fn node_to_wire(p: &Problem, n: Node) -> WireNode {
    match n {
        Node::Base(b) => b as WireNode,
        Node::Sink(s) => (p.bases.len() + s) as WireNode,
    }
}

/// Encode an optional node ([`NO_NODE`] for none).
pub fn opt_node_to_wire(p: &Problem, n: Option<Node>) -> WireNode {
    n.map_or(NO_NODE, |n| node_to_wire(p, n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nodes_round_trip_and_out_of_range_is_none() {
        let s = datamule_planner::Scenario::default_scenario();
        let p = &s.problem;
        for n in [Node::Base(0), Node::Base(p.bases.len() - 1), Node::Sink(0), Node::Sink(p.sinks.len() - 1)] {
            assert_eq!(node_from_wire(p, node_to_wire(p, n)), Some(n));
        }
        assert_eq!(node_from_wire(p, NO_NODE), None);
        assert_eq!(node_from_wire(p, (p.bases.len() + p.sinks.len()) as WireNode), None);
        assert_eq!(opt_node_to_wire(p, None), NO_NODE);
    }
}
