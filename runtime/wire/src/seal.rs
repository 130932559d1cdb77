//! Keys and seals: the per-run readings key and a reading's MAC, each
//! sender's key and a message's seal ([`Keyring`]), and the payload
//! generator of the sinks.
//!
//! Messages, sealed by their senders (the layout is a contract too):
//! - every process of a run has a key of its own, 32 bytes: BLAKE3 keyed
//!   with the run's master key (made by the supervisor in memory, never
//!   written) over `"datamule member key v1"`, the role's name, one zero
//!   byte, the index as u32 little-endian;
//! - the supervisor gives each child, on its standard input at each start,
//!   its own key and the keys of the processes it hears from (the topic
//!   table's senders of what it receives, the servers it asks) and nothing
//!   else ([`Keyring::encode`]);
//! - a message's seal ([`datamule_abi::Header::tag`]) is the first 16
//!   bytes of BLAKE3 keyed with its sender's key over the type's name
//!   (`datamule.v9.Telemetry`), one zero byte, and the message's sealed
//!   bytes with the tag zeroed ([`datamule_abi::Sealed`]); the header's
//!   `role` and `sender` name the sender, so the receiver knows whose key
//!   to check it with, and the incarnation and seq are under the seal.
//!
//! The layout is a contract (an independent script can verify a ledger):
//! - the key is 32 random bytes made by the supervisor, which hands it to
//!   the sinks and the ledger only, in their keyrings on their standard
//!   input ([`Keyring::readings_key`]), and keeps it
//!   off the disk while the run goes on (a process of the same user could
//!   read a file, and seal forgeries); when the run ends the supervisor
//!   writes it to `RUN_DIR/key` (mode 0600), so the ledger can be checked
//!   afterwards (`datamule ledger verify`);
//! - a reading's MAC is BLAKE3's keyed hash of the sink id as UTF-8, one
//!   zero byte, seq as u64 little-endian, produced_at as f64 little-endian,
//!   then the payload.
//!
//! The payload generator is documented too, so a reading's bytes can be
//! checked against what its sink made: BLAKE3's extendable output of
//! `derive_key("datamule payload v1")` over the same prefix (sink id,
//! zero byte, seq LE), as long as the reading.

use std::io::{Read, Write};
use std::path::Path;

use std::collections::HashMap;

use datamule_abi::topic::{Member, Pattern, Role, RunSize};
use datamule_abi::{Sealed, MAC_LEN, TAG_LEN, TAG_OFFSET};

/// The per-run key.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; MAC_LEN]);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Key(..)")
    }
}

/// Why a key could not be made or read.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    #[error("{path}: {source}")]
    Io { path: String, source: std::io::Error },
    #[error("{from}: expected {MAC_LEN} key bytes: {source}")]
    Short { from: String, source: std::io::Error },
    #[error("{from}: not a keyring: it {what}")]
    Keyring { from: String, what: String },
}

impl Key {
    pub const fn from_bytes(bytes: [u8; MAC_LEN]) -> Key {
        Key(bytes)
    }

    pub fn as_bytes(&self) -> &[u8; MAC_LEN] {
        &self.0
    }

    /// A fresh key from the system's random source, in memory only.
    pub fn generate() -> Result<Key, KeyError> {
        let io = |source| KeyError::Io { path: "/dev/urandom".into(), source };
        let mut bytes = [0u8; MAC_LEN];
        std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(&mut bytes)).map_err(io)?;
        Ok(Key(bytes))
    }

    /// Write the key to `path` (created, mode 0600; an existing file is an
    /// error: a key is never replaced).
    pub fn write_new(&self, path: &Path) -> Result<(), KeyError> {
        let io = |source| KeyError::Io { path: path.display().to_string(), source };
        use std::os::unix::fs::OpenOptionsExt;
        let mut f = std::fs::OpenOptions::new().write(true).create_new(true).mode(0o600).open(path).map_err(io)?;
        f.write_all(&self.0).and_then(|()| f.sync_all()).map_err(io)
    }

    /// Read a key: exactly its 32 bytes.
    pub fn read_from(mut r: impl Read, from: &str) -> Result<Key, KeyError> {
        let mut bytes = [0u8; MAC_LEN];
        r.read_exact(&mut bytes).map_err(|source| KeyError::Short { from: from.to_owned(), source })?;
        Ok(Key(bytes))
    }

    /// Read `RUN_DIR/key` once the run has ended (`datamule ledger get`
    /// and `verify`).
    pub fn load(path: &Path) -> Result<Key, KeyError> {
        let f =
            std::fs::File::open(path).map_err(|source| KeyError::Io { path: path.display().to_string(), source })?;
        Key::read_from(f, &path.display().to_string())
    }

    /// The MAC of a reading.
    pub fn mac(&self, sink_id: &str, seq: u64, produced_at: f64, payload: &[u8]) -> [u8; MAC_LEN] {
        let mut h = blake3::Hasher::new_keyed(&self.0);
        h.update(sink_id.as_bytes()).update(&[0]).update(&seq.to_le_bytes());
        h.update(&produced_at.to_le_bytes()).update(payload);
        *h.finalize().as_bytes()
    }

    /// Whether `mac` is the reading's (compared in constant time).
    pub fn verify(&self, sink_id: &str, seq: u64, produced_at: f64, payload: &[u8], mac: &[u8; MAC_LEN]) -> bool {
        blake3::Hash::from_bytes(self.mac(sink_id, seq, produced_at, payload)) == blake3::Hash::from_bytes(*mac)
    }
}

