//! `search`: ruin-and-recreate with simulated annealing, over exactly the
//! model of docs/model.md (soft early and late penalties, hard bounds with
//! optional sinks, heterogeneous speeds and energy rates, batteries and
//! memory, open routes ending at any base with room, delivery paths that
//! share no intermediate), minimising (unvisited sinks, Z)
//! lexicographically.
//!
//! 1. Start: the cooperative plan (or, warm, a previous plan repaired for
//!    the new state), and, on networks small enough, a cheapest-insertion
//!    construction; the better is kept. Local search ([`improve`]) to a
//!    local optimum.
//! 2. Iterate: take strings of sinks off the routes near a random seed
//!    ([`ruin`], SISR's adjacent string removal), insert them and every
//!    unvisited sink again, in a random order and each at its cheapest
//!    position among granular candidates (next to its nearest sinks and at
//!    the front of its nearest UAVs' routes), skipping a position now and
//!    then and, early on, pricing with a little noise ([`insert`]); move
//!    the ends of the touched routes to the nearest base with room;
//!    accept the result by the annealing rule on Z (always when it visits
//!    more sinks, never when fewer), with a temperature falling from a
//!    share of the average cost of a visit to a hundredth of that. A
//!    search stuck for long restarts from a noised construction (on
//!    networks small enough). Every move and insertion is priced without
//!    re-evaluating a plan ([`route`]).
//! 3. The best plan found gets a last local search; it is evaluated by the
//!    one cost model ([`RoundPlan::evaluate`]) and returned only if it is
//!    feasible and no worse than the start, which is returned otherwise.
//!
//! Deterministic for a seed and an iteration budget; anytime with a time
//! budget (see [`clock`]).

mod clock;
mod ctx;
mod improve;
mod insert;
mod route;
mod ruin;
mod solution;
#[cfg(test)]
mod tests;
mod warm;

use std::time::Duration;

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use self::clock::Clock;
use self::ctx::Ctx;
pub use self::ctx::SearchCache;
use self::insert::Stray;
use self::solution::{Key, Solution};
use super::{check_state, Cooperative, SolveError, Solver};
use crate::model::{Node, Problem};
use crate::plan::RoundPlan;
use crate::state::PlanState;

/// The construction by insertion is tried up to this many open sinks
/// (above, each of its insertions scans granular positions only and the
/// cooperative plan is the better start anyway).
const CONSTRUCT_UP_TO: usize = 2_000;
/// Share of a time budget for construction and ruin-and-recreate; the rest
/// is the final local search's.
const SEARCH_SHARE: f64 = 0.95;
/// Chance to skip a position in recreate (SISR's blink rate).
const BLINK: f64 = 0.01;
/// Share of recreates with noised insertion costs, and the noise, as a
/// share of the start's average cost per visited sink.
const NOISY: f64 = 0.3;
const NOISE: f64 = 0.2;
/// Iterations without a new best after which the search starts again from
/// a new construction: at least this many, and this many per open sink.
const RESTART_AFTER: u64 = 1_000;
const RESTART_PER_SINK: u64 = 50;
/// The noise of a restart's construction (as [`NOISE`]).
const RESTART_NOISE: f64 = 0.5;
/// Annealing temperatures, as shares of the start's average cost per
/// visited sink.
const T_START: f64 = 0.3;
const T_END: f64 = 0.003;

/// The search solver and its budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Search {
    /// Wall time to search (None: no time limit).
    pub budget: Option<Duration>,
    /// Ruin-and-recreate iterations (None: no limit).
    pub iterations: Option<u64>,
    pub seed: u64,
    /// A local search to a local optimum at the start and on the best
    /// plan at the end (off: iterations only, for re-plans that must take
    /// well under a millisecond on large networks).
    pub local_search: bool,
}

impl Default for Search {
    /// One second.
    fn default() -> Self {
        Search { budget: Some(Duration::from_secs(1)), iterations: None, seed: 1, local_search: true }
    }
}

impl Solver for Search {
    fn name(&self) -> &'static str {
        "search"
    }

    fn solve(&self, problem: &Problem, state: &PlanState) -> Result<RoundPlan, SolveError> {
        check_state(problem, state)?;
        let start = Cooperative.solve(problem, state)?;
        Ok(self.run(problem, state, start, true))
    }
}

