//! The wire ABI of a datamule run: the only `#[repr(C)]` + `ZeroCopySend`
//! types, defined once so every process maps the same layout, and the
//! table of the run's services ([`topic`]). Depends on iceoryx2 and zerocopy
//! (which proves each type has no padding, so its bytes can be sealed) alone, so
//! a program that speaks to a run (a bridge, a probe, a test's rogue)
//! needs neither the planner nor the runtime. Fixed-size fields
//! only (no heap, no pointers); routes and reading batches are fixed-capacity
//! arrays with a count. Modules are named by direction.
//!
//! Every type's iceoryx2 type name carries [`ABI_VERSION`]: a process built
//! with another layout fails to connect (`IncompatibleTypes`) instead of
//! misreading memory. Bump the version with any layout change.
//!
//! Domain types (planner indices, readings in the sinks' buffers) are
//! converted at the edges; nothing here knows the planner.

pub mod allocator_journal;
pub mod allocator_to_uav;
pub mod child_to_supervisor;
#[cfg(test)]
mod layout;
pub mod ledger_to_sink;
pub mod service;
pub mod sink_to_allocator;
pub mod supervisor_to_all;
pub mod topic;
pub mod uav_to_allocator;
pub mod uav_to_ledger;
pub mod uav_to_sink;

use iceoryx2::prelude::ZeroCopySend;
use zerocopy::{FromBytes, Immutable, IntoBytes};

/// Layout version of every message type; part of each type name.
pub const ABI_VERSION: u32 = 9;

/// Nodes in one assignment's path: collections, the nodes flown over
/// between them and on the delivery path, the landing. Sized for 10,000
/// sinks over 100 UAVs (about 100 stops each) with room; a longer route is
/// cut where its path, delivery included, fits, and the rest re-planned.
pub const MAX_PATH: usize = 256;
/// Readings in one hand-over or delivery message (their metadata is the
/// message's header: 256 * 64 B = 16 KiB; their payloads its byte slice).
pub const MAX_BATCH: usize = 256;
/// Payload bytes in one hand-over or delivery message, unless one reading
/// alone is larger (it then has a message of its own: a reading is never
/// split). Small, so the shared memory a UAV touches stays small: a port's
/// chunks all grow to the largest message it sent (a power of two above).
pub const MAX_BATCH_BYTES: usize = 256 << 10;
/// Whether a reading of `next` payload bytes starts a new message after
/// one holding `count` readings and `bytes` bytes, at most `max_readings`
/// and `max_bytes` to a message: a reading is never split, and a message
/// holds one at least. The one rule of hand-overs and deliveries.
pub fn starts_new_message(count: usize, bytes: u64, next: u64, max_readings: usize, max_bytes: u64) -> bool {
    count > 0 && (count >= max_readings || bytes + next > max_bytes)
}

/// The largest reading (`[runtime] reading_bytes`).
pub const MAX_READING_BYTES: usize = 16 << 20;
/// Length of a reading's MAC (BLAKE3, keyed).
pub const MAC_LEN: usize = 32;
/// Sinks per watermark message.
pub const WATERMARK_CHUNK: usize = 128;

/// Encoding of a planner node on the wire: bases `0..nb`, sinks `nb..`,
/// [`NO_NODE`] for none.
pub type WireNode = i32;
pub const NO_NODE: WireNode = -1;

/// Carried by every message, for probes (rate, loss, latency) and for
/// receivers to drop replays and stale senders.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Header")]
pub struct Header {
    /// Sender index within its role (UAV index, sink process index, ...).
    pub sender: u32,
    /// Restart count of the sending process (0 for its first start).
    pub incarnation: u32,
    /// Per-sender sequence number, from 1, reset on restart.
    pub seq: u64,
    /// Scenario time at publish, minutes.
    pub sim_time: f64,
    /// The host's monotonic clock at publish, ns (`datamule_wire::clock::mono_ns`):
    /// latency between processes, immune to wall-clock steps.
    pub mono_ns: u64,
    /// The sender's role ([`topic::Role::wire`]): with `sender`, whose key
    /// seals the message.
    pub role: u32,
    pub _reserved: u32,
    /// The sender's seal: the first [`TAG_LEN`] bytes of BLAKE3 keyed with
    /// the sender's key over the message ([`Sealed`]), this field zero.
    pub tag: [u8; TAG_LEN],
}