impl Key {
    /// The key of `member`, derived from the run's master key.
    pub fn of_member(&self, member: Member) -> Key {
        let mut h = blake3::Hasher::new_keyed(&self.0);
        h.update(b"datamule member key v1").update(member.role.name().as_bytes()).update(&[0]);
        h.update(&(member.index as u32).to_le_bytes());
        Key(*h.finalize().as_bytes())
    }

    /// The seal of `m` under this key.
    pub fn tag<M: Sealed>(&self, m: &M) -> [u8; TAG_LEN] {
        let bytes = m.sealed_bytes();
        self.tag_parts(M::NAME, &[&bytes[..TAG_OFFSET], &[0; TAG_LEN], &bytes[TAG_OFFSET + TAG_LEN..]])
    }

    /// A seal over `name`, a zero byte and `parts` in order.
    pub fn tag_parts(&self, name: &str, parts: &[&[u8]]) -> [u8; TAG_LEN] {
        let mut h = blake3::Hasher::new_keyed(&self.0);
        h.update(name.as_bytes()).update(&[0]);
        for p in parts {
            h.update(p);
        }
        let mut tag = [0; TAG_LEN];
        tag.copy_from_slice(&h.finalize().as_bytes()[..TAG_LEN]);
        tag
    }

    /// Seal `m` as `from`, whose key this is: its header names the sender.
    pub fn seal_as<M: Sealed>(&self, from: Member, m: &mut M) {
        let h = m.header_mut();
        h.role = from.role.wire();
        h.sender = from.index as u32;
        let tag = self.tag(m);
        m.header_mut().tag = tag;
    }

    /// Whether `m`'s seal is this key's (compared in constant time).
    pub fn sealed<M: Sealed>(&self, m: &M) -> bool {
        let (want, got) = (self.tag(m), m.header().tag);
        want.iter().zip(got).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
    }
}

/// Why a message's seal was not believed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Unsealed {
    #[error("its header names {named:?} as its sender, not {claimed}")]
    OtherSender { named: (u32, u32), claimed: Member },
    #[error("no key is known for {0}: this process never hears from it")]
    NoKey(Member),
    #[error("its seal is not {0}'s")]
    BadSeal(Member),
}

/// A process's keys: its own (to seal what it sends), the readings key
/// (sinks and the ledger), and those of the processes it hears from.
#[derive(Clone)]
pub struct Keyring {
    me: Member,
    own: Key,
    readings: Option<Key>,
    peers: HashMap<Member, Key>,
}

impl std::fmt::Debug for Keyring {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Keyring({}, {} peers, readings key: {})", self.me, self.peers.len(), self.readings.is_some())
    }
}

const KEYRING_MAGIC: &[u8; 4] = b"DMK1";

impl Keyring {
    /// The keyring the supervisor gives `me`: derived from `master`, with
    /// the keys of every member of `size` it hears from
    /// ([`Keyring::hears_from`]).
    pub fn for_member(master: &Key, me: Member, size: &RunSize, readings: Option<&Key>) -> Keyring {
        let peers = Keyring::hears_from(me.role, size).into_iter().map(|m| (m, master.of_member(m))).collect();
        Keyring { me, own: master.of_member(me), readings: readings.cloned(), peers }
    }

