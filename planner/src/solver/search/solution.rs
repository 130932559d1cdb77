//! A whole plan as the search holds it: every UAV's route with its cache,
//! where each sink is, which are unvisited, and the shared delivery state
//! (how many UAVs end at each base, which sinks are intermediates of a
//! delivery path). Changes are made through [`Solution::set`], recorded so
//! that a rejected candidate is undone by restoring the routes it touched.

use super::ctx::Ctx;
use super::route::{keep_fitting, Change, End, Route};
use crate::graph::DeliveryPath;
use crate::model::Node;
use crate::plan::RoundPlan;

/// The lexicographic objective: fewer unvisited sinks, then lower Z.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Key {
    pub unvisited: usize,
    pub z: f64,
}

impl Key {
    /// Strictly better, with a relative tolerance on Z so that rounding
    /// never counts as progress.
    pub fn better(&self, other: &Key) -> bool {
        self.unvisited < other.unvisited
            || (self.unvisited == other.unvisited && self.z < other.z - 1e-9 * (1.0 + other.z.abs()))
    }
}

/// The search's plan.
#[derive(Debug, Clone)]
pub(super) struct Solution {
    pub routes: Vec<Route>,
    /// Route and position of each sink on a route.
    pub pos_of: Vec<Option<(usize, usize)>>,
    /// Open sinks on no route, and each sink's index in that list.
    pub unvisited: Vec<usize>,
    unvisited_at: Vec<usize>,
    /// UAVs ending at each base.
    ends_at: Vec<usize>,
    /// Delivery paths each sink is an intermediate of.
    via_count: Vec<u32>,
    /// Routes before their first change since [`Solution::mark`].
    saved: Vec<(usize, Route)>,
    /// Spare routes whose buffers the saved copies reuse.
    pool: Vec<Route>,
    saved_unvisited: Vec<usize>,
    /// A sink was put on a route while another still had it (a move
    /// between routes half made): undo re-indexes every route.
    crossed: bool,
}

impl Solution {
    /// A solution of given routes and ends (which must be feasible).
    pub fn new(ctx: &Ctx<'_>, routes: Vec<(Vec<usize>, End)>) -> Solution {
        let routes: Vec<Route> =
            routes.into_iter().enumerate().map(|(u, (seq, end))| Route::new(ctx, u, seq, end)).collect();
        let mut s = Solution {
            routes,
            pos_of: vec![None; ctx.problem.sinks.len()],
            unvisited: Vec::new(),
            unvisited_at: vec![usize::MAX; ctx.problem.sinks.len()],
            ends_at: vec![0; ctx.problem.bases.len()],
            via_count: vec![0; ctx.problem.sinks.len()],
            saved: Vec::new(),
            pool: Vec::new(),
            saved_unvisited: Vec::new(),
            crossed: false,
        };
        for r in 0..s.routes.len() {
            s.index(r);
        }
        s.recount();
        for &x in &ctx.open {
            if s.pos_of[x].is_none() {
                s.push_unvisited(x);
            }
        }
        s
    }

    fn push_unvisited(&mut self, x: usize) {
        if self.unvisited_at[x] == usize::MAX {
            self.unvisited_at[x] = self.unvisited.len();
            self.unvisited.push(x);
        }
    }

    fn drop_unvisited(&mut self, x: usize) {
        let i = self.unvisited_at[x];
        if i == usize::MAX {
            return;
        }
        self.unvisited.swap_remove(i);
        if let Some(&moved) = self.unvisited.get(i) {
            self.unvisited_at[moved] = i;
        }
        self.unvisited_at[x] = usize::MAX;
    }

    /// From a plan (its routes and delivery paths).
    /// Every UAV with nothing to collect: one at a base stays, one at a
    /// sink delivers the shortest way.
    pub fn idle(ctx: &Ctx<'_>) -> Solution {
        let routes = ctx
            .uavs
            .iter()
            .map(|u| {
                let end = match u.origin {
                    Node::Base(b) => End::Stay(b),
                    Node::Sink(s) => {
                        let o = &ctx.delivery_options(s)[0];
                        End::Deliver { base: o.base, via: o.via.clone(), length: o.length }
                    }
                };
                (Vec::new(), end)
            })
            .collect();
        Solution::new(ctx, routes)
    }

