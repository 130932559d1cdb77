//! Assignments: one UAV's route for one plan epoch, as the node path it
//! must fly over P (collections, the sinks flown over between them, the
//! delivery path, the landing), each stop with its planned times, so the
//! UAV flies exactly what was planned and can tell how far it is off.
//!
//! Must not be lost: the service does not overwrite unread samples, and the
//! allocator re-sends a UAV's current assignment while its telemetry shows
//! an older epoch.

use iceoryx2::prelude::ZeroCopySend;
use zerocopy::{FromBytes, Immutable, IntoBytes};

use super::{Header, WireNode, MAX_PATH, NO_NODE};

/// What a UAV does at a stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum StopAction {
    /// Fly over (an intermediate node of a leg over P).
    Pass = 0,
    /// Wait for the data to mature (no longer than allowed), collect, and
    /// spend the transfer time s_i.
    Collect = 1,
    /// Land and deliver: the end of the route.
    Land = 2,
}

impl StopAction {
    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Pass),
            1 => Some(Self::Collect),
            2 => Some(Self::Land),
            _ => None,
        }
    }
}

/// One node of the path, in order.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Stop")]
pub struct Stop {
    pub node: WireNode,
    /// [`StopAction`] as u32.
    pub action: u32,
    /// Metres from the previous node of the path (the first: from where the
    /// UAV was planned to start, or the rest of the leg it flies).
    pub leg_m: f64,
    /// Planned arrival, scenario minutes.
    pub arrive: f64,
    /// Collections: when the data is mature (the UAV waits until then, no
    /// longer than `max_wait`), the transfer time, and the latest allowed
    /// arrival. Other stops: 0, 0, -1.
    pub ready_at: f64,
    pub service: f64,
    /// W_i in minutes (negative: no bound).
    pub max_wait: f64,
    /// ready_at + L_i (negative: no bound).
    pub latest: f64,
}

impl Stop {
    /// When a UAV flying on time leaves this stop: a collection starts when
    /// the data is mature (waiting no longer than `max_wait`) and lasts the
    /// transfer time; a pass is left on arrival; a landing, never.
    pub fn departure(&self) -> f64 {
        match StopAction::from_wire(self.action) {
            Some(StopAction::Collect) => {
                let mut start = self.arrive.max(self.ready_at);
                if self.max_wait >= 0.0 {
                    start = start.min(self.arrive + self.max_wait);
                }
                start + self.service
            }
            Some(StopAction::Land) => f64::INFINITY,
            _ => self.arrive,
        }
    }
}

impl Default for Stop {
    fn default() -> Self {
        Stop {
            node: NO_NODE,
            action: StopAction::Pass as u32,
            leg_m: 0.0,
            arrive: 0.0,
            ready_at: 0.0,
            service: 0.0,
            max_wait: -1.0,
            latest: -1.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Assignment")]
pub struct Assignment {
    pub header: Header,
    /// Plan epoch: strictly increasing across allocator restarts.
    pub epoch: u64,
    pub uav: u32,
    pub round: u32,
    /// Stops in `path`; the collections among them.
    pub n_stops: u32,
    pub n_collect: u32,
    /// The plan's cost of this route (its share of Z) and its flight
    /// energy (collection and delivery), from where it starts.
    pub planned_cost: f64,
    pub planned_energy: f64,
    /// Publish time (wall ns) of the readiness that triggered this plan
    /// (0: another event did), so probes can time readiness -> assignment.
    pub trigger_published_ns: u64,
    /// The committed prefix: the first `n_prefix` stops of `path` are
    /// stops `prefix_from..` of the path of epoch `commit_from`, which the
    /// UAV was flying on time when this plan was made. They are what it
    /// will have flown before the plan can reach it, so the new route starts
    /// where they end. A UAV flying that epoch joins the path at the stop it
    /// is at (dropping the prefix stops it has passed); any other flies the
    /// whole path. 0: no prefix.
    pub commit_from: u64,
    pub prefix_from: u32,
    pub n_prefix: u32,
    pub path: [Stop; MAX_PATH],
}

crate::sealed!(Assignment, "datamule.v9.Assignment", path[n_stops]);

impl Assignment {
    /// The stops in use.
    pub fn stops(&self) -> &[Stop] {
        &self.path[..(self.n_stops as usize).min(MAX_PATH)]
    }

    /// The sinks to collect, in order (wire nodes).
    pub fn collections(&self) -> impl Iterator<Item = WireNode> + '_ {
        self.stops().iter().filter(|s| s.action == StopAction::Collect as u32).map(|s| s.node)
    }

    /// Where it lands (None: it stays where it is).
    pub fn land(&self) -> Option<WireNode> {
        self.stops().last().filter(|s| s.action == StopAction::Land as u32).map(|s| s.node)
    }
}

impl Default for Assignment {
    fn default() -> Self {
        Assignment {
            header: Header::default(),
            epoch: 0,
            uav: 0,
            round: 0,
            n_stops: 0,
            n_collect: 0,
            planned_cost: 0.0,
            planned_energy: 0.0,
            trigger_published_ns: 0,
            commit_from: 0,
            prefix_from: 0,
            n_prefix: 0,
            path: [Stop::default(); MAX_PATH],
        }
    }
}
