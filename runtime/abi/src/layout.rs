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
    assert_eq!(ABI_VERSION, 8, "a new version: update the figures below with it");
    layout!(crate::allocator_journal::JournalChunk, 4136, 8, [header = 0, len = 32, last = 36, bytes = 40]);
    layout!(
        crate::allocator_to_uav::Stop,
        56,
        8,
        [node = 0, action = 4, leg_m = 8, arrive = 16, ready_at = 24, service = 32, max_wait = 40, latest = 48]
    );
    layout!(
        crate::allocator_to_uav::Assignment,
        14432,
        8,
        [
            header = 0,
            epoch = 32,
            uav = 40,
            round = 44,
            n_stops = 48,
            n_collect = 52,
            planned_cost = 56,
            planned_energy = 64,
            trigger_published_ns = 72,
            commit_from = 80,
            prefix_from = 88,
            n_prefix = 92,
            path = 96
        ]
    );
    layout!(crate::child_to_supervisor::Heartbeat, 32, 8, [header = 0]);
    layout!(crate::ledger_to_sink::Watermarks, 1576, 8, [header = 0, count = 32, _pad = 36, sink = 40, upto = 552]);
    layout!(crate::Header, 32, 8, [sender = 0, incarnation = 4, seq = 8, sim_time = 16, mono_ns = 24]);
    layout!(crate::Reading, 64, 8, [sink = 0, bytes = 4, seq = 8, produced_at = 16, offset = 24, mac = 32]);
    layout!(
        crate::sink_to_allocator::Readiness,
        96,
        8,
        [
            header = 0,
            sink = 32,
            pending = 36,
            pending_bytes = 40,
            buffered = 48,
            produced = 56,
            dropped = 64,
            oldest_pending_at = 72,
            last_collected_at = 80,
            last_collected_by = 88,
            _reserved = 92
        ]
    );
    layout!(crate::supervisor_to_all::Control, 56, 8, [header = 0, phase = 32, _pad = 36, epoch_ns = 40, scale = 48]);
    layout!(
        crate::uav_to_allocator::Telemetry,
        176,
        8,
        [
            header = 0,
            uav = 32,
            phase = 36,
            pos = 40,
            at = 64,
            leg_from = 68,
            leg_to = 72,
            path_index = 76,
            leg_remaining_m = 80,
            energy_used = 88,
            carried_readings = 96,
            stop_index = 100,
            carried_bytes = 104,
            carried_staged_bytes = 112,
            epoch = 120,
            done = 128,
            last_collected = 132,
            epoch_recv_ns = 136,
            at_time = 144,
            busy_until = 152,
            violations = 160
        ]
    );
    layout!(
        crate::uav_to_ledger::Delivery,
        16432,
        8,
        [header = 0, uav = 32, base = 36, count = 40, _pad = 44, readings = 48]
    );
    layout!(
        crate::uav_to_ledger::DeliveryAck,
        56,
        8,
        [header = 0, accepted = 32, duplicates = 36, rejected = 40, status = 44, forged = 48, _pad = 52]
    );
    layout!(
        crate::uav_to_sink::CollectRequest,
        56,
        8,
        [header = 0, uav = 32, sink = 36, max_bytes = 40, max_staged = 48, _reserved = 52]
    );
    layout!(
        crate::uav_to_sink::Staged,
        112,
        8,
        [header = 0, reading = 32, to_uav = 96, to_incarnation = 100, to_request = 104]
    );
    layout!(
        crate::uav_to_sink::CollectBatch,
        16432,
        8,
        [header = 0, sink = 32, count = 36, more = 40, status = 44, readings = 48]
    );
}
