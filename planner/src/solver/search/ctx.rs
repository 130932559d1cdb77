//! What the search knows before it starts and never changes while it runs:
//! the problem and the state it plans from, each UAV's constants, each
//! sink's delivery options and its nearest neighbours.

use std::cell::{OnceCell, RefCell};
use std::rc::Rc;

use crate::cost::Cursor;
use crate::graph::DeliveryPath;
use crate::model::{Node, Problem};
use crate::state::PlanState;

/// Neighbours kept per sink for the granular neighbourhoods: enough that a
/// good tour's next sink is almost always among them (on uniform networks
/// 99% of optimal TSP edges join a node to one of its 10 nearest; the
/// rest of the margin is for time windows and heterogeneous fleets).
pub(super) const NEIGHBOURS: usize = 16;
/// UAVs kept per sink whose routes a granular move may start with it.
pub(super) const NEAR_ORIGINS: usize = 8;

/// One UAV as the search sees it.
#[derive(Debug, Clone)]
pub(super) struct Uav {
    /// Where its plan starts, and when, with what used and carried.
    pub origin: Node,
    pub t0: f64,
    pub e0: f64,
    pub b0: u64,
    pub speed: f64,
    /// Energy per metre.
    pub k: f64,
    /// Flight energy available (infinite without a battery).
    pub battery: f64,
    /// Bytes it can carry (`u64::MAX` without a limit).
    pub memory: u64,
}

/// A way to deliver from a sink: the shortest path over P to `base`
/// ignoring other UAVs' delivery paths.
#[derive(Debug, Clone)]
pub(super) struct DelOpt {
    pub base: usize,
    pub via: Vec<usize>,
    pub length: f64,
}

/// What the search derives from a problem alone (neighbour lists, the
/// distance matrix, delivery options): built once and shared by every
/// search on that problem, so a re-plan after an event does not rebuild
/// it. Cheap to clone.
#[derive(Debug, Clone)]
pub struct SearchCache {
    sinks: usize,
    bases: usize,
    near: Rc<Vec<Vec<usize>>>,
    nearest_base: Rc<Vec<f64>>,
    capacity: Rc<Vec<usize>>,
    matrix: Option<Rc<[f64]>>,
    del_opts: Rc<RefCell<Vec<Option<Vec<DelOpt>>>>>,
}

impl SearchCache {
    pub fn new(problem: &Problem) -> Self {
        let ns = problem.sinks.len();
        SearchCache {
            sinks: ns,
            bases: problem.bases.len(),
            near: Rc::new(neighbours(problem, NEIGHBOURS)),
            nearest_base: Rc::new((0..ns).map(|s| problem.metric.nearest_base_dist(s)).collect()),
            capacity: Rc::new(problem.bases.iter().map(|b| b.capacity).collect()),
            matrix: (ns <= MATRIX_UP_TO).then(|| {
                let mut m = vec![0.0; ns * ns];
                for i in 0..ns {
                    for j in 0..ns {
                        m[i * ns + j] = problem.dist(Node::Sink(i), Node::Sink(j));
                    }
                }
                Rc::from(m)
            }),
            del_opts: Rc::new(RefCell::new(vec![None; ns])),
        }
    }

    /// Whether the cache was made for a problem of this shape.
    pub fn fits(&self, problem: &Problem) -> bool {
        self.sinks == problem.sinks.len() && self.bases == problem.bases.len()
    }
}

/// The search's fixed inputs.
#[derive(Debug)]
pub(super) struct Ctx<'a> {
    pub problem: &'a Problem,
    pub state: &'a PlanState,
    pub uavs: Vec<Uav>,
    /// Sinks open in the state (not taken).
    pub open: Vec<usize>,
    pub is_open: Vec<bool>,
    /// Per sink: its nearest sinks, nearest first (open or not).
    pub near: Rc<Vec<Vec<usize>>>,
    /// Per UAV, when first asked: the open sinks nearest its origin.
    origin_near: Vec<OnceCell<Vec<usize>>>,
    /// Per sink, when first asked: the UAVs whose origins are nearest it
    /// (the routes a granular move tries to start with it). Lazy, so a
    /// re-plan that touches a few sinks does not pay for all of them.
    near_origins: Vec<OnceCell<Vec<usize>>>,
    /// Per sink: k * nearest-base distance is the battery reserve.
    pub nearest_base: Rc<Vec<f64>>,
    /// Per sink, computed when first needed: delivery options by length.
    del_opts: Rc<RefCell<Vec<Option<Vec<DelOpt>>>>>,
    /// Base capacities.
    pub capacity: Rc<Vec<usize>>,
    /// Sink-to-sink distances as a matrix, on networks small enough
    /// ([`MATRIX_UP_TO`]): looked up rather than computed in the hot loops.
    matrix: Option<Rc<[f64]>>,
}

