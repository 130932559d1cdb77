//! Staged payloads: a large reading's payload written into a sample of
//! the sink process's payload service when it is produced, held (loaned,
//! not sent) until a UAV asks, then sent to that UAV, which carries the
//! sample itself. A hand-over of staged readings copies no payload byte:
//! the bytes were written once, at production, beside the buffer's copy
//! (which stays the durable one: a restarted process stages only what it
//! produces after, and hands the rest over from its buffer).
//!
//! Only readings of at least [`ipc::STAGE_MIN_BYTES`] (256 KiB) are staged, and at
//! most [`ipc::STAGE_LOANS`] at once (the first produced, which a hand-over
//! takes first); the others go in the hand-over's batches, read from the
//! buffer.

use std::collections::{BTreeMap, HashSet};

use datamule_abi::uav_to_sink::{CollectRequest, Staged};
use datamule_abi::{Header, Reading, ReadingKey};
use datamule_wire::ipc::{self, IpcError, PayloadPublisher, StagedLoan, STAGED_PER_HANDOVER, STAGE_LOANS};
use datamule_wire::seal::Keyring;
use iceoryx2::prelude::Node;

use crate::store::{Handed, Hosted, SinkStore};

/// A sink process's staged payloads.
#[derive(Debug)]
pub struct Stage {
    publisher: Option<PayloadPublisher>,
    /// Keyed by (sink, seq).
    loans: BTreeMap<ReadingKey, StagedLoan>,
}

impl Stage {
    /// Staging for sink process `k`, if any sink it hosts has readings of
    /// at least [`ipc::STAGE_MIN_BYTES`] (a sample is the largest of them).
    pub fn open(node: &Node<ipc::Ipc>, k: usize, hosted: &[Hosted]) -> Result<Stage, IpcError> {
        let slot = hosted.iter().map(|h| h.reading_bytes as usize).filter(|&b| ipc::stages(b)).max();
        let publisher = slot.map(|slot| ipc::payload_publisher(node, k, slot)).transpose()?;
        Ok(Stage { publisher, loans: BTreeMap::new() })
    }

    /// No staging (every hand-over in batches).
    pub fn off() -> Stage {
        Stage { publisher: None, loans: BTreeMap::new() }
    }

    /// Whether this process stages.
    pub fn on(&self) -> bool {
        self.publisher.is_some()
    }

    /// Readings held staged.
    pub fn held(&self) -> usize {
        self.loans.len()
    }

    /// A sample holding `payload`, reading `r`'s, if it is staged: loaned
    /// and written now, kept once the caller has made the reading durable
    /// ([`Stage::keep`]).
    pub fn write(&mut self, r: &Reading, payload: &[u8]) -> Option<StagedLoan> {
        let p = self.publisher.as_ref()?;
        if !ipc::stages(payload.len()) || self.loans.len() >= STAGE_LOANS {
            return None;
        }
        let loan = match p.loan_slice_uninit(payload.len()) {
            Ok(l) => l,
            Err(e) => {
                tracing::debug!("no staged sample for reading {} of sink {}: {e:?}", r.seq, r.sink);
                return None;
            }
        };
        let mut loan = loan.write_from_slice(payload);
        *loan.user_header_mut() = Staged { reading: Reading { offset: 0, ..*r }, ..Staged::default() };
        Some(loan)
    }

    /// Keep samples written by [`Stage::write`] for readings now in the
    /// buffer.
    pub fn keep(&mut self, loans: Vec<StagedLoan>) {
        for l in loans {
            let r = l.user_header().reading;
            self.loans.insert(r.key(), l);
        }
    }

    /// Drop the samples of readings no longer in the buffer (dropped when
    /// it was full).
    pub fn prune(&mut self, store: &SinkStore) {
        self.loans.retain(|k, _| store.holds(k.sink, k.seq));
    }

    /// Send the staged samples of the readings in `handed` to the UAV of
    /// request `req`, at most `req.max_staged` and [`STAGED_PER_HANDOVER`].
    /// Returns the readings sent so: their batches list them at
    /// [`datamule_abi::uav_to_sink::STAGED`] and carry no payload
    /// for them. A sample that cannot be sent is gone; its reading goes in
    /// a batch.
    pub fn send(
        &mut self,
        handed: &[Handed],
        req: &CollectRequest,
        header: Header,
        keys: &Keyring,
    ) -> HashSet<ReadingKey> {
        let mut sent = HashSet::new();
        let most = (req.max_staged as usize).min(STAGED_PER_HANDOVER);
        for h in handed {
            if sent.len() >= most {
                break;
            }
            let key = h.reading.key();
            let Some(mut loan) = self.loans.remove(&key) else { continue };
            let s = Staged {
                header,
                to_uav: req.uav,
                to_incarnation: req.header.incarnation,
                to_request: req.header.seq,
                ..*loan.user_header()
            };
            *loan.user_header_mut() = keys.sealed(s);
            match loan.send() {
                Ok(_) => {
                    sent.insert(key);
                }
                Err(e) => tracing::warn!("staged reading {} of sink {} not sent: {e:?}", key.seq, key.sink),
            }
        }
        sent
    }
}
