//! Readings sealed at the source: the per-run key, the MAC of a reading,
//! and the payload generator of the sinks.
//!
//! The layout is a contract (an independent script can verify a ledger):
//! - the key is 32 random bytes made by the supervisor, which hands it to
//!   the sinks and the ledger only, on their standard input, and keeps it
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

use datamule_abi::MAC_LEN;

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
}

impl Key {
    pub fn from_bytes(bytes: [u8; MAC_LEN]) -> Key {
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

    /// The key the supervisor wrote on this process's standard input.
    pub fn from_stdin() -> Result<Key, KeyError> {
        Key::read_from(
            std::io::stdin().lock(),
            "standard input (the supervisor gives sinks and the ledger the run's key)",
        )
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
    fn payloads_are_reproducible_and_differ_by_reading() {
        let (mut a, mut b, mut c) = ([0u8; 64], [0u8; 64], [0u8; 64]);
        generate_payload("7", 1, &mut a);
        generate_payload("7", 1, &mut b);
        generate_payload("7", 2, &mut c);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }
}
