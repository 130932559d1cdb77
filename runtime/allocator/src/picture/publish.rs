//! Publishing a plan: its routes as assignments (cut to fit, landing),
//! sent only where they change what a UAV flies, and sent again to a UAV
//! whose telemetry shows it has not heard.

use datamule_abi::allocator_to_uav::{Assignment, Stop, StopAction};
use datamule_abi::WireNode;
use datamule_abi::MAX_PATH;
use datamule_planner::model::Node;
use datamule_planner::plan::Route;
use datamule_planner::{plan_of, PlanState, RoundPlan};
use datamule_wire::nodes::{node_from_wire, node_to_wire};

use super::{Picture, Planned};
use crate::commit::Commit;
use crate::path::route_path;

/// Re-send an unacknowledged assignment after this long (wall).
const RESEND_NS: u64 = 200_000_000;

impl Picture<'_> {
    /// Turn a plan into assignments (routes whose path does not fit an
    /// assignment are cut where it does, and land), keep them as current,
    /// and return those that changed.
    pub(super) fn publish(
        &mut self,
        state: &PlanState,
        commits: &[Option<Commit>],
        mut plan: RoundPlan,
        published: u64,
        wall: u64,
        background: bool,
    ) -> Planned {
        let p = self.problem;
        // The prefix, then the route from where it ends.
        let full = |r: &Route| {
            let tail = route_path(p, state, r)?;
            let Some(c) = &commits[r.uav] else { return Some(tail) };
            // A prefix that lands, with more to fly, keeps its landing: the
            // UAV delivers what it carries there and goes on.
            let mut path = c.stops.clone();
            path.extend(tail);
            Some(path)
        };
        let prefix_collects = |u: usize| commits[u].as_ref().map_or(0, |c| c.sinks.len());
        // A route the UAV already flies is not sent, so its path is not
        // worked out: None. (Publishing was half of a repair-only re-plan
        // at 1,000 x 50 in a profile, most of it these paths, and most
        // routes are unchanged; skipping them took the re-plan from 202 to
        // 165 us in the bench.)
        let paths_of = |this: &Self, plan: &RoundPlan| -> Vec<ToSend> {
            plan.routes
                .iter()
                .map(|r| match (this.keeps(state, r), full(r)) {
                    (true, _) => ToSend::Kept,
                    (false, None) => ToSend::NoPath,
                    (false, Some(path)) => ToSend::Path(path),
                })
                .collect()
        };
        let mut paths = paths_of(self, &plan);
        for _ in 0..8 {
            let long: Vec<usize> =
                (0..paths.len()).filter(|&u| matches!(&paths[u], ToSend::Path(x) if x.len() > MAX_PATH)).collect();
            if long.is_empty() {
                break;
            }
            let mut collect: Vec<Vec<usize>> = plan.routes.iter().map(|r| r.collect.clone()).collect();
            for &u in &long {
                // Keep the collections whose path fits, with room to land.
                let ToSend::Path(stops) = &paths[u] else { unreachable!("long paths exist") };
                let fits =
                    stops[..MAX_PATH - MAX_PATH / 8].iter().filter(|s| s.action == StopAction::Collect as u32).count();
                let keep = fits.saturating_sub(prefix_collects(u)).min(collect[u].len().saturating_sub(1));
                collect[u].truncate(keep);
            }
            let Ok(cut) = plan_of(p, state, collect) else { break };
            plan = cut;
            paths = paths_of(self, &plan);
        }
        let round = self.st.round.unwrap_or(0);
        self.st.epoch = datamule_wire::clock::epoch_at(wall).max(self.st.epoch + 1);
        // Z of what the fleet will fly: the plan and the committed prefixes.
        let z = plan.cost.total + commits.iter().flatten().map(|c| c.cost).sum::<f64>();
        let mut out = Planned { round, z, unvisited: plan.unvisited.len(), background, ..Planned::default() };
        for (r, path) in plan.routes.iter().zip(paths) {
            let path = match path {
                ToSend::Path(path) => Some(path),
                ToSend::NoPath => None,
                ToSend::Kept => {
                    // Kept. (Checked against the assignment it would have made,
                    // in debug builds: the two tests must agree.)
                    debug_assert!(full(r).is_none_or(|path| path.len() > MAX_PATH || {
                        let mut a = Assignment { round, n_stops: path.len() as u32, ..Assignment::default() };
                        a.path[..path.len()].copy_from_slice(&path);
                        self.flying_it_already(state, r.uav, &a)
                    }));
                    continue;
                }
            };
            let Some(path) = path.filter(|x| x.len() <= MAX_PATH) else {
                tracing::warn!("UAV {}: no path over P fits an assignment; not sent", r.uav);
                continue;
            };
            if !self.st.uavs[r.uav].alive {
                continue;
            }
            let mut a = Assignment {
                epoch: self.st.epoch,
                uav: r.uav as u32,
                round,
                n_stops: path.len() as u32,
                n_collect: (r.collect.len() + prefix_collects(r.uav)) as u32,
                planned_cost: r.eval.terms.total,
                planned_energy: r.eval.terms.travel + r.eval.terms.delivery,
                trigger_published_ns: published,
                ..Assignment::default()
            };
            if let Some(c) = &commits[r.uav] {
                a.commit_from = c.epoch;
                a.prefix_from = c.from;
                a.n_prefix = c.stops.len() as u32;
            }
            a.path[..path.len()].copy_from_slice(&path);
            if self.flying_it_already(state, r.uav, &a) {
                continue;
            }
            tracing::debug!(
                uav = r.uav,
                epoch = a.epoch,
                background,
                "route changed: from {:?}, {:?} landing {:?}, was {:?} landing {:?}",
                state.uavs[r.uav].at,
                a.collections().collect::<Vec<_>>(),
                a.land(),
                self.st.current[r.uav].map(|c| c.collections().collect::<Vec<_>>()),
                self.st.current[r.uav].and_then(|c| c.land())
            );
            self.st.current[r.uav] = Some(a);
            self.st.uavs[r.uav].sent(&a);
            self.st.sent_wall[r.uav] = wall;
            out.sent.push(a);
        }
        out.changed = out.sent.len();
        out
    }

    /// Whether the UAV already flies `a`'s route: it has acknowledged its
    /// current assignment, and what is left of that (past the collections it
    /// has done) is `a`'s collections and landing, in order. Then it keeps
    /// its epoch and is not woken; a re-plan sends only the routes that
    /// changed.
    fn flying_it_already(&self, state: &PlanState, u: usize, a: &Assignment) -> bool {
        self.flies(state, u, a.round, a.collections(), a.land())
    }

    /// [`Picture::flying_it_already`] of the assignment `r` would make,
    /// read from the route without working out its path: a route with
    /// collections ends in a landing at its end base, and its path's
    /// collections past the committed prefix (whose sinks are taken) are
    /// its own. A route without collections is left to the full test.
    fn keeps(&self, state: &PlanState, r: &Route) -> bool {
        let p = self.problem;
        let (false, Some(end)) = (r.collect.is_empty(), r.end_base()) else { return false };
        let collections = r.collect.iter().map(|&s| node_to_wire(p, Node::Sink(s)));
        self.flies(state, r.uav, self.st.round.unwrap_or(0), collections, Some(node_to_wire(p, Node::Base(end))))
    }

    /// Whether UAV `u` already flies a route of `round` with these
    /// collections and landing.
    fn flies(
        &self,
        state: &PlanState,
        u: usize,
        round: u32,
        collections: impl Iterator<Item = WireNode>,
        land: Option<WireNode>,
    ) -> bool {
        let Some(cur) = &self.st.current[u] else { return false };
        // A UAV that says it flies nothing (restarted) has lost it.
        let holds_nothing = self.st.uavs[u].last.is_some_and(|t| t.epoch == 0);
        if cur.round != round || holds_nothing {
            return false;
        }
        // Not acknowledged yet: done is what its prefix has passed (re-sends
        // take care of a lost one, with its own epoch). A sink whose
        // collection is known (from the sink, before the UAV says so) is
        // done as well.
        let last = self.st.uavs[u].last;
        let done = self.st.uavs[u].done_under(cur);
        let t = last.filter(|t| t.epoch == cur.epoch);
        let open = |n: &i32| match node_from_wire(self.problem, *n) {
            Some(Node::Sink(s)) => !state.sinks[s].taken,
            _ => false,
        };
        // (A committed prefix's collections are taken: only the rest counts.)
        let rest_same = cur.collections().skip(done).filter(open).eq(collections.filter(open));
        // Landed where it was sent, with nothing more to do: staying is
        // the same route.
        let landed = land.is_none() && t.is_some_and(|t| cur.land() == Some(t.at));
        rest_same && (cur.land() == land || landed)
    }

    /// Assignments to send again: the UAV's telemetry shows an older epoch.
    pub fn resends(&mut self, wall: u64) -> Vec<Assignment> {
        let mut out = Vec::new();
        for (u, a) in self.st.current.iter().enumerate() {
            let (Some(a), v) = (a, &self.st.uavs[u]) else { continue };
            let behind = v.last.is_none_or(|t| t.epoch < a.epoch);
            if v.alive && behind && wall.saturating_sub(self.st.sent_wall[u]) > RESEND_NS {
                out.push(*a);
            }
        }
        for a in &out {
            self.st.sent_wall[a.uav as usize] = wall;
        }
        out
    }
}

/// What publishing does with a planned route.
#[derive(Debug)]
enum ToSend {
    /// The UAV already flies it: nothing is sent, and its path is not
    /// worked out.
    Kept,
    /// No path over P flies it.
    NoPath,
    /// Its path (too long for an assignment, it is cut first).
    Path(Vec<Stop>),
}