    pub fn from_plan(ctx: &Ctx<'_>, plan: &RoundPlan) -> Solution {
        let routes = plan
            .routes
            .iter()
            .map(|r| {
                let end = match (&r.delivery, r.start) {
                    (Some(d), _) => End::Deliver { base: d.base, via: d.via.clone(), length: d.length },
                    (None, Node::Base(b)) => End::Stay(b),
                    // No solver leaves a UAV on a sink without a delivery;
                    // should one, it delivers the shortest way.
                    (None, Node::Sink(s)) => {
                        let o = &ctx.delivery_options(s)[0];
                        End::Deliver { base: o.base, via: o.via.clone(), length: o.length }
                    }
                };
                (r.collect.clone(), end)
            })
            .collect();
        Solution::new(ctx, routes)
    }

    fn index(&mut self, r: usize) {
        for (j, &s) in self.routes[r].seq.iter().enumerate() {
            self.pos_of[s] = Some((r, j));
        }
    }

    fn recount(&mut self) {
        self.ends_at.iter_mut().for_each(|c| *c = 0);
        self.via_count.iter_mut().for_each(|c| *c = 0);
        for r in &self.routes {
            self.ends_at[r.end.base()] += 1;
            for &v in r.end.via() {
                self.via_count[v] += 1;
            }
        }
    }

    pub fn key(&self, ctx: &Ctx<'_>) -> Key {
        Key { unvisited: self.unvisited.len(), z: self.z(ctx) }
    }

    pub fn z(&self, ctx: &Ctx<'_>) -> f64 {
        self.routes.iter().map(|r| r.total(ctx)).sum()
    }

    /// The end route `r` would have if its last node were `last`, the
    /// other routes' ends as they are: the shortest delivery to a base with
    /// room whose intermediates are on no other delivery path; a UAV left
    /// at its base with nothing to collect stays.
    pub fn end_for(&self, ctx: &Ctx<'_>, r: usize, last: Node) -> Option<End> {
        self.end_avoiding(ctx, r, last, None)
    }

    /// [`Solution::end_for`] at a base other than `leaving` (a route
    /// giving its slot there to another).
    pub fn end_for_leaving(&self, ctx: &Ctx<'_>, r: usize, last: Node, leaving: usize) -> Option<End> {
        self.end_avoiding(ctx, r, last, Some(leaving))
    }

    fn end_avoiding(&self, ctx: &Ctx<'_>, r: usize, last: Node, leaving: Option<usize>) -> Option<End> {
        let own = &self.routes[r].end;
        let room = |b: usize| Some(b) != leaving && self.ends_at[b] - usize::from(own.base() == b) < ctx.capacity[b];
        let free = |v: usize| self.via_count[v] - u32::from(own.via().contains(&v)) == 0;
        let s = match last {
            Node::Base(b) => return room(b).then_some(End::Stay(b)),
            Node::Sink(s) => s,
        };
        let opts = ctx.delivery_options(s);
        let mut blocked_somewhere = false;
        for o in opts.iter() {
            if !room(o.base) {
                continue;
            }
            if o.via.iter().all(|&v| free(v)) {
                return Some(End::Deliver { base: o.base, via: o.via.clone(), length: o.length });
            }
            blocked_somewhere = true;
        }
        if !blocked_somewhere {
            return None;
        }
        // The shortest paths cross other UAVs' delivery paths: look for
        // paths around them.
        ctx.delivery_avoiding(last, |v| !free(v))
            .into_iter()
            .flatten()
            .filter(|p| room(p.base))
            .min_by(|a, b| a.length.total_cmp(&b.length).then(a.base.cmp(&b.base)))
            .map(|p| End::Deliver { base: p.base, via: p.via, length: p.length })
    }

