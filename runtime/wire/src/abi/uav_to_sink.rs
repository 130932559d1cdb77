//! Collection (request-response, UAV -> sink process): the UAV asks for a
//! sink's pending readings; the sink answers with one or more batches and
//! keeps its copies until the ledger's watermark passes them.
//!
//! A batch is a byte slice (the payloads, written in place by the sink
//! from its buffer: no serialization, no kernel copy) with a
//! [`CollectBatch`] user header (the readings' metadata: where each
//! payload is in the slice, and its MAC).

use iceoryx2::prelude::ZeroCopySend;

use super::{Header, Reading, MAX_BATCH};

#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("datamule.v7.CollectRequest")]
pub struct CollectRequest {
    pub header: Header,
    pub uav: u32,
    pub sink: u32,
    /// Payload bytes the UAV can still carry (u64::MAX: no limit).
    pub max_bytes: u64,
}

/// The user header of one hand-over batch.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("datamule.v7.CollectBatch")]
pub struct CollectBatch {
    pub header: Header,
    pub sink: u32,
    pub count: u32,
    /// 1 while more batches follow for this request.
    pub more: u32,
    /// 0: ok; 1: the sink is not hosted by this process; 2: refused, the
    /// request did not come from the UAV it names.
    pub status: u32,
    pub readings: [Reading; MAX_BATCH],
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
