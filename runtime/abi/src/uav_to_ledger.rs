//! Delivery (request-response, UAV -> ledger): a batch of readings, a byte
//! slice of payloads with a [`Delivery`] user header (their metadata, as
//! in a hand-over). The ledger verifies each reading's MAC and commits the
//! batch to SQLite before it acks. A UAV drops its copies only after the
//! ack, and re-sends until it gets one: the ledger's key (sink, seq) makes
//! a repeat harmless and countable.

use iceoryx2::prelude::ZeroCopySend;
use zerocopy::{FromBytes, Immutable, IntoBytes};

use super::{Header, Reading, MAX_BATCH};

/// The user header of one delivery.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Delivery")]
pub struct Delivery {
    pub header: Header,
    pub uav: u32,
    pub base: u32,
    pub count: u32,
    pub _pad: u32,
    pub readings: [Reading; MAX_BATCH],
}

crate::sealed!(Delivery, "datamule.v9.Delivery", readings[count]);

impl Default for Delivery {
    fn default() -> Self {
        Delivery {
            header: Header::default(),
            uav: 0,
            base: 0,
            count: 0,
            _pad: 0,
            readings: [Reading::default(); MAX_BATCH],
        }
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.DeliveryAck")]
pub struct DeliveryAck {
    pub header: Header,
    /// Rows newly committed.
    pub accepted: u32,
    /// Readings already in the ledger (and sealed as they were).
    pub duplicates: u32,
    /// Readings refused as malformed (unknown sink, seq 0, NaN time, a
    /// payload outside the message's slice).
    pub rejected: u32,
    /// [`DeliveryStatus`] as u32 (read it with [`DeliveryAck::status`]).
    pub status: u32,
    /// Readings whose MAC does not verify (forged or altered), refused.
    pub forged: u32,
    pub _pad: u32,
}

crate::sealed!(DeliveryAck, "datamule.v9.DeliveryAck");

/// How the ledger answered a delivery.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum DeliveryStatus {
    /// Committed (its counts say how many rows were new).
    Committed = 0,
    /// The ledger could not commit: send it again.
    Retry = 1,
    /// Refused: the delivery did not come from the UAV it names.
    Refused = 2,
}

impl DeliveryStatus {
    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Committed),
            1 => Some(Self::Retry),
            2 => Some(Self::Refused),
            _ => None,
        }
    }
}

impl DeliveryAck {
    /// An ack with `status` and no counts.
    pub fn answer(header: Header, status: DeliveryStatus) -> Self {
        DeliveryAck { header, status: status as u32, ..DeliveryAck::default() }
    }

    /// Its status (None: a code no ledger sends).
    pub fn status(&self) -> Option<DeliveryStatus> {
        DeliveryStatus::from_wire(self.status)
    }
}