/// The distance matrix is kept up to this many sinks (1,500^2 * 8 B = 18 MB).
const MATRIX_UP_TO: usize = 1_500;

impl<'a> Ctx<'a> {
    pub fn new(problem: &'a Problem, state: &'a PlanState) -> Self {
        Self::with_cache(problem, state, &SearchCache::new(problem))
    }

    /// The inputs for `state`, with what the problem alone gives taken
    /// from `cache` (made for this problem).
    pub fn with_cache(problem: &'a Problem, state: &'a PlanState, cache: &SearchCache) -> Self {
        debug_assert!(cache.fits(problem));
        let uavs: Vec<Uav> = (0..problem.uavs.len())
            .map(|u| {
                let cur = Cursor::start(problem, state, u);
                let uav = &problem.uavs[u];
                Uav {
                    origin: cur.node,
                    t0: cur.time,
                    e0: cur.energy,
                    b0: cur.bytes,
                    speed: uav.speed,
                    k: uav.energy_per_m,
                    battery: state.uavs[u].battery_left.unwrap_or(f64::INFINITY),
                    memory: uav.memory.unwrap_or(u64::MAX),
                }
            })
            .collect();
        let ns = problem.sinks.len();
        let is_open: Vec<bool> = state.sinks.iter().map(|s| !s.taken).collect();
        let open: Vec<usize> = (0..ns).filter(|&s| is_open[s]).collect();
        Ctx {
            problem,
            state,
            uavs,
            near_origins: (0..ns).map(|_| OnceCell::new()).collect(),
            origin_near: (0..problem.uavs.len()).map(|_| OnceCell::new()).collect(),
            open,
            is_open,
            near: Rc::clone(&cache.near),
            nearest_base: Rc::clone(&cache.nearest_base),
            del_opts: Rc::clone(&cache.del_opts),
            capacity: Rc::clone(&cache.capacity),
            matrix: cache.matrix.clone(),
        }
    }

    /// The open sinks nearest UAV `u`'s origin, nearest first.
    pub fn origin_near(&self, u: usize) -> &[usize] {
        self.origin_near[u].get_or_init(|| {
            let origin = self.uavs[u].origin;
            let d = self.open.iter().map(|&s| (self.problem.dist(origin, Node::Sink(s)), s));
            nearest(d, NEIGHBOURS)
        })
    }

    /// The UAVs whose origins are nearest sink `s`, nearest first.
    pub fn near_origins(&self, s: usize) -> &[usize] {
        self.near_origins[s].get_or_init(|| {
            let d = self.uavs.iter().enumerate().map(|(r, u)| (self.problem.dist(u.origin, Node::Sink(s)), r));
            nearest(d, NEAR_ORIGINS)
        })
    }

    pub fn dist(&self, a: Node, b: Node) -> f64 {
        match (a, b, &self.matrix) {
            (Node::Sink(i), Node::Sink(j), Some(m)) => m[i * self.is_open.len() + j],
            _ => self.problem.dist(a, b),
        }
    }

    /// Delivery options from sink `s`, shortest first.
    pub fn delivery_options(&self, s: usize) -> std::cell::Ref<'_, Vec<DelOpt>> {
        {
            let mut cache = self.del_opts.borrow_mut();
            if cache[s].is_none() {
                let none = vec![false; self.problem.sinks.len()];
                let mut opts: Vec<DelOpt> = self
                    .problem
                    .metric
                    .delivery_paths(Node::Sink(s), &none)
                    .into_iter()
                    .flatten()
                    .map(|p| DelOpt { base: p.base, via: p.via, length: p.length })
                    .collect();
                opts.sort_by(|a, b| {
                    a.length
                        .total_cmp(&b.length)
                        .then(self.problem.base_rank(a.base).cmp(&self.problem.base_rank(b.base)))
                });
                cache[s] = Some(opts);
            }
        }
        std::cell::Ref::map(self.del_opts.borrow(), |c| c[s].as_ref().expect("filled above"))
    }

    /// The shortest delivery from `from` to each base avoiding `blocked`
    /// sinks (the slow path, when the shortest path crosses another UAV's).
    pub fn delivery_avoiding(&self, from: Node, blocked: impl Fn(usize) -> bool) -> Vec<Option<DeliveryPath>> {
        self.problem.metric.delivery_paths_avoiding(from, blocked)
    }
}

