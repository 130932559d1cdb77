//! The open sinks of a round, with a uniform grid over their positions so
//! that a UAV's cheapest next sink is found without scanning all of them.
//!
//! The Eq. 2 cost of a step is at least `k * d + gamma * e_min` (waiting and
//! lateness terms are never negative), and `d` is at least the planar
//! distance to a grid cell. Rings of cells are searched outwards until that
//! bound exceeds the best cost found. The grid is used only where sink-sink
//! distance is Euclidean (complete sink-sink links) and the UAV stands at a
//! sink; from a base, or over a sparse graph, the open sinks are scanned.

use crate::cost::{visit, Cursor, Visit};
use crate::model::{Node, Problem};
use crate::state::PlanState;

/// Target sinks per grid cell: small enough that a query touches few
/// sinks, large enough that rings are not mostly empty early on.
const SINKS_PER_CELL: f64 = 2.0;

#[derive(Debug)]
pub(crate) struct SinkPool {
    live: Vec<bool>,
    list: Vec<usize>,
    slot: Vec<usize>,
    grid: Option<Grid>,
    e_min: f64,
}

#[derive(Debug)]
struct Grid {
    x0: f64,
    y0: f64,
    cell: f64,
    nx: usize,
    ny: usize,
    cells: Vec<Vec<usize>>,
    of: Vec<usize>,
}

impl SinkPool {
    /// The sinks open in `state`.
    pub fn new(problem: &Problem, state: &PlanState) -> Self {
        let n = problem.sinks.len();
        let live: Vec<bool> = state.sinks.iter().map(|s| !s.taken).collect();
        let list: Vec<usize> = (0..n).filter(|&s| live[s]).collect();
        let mut slot = vec![usize::MAX; n];
        for (i, &s) in list.iter().enumerate() {
            slot[s] = i;
        }
        let grid = problem.metric.is_complete().then(|| Grid::new(problem, &list));
        let e_min = list.iter().map(|&s| problem.sinks[s].energy).fold(f64::INFINITY, f64::min);
        SinkPool { live, list, slot, grid, e_min }
    }

    pub fn is_live(&self, sink: usize) -> bool {
        self.live[sink]
    }

    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// Remove a sink from the pool.
    pub fn take(&mut self, sink: usize) {
        if !self.live[sink] {
            return;
        }
        self.live[sink] = false;
        let i = self.slot[sink];
        self.list.swap_remove(i);
        if let Some(&moved) = self.list.get(i) {
            self.slot[moved] = i;
        }
        if let Some(g) = &mut self.grid {
            let cell = &mut g.cells[g.of[sink]];
            if let Some(k) = cell.iter().position(|&s| s == sink) {
                cell.swap_remove(k);
            }
        }
    }

    /// The cheapest feasible next sink for UAV `u` at `cur` (Eq. 2), ties
    /// to the lower sink id.
    pub fn best(&self, problem: &Problem, state: &PlanState, u: usize, cur: &Cursor) -> Option<Visit> {
        let mut best: Option<(Visit, f64)> = None;
        let consider = |best: &mut Option<(Visit, f64)>, s: usize| {
            if let Ok(v) = visit(problem, state, u, cur, s) {
                let c = v.step_cost();
                let better = match best {
                    None => true,
                    Some((b, bc)) => c < *bc || (c == *bc && problem.sink_rank(s) < problem.sink_rank(b.sink)),
                };
                if better {
                    *best = Some((v, c));
                }
            }
        };
        match (&self.grid, cur.node) {
            (Some(g), Node::Sink(at)) => {
                let k = problem.uavs[u].energy_per_m;
                let floor = problem.weights.gamma * self.e_min;
                let p = problem.sinks[at].pos;
                let (cx, cy) = g.cell_of(p.x, p.y);
                let max_r = cx.max(g.nx - 1 - cx).max(cy).max(g.ny - 1 - cy);
                for r in 0..=max_r {
                    // Strictly greater: an equal bound may still hide a tie
                    // with a lower id.
                    let gap = r.saturating_sub(1) as f64 * g.cell;
                    if best.as_ref().is_some_and(|(_, bc)| k * gap + floor > *bc) {
                        break;
                    }
                    g.ring(cx, cy, r, |cell| {
                        for &s in &g.cells[cell] {
                            consider(&mut best, s);
                        }
                    });
                }
            }
            _ => {
                for &s in &self.list {
                    consider(&mut best, s);
                }
            }
        }
        best.map(|(v, _)| v)
    }
}

impl Grid {
    fn new(problem: &Problem, list: &[usize]) -> Self {
        let n = problem.sinks.len();
        let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for s in &problem.sinks {
            x0 = x0.min(s.pos.x);
            y0 = y0.min(s.pos.y);
            x1 = x1.max(s.pos.x);
            y1 = y1.max(s.pos.y);
        }
        if n == 0 {
            (x0, y0, x1, y1) = (0.0, 0.0, 1.0, 1.0);
        }
        let (w, h) = ((x1 - x0).max(1e-6), (y1 - y0).max(1e-6));
        let cells_wanted = (n as f64 / SINKS_PER_CELL).max(1.0);
        let cell = (w * h / cells_wanted).sqrt().max(w.max(h) / 4096.0).max(1e-6);
        let nx = ((w / cell).floor() as usize + 1).min(4096);
        let ny = ((h / cell).floor() as usize + 1).min(4096);
        let mut g = Grid { x0, y0, cell, nx, ny, cells: vec![Vec::new(); nx * ny], of: vec![0; n] };
        for (s, sink) in problem.sinks.iter().enumerate() {
            let (cx, cy) = g.cell_of(sink.pos.x, sink.pos.y);
            g.of[s] = cy * nx + cx;
        }
        for &s in list {
            g.cells[g.of[s]].push(s);
        }
        g
    }

    fn cell_of(&self, x: f64, y: f64) -> (usize, usize) {
        let cx = ((x - self.x0) / self.cell).floor().clamp(0.0, (self.nx - 1) as f64) as usize;
        let cy = ((y - self.y0) / self.cell).floor().clamp(0.0, (self.ny - 1) as f64) as usize;
        (cx, cy)
    }

    /// Visit the cells at Chebyshev distance exactly `r` from (cx, cy).
    fn ring(&self, cx: usize, cy: usize, r: usize, mut f: impl FnMut(usize)) {
        let (cx, cy, r) = (cx as isize, cy as isize, r as isize);
        for dy in -r..=r {
            let y = cy + dy;
            if y < 0 || y >= self.ny as isize {
                continue;
            }
            let step = if dy.abs() == r { 1 } else { (2 * r).max(1) };
            let mut dx = -r;
            while dx <= r {
                let x = cx + dx;
                if x >= 0 && x < self.nx as isize {
                    f(y as usize * self.nx + x as usize);
                }
                dx += step;
            }
        }
    }
}