impl Search {
    /// Repair `previous` (a plan made for an earlier state of the same
    /// problem) for `state` and improve it within the budget: sinks taken
    /// since leave the routes, UAVs that can no longer fly give theirs up,
    /// routes start where their UAVs now are, what no longer fits is
    /// removed, and every open sink not on a route is offered again. What
    /// still holds is kept, so a small change of state changes the plan
    /// little.
    pub fn solve_from(
        &self,
        problem: &Problem,
        previous: &RoundPlan,
        state: &PlanState,
    ) -> Result<RoundPlan, SolveError> {
        Ok(self.repair_and_improve(problem, previous, state)?.1)
    }

    /// [`Search::solve_from`], also returning the repaired plan it started
    /// from (the previous plan changed only where the new state requires,
    /// with the sinks set free inserted at their cheapest places; the
    /// greedy's plan if the repair is infeasible), so a caller can keep
    /// it unless the improvement is worth a change.
    pub fn repair_and_improve(
        &self,
        problem: &Problem,
        previous: &RoundPlan,
        state: &PlanState,
    ) -> Result<(RoundPlan, RoundPlan), SolveError> {
        self.repair_and_improve_cached(&SearchCache::new(problem), problem, previous, state)
    }

    /// [`Search::repair_and_improve`] with what the problem alone gives
    /// from `cache` (made for this problem): what the allocator calls on
    /// every event.
    pub fn repair_and_improve_cached(
        &self,
        cache: &SearchCache,
        problem: &Problem,
        previous: &RoundPlan,
        state: &PlanState,
    ) -> Result<(RoundPlan, RoundPlan), SolveError> {
        self.repair_with(cache, problem, state, |ctx| warm::repair(ctx, previous))
    }

    /// [`Search::repair_and_improve_cached`] from the previous plan's
    /// collections alone: `previous[u]` is UAV `u`'s, in order. Nothing of
    /// the previous plan is evaluated, so an event's re-plan does not
    /// price the whole fleet once more before it repairs it.
    pub fn repair_routes_and_improve_cached(
        &self,
        cache: &SearchCache,
        problem: &Problem,
        previous: &[Vec<usize>],
        state: &PlanState,
    ) -> Result<(RoundPlan, RoundPlan), SolveError> {
        self.repair_with(cache, problem, state, |ctx| {
            warm::repair_routes(ctx, previous.iter().enumerate().map(|(u, c)| (u, &c[..])))
        })
    }

    /// Check the state, take `cache` if it was made for this problem (else
    /// build one), repair with `repair`, then [`Search::finish_repair`].
    fn repair_with(
        &self,
        cache: &SearchCache,
        problem: &Problem,
        state: &PlanState,
        repair: impl FnOnce(&Ctx<'_>) -> Solution,
    ) -> Result<(RoundPlan, RoundPlan), SolveError> {
        check_state(problem, state)?;
        let own;
        let cache = if cache.fits(problem) {
            cache
        } else {
            own = SearchCache::new(problem);
            &own
        };
        let ctx = Ctx::with_cache(problem, state, cache);
        let repaired = repair(&ctx);
        self.finish_repair(ctx, repaired)
    }

    /// Insert what the repair left open, price it, and improve it.
    fn finish_repair(&self, ctx: Ctx<'_>, mut repaired: Solution) -> Result<(RoundPlan, RoundPlan), SolveError> {
        let (problem, state) = (ctx.problem, ctx.state);
        // Sinks set free (a lost UAV's, a newly open one) go where they
        // cost least; the routes that kept theirs are otherwise unchanged.
        let unvisited = repaired.unvisited.clone();
        insert::recreate(&ctx, &mut repaired, &unvisited, Stray::NONE, &mut ChaCha8Rng::seed_from_u64(self.seed));
        let plan = RoundPlan::evaluate(problem, state, repaired.parts());
        let start = if plan.is_feasible() { plan } else { Cooperative.solve(problem, state)? };
        // No iterations and no local search: the repair is the plan, with
        // no session to set up (what a repair-only re-plan costs).
        let improved = if self.iterations == Some(0) && !self.local_search {
            start.clone()
        } else {
            self.run_in(ctx, start.clone(), false)
        };
        Ok((start, improved))
    }

    fn run(&self, problem: &Problem, state: &PlanState, start: RoundPlan, construct: bool) -> RoundPlan {
        self.run_in(Ctx::new(problem, state), start, construct)
    }

    fn run_in(&self, ctx: Ctx<'_>, start: RoundPlan, construct: bool) -> RoundPlan {
        let (problem, state) = (ctx.problem, ctx.state);
        let whole = Clock::start(self.budget, self.iterations);
        let clock = whole.share(SEARCH_SHARE);
        let mut session = Session::new(ctx, &start, construct, self.seed);
        if self.local_search {
            improve::improve(&session.ctx, &mut session.cur, &clock, 0, &mut session.rng);
            session.best = session.cur.clone();
        }
        session.calibrate();
        while !clock.done(session.iteration) {
            session.step(&clock);
        }
        let Session { ctx, mut best, mut rng, .. } = session;
        if self.local_search {
            improve::improve(&ctx, &mut best, &whole, 0, &mut rng);
        }
        finish(problem, state, &best, start)
    }

    /// A search session on `problem` from `state`, started from the
    /// greedy's plan (or a construction, when better) without the first
    /// local search, for driving the ruin-and-recreate iterations one at a
    /// time: what the criterion bench measures.
    pub fn session<'a>(&self, problem: &'a Problem, state: &'a PlanState) -> Result<Session<'a>, SolveError> {
        check_state(problem, state)?;
        let start = Cooperative.solve(problem, state)?;
        let mut session = Session::new(Ctx::new(problem, state), &start, true, self.seed);
        session.calibrate();
        Ok(session)
    }
}

/// The search's working state: the current and best solutions, the
/// annealing schedule, the restart counter.
#[derive(Debug)]
pub struct Session<'a> {
    ctx: Ctx<'a>,
    rng: ChaCha8Rng,
    cur: Solution,
    best: Solution,
    /// Annealing temperatures at the start and the end.
    t0: f64,
    t1: f64,
    noise: f64,
    restart_after: u64,
    stale: u64,
    iteration: u64,
}