/// The `k` nearest of `(distance, index)` pairs, nearest first (ties to the
/// lower index); infinite distances are left out.
fn nearest(d: impl Iterator<Item = (f64, usize)>, k: usize) -> Vec<usize> {
    let mut d: Vec<(f64, usize)> = d.filter(|(d, _)| d.is_finite()).collect();
    let k = k.min(d.len());
    if k < d.len() {
        d.select_nth_unstable_by(k, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        d.truncate(k);
    }
    d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    d.into_iter().map(|(_, i)| i).collect()
}

/// Each sink's `k` nearest other sinks over P, nearest first (ties to the
/// lower index, so the lists are deterministic).
fn neighbours(problem: &Problem, k: usize) -> Vec<Vec<usize>> {
    let ns = problem.sinks.len();
    let k = k.min(ns.saturating_sub(1));
    if problem.metric.is_complete() && ns > 2_000 {
        return grid_neighbours(problem, k);
    }
    (0..ns)
        .map(|s| nearest((0..ns).filter(|&t| t != s).map(|t| (problem.dist(Node::Sink(s), Node::Sink(t)), t)), k))
        .collect()
}

/// Nearest neighbours through a uniform grid (complete sink-sink links:
/// distance is Euclidean), rings searched outwards until the k-th best is
/// closer than the next ring can be.
fn grid_neighbours(problem: &Problem, k: usize) -> Vec<Vec<usize>> {
    let sinks = &problem.sinks;
    let ns = sinks.len();
    let (mut x0, mut y0, mut x1, mut y1) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for s in sinks {
        x0 = x0.min(s.pos.x);
        y0 = y0.min(s.pos.y);
        x1 = x1.max(s.pos.x);
        y1 = y1.max(s.pos.y);
    }
    let (w, h) = ((x1 - x0).max(1e-6), (y1 - y0).max(1e-6));
    // About two sinks a cell.
    let cell = (w * h / (ns as f64 / 2.0)).sqrt().max(1e-6);
    let nx = ((w / cell) as usize + 1).min(4096);
    let ny = ((h / cell) as usize + 1).min(4096);
    let at = |x: f64, y: f64| {
        let cx = (((x - x0) / cell) as usize).min(nx - 1);
        let cy = (((y - y0) / cell) as usize).min(ny - 1);
        (cx, cy)
    };
    let mut cells: Vec<Vec<usize>> = vec![Vec::new(); nx * ny];
    for (i, s) in sinks.iter().enumerate() {
        let (cx, cy) = at(s.pos.x, s.pos.y);
        cells[cy * nx + cx].push(i);
    }
    (0..ns)
        .map(|s| {
            let p = sinks[s].pos;
            let (cx, cy) = at(p.x, p.y);
            let mut found: Vec<(f64, usize)> = Vec::new();
            let max_r = nx.max(ny);
            for r in 0..=max_r {
                // The nearest point of ring r is at least (r - 1) cells away.
                if found.len() >= k {
                    found.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                    found.truncate(k);
                    if found[k - 1].0 < (r as f64 - 1.0) * cell {
                        break;
                    }
                }
                let (r, cxi, cyi) = (r as isize, cx as isize, cy as isize);
                for dy in -r..=r {
                    let y = cyi + dy;
                    if y < 0 || y >= ny as isize {
                        continue;
                    }
                    let step = if dy.abs() == r { 1 } else { (2 * r).max(1) };
                    let mut dx = -r;
                    while dx <= r {
                        let x = cxi + dx;
                        if x >= 0 && x < nx as isize {
                            for &t in &cells[y as usize * nx + x as usize] {
                                if t != s {
                                    found.push(((sinks[t].pos - p).norm(), t));
                                }
                            }
                        }
                        dx += step;
                    }
                }
            }
            found.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            found.truncate(k);
            found.into_iter().map(|(_, t)| t).collect()
        })
        .collect()
}
