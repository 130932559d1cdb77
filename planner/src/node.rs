//! The two things both the model and the move graph speak of: a node of P
//! and a position. Their own module, so that `model` (which holds the
//! graph's metric) and `graph` (which measures between nodes) need not
//! import each other.

use nalgebra::Point3;

/// A point in the scenario's local east-north-up frame, metres.
pub type Pos = Point3<f64>;

/// A node of the move graph: bases first, then sinks, by index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Node {
    Base(usize),
    Sink(usize),
}