    /// The cost of replacing positions `[p, resume)` of route `r` by
    /// `window`.
    pub fn eval(&self, ctx: &Ctx<'_>, r: usize, p: usize, window: &[usize], resume: usize) -> Option<Change> {
        self.routes[r].replace(ctx, p, window, resume, &mut |last| self.end_for(ctx, r, last))
    }

    /// Start recording changes (a candidate begins).
    pub fn mark(&mut self) {
        self.pool.extend(self.saved.drain(..).map(|(_, route)| route));
        self.crossed = false;
        self.saved_unvisited.clone_from(&self.unvisited);
    }

    /// The routes changed since [`Solution::mark`].
    pub fn touched(&self) -> Vec<usize> {
        self.saved.iter().map(|(r, _)| *r).collect()
    }

    /// Undo every change since [`Solution::mark`].
    pub fn undo(&mut self, _ctx: &Ctx<'_>) {
        let saved = std::mem::take(&mut self.saved);
        for (r, _) in &saved {
            for &x in &self.routes[*r].seq {
                if self.pos_of[x].is_some_and(|(at, _)| at == *r) {
                    self.pos_of[x] = None;
                }
            }
        }
        for (r, mut route) in saved {
            std::mem::swap(&mut self.routes[r], &mut route);
            self.pool.push(route);
            self.index(r);
        }
        for &x in &self.unvisited {
            self.unvisited_at[x] = usize::MAX;
        }
        self.unvisited = std::mem::take(&mut self.saved_unvisited);
        for (i, &x) in self.unvisited.iter().enumerate() {
            self.unvisited_at[x] = i;
            self.pos_of[x] = None;
        }
        if std::mem::take(&mut self.crossed) {
            for r in 0..self.routes.len() {
                self.index(r);
            }
        }
        self.recount();
    }

    /// Give route `r` the sequence `seq` and recompute its end if its last node changed or its end is
    /// no longer possible. Sinks it no longer has become unvisited unless
    /// another route has them, sinks it takes leave the unvisited list. To
    /// move sinks between routes, set both routes (in either order) before
    /// reading positions. False, and nothing changed, if the route then
    /// has no feasible end or breaks a constraint.
    pub fn set(&mut self, ctx: &Ctx<'_>, r: usize, seq: Vec<usize>) -> bool {
        let u = &ctx.uavs[r];
        let last_node = seq.last().map_or(u.origin, |&s| Node::Sink(s));
        let same_last = self.routes[r].seq.last() == seq.last();
        let end = if same_last && self.end_still_fits(ctx, r) {
            self.routes[r].end.clone()
        } else {
            match self.end_for(ctx, r, last_node) {
                Some(e) => e,
                None => return false,
            }
        };
        if !self.saved.iter().any(|(i, _)| *i == r) {
            let mut copy = self.pool.pop().unwrap_or_else(|| self.routes[r].clone());
            copy.copy_from(&self.routes[r]);
            self.saved.push((r, copy));
        }
        let same = self.routes[r].seq.iter().zip(&seq).take_while(|(a, b)| a == b).count();
        let old_seq = std::mem::replace(&mut self.routes[r].seq, seq);
        let old_end = std::mem::replace(&mut self.routes[r].end, end);
        self.routes[r].rebuild_from(ctx, same);
        if !self.routes[r].is_feasible(ctx) {
            self.routes[r].seq = old_seq;
            self.routes[r].end = old_end;
            self.routes[r].rebuild(ctx);
            return false;
        }
        self.ends_at[old_end.base()] -= 1;
        for &v in old_end.via() {
            self.via_count[v] -= 1;
        }
        let new_end = &self.routes[r].end;
        self.ends_at[new_end.base()] += 1;
        for &v in new_end.via() {
            self.via_count[v] += 1;
        }
        for &x in &old_seq {
            if self.pos_of[x].is_some_and(|(at, _)| at == r) {
                self.pos_of[x] = None;
            }
        }
        self.crossed |= self.routes[r].seq.iter().any(|&x| self.pos_of[x].is_some_and(|(at, _)| at != r));
        self.index(r);
        for &x in &old_seq {
            if self.pos_of[x].is_none() {
                self.push_unvisited(x);
            }
        }
        for j in 0..self.routes[r].len() {
            let x = self.routes[r].seq[j];
            self.drop_unvisited(x);
        }
        true
    }

