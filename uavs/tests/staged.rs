//! A staged hand-over between a sink's node and two UAVs' nodes, over the
//! services a run creates (iceoryx2 shared memory, the sink's and the
//! UAV's own code): the samples reach every UAV, only the request they
//! answer takes them, a sample that does not match its batch is refused,
//! and a sample taken outlives its sink's publisher and node.

use datamule_abi::topic::Member;
use datamule_abi::uav_to_sink::Staged;
use datamule_abi::uav_to_sink::{CollectRequest, STAGED};
use datamule_abi::{Header, Reading};
use datamule_sinks::{Handed, Hosted, Stage};
use datamule_uavs::{take_staged, Carried, Payload};
use datamule_wire::ipc;
use datamule_wire::seal::{Key, Keyring};

const BYTES: usize = ipc::STAGE_MIN_BYTES;

fn reading(seq: u64) -> Reading {
    Reading { sink: 0, seq, produced_at: seq as f64, bytes: BYTES as u32, mac: [seq as u8; 32], offset: 0 }
}

fn payload(seq: u64) -> Vec<u8> {
    (0..BYTES).map(|i| (i as u64 * 31 + seq) as u8).collect()
}

fn request(uav: u32, seq: u64, max_staged: u32) -> CollectRequest {
    CollectRequest {
        header: Header { incarnation: 3, seq, ..Header::default() },
        uav,
        sink: 0,
        max_bytes: u64::MAX,
        max_staged,
        _reserved: 0,
    }
}

/// As a batch lists a staged reading.
fn listed(seq: u64) -> Reading {
    Reading { offset: STAGED, ..reading(seq) }
}

#[test]
fn staged_samples_go_to_the_request_they_answer_and_outlive_their_sink() {
    let prefix = format!("dmstaged{}_", std::process::id());
    let config = ipc::run_config(&prefix).unwrap();
    let owner = ipc::node(&config, "owner").unwrap();
    let size = ipc::RunSize { uavs: 2, sinks: 1, sink_procs: 1, sinks_per_proc: 1 };
    let services = ipc::create_all(&owner, &size).unwrap();
    // Sealed by the sink process, checked by each UAV with its key.
    let master = Key::generate().unwrap();
    let sink_keys = Keyring::for_member(&master, Member::sink(0), &size, None);
    let uav_keys = Keyring::for_member(&master, Member::uav(0), &size, None);
    let sealed = |_: &ipc::StagedSample, h: &Staged| uav_keys.check(Member::sink(0), h).is_ok();
    let sink_node = ipc::node(&config, "sink").unwrap();
    let hosted = [Hosted { index: 0, id: "0".into(), reading_bytes: BYTES as u32 }];
    let mut stage = Stage::open(&sink_node, 0, &hosted).unwrap();
    assert!(stage.on());
    let (uav0, uav1) = (ipc::node(&config, "uav0").unwrap(), ipc::node(&config, "uav1").unwrap());
    let (sub0, sub1) = (ipc::payload_subscriber(&uav0, 0).unwrap(), ipc::payload_subscriber(&uav1, 0).unwrap());

    // Three readings staged at production; a small one is not.
    let loans: Vec<_> = (1..=3).filter_map(|q| stage.write(&reading(q), &payload(q))).collect();
    assert!(stage.write(&Reading { bytes: 10, ..reading(4) }, &[0; 10]).is_none(), "small: batched");
    assert_eq!(loans.len(), 3);
    stage.keep(loans);
    assert_eq!(stage.held(), 3);

    // UAV 0 asks and can hold two more: the first two go.
    let req = request(0, 7, 2);
    let handed: Vec<Handed> = (1..=3).map(|q| Handed { reading: reading(q) }).collect();
    let sent = stage.send(&handed, &req, Header::default(), &sink_keys);
    assert_eq!(sent, [(0, 1), (0, 2)].into_iter().map(|(sink, seq)| datamule_abi::ReadingKey { sink, seq }).collect());
    assert_eq!(stage.held(), 1, "the third stays staged");

    // UAV 1 hears both and takes neither: they answer another request.
    let mut got: Vec<Carried> = Vec::new();
    let mut expect = vec![listed(1), listed(2)];
    assert_eq!(take_staged(&sub1, &request(1, 7, 64), &sealed, &mut expect, &mut got), 0);
    assert!(got.is_empty());
    // UAV 0 takes both; the third, listed but never sent, stays with the
    // sink (no refusal: it is left to the lease).
    let mut expect = vec![listed(1), listed(2), listed(3)];
    assert_eq!(take_staged(&sub0, &req, &sealed, &mut expect, &mut got), 0);
    assert_eq!(got.iter().map(|c| c.reading.seq).collect::<Vec<_>>(), vec![1, 2]);
    assert!(expect.is_empty());
    for c in &got {
        assert!(matches!(c.payload, Payload::Staged(_)), "kept as the sample itself");
        assert_eq!(&c.payload[..], &payload(c.reading.seq)[..]);
        assert_eq!(c.reading, reading(c.reading.seq), "its metadata as produced, offset 0");
    }

    // The third, to a new request of UAV 0's, against a batch that lists
    // it with another MAC: refused; and sealed by another sink process's
    // key: refused.
    let req2 = request(0, 8, 64);
    stage.send(&handed[2..], &req2, Header::default(), &sink_keys);
    let mut wrong = vec![Reading { mac: [0; 32], ..listed(3) }];
    let mut none = Vec::new();
    assert_eq!(take_staged(&sub0, &req2, &sealed, &mut wrong, &mut none), 1);
    assert!(none.is_empty());
    let mut redo = vec![listed(1)];
    let again = stage.write(&reading(1), &payload(1)).into_iter().collect();
    stage.keep(again);
    stage.send(&handed[..1], &req2, Header::default(), &Keyring::for_member(&master, Member::sink(1), &size, None));
    assert_eq!(take_staged(&sub0, &req2, &sealed, &mut redo, &mut none), 1);
    assert!(none.is_empty());

    // The sink's publisher and node go (as a killed sink's are removed):
    // what UAV 0 carries is still there, byte for byte.
    drop(stage);
    drop(sink_node);
    ipc::remove_dead_nodes(&config);
    assert!(sub0.receive().unwrap().is_none());
    for c in &got {
        assert_eq!(&c.payload[..], &payload(c.reading.seq)[..]);
    }
    drop(got);
    drop((sub0, sub1, uav0, uav1, services, owner));
    // What iceoryx2 leaves of a domain (a run's supervisor removes it too).
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}