    /// A keyring that knows every member of a run (the supervisor's, the
    /// replayer's: they check or seal in anyone's name).
    pub fn everyone(master: &Key, me: Member, size: &RunSize) -> Keyring {
        let peers = members(size).into_iter().map(|m| (m, master.of_member(m))).collect();
        Keyring { me, own: master.of_member(me), readings: None, peers }
    }

    /// This keyring, knowing `member`'s key too.
    pub fn with_peer(mut self, master: &Key, member: Member) -> Keyring {
        self.peers.insert(member, master.of_member(member));
        self
    }

    /// The members whose messages a process of `role` receives, from the
    /// topic table: the senders of what it receives, and the servers of
    /// what it asks (their answers).
    pub fn hears_from(role: Role, size: &RunSize) -> Vec<Member> {
        let mut roles: Vec<Role> = Vec::new();
        for t in datamule_abi::topic::all() {
            if t.pattern == Pattern::Event {
                continue;
            }
            if t.receivers.contains(&role) {
                roles.extend(t.senders);
            }
            if t.pattern == Pattern::RequestResponse && t.senders.contains(&role) {
                roles.extend(t.receivers);
            }
        }
        members(size).into_iter().filter(|m| roles.contains(&m.role)).collect()
    }

    pub fn me(&self) -> Member {
        self.me
    }

    /// The readings key, which a sink or the ledger must have been given.
    pub fn readings_key(&self) -> Result<Key, KeyError> {
        self.readings.clone().ok_or_else(|| KeyError::Keyring {
            from: format!("the keys of {}", self.me),
            what: "holds no readings key (only sinks and the ledger are given it)".into(),
        })
    }

    /// Seal `m` as this process.
    pub fn seal<M: Sealed>(&self, m: &mut M) {
        self.own.seal_as(self.me, m);
    }

    /// `m`, sealed as this process.
    pub fn sealed<M: Sealed>(&self, mut m: M) -> M {
        self.seal(&mut m);
        m
    }

    /// Whether `m` is sealed by `from`: its header names `from` and its
    /// seal is `from`'s key's.
    pub fn check<M: Sealed>(&self, from: Member, m: &M) -> Result<(), Unsealed> {
        let h = m.header();
        if h.role != from.role.wire() || h.sender as usize != from.index {
            return Err(Unsealed::OtherSender { named: (h.role, h.sender), claimed: from });
        }
        let key = self.peers.get(&from).ok_or(Unsealed::NoKey(from))?;
        if key.sealed(m) {
            Ok(())
        } else {
            Err(Unsealed::BadSeal(from))
        }
    }

    /// The keyring as the supervisor writes it on a child's standard input:
    /// `DMK1`, the member (role code, index: u32 LE each), its key, a byte
    /// 1 and the readings key or a byte 0, the number of peers (u32 LE),
    /// then each peer's role code, index and key.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(80 + 40 * self.peers.len());
        let member = |out: &mut Vec<u8>, m: &Member| {
            out.extend_from_slice(&m.role.wire().to_le_bytes());
            out.extend_from_slice(&(m.index as u32).to_le_bytes());
        };
        out.extend_from_slice(KEYRING_MAGIC);
        member(&mut out, &self.me);
        out.extend_from_slice(&self.own.0);
        match &self.readings {
            Some(k) => {
                out.push(1);
                out.extend_from_slice(&k.0);
            }
            None => out.push(0),
        }
        let mut peers: Vec<_> = self.peers.iter().collect();
        peers.sort_by_key(|(m, _)| **m);
        out.extend_from_slice(&(peers.len() as u32).to_le_bytes());
        for (m, k) in peers {
            member(&mut out, m);
            out.extend_from_slice(&k.0);
        }
        out
    }

    /// Read a keyring ([`Keyring::encode`]) from `r`, all of it.
    pub fn read_from(mut r: impl Read, from: &str) -> Result<Keyring, KeyError> {
        let mut bytes = Vec::new();
        r.read_to_end(&mut bytes).map_err(|source| KeyError::Short { from: from.to_owned(), source })?;
        let mut c = Cursor { at: &bytes, from };
        if c.take(4, "its magic")? != KEYRING_MAGIC {
            return Err(c.bad("does not start with DMK1"));
        }
        let me = c.member()?;
        let own = c.key("its key")?;
        let readings = match c.take(1, "the readings flag")?[0] {
            0 => None,
            1 => Some(c.key("the readings key")?),
            f => return Err(c.bad(&format!("has readings flag {f}"))),
        };
        let n = c.u32("the number of peers")? as usize;
        let mut peers = HashMap::with_capacity(n.min(1 << 16));
        for _ in 0..n {
            let m = c.member()?;
            peers.insert(m, c.key("a peer's key")?);
        }
        if !c.at.is_empty() {
            return Err(c.bad("has bytes after its last peer"));
        }
        Ok(Keyring { me, own, readings, peers })
    }

    /// The keyring the supervisor wrote on this process's standard input.
    pub fn from_stdin() -> Result<Keyring, KeyError> {
        Keyring::read_from(std::io::stdin().lock(), "standard input (the supervisor gives each child its keys)")
    }
}

