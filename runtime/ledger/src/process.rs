//! The ledger process: deliveries answered after their commit, watermarks
//! published after each commit and every [`WATERMARK_PERIOD`].

use std::time::Duration;

use datamule_planner::Problem;
use datamule_wire::abi::ledger_to_sink::Watermarks;
use datamule_wire::abi::uav_to_ledger::{Delivery, DeliveryAck};
use datamule_wire::abi::{Header, WATERMARK_CHUNK};
use datamule_wire::authority::Role;
use datamule_wire::child::{Child, ChildSetupError};
use datamule_wire::clock::{SimClock, Stamper};
use datamule_wire::ipc::{self, DeliverServer, IpcError, Publisher, UavWakes};
use datamule_wire::rundir::RunDir;
use datamule_wire::seal::Key;
use iceoryx2::prelude::PayloadHeader;
use rusqlite::Connection;
use thiserror::Error;

use crate::db::{self, Mark};

/// Watermarks are republished this often even without deliveries.
const WATERMARK_PERIOD: Duration = Duration::from_millis(500);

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
    let child = Child::open(dir, Role::Ledger, incarnation)?;
    let key = Key::from_stdin().map_err(ChildSetupError::from)?;
    let p = &child.scenario.problem;
    let path = dir.ledger_db();
    let db_err = |source| LedgerRunError::Db { path: path.display().to_string(), source };
    let db = db::open_db(&path).map_err(db_err)?;
    let marks = db::marks(&db, p).map_err(db_err)?;
    let node = child.node();
    let server = ipc::deliver_server(node)?;
    let wm_pub = ipc::publisher(&ipc::open_pubsub::<Watermarks>(node, ipc::WATERMARK)?, ipc::WATERMARK)?;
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
}

impl Ledger<'_> {
    fn header(&mut self) -> Header {
        self.stamp.stamp()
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
            let _ = self.wm_pub.send_copy(w);
        }
    }

    fn serve(&mut self, child: &Child, server: &DeliverServer) {
        let mut committed_any = false;
        while let Ok(Some(req)) = server.receive() {
            // Copied out of shared memory before anything is checked: the
            // MAC verified is over the bytes that are stored.
            let d: Delivery = *req.user_header();
            // Only the UAV it names may deliver (its own copies, sealed by
            // the sinks); anyone else is refused before the database.
            let uav = d.uav as usize;
            if !child.believe(&req.header().node_id(), Role::Uav(uav), Some(d.header.incarnation)) {
                let _ = req.send_copy(DeliveryAck { header: self.header(), status: 2, ..DeliveryAck::default() });
                continue;
            }
            let slice = req.payload().to_vec();
            let ack = match db::commit(&self.db, self.problem, &self.key, &d, &slice, self.clock.now()) {
                Ok((ack, stored)) => {
                    for (sink, s) in stored {
                        self.marks[sink].add(s);
                    }
                    committed_any = true;
                    ack
                }
                Err(e) => {
                    tracing::error!("commit failed, delivery not acked: {e}");
                    DeliveryAck { status: 1, ..DeliveryAck::default() }
                }
            };
            let ack = DeliveryAck { header: self.header(), ..ack };
            let _ = req.send_copy(ack);
            if uav < self.problem.uavs.len() {
                if let Err(e) = self.uav_wakes.notify(child.node(), uav) {
                    tracing::warn!("{e}");
                }
            }
        }
        if committed_any {
            self.publish_marks();
        }
    }
}
