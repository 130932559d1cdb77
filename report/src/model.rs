//! The problem as resolved (positions projected, links applied, distances
//! over P computed), as JSON, for solvers outside datamule (the OR-Tools
//! comparison in `scripts/`): everything they need to plan exactly the
//! model datamule plans, at a round start.

use datamule_planner::model::{Node, Problem};
use serde::Serialize;

/// `datamule model SCENARIO`.
#[derive(Debug, Clone, Serialize)]
pub struct ModelJson {
    pub scenario: String,
    pub alpha: f64,
    pub beta: f64,
    pub gamma: f64,
    pub bases: Vec<BaseJson>,
    pub sinks: Vec<SinkJson>,
    pub uavs: Vec<UavJson>,
    /// `dist[i][j]` over P, metres; nodes are the bases, then the sinks.
    /// Null where P does not connect them.
    pub dist: Vec<Vec<Option<f64>>>,
    /// `delivery[s][b]`: the shortest delivery path from sink s to base b,
    /// metres (bases are never intermediates); null where none.
    pub delivery: Vec<Vec<Option<f64>>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct BaseJson {
    pub id: String,
    pub capacity: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct SinkJson {
    pub id: String,
    /// r_i, minutes after the round start.
    pub revisit: f64,
    pub service: f64,
    pub energy: f64,
    pub max_wait: Option<f64>,
    pub max_late: Option<f64>,
    pub bytes: u64,
}

#[derive(Debug, Clone, Serialize)]
pub struct UavJson {
    pub id: String,
    /// Index of its start base.
    pub base: usize,
    pub speed: f64,
    pub energy_per_m: f64,
    pub battery: Option<f64>,
    pub memory: Option<u64>,
}

impl ModelJson {
    pub fn new(p: &Problem) -> Self {
        let nodes: Vec<Node> = (0..p.bases.len()).map(Node::Base).chain((0..p.sinks.len()).map(Node::Sink)).collect();
        let finite = |d: f64| d.is_finite().then_some(d);
        let none = vec![false; p.sinks.len()];
        ModelJson {
            scenario: p.name.clone(),
            alpha: p.weights.alpha,
            beta: p.weights.beta,
            gamma: p.weights.gamma,
            bases: p.bases.iter().map(|b| BaseJson { id: b.id.clone(), capacity: b.capacity }).collect(),
            sinks: p
                .sinks
                .iter()
                .map(|s| SinkJson {
                    id: s.id.clone(),
                    revisit: s.revisit,
                    service: s.service,
                    energy: s.energy,
                    max_wait: s.max_wait,
                    max_late: s.max_late,
                    bytes: s.bytes,
                })
                .collect(),
            uavs: p
                .uavs
                .iter()
                .map(|u| UavJson {
                    id: u.id.clone(),
                    base: u.base,
                    speed: u.speed,
                    energy_per_m: u.energy_per_m,
                    battery: u.battery,
                    memory: u.memory,
                })
                .collect(),
            dist: nodes.iter().map(|&a| nodes.iter().map(|&b| finite(p.dist(a, b))).collect()).collect(),
            delivery: (0..p.sinks.len())
                .map(|s| {
                    let paths = p.metric.delivery_paths(Node::Sink(s), &none);
                    paths.into_iter().map(|d| d.map(|d| d.length)).collect()
                })
                .collect(),
        }
    }
}