impl<'a> Session<'a> {
    fn new(ctx: Ctx<'a>, start: &RoundPlan, construct: bool, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut cur = Solution::from_plan(&ctx, start);
        if construct && ctx.open.len() <= CONSTRUCT_UP_TO {
            let built = construction(&ctx, Stray::NONE, &mut rng);
            if built.key(&ctx).better(&cur.key(&ctx)) {
                cur = built;
            }
        }
        let unvisited = cur.unvisited.clone();
        insert::recreate(&ctx, &mut cur, &unvisited, Stray::NONE, &mut rng);
        let restart_after = RESTART_AFTER.max(RESTART_PER_SINK * ctx.open.len() as u64);
        let best = cur.clone();
        Session { ctx, rng, cur, best, t0: 0.0, t1: 0.0, noise: 0.0, restart_after, stale: 0, iteration: 0 }
    }

    /// Scale temperatures and noise to the best plan's cost per visit.
    fn calibrate(&mut self) {
        let key = self.best.key(&self.ctx);
        let visited = self.ctx.open.len() - self.best.unvisited.len();
        let per_visit = key.z / visited.max(1) as f64;
        (self.t0, self.t1, self.noise) = (T_START * per_visit, T_END * per_visit, NOISE * per_visit);
    }

    /// One ruin-and-recreate iteration (or, when stuck, a restart), at the
    /// temperature `clock` says.
    fn step(&mut self, clock: &Clock) {
        let ctx = &self.ctx;
        let rng = &mut self.rng;
        if self.stale >= self.restart_after && ctx.open.len() <= CONSTRUCT_UP_TO {
            // Stuck: start again from a new construction, keeping the best.
            let stray = Stray { blink: BLINK, noise: self.noise * RESTART_NOISE / NOISE };
            let mut fresh = construction(ctx, stray, rng);
            let unvisited = fresh.unvisited.clone();
            insert::recreate(ctx, &mut fresh, &unvisited, Stray::NONE, rng);
            improve::improve(ctx, &mut fresh, clock, self.iteration, rng);
            self.cur = fresh;
            self.stale = 0;
        }
        let temperature = self.t0 * (self.t1 / self.t0).powf(clock.fraction(self.iteration));
        let cur = &mut self.cur;
        let before = cur.key(ctx);
        cur.mark();
        let (removed, seed) = ruin::ruin(ctx, cur, rng);
        let mut order: Vec<usize> = removed;
        order.extend(cur.unvisited.iter().copied());
        order.sort_unstable();
        order.dedup();
        sort_for_recreate(ctx, &mut order, seed, rng);
        let noise = if rng.random::<f64>() < NOISY { self.noise } else { 0.0 };
        insert::recreate(ctx, cur, &order, Stray { blink: BLINK, noise }, rng);
        // A route the ruin emptied may have kept an end chosen while a
        // shorter one was taken.
        for r in cur.touched() {
            cur.shorten_end(ctx, r);
        }
        let after = cur.key(ctx);
        if accept(&after, &before, temperature, rng) {
            if after.better(&self.best.key(ctx)) {
                self.best.clone_from(cur);
                self.stale = 0;
            }
        } else {
            cur.undo(ctx);
        }
        self.iteration += 1;
        self.stale += 1;
    }