/// Reading an encoded keyring.
struct Cursor<'a> {
    at: &'a [u8],
    from: &'a str,
}

impl<'a> Cursor<'a> {
    fn bad(&self, what: &str) -> KeyError {
        KeyError::Keyring { from: self.from.to_owned(), what: what.to_owned() }
    }

    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], KeyError> {
        if self.at.len() < n {
            return Err(self.bad(&format!("ends before {what}")));
        }
        let (head, rest) = self.at.split_at(n);
        self.at = rest;
        Ok(head)
    }

    fn u32(&mut self, what: &str) -> Result<u32, KeyError> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().expect("4 bytes")))
    }

    fn key(&mut self, what: &str) -> Result<Key, KeyError> {
        Ok(Key(self.take(MAC_LEN, what)?.try_into().expect("32 bytes")))
    }

    fn member(&mut self) -> Result<Member, KeyError> {
        let code = self.u32("a role")?;
        let role = Role::from_wire(code).ok_or_else(|| self.bad(&format!("names role code {code}")))?;
        Ok(Member { role, index: self.u32("an index")? as usize })
    }
}

/// Every process of a run of `size` that sends: supervisor, ledger,
/// allocator, each sink process, each UAV.
fn members(size: &RunSize) -> Vec<Member> {
    let mut out = vec![Member::SUPERVISOR, Member::LEDGER, Member::ALLOCATOR];
    out.extend((0..size.sink_procs).map(Member::sink));
    out.extend((0..size.uavs).map(Member::uav));
    out
}

