//! The allocator's journal: what it consumed and decided, step by step, as
//! a byte stream of codec records (see the allocator's `codec`) cut into chunks. The
//! allocator publishes it only while someone subscribes (`probe record`),
//! and a replayer feeds a recording back the same way. Telemetry-like on a
//! live run (a slow recorder loses chunks and sees the gap in `header.seq`);
//! lossless on a replay's input service.

use iceoryx2::prelude::ZeroCopySend;
use zerocopy::{FromBytes, Immutable, IntoBytes};

use super::Header;

/// Bytes of record data in one chunk.
pub const JOURNAL_CHUNK: usize = 4096;

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.JournalChunk")]
pub struct JournalChunk {
    /// `seq` counts chunks of one sender incarnation from 1, without gaps.
    pub header: Header,
    /// Bytes used in `bytes`.
    pub len: u32,
    /// 1 on the last chunk of a record.
    pub last: u32,
    pub bytes: [u8; JOURNAL_CHUNK],
}

crate::sealed!(JournalChunk, "datamule.v9.JournalChunk", bytes[len]);

impl Default for JournalChunk {
    fn default() -> Self {
        JournalChunk { header: Header::default(), len: 0, last: 0, bytes: [0; JOURNAL_CHUNK] }
    }
}
