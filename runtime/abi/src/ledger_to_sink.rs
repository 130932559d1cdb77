//! Delivered watermarks: for each sink, every reading with seq <= `upto` is
//! in the ledger. The ledger republishes all of them periodically, so a
//! lost sample costs only a delay; telemetry-like.

use iceoryx2::prelude::ZeroCopySend;
use zerocopy::{FromBytes, Immutable, IntoBytes};

use super::{Header, WATERMARK_CHUNK};

#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Watermarks")]
pub struct Watermarks {
    pub header: Header,
    pub count: u32,
    pub _pad: u32,
    pub sink: [u32; WATERMARK_CHUNK],
    pub upto: [u64; WATERMARK_CHUNK],
}

crate::sealed!(Watermarks, "datamule.v9.Watermarks");

impl Default for Watermarks {
    fn default() -> Self {
        Watermarks {
            header: Header::default(),
            count: 0,
            _pad: 0,
            sink: [0; WATERMARK_CHUNK],
            upto: [0; WATERMARK_CHUNK],
        }
    }
}