    /// Run `n` more iterations, annealing as if `n` were the whole budget.
    pub fn iterate(&mut self, n: u64) {
        let clock = Clock::start(None, Some(self.iteration + n));
        for _ in 0..n {
            self.step(&clock);
        }
    }

    /// The best plan's (unvisited count, Z) so far.
    pub fn best_key(&self) -> (usize, f64) {
        let k = self.best.key(&self.ctx);
        (k.unvisited, k.z)
    }

    /// Iterations run.
    pub fn iterations(&self) -> u64 {
        self.iteration
    }
}

/// The annealing rule on Z, after the unvisited count.
fn accept(cand: &Key, cur: &Key, temperature: f64, rng: &mut ChaCha8Rng) -> bool {
    if cand.unvisited != cur.unvisited {
        return cand.unvisited < cur.unvisited;
    }
    let u: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    cand.z < cur.z - temperature * u.ln()
}

/// SISR's orders for recreate: random, by readiness, nearest the seed
/// first, farthest from a base first.
fn sort_for_recreate(ctx: &Ctx<'_>, order: &mut [usize], seed: Option<usize>, rng: &mut ChaCha8Rng) {
    let ready = |s: usize| ctx.state.sinks[s].ready_at;
    match rng.random_range(0..4) {
        0 => order.shuffle(rng),
        1 => order.sort_by(|&a, &b| ready(a).total_cmp(&ready(b)).then(a.cmp(&b))),
        2 => {
            if let Some(seed) = seed {
                let d = |s: usize| ctx.dist(Node::Sink(seed), Node::Sink(s));
                order.sort_by(|&a, &b| d(a).total_cmp(&d(b)).then(a.cmp(&b)));
            } else {
                order.shuffle(rng);
            }
        }
        _ => order.sort_by(|&a, &b| ctx.nearest_base[b].total_cmp(&ctx.nearest_base[a]).then(a.cmp(&b))),
    }
}

/// Every open sink inserted, one at a time where it costs least, into
/// empty routes: farthest from a base first, or, straying, in random order.
fn construction(ctx: &Ctx<'_>, stray: Stray, rng: &mut ChaCha8Rng) -> Solution {
    let mut sol = Solution::idle(ctx);
    let mut order = ctx.open.clone();
    if stray == Stray::NONE {
        order.sort_by(|&a, &b| ctx.nearest_base[b].total_cmp(&ctx.nearest_base[a]).then(a.cmp(&b)));
    } else {
        order.shuffle(rng);
    }
    insert::recreate(ctx, &mut sol, &order, stray, rng);
    sol
}

/// The plan of `best` by the cost model, if it is feasible and no worse
/// than `start`; else `start`.
fn finish(problem: &Problem, state: &PlanState, best: &Solution, start: RoundPlan) -> RoundPlan {
    let plan = RoundPlan::evaluate(problem, state, best.parts());
    let better_or_equal = plan.key().0 < start.key().0
        || (plan.key().0 == start.key().0 && plan.key().1 <= start.key().1 + 1e-9 * (1.0 + start.key().1.abs()));
    if plan.is_feasible() && deliveries_ok(problem, &plan) && better_or_equal {
        plan
    } else {
        start
    }
}

/// docs/model.md §4 rules 2 and 3: no sink is an intermediate of two delivery
/// paths, no base holds more UAVs than its capacity.
fn deliveries_ok(problem: &Problem, plan: &RoundPlan) -> bool {
    let mut via = vec![false; problem.sinks.len()];
    let mut ends = vec![0usize; problem.bases.len()];
    for r in &plan.routes {
        match r.end_base() {
            Some(b) => ends[b] += 1,
            None => return false,
        }
        for &s in r.delivery.iter().flat_map(|d| d.via.iter()) {
            if std::mem::replace(&mut via[s], true) {
                return false;
            }
        }
    }
    ends.iter().zip(&problem.bases).all(|(&n, b)| n <= b.capacity)
}
