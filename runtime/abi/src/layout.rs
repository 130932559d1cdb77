//! The layout of every message type, as version [`crate::ABI_VERSION`]
//! fixes it: sizes, alignments and field offsets. A change to any of them
//! fails here until the version is bumped and these figures with it, so
//! no two builds that disagree on a layout can speak one version.

use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

use crate::ABI_VERSION;

macro_rules! layout {
    ($t:path, $size:expr, $align:expr, [$($field:ident = $off:expr),* $(,)?]) => {{
        assert_eq!(size_of::<$t>(), $size, "size of {}", stringify!($t));
        assert_eq!(align_of::<$t>(), $align, "alignment of {}", stringify!($t));
        $(assert_eq!(offset_of!($t, $field), $off, "offset of {}.{}", stringify!($t), stringify!($field));)*
        type_name_carries_version::<$t>();
    }};
}

fn type_name_carries_version<T: ZeroCopySend>() {
    // SAFETY: `type_name` only returns the name the derive macro stored.
    #[allow(unsafe_code)]
    let name = unsafe { <T as ZeroCopySend>::type_name() };
    assert_eq!(name.split('.').nth(1), Some(format!("v{ABI_VERSION}").as_str()), "{name}");
    assert!(name.starts_with("datamule."), "{name}");
}

#[test]
fn every_message_has_the_layout_of_its_version() {
    assert_eq!(ABI_VERSION, 9, "a new version: update the figures below with it");
    layout!(crate::allocator_journal::JournalChunk, 4160, 8, [header = 0, len = 56, last = 60, bytes = 64]);
    layout!(
        crate::allocator_to_uav::Stop,
        56,
        8,
        [node = 0, action = 4, leg_m = 8, arrive = 16, ready_at = 24, service = 32, max_wait = 40, latest = 48]
    );
    layout!(
        crate::allocator_to_uav::Assignment,
        14456,
        8,
        [
            header = 0,
            epoch = 56,
            uav = 64,
            round = 68,
            n_stops = 72,
            n_collect = 76,
            planned_cost = 80,
            planned_energy = 88,
            trigger_published_ns = 96,
            commit_from = 104,
            prefix_from = 112,
            n_prefix = 116,
            path = 120
        ]
    );
    layout!(crate::child_to_supervisor::Heartbeat, 56, 8, [header = 0]);
    layout!(crate::ledger_to_sink::Watermarks, 1600, 8, [header = 0, count = 56, _pad = 60, sink = 64, upto = 576]);
    layout!(
        crate::Header,
        56,
        8,
        [sender = 0, incarnation = 4, seq = 8, sim_time = 16, mono_ns = 24, role = 32, _reserved = 36, tag = 40]
    );
    layout!(crate::Reading, 64, 8, [sink = 0, bytes = 4, seq = 8, produced_at = 16, offset = 24, mac = 32]);
    layout!(
        crate::sink_to_allocator::Readiness,
        120,
        8,
        [
            header = 0,
            sink = 56,
            pending = 60,
            pending_bytes = 64,
            buffered = 72,
            produced = 80,
            dropped = 88,
            oldest_pending_at = 96,
            last_collected_at = 104,
            last_collected_by = 112,
            _reserved = 116
        ]
    );
    layout!(crate::supervisor_to_all::Control, 80, 8, [header = 0, phase = 56, _pad = 60, epoch_ns = 64, scale = 72]);
    layout!(
        crate::uav_to_allocator::Telemetry,
        200,
        8,
        [
            header = 0,
            uav = 56,
            phase = 60,
            pos = 64,
            at = 88,
            leg_from = 92,
            leg_to = 96,
            path_index = 100,
            leg_remaining_m = 104,
            energy_used = 112,
            carried_readings = 120,
            stop_index = 124,
            carried_bytes = 128,
            carried_staged_bytes = 136,
            epoch = 144,
            done = 152,
            last_collected = 156,
            epoch_recv_ns = 160,
            at_time = 168,
            busy_until = 176,
            violations = 184
        ]
    );
    layout!(
        crate::uav_to_ledger::Delivery,
        16456,
        8,
        [header = 0, uav = 56, base = 60, count = 64, _pad = 68, readings = 72]
    );
    layout!(
        crate::uav_to_ledger::DeliveryAck,
        80,
        8,
        [header = 0, accepted = 56, duplicates = 60, rejected = 64, status = 68, forged = 72, _pad = 76]
    );
    layout!(
        crate::uav_to_sink::CollectRequest,
        80,
        8,
        [header = 0, uav = 56, sink = 60, max_bytes = 64, max_staged = 72, _reserved = 76]
    );
    layout!(
        crate::uav_to_sink::Staged,
        136,
        8,
        [header = 0, reading = 56, to_uav = 120, to_incarnation = 124, to_request = 128]
    );
    layout!(
        crate::uav_to_sink::CollectBatch,
        16456,
        8,
        [header = 0, sink = 56, count = 60, more = 64, status = 68, readings = 72]
    );
}

/// Each sealed type's name is its iceoryx2 type name, its header first,
/// and a type ended by a counted array seals just the entries in use.
#[test]
fn every_message_is_sealed_under_its_type_name() {
    use crate::Sealed;
    fn named<T: Sealed + ZeroCopySend + Default>() -> T {
        // SAFETY: `type_name` only returns the name the derive macro stored.
        #[allow(unsafe_code)]
        let name = unsafe { <T as ZeroCopySend>::type_name() };
        assert_eq!(T::NAME, name);
        T::default()
    }
    let full = |len: usize, size: usize, what: &str| assert_eq!(len, size, "{what}: the whole message sealed");
    full(named::<crate::child_to_supervisor::Heartbeat>().sealed_len(), 56, "heartbeat");
    full(
        named::<crate::supervisor_to_all::Control>().sealed_len(),
        size_of::<crate::supervisor_to_all::Control>(),
        "control",
    );
    named::<crate::sink_to_allocator::Readiness>();
    named::<crate::uav_to_allocator::Telemetry>();
    named::<crate::ledger_to_sink::Watermarks>();
    named::<crate::uav_to_ledger::DeliveryAck>();
    named::<crate::uav_to_sink::CollectRequest>();
    named::<crate::uav_to_sink::Staged>();
    let mut batch = named::<crate::uav_to_sink::CollectBatch>();
    assert_eq!(batch.sealed_len(), 72, "no reading: the header and counts");
    batch.count = 3;
    assert_eq!(batch.sealed_len(), 72 + 3 * 64);
    batch.count = u32::MAX;
    assert_eq!(batch.sealed_len(), size_of::<crate::uav_to_sink::CollectBatch>(), "a count past the array: all of it");
    let mut d = named::<crate::uav_to_ledger::Delivery>();
    d.count = crate::MAX_BATCH as u32;
    assert_eq!(d.sealed_len(), size_of::<crate::uav_to_ledger::Delivery>());
    let mut a = named::<crate::allocator_to_uav::Assignment>();
    a.n_stops = crate::MAX_PATH as u32;
    assert_eq!(a.sealed_len(), size_of::<crate::allocator_to_uav::Assignment>());
    let mut j = named::<crate::allocator_journal::JournalChunk>();
    j.len = crate::allocator_journal::JOURNAL_CHUNK as u32;
    assert_eq!(j.sealed_len(), size_of::<crate::allocator_journal::JournalChunk>());
    // Even an empty message seals its whole header, the tag's place included.
    assert!(j.sealed_bytes().len() > crate::TAG_OFFSET + crate::TAG_LEN);
}