/// Fill `out` with the payload of reading `seq` of sink `sink_id`.
pub fn generate_payload(sink_id: &str, seq: u64, out: &mut [u8]) {
    let mut h = blake3::Hasher::new_derive_key("datamule payload v1");
    h.update(sink_id.as_bytes()).update(&[0]).update(&seq.to_le_bytes());
    h.finalize_xof().fill(out);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mac_is_blake3_keyed_over_the_documented_layout() {
        let key = Key::from_bytes(*b"0123456789abcdef0123456789abcdef");
        let payload = b"hello";
        let mut msg = Vec::new();
        msg.extend_from_slice(b"S7");
        msg.push(0);
        msg.extend_from_slice(&3u64.to_le_bytes());
        msg.extend_from_slice(&1.5f64.to_le_bytes());
        msg.extend_from_slice(payload);
        let expected = blake3::keyed_hash(key.as_bytes(), &msg);
        let mac = key.mac("S7", 3, 1.5, payload);
        assert_eq!(&mac, expected.as_bytes());
        assert!(key.verify("S7", 3, 1.5, payload, &mac));
        // Any field changed, the MAC fails: sink, seq, time, a payload bit.
        assert!(!key.verify("S8", 3, 1.5, payload, &mac));
        assert!(!key.verify("S7", 4, 1.5, payload, &mac));
        assert!(!key.verify("S7", 3, 1.5000001, payload, &mac));
        assert!(!key.verify("S7", 3, 1.5, b"hellp", &mac));
        // The zero byte separates the id from seq: "S" + seq 7.. is not "S7".
        assert_ne!(key.mac("S", 3, 1.5, payload), mac);
    }

    #[test]
    fn a_created_key_is_private_and_reads_back() {
        use std::os::unix::fs::PermissionsExt;
        let dir = std::env::temp_dir().join(format!("datamule-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("key");
        let _ = std::fs::remove_file(&path);
        let key = Key::generate().unwrap();
        assert!(!path.exists(), "made in memory");
        key.write_new(&path).unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().permissions().mode() & 0o777, 0o600);
        assert_eq!(Key::load(&path).unwrap(), key);
        assert!(Key::generate().unwrap().write_new(&path).is_err(), "an existing key is never replaced");
        assert!(Key::read_from(&b"short"[..], "stdin").is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_seal_binds_every_byte_the_sender_and_its_key() {
        use datamule_abi::uav_to_allocator::Telemetry;
        use datamule_abi::uav_to_sink::CollectBatch;
        let size = RunSize { uavs: 2, sinks: 4, sink_procs: 2, sinks_per_proc: 2 };
        let master = Key::generate().unwrap();
        let uav = Keyring::for_member(&master, Member::uav(1), &size, None);
        let allocator = Keyring::for_member(&master, Member::ALLOCATOR, &size, None);
        let t = uav.sealed(Telemetry { uav: 1, energy_used: 2.5, ..Telemetry::default() });
        assert_eq!((t.header.role, t.header.sender), (Role::Uav.wire(), 1), "the seal names its sender");
        assert_eq!(allocator.check(Member::uav(1), &t), Ok(()));
        // Any byte changed (a field, the seq, the incarnation, the tag),
        // the seal fails; as another sender, or with another key, too.
        let bytes = zerocopy::IntoBytes::as_bytes(&t).to_vec();
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 1;
            let forged: Telemetry = zerocopy::FromBytes::read_from_bytes(&b[..]).unwrap();
            assert!(allocator.check(Member::uav(1), &forged).is_err(), "byte {i} changed, still believed");
        }
        assert_eq!(
            allocator.check(Member::uav(0), &t),
            Err(Unsealed::OtherSender { named: (Role::Uav.wire(), 1), claimed: Member::uav(0) })
        );
        let other_run = Keyring::for_member(&Key::generate().unwrap(), Member::uav(1), &size, None);
        assert_eq!(allocator.check(Member::uav(1), &other_run.sealed(t)), Err(Unsealed::BadSeal(Member::uav(1))));
        // A process hears only from the senders of what it receives.
        assert_eq!(
            uav.check(Member::uav(0), &Keyring::for_member(&master, Member::uav(0), &size, None).sealed(t)),
            Err(Unsealed::NoKey(Member::uav(0)))
        );
        // A batch seals the readings it lists, not the unused rest.
        let sink = Keyring::for_member(&master, Member::sink(1), &size, None);
        let mut b = sink.sealed(CollectBatch { count: 1, ..CollectBatch::default() });
        b.readings[5].seq = 9;
        assert_eq!(uav.check(Member::sink(1), &b), Ok(()), "past count: not part of the message");
        b.readings[0].seq = 9;
        assert!(uav.check(Member::sink(1), &b).is_err());
    }

    #[test]
    fn a_keyring_reads_back_and_holds_only_what_its_role_hears() {
        let size = RunSize { uavs: 3, sinks: 4, sink_procs: 2, sinks_per_proc: 2 };
        let master = Key::generate().unwrap();
        let readings = Key::generate().unwrap();
        let sink = Keyring::for_member(&master, Member::sink(1), &size, Some(&readings));
        let back = Keyring::read_from(&sink.encode()[..], "test").unwrap();
        assert_eq!(back.encode(), sink.encode());
        assert_eq!(back.readings_key().unwrap(), readings);
        let mut heard: Vec<Member> = back.peers.keys().copied().collect();
        heard.sort();
        // Control from the supervisor, watermarks from the ledger, requests
        // from every UAV; never another sink process or the allocator.
        let mut want = vec![Member::SUPERVISOR, Member::LEDGER];
        want.extend((0..3).map(Member::uav));
        want.sort();
        assert_eq!(heard, want);
        let uav = Keyring::for_member(&master, Member::uav(0), &size, None);
        assert!(uav.readings_key().is_err(), "a UAV is not given the readings key");
        assert!(!uav.peers.contains_key(&Member::uav(1)), "a UAV does not hear other UAVs");
        // Refused whole: short, another magic, trailing bytes.
        let bytes = sink.encode();
        assert!(Keyring::read_from(&bytes[..bytes.len() - 1], "t").is_err());
        assert!(Keyring::read_from(&b"DMK2"[..], "t").is_err());
        assert!(Keyring::read_from(&[bytes.as_slice(), &[0]].concat()[..], "t").is_err());
        assert!(Keyring::read_from(&[][..], "t").is_err());
    }

    #[test]
    fn payloads_are_reproducible_and_differ_by_reading() {
        let (mut a, mut b, mut c) = ([0u8; 64], [0u8; 64], [0u8; 64]);
        generate_payload("7", 1, &mut a);
        generate_payload("7", 1, &mut b);
        generate_payload("7", 2, &mut c);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
