//! When the search stops, and how far along it is (which sets the
//! annealing temperature): after a number of iterations, after a wall
//! time, or at whichever comes first.
//!
//! The planner reads no clock otherwise. With an iteration budget alone it
//! reads none at all, so the result depends only on the inputs and the
//! seed (tests and `--iterations` are reproducible); a time budget makes
//! the search anytime: it returns the best plan found when time is up.

use std::time::{Duration, Instant};

/// The search's budget.
#[derive(Debug, Clone)]
pub(super) struct Clock {
    started: Option<Instant>,
    budget: Option<Duration>,
    iterations: Option<u64>,
}

impl Clock {
    pub fn start(budget: Option<Duration>, iterations: Option<u64>) -> Clock {
        Clock { started: budget.map(|_| Instant::now()), budget, iterations }
    }

    /// The same clock, its time budget cut to `share` of the whole (the
    /// rest left for what follows); an iteration budget is unchanged.
    pub fn share(&self, share: f64) -> Clock {
        Clock { budget: self.budget.map(|b| b.mul_f64(share)), ..self.clone() }
    }

    /// How far along the search is after `iteration` iterations, 0 to 1.
    pub fn fraction(&self, iteration: u64) -> f64 {
        let by_count = self.iterations.map_or(0.0, |n| iteration as f64 / n.max(1) as f64);
        let by_time = match (self.started, self.budget) {
            (Some(t), Some(b)) => t.elapsed().as_secs_f64() / b.as_secs_f64().max(1e-9),
            _ => 0.0,
        };
        by_count.max(by_time).clamp(0.0, 1.0)
    }

    /// Whether the budget is spent.
    pub fn done(&self, iteration: u64) -> bool {
        self.iterations.is_some_and(|n| iteration >= n)
            || matches!((self.started, self.budget), (Some(t), Some(b)) if t.elapsed() >= b)
    }
}
