//! The ledger process: deliveries answered after their commit, watermarks
//! published after each commit and every [`WATERMARK_PERIOD`].

use std::time::Duration;

use datamule_abi::ledger_to_sink::Watermarks;
use datamule_abi::topic;
use datamule_abi::uav_to_ledger::{Delivery, DeliveryAck, DeliveryStatus};
use datamule_abi::{Header, WATERMARK_CHUNK};
use datamule_planner::Problem;
use datamule_wire::authority::Member;
use datamule_wire::child::{Child, ChildSetupError};
use datamule_wire::clock::{SimClock, Stamper};
use datamule_wire::ipc::{self, DeliverServer, IpcError, Publisher, UavWakes};
use datamule_wire::rundir::RunDir;
use datamule_wire::seal::{Key, Keyring};
use iceoryx2::prelude::PayloadHeader;
use rusqlite::Connection;
use thiserror::Error;

use crate::db::{self, Mark};

/// Watermarks are republished this often even without deliveries.
const WATERMARK_PERIOD: Duration = Duration::from_millis(500);
/// Deliveries committed in one transaction, at most.
const GROUP: usize = 16;

/// Why the ledger stopped.
#[derive(Debug, Error)]
pub enum LedgerRunError {
    #[error(transparent)]
    Setup(#[from] ChildSetupError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("ledger database {path}: {source}")]
    Db { path: String, source: rusqlite::Error },
}

/// Run the ledger until SIGTERM.
pub fn run(dir: &RunDir, incarnation: u32) -> Result<(), LedgerRunError> {
    let child = Child::open(dir, Member::LEDGER, incarnation)?;
    let key = child.keys().readings_key().map_err(ChildSetupError::from)?;
    let p = &child.scenario.problem;
    let path = dir.ledger_db();
    let db_err = |source| LedgerRunError::Db { path: path.display().to_string(), source };
    let db = db::open_db(&path).map_err(db_err)?;
    let marks = db::marks(&db, p).map_err(db_err)?;
    let node = child.node();
    let server = ipc::deliver_server(node)?;
    let wm_pub = ipc::publisher(node, &topic::WATERMARK, 0)?;
    let Some(start) = child.start() else { return Ok(()) };
    let mut ledger = Ledger {
        db,
        key,
        problem: p,
        marks,
        stamp: Stamper::new(0, incarnation, start.clock),
        clock: start.clock,
        wm_pub,
        uav_wakes: UavWakes::default(),
        keys: child.keys().clone(),
    };
    ledger.publish_marks();
    child.serve(WATERMARK_PERIOD, |wake| -> Result<(), LedgerRunError> {
        if wake.ticked {
            ledger.publish_marks();
        }
        ledger.serve(&child, &server);
        Ok(())
    })
}

struct Ledger<'a> {
    db: Connection,
    key: Key,
    problem: &'a Problem,
    marks: Vec<Mark>,
    stamp: Stamper,
    clock: SimClock,
    wm_pub: Publisher<Watermarks>,
    uav_wakes: UavWakes,
    /// Seals its watermarks and acks.
    keys: Keyring,
}

impl Ledger<'_> {
    fn header(&mut self) -> Header {
        self.stamp.stamp()
    }

    /// An ack of `ack`'s counts, stamped and sealed.
    fn ack(&mut self, ack: DeliveryAck) -> DeliveryAck {
        let header = self.header();
        self.keys.sealed(DeliveryAck { header, ..ack })
    }

    fn publish_marks(&mut self) {
        let n = self.marks.len();
        for start in (0..n.max(1)).step_by(WATERMARK_CHUNK) {
            let end = (start + WATERMARK_CHUNK).min(n);
            let mut w = Watermarks { header: self.header(), count: (end - start) as u32, ..Watermarks::default() };
            for (k, i) in (start..end).enumerate() {
                w.sink[k] = i as u32;
                w.upto[k] = self.marks[i].upto;
            }
            let _ = self.wm_pub.send_copy(self.keys.sealed(w));
        }
    }

    /// Answer the deliveries waiting, [`GROUP`] at a time: each group is
    /// one transaction (one commit for up to 16 deliveries, not one each:
    /// at 1,000 sinks and 50 UAVs the ledger's commits were what UAVs
    /// waited for at their bases), acked once it commits. It beats between
    /// groups: a ledger answering a long queue is busy, not hung.
    fn serve(&mut self, child: &Child, server: &DeliverServer) {
        let mut committed_any = false;
        loop {
            let mut requests = Vec::new();
            let mut copied = Vec::new();
            while requests.len() < GROUP {
                let Ok(Some(req)) = server.receive() else { break };
                // Copied out of shared memory before anything is checked:
                // the MAC verified is over the bytes that are stored.
                let d: Delivery = *req.user_header();
                // Only the UAV it names may deliver (its own copies, sealed
                // by the sinks); anyone else is refused before the database.
                if !child.believe(&req.header().node_id(), Member::uav(d.uav as usize), &d, Some(d.header.incarnation))
                {
                    let _ = req.send_copy(self.ack(DeliveryAck::answer(Header::default(), DeliveryStatus::Refused)));
                    continue;
                }
                copied.push((d, req.payload().to_vec()));
                // Its pages are given back: the ledger's RSS does not grow
                // with every UAV's delivery segment it has read.
                ipc::give_back_read_pages(&req);
                requests.push(req);
            }
            if requests.is_empty() {
                break;
            }
            let results = match db::commit_all(&self.db, self.problem, &self.key, &copied, self.clock.now()) {
                Ok(results) => {
                    committed_any = true;
                    results
                }
                Err(e) => {
                    tracing::error!("commit failed, {} deliveries not acked: {e}", copied.len());
                    vec![(DeliveryAck::answer(Header::default(), DeliveryStatus::Retry), Vec::new()); copied.len()]
                }
            };
            for ((req, (d, _)), (ack, stored)) in requests.iter().zip(&copied).zip(results) {
                for (sink, seq) in stored {
                    self.marks[sink].add(seq);
                }
                let _ = req.send_copy(self.ack(ack));
                if (d.uav as usize) < self.problem.uavs.len() {
                    if let Err(e) = self.uav_wakes.notify(child.node(), d.uav as usize) {
                        tracing::warn!("{e}");
                    }
                }
            }
            child.beat();
        }
        if committed_any {
            self.publish_marks();
        }
    }
}