/// Length of a message's seal ([`Header::tag`]).
pub const TAG_LEN: usize = 16;
/// Where the seal is in a message (every message starts with its header).
pub const TAG_OFFSET: usize = core::mem::offset_of!(Header, tag);

/// A message that carries its sender's seal: every message type. Its
/// bytes are its own (`IntoBytes`: no padding, so no byte is left
/// undefined, proven when it compiles), its header comes first (asserted
/// where it is declared sealed), and the seal covers the type's name and
/// [`Sealed::sealed_bytes`]. A reading's payload is not in the message's
/// bytes: it is bound by the reading's MAC, which is.
pub trait Sealed: IntoBytes + Immutable + Copy {
    /// The type's name on the wire (with the ABI version).
    const NAME: &'static str;
    fn header(&self) -> &Header;
    fn header_mut(&mut self) -> &mut Header;
    /// How many of its bytes are in use: all but the unused tail of a
    /// fixed-capacity array that ends it (a batch of 3 readings seals the
    /// 3, not 256). Bounded by the type's size whatever a count says.
    fn sealed_len(&self) -> usize {
        core::mem::size_of::<Self>()
    }
    /// The bytes the seal covers (the tag among them: zeroed while sealing
    /// and checking, see `datamule_wire::seal`).
    fn sealed_bytes(&self) -> &[u8] {
        let all = self.as_bytes();
        &all[..self.sealed_len().clamp(TAG_OFFSET + TAG_LEN, all.len())]
    }
}

/// Declare a message type sealed: its name, and (optionally) the array
/// that ends it and the field counting its used entries.
macro_rules! sealed {
    ($t:ty, $name:literal) => {
        $crate::sealed!(@impl $t, $name, {});
    };
    ($t:ty, $name:literal, $array:ident[$count:ident]) => {
        $crate::sealed!(@impl $t, $name, {
            fn sealed_len(&self) -> usize {
                let one = core::mem::size_of_val(&self.$array[0]);
                let used = (self.$count as usize).min(self.$array.len());
                core::mem::offset_of!($t, $array) + used * one
            }
        });
    };
    (@impl $t:ty, $name:literal, { $($body:tt)* }) => {
        const _: () = assert!(core::mem::offset_of!($t, header) == 0, "a message starts with its header");
        impl $crate::Sealed for $t {
            const NAME: &'static str = $name;
            fn header(&self) -> &$crate::Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut $crate::Header {
                &mut self.header
            }
            $($body)*
        }
    };
}
pub(crate) use sealed;

/// One reading of a sink, as handed over and delivered: its metadata, in
/// a message's header; its payload is `bytes` bytes at `offset` in the
/// message's byte slice.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, IntoBytes, FromBytes, Immutable)]
#[repr(C)]
#[type_name("datamule.v9.Reading")]
pub struct Reading {
    /// Sink index (planner order).
    pub sink: u32,
    /// Length of its payload, bytes.
    pub bytes: u32,
    /// Sequence number within its sink, from 1.
    pub seq: u64,
    /// Scenario time it was produced, minutes.
    pub produced_at: f64,
    /// Where its payload starts in the message's byte slice.
    pub offset: u64,
    /// Sealed at the sink (`datamule_wire::seal`), verified at the ledger.
    pub mac: [u8; MAC_LEN],
}

/// A reading's identity across a run: its sink and its sequence number
/// (the ledger's key).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ReadingKey {
    pub sink: u32,
    pub seq: u64,
}

impl Reading {
    pub fn key(&self) -> ReadingKey {
        ReadingKey { sink: self.sink, seq: self.seq }
    }

    /// Its payload in a message's byte slice, if the slice holds it.
    pub fn payload_in<'a>(&self, slice: &'a [u8]) -> Option<&'a [u8]> {
        let start = usize::try_from(self.offset).ok()?;
        slice.get(start..start.checked_add(self.bytes as usize)?)
    }
}