    /// Give route `r` the end `end` (its sequence unchanged). Room at the
    /// base and free intermediates are the caller's to check (a trade of
    /// ends between routes passes through an over-full base); false, and
    /// nothing changed, if the battery cannot fly it.
    pub fn set_end(&mut self, ctx: &Ctx<'_>, r: usize, end: End) -> bool {
        let u = &ctx.uavs[r];
        if self.routes[r].last(ctx).energy + u.k * end.length() > u.battery + 1e-9 {
            return false;
        }
        if !self.saved.iter().any(|(i, _)| *i == r) {
            let mut copy = self.pool.pop().unwrap_or_else(|| self.routes[r].clone());
            copy.copy_from(&self.routes[r]);
            self.saved.push((r, copy));
        }
        let old = std::mem::replace(&mut self.routes[r].end, end);
        self.ends_at[old.base()] -= 1;
        for &v in old.via() {
            self.via_count[v] -= 1;
        }
        let new = &self.routes[r].end;
        self.ends_at[new.base()] += 1;
        for &v in new.via() {
            self.via_count[v] += 1;
        }
        true
    }

    /// Give route `r` the best end open to it now if that is shorter than
    /// its own (another route may have left a base or a path since its
    /// end was chosen); whether it changed.
    pub fn shorten_end(&mut self, ctx: &Ctx<'_>, r: usize) -> bool {
        let last = self.routes[r].seq.last().map_or(ctx.uavs[r].origin, |&s| Node::Sink(s));
        if matches!(last, Node::Base(_)) {
            return false;
        }
        match self.end_for(ctx, r, last) {
            Some(alt) if alt.length() < self.routes[r].end.length() - 1e-9 * (1.0 + alt.length()) => {
                self.set_end(ctx, r, alt)
            }
            _ => false,
        }
    }

    /// Whether every base holds at most its capacity and no sink is an
    /// intermediate of two delivery paths.
    pub fn ends_fit(&self, ctx: &Ctx<'_>) -> bool {
        self.ends_at.iter().zip(ctx.capacity.iter()).all(|(&n, &c)| n <= c) && self.via_count.iter().all(|&n| n <= 1)
    }

    /// Whether route `r`'s present end is still open to it (room at the
    /// base; intermediates not taken by another path).
    fn end_still_fits(&self, ctx: &Ctx<'_>, r: usize) -> bool {
        let end = &self.routes[r].end;
        end.length().is_finite()
            && self.ends_at[end.base()] <= ctx.capacity[end.base()]
            && end.via().iter().all(|&v| self.via_count[v] == 1)
    }

    /// Give route `r` as much of `seq` as still fits (see
    /// [`keep_fitting`]), dropping sinks from the end too while the route
    /// has no way to a base; returns the sinks left out, which become
    /// unvisited. None, and nothing changed, if not even the empty route
    /// fits (its UAV's base is full).
    pub fn set_fitting(&mut self, ctx: &Ctx<'_>, r: usize, seq: Vec<usize>) -> Option<Vec<usize>> {
        let (mut kept, mut dropped) = keep_fitting(ctx, r, &seq);
        loop {
            if self.set(ctx, r, kept.clone()) {
                return Some(dropped);
            }
            dropped.push(kept.pop()?);
        }
    }

    /// Every route's plan: (collect, delivery), in UAV order.
    pub fn parts(&self) -> Vec<(Vec<usize>, Option<DeliveryPath>)> {
        self.routes
            .iter()
            .map(|r| {
                let d = match &r.end {
                    End::Stay(_) => None,
                    End::Deliver { base, via, length } => {
                        Some(DeliveryPath { base: *base, via: via.clone(), length: *length })
                    }
                };
                (r.seq.clone(), d)
            })
            .collect()
    }
}
