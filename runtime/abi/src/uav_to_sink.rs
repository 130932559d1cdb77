//! Collection (request-response, UAV -> sink process): the UAV asks for a
//! sink's pending readings; the sink answers with one or more batches and
//! keeps its copies until the ledger's watermark passes them.
//!
//! A batch is a byte slice (the payloads, written in place by the sink
//! from its buffer: no serialization, no kernel copy) with a
//! [`CollectBatch`] user header (the readings' metadata: where each
//! payload is in the slice, and its MAC).
//!
//! A large reading can instead be *staged*: the sink writes its payload
//! into a sample of its payload service when it produces it, and at the
//! hand-over sends that sample, addressed by its [`Staged`] user header,
//! before the batch that lists it (at [`STAGED`] instead of an offset).
//! The UAV keeps the sample itself until it delivers it: the hand-over
//! copies no payload byte.

use iceoryx2::prelude::ZeroCopySend;
use zerocopy::{FromBytes, Immutable, IntoBytes};

use super::{Header, Reading, MAX_BATCH};

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.CollectRequest")]
pub struct CollectRequest {
    pub header: Header,
    pub uav: u32,
    pub sink: u32,
    /// Payload bytes the UAV can still carry (u64::MAX: no limit).
    pub max_bytes: u64,
    /// Staged samples of this sink process the UAV can still hold.
    pub max_staged: u32,
    pub _reserved: u32,
}

crate::sealed!(CollectRequest, "datamule.v9.CollectRequest");

/// Where a batch lists a reading whose payload came as a staged sample.
pub const STAGED: u64 = u64::MAX;

/// The user header of a staged payload sample: the reading (offset 0),
/// and, set at the hand-over, the request it answers. Every UAV subscribes
/// to every sink process's payload service; a UAV keeps only the samples
/// addressed to its own request and drops the rest.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Staged")]
pub struct Staged {
    pub header: Header,
    pub reading: Reading,
    /// The UAV asking, and its request's incarnation and sequence number
    /// ([`CollectRequest::header`]).
    pub to_uav: u32,
    pub to_incarnation: u32,
    pub to_request: u64,
}

crate::sealed!(Staged, "datamule.v9.Staged");

/// The user header of one hand-over batch.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.CollectBatch")]
pub struct CollectBatch {
    pub header: Header,
    pub sink: u32,
    pub count: u32,
    /// 1 while more batches follow for this request.
    pub more: u32,
    /// [`CollectStatus`] as u32 (read it with [`CollectBatch::status`]).
    pub status: u32,
    pub readings: [Reading; MAX_BATCH],
}

crate::sealed!(CollectBatch, "datamule.v9.CollectBatch", readings[count]);

/// How a sink process answered a hand-over request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum CollectStatus {
    /// The readings follow (possibly none).
    Ok = 0,
    /// The sink is not hosted by this process.
    NotHosted = 1,
    /// Refused: the request did not come from the UAV it names.
    Refused = 2,
}

impl CollectStatus {
    pub fn from_wire(v: u32) -> Option<Self> {
        match v {
            0 => Some(Self::Ok),
            1 => Some(Self::NotHosted),
            2 => Some(Self::Refused),
            _ => None,
        }
    }
}

impl CollectBatch {
    /// A batch answering with `status` and no readings.
    pub fn answer(header: Header, sink: u32, status: CollectStatus) -> Self {
        CollectBatch { header, sink, status: status as u32, ..CollectBatch::default() }
    }

    /// Its status (None: a code no sink sends).
    pub fn status(&self) -> Option<CollectStatus> {
        CollectStatus::from_wire(self.status)
    }
}

impl Default for CollectBatch {
    fn default() -> Self {
        CollectBatch {
            header: Header::default(),
            sink: 0,
            count: 0,
            more: 0,
            status: 0,
            readings: [Reading::default(); MAX_BATCH],
        }
    }
}
