//! Binary records: the one module that knows bincode (2.0.x; the crate is
//! unmaintained and 3.0 does not compile, so nothing else depends on it).
//!
//! It encodes the allocator's journal [`Record`]s, for the wire (chunks of
//! [`datamule_abi::allocator_journal::JournalChunk`]) and for
//! recording files:
//!
//! ```text
//! MAGIC  frame(RecordingHeader)  frame(Record)*
//! frame = u32 little-endian length, then that many bincode bytes
//! ```
//!
//! The encoding lists every field of every wire type by hand (the wire
//! types stay free of serialisation derives); decoding builds each struct
//! with all its fields named, so a field added to a wire type and not here
//! fails to compile.

use std::io::{Read, Write};

use bincode::de::{Decode, Decoder};
use bincode::enc::{Encode, Encoder};
use bincode::error::{DecodeError, EncodeError};
use thiserror::Error;

use datamule_abi::allocator_to_uav::{Assignment, Stop};
use datamule_abi::sink_to_allocator::Readiness;
use datamule_abi::supervisor_to_all::{Control, Phase};
use datamule_abi::uav_to_allocator::Telemetry;
use datamule_abi::Header;

use crate::record::{Record, RecordingHeader};
use crate::state::{Link, PictureState, Trigger, TriggerKind, UavView};

/// First bytes of a recording file.
pub const MAGIC: &[u8; 13] = b"datamule-rec\n";
/// Layout of recording files; bump with any change to the encoding.
pub const FORMAT_VERSION: u32 = 8;
/// No frame in a recording is larger (a snapshot of 10,000 sinks is ~1 MiB).
const MAX_FRAME: usize = 64 << 20;

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_FRAME>()
}

/// A record or recording that cannot be read.
#[derive(Debug, Error)]
pub enum CodecError {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("not a datamule recording (bad magic bytes)")]
    Magic,
    #[error("recording format {found}, this build reads format {FORMAT_VERSION}")]
    Version { found: u32 },
    #[error("frame of {0} bytes exceeds the {MAX_FRAME}-byte limit: the file is damaged")]
    FrameTooLarge(usize),
    #[error("the file ends inside a frame: truncated")]
    Truncated,
    #[error("undecodable record: {0}")]
    Decode(String),
}

/// How this module encodes a type: bincode's own encoding of each field,
/// in order. A trait of this module rather than bincode's `Encode` and
/// `Decode`, which cannot be implemented here for the wire types (both the
/// trait and the type would be foreign to this crate); the bytes are the
/// same bincode would write for the fields.
trait Field: Sized {
    fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError>;
    fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError>;
}

/// Primitives and fixed arrays: bincode's encoding as is.
macro_rules! primitive {
    ($($t:ty),* $(,)?) => {
        $(impl Field for $t {
            fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
                Encode::encode(self, e)
            }
            fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError> {
                Decode::decode(d)
            }
        })*
    };
}
primitive!(u8, u32, u64, i32, usize, f64, bool, String);

macro_rules! array {
    ($($t:ty),* $(,)?) => {
        $(impl<const N: usize> Field for [$t; N] {
            fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
                Encode::encode(self, e)
            }
            fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError> {
                Decode::decode(d)
            }
        })*
    };
}
array!(u8, u32, f64);

impl<T: Field> Field for Option<T> {
    fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
        match self {
            None => 0u8.put(e),
            Some(v) => {
                1u8.put(e)?;
                v.put(e)
            }
        }
    }
    fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError> {
        match u8::take(d)? {
            0 => Ok(None),
            1 => Ok(Some(T::take(d)?)),
            found => Err(DecodeError::UnexpectedVariant {
                type_name: "Option",
                allowed: &ALLOWED_OPTION,
                found: found.into(),
            }),
        }
    }
}
const ALLOWED_OPTION: bincode::error::AllowedEnumVariants =
    bincode::error::AllowedEnumVariants::Range { min: 0, max: 1 };

impl<T: Field> Field for Vec<T> {
    fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
        (self.len() as u64).put(e)?;
        self.iter().try_for_each(|v| v.put(e))
    }
    fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError> {
        let n = u64::take(d)?;
        let n = usize::try_from(n).map_err(|_| DecodeError::OutsideUsizeRange(n))?;
        // Counts against the frame limit before anything is allocated.
        d.claim_container_read::<T>(n)?;
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            d.unclaim_bytes_read(std::mem::size_of::<T>());
            v.push(T::take(d)?);
        }
        Ok(v)
    }
}

impl<T: Field> Field for Box<T> {
    fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
        self.as_ref().put(e)
    }
    fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError> {
        T::take(d).map(Box::new)
    }
}

/// Encode and decode a struct field by field, in order. Decoding names
/// every field, so a field added to the type and not here fails to compile.
macro_rules! fields {
    ($t:ty { $($f:ident),* $(,)? }) => {
        impl Field for $t {
            fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
                $( self.$f.put(e)?; )*
                Ok(())
            }
            fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError> {
                Ok(Self { $( $f: Field::take(d)? ),* })
            }
        }
    };
}

fields!(Header { sender, incarnation, seq, sim_time, mono_ns, role, _reserved, tag });
fields!(Readiness {
    header,
    sink,
    pending,
    pending_bytes,
    buffered,
    produced,
    dropped,
    oldest_pending_at,
    last_collected_at,
    last_collected_by,
    _reserved,
});
fields!(Telemetry {
    header,
    uav,
    phase,
    pos,
    at,
    leg_from,
    leg_to,
    path_index,
    leg_remaining_m,
    energy_used,
    carried_readings,
    stop_index,
    carried_bytes,
    carried_staged_bytes,
    epoch,
    done,
    last_collected,
    epoch_recv_ns,
    at_time,
    busy_until,
    violations,
});
fields!(Control { header, phase, _pad, epoch_ns, scale });
fields!(Stop { node, action, leg_m, arrive, ready_at, service, max_wait, latest });
fields!(Assignment {
    header,
    epoch,
    uav,
    round,
    n_stops,
    n_collect,
    planned_cost,
    planned_energy,
    trigger_published_ns,
    commit_from,
    prefix_from,
    n_prefix,
    path
});

impl<const N: usize> Field for [Stop; N] {
    fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
        self.iter().try_for_each(|s| s.put(e))
    }
    fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError> {
        let mut out = [Stop::default(); N];
        for s in &mut out {
            *s = Stop::take(d)?;
        }
        Ok(out)
    }
}
fields!(UavView { last, seen_wall, alive, base, chain });
fields!(Link { epoch, commit_from, prefix_from, n_prefix });
fields!(PictureState {
    round,
    phase,
    epoch,
    uavs,
    collected_round,
    readiness,
    current,
    sent_wall,
    dirty,
    trigger,
    dropped,
    started_wall,
    improved_wall,
    dispatch_ns,
    refine,
});
fields!(Trigger { kind, received, published });
fields!(RecordingHeader { format, abi, info_json, scenario_text, source, started_wall_ns });

impl Field for Phase {
    fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
        (*self as u32).put(e)
    }
    fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError> {
        match u32::take(d)? {
            0 => Ok(Phase::Run),
            1 => Ok(Phase::Drain),
            found => Err(DecodeError::UnexpectedVariant { type_name: "Phase", allowed: &ALLOWED_PHASE, found }),
        }
    }
}
impl Field for TriggerKind {
    fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
        (*self as u32).put(e)
    }
    fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError> {
        let found = u32::take(d)?;
        TriggerKind::ALL.get(found as usize).copied().ok_or(DecodeError::UnexpectedVariant {
            type_name: "TriggerKind",
            allowed: &ALLOWED_TRIGGER,
            found,
        })
    }
}
const ALLOWED_TRIGGER: bincode::error::AllowedEnumVariants =
    bincode::error::AllowedEnumVariants::Range { min: 0, max: 3 };

const ALLOWED_PHASE: bincode::error::AllowedEnumVariants =
    bincode::error::AllowedEnumVariants::Range { min: 0, max: 1 };

impl Field for Record {
    fn put<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
        match self {
            Record::Snapshot(s) => {
                0u8.put(e)?;
                s.put(e)
            }
            Record::Control(c) => {
                1u8.put(e)?;
                c.put(e)
            }
            Record::Readiness { msg, recv_wall } => {
                2u8.put(e)?;
                msg.put(e)?;
                recv_wall.put(e)
            }
            Record::Telemetry { msg, recv_wall } => {
                3u8.put(e)?;
                msg.put(e)?;
                recv_wall.put(e)
            }
            Record::Step { now, wall } => {
                4u8.put(e)?;
                now.put(e)?;
                wall.put(e)
            }
            Record::Decision(a) => {
                5u8.put(e)?;
                a.put(e)
            }
            Record::End => 6u8.put(e),
            Record::Gap { lost_chunks } => {
                7u8.put(e)?;
                lost_chunks.put(e)
            }
        }
    }
    fn take<D: Decoder>(d: &mut D) -> Result<Self, DecodeError> {
        Ok(match u8::take(d)? {
            0 => Record::Snapshot(Field::take(d)?),
            1 => Record::Control(Field::take(d)?),
            2 => Record::Readiness { msg: Field::take(d)?, recv_wall: Field::take(d)? },
            3 => Record::Telemetry { msg: Field::take(d)?, recv_wall: Field::take(d)? },
            4 => Record::Step { now: Field::take(d)?, wall: Field::take(d)? },
            5 => Record::Decision(Field::take(d)?),
            6 => Record::End,
            7 => Record::Gap { lost_chunks: Field::take(d)? },
            found => {
                return Err(DecodeError::UnexpectedVariant {
                    type_name: "Record",
                    allowed: &ALLOWED_RECORD,
                    found: found.into(),
                })
            }
        })
    }
}
const ALLOWED_RECORD: bincode::error::AllowedEnumVariants =
    bincode::error::AllowedEnumVariants::Range { min: 0, max: 7 };

/// A value to encode, as bincode sees it.
struct Out<'a, T>(&'a T);

impl<T: Field> Encode for Out<'_, T> {
    fn encode<E: Encoder>(&self, e: &mut E) -> Result<(), EncodeError> {
        self.0.put(e)
    }
}

/// A decoded value, as bincode sees it.
struct In<T>(T);

impl<C, T: Field> Decode<C> for In<T> {
    fn decode<D: Decoder<Context = C>>(d: &mut D) -> Result<Self, DecodeError> {
        T::take(d).map(In)
    }
}

/// A record's bytes.
pub fn encode_record(r: &Record) -> Vec<u8> {
    // Only an allocation failure can make encoding into a Vec fail.
    bincode::encode_to_vec(Out(r), config()).expect("encoding into memory")
}

/// A record from its bytes; all of them must be used.
pub fn decode_record(bytes: &[u8]) -> Result<Record, CodecError> {
    let (In(r), used) = bincode::decode_from_slice(bytes, config()).map_err(|e| CodecError::Decode(e.to_string()))?;
    if used != bytes.len() {
        return Err(CodecError::Decode(format!("{} trailing bytes after the record", bytes.len() - used)));
    }
    Ok(r)
}

fn write_frame(w: &mut impl Write, bytes: &[u8]) -> std::io::Result<()> {
    w.write_all(&(bytes.len() as u32).to_le_bytes())?;
    w.write_all(bytes)
}

/// The next frame, or None at a clean end of file.
fn read_frame(r: &mut impl Read) -> Result<Option<Vec<u8>>, CodecError> {
    let mut len = [0u8; 4];
    let mut got = 0;
    while got < 4 {
        match r.read(&mut len[got..])? {
            0 if got == 0 => return Ok(None),
            0 => return Err(CodecError::Truncated),
            n => got += n,
        }
    }
    let n = u32::from_le_bytes(len) as usize;
    if n > MAX_FRAME {
        return Err(CodecError::FrameTooLarge(n));
    }
    let mut buf = vec![0u8; n];
    r.read_exact(&mut buf).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => CodecError::Truncated,
        _ => CodecError::Io(e),
    })?;
    Ok(Some(buf))
}

/// Start a recording file: magic and header.
pub fn write_header(w: &mut impl Write, h: &RecordingHeader) -> std::io::Result<()> {
    w.write_all(MAGIC)?;
    write_frame(w, &bincode::encode_to_vec(Out(h), config()).expect("encoding into memory"))
}

/// Append an already encoded record to a recording file.
pub fn write_record_bytes(w: &mut impl Write, bytes: &[u8]) -> std::io::Result<()> {
    write_frame(w, bytes)
}

/// Read a recording's magic and header.
pub fn read_header(r: &mut impl Read) -> Result<RecordingHeader, CodecError> {
    let mut magic = [0u8; MAGIC.len()];
    r.read_exact(&mut magic).map_err(|_| CodecError::Magic)?;
    if &magic != MAGIC {
        return Err(CodecError::Magic);
    }
    let frame = read_frame(r)?.ok_or(CodecError::Truncated)?;
    // The format number comes first, so an old or new file is named as
    // such rather than failing to decode.
    let (format, _): (u32, usize) =
        bincode::decode_from_slice(&frame, config()).map_err(|e| CodecError::Decode(e.to_string()))?;
    if format != FORMAT_VERSION {
        return Err(CodecError::Version { found: format });
    }
    let (In(h), _) = bincode::decode_from_slice(&frame, config()).map_err(|e| CodecError::Decode(e.to_string()))?;
    Ok(h)
}

/// The next record of a recording file, or None at its end.
pub fn read_record(r: &mut impl Read) -> Result<Option<Record>, CodecError> {
    match read_frame(r)? {
        Some(bytes) => decode_record(&bytes).map(Some),
        None => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use datamule_abi::NO_NODE;

    fn records() -> Vec<Record> {
        let mut a = Assignment { epoch: 7, uav: 2, round: 1, n_stops: 3, n_collect: 2, ..Assignment::default() };
        a.path[0] = Stop {
            node: 4,
            action: 1,
            leg_m: 10.0,
            arrive: 1.0,
            ready_at: 1.5,
            service: 0.1,
            max_wait: 2.0,
            latest: -1.0,
        };
        a.path[1] = Stop { node: 9, action: 1, arrive: 2.0, ready_at: 2.25, ..Stop::default() };
        a.path[2] = Stop { node: 1, action: 2, arrive: 3.0, ..Stop::default() };
        let t = Telemetry {
            header: Header {
                sender: 2,
                incarnation: 1,
                seq: 40,
                sim_time: 3.5,
                mono_ns: 99,
                role: 5,
                _reserved: 0,
                tag: [3; 16],
            },
            uav: 2,
            pos: [1.0, -2.0, 30.0],
            at: NO_NODE,
            leg_from: 1,
            leg_to: 5,
            leg_remaining_m: 12.5,
            last_collected: -1,
            ..Telemetry::default()
        };
        let state = PictureState {
            round: Some(3),
            phase: Phase::Drain,
            epoch: 12,
            uavs: vec![
                UavView {
                    last: Some(t),
                    seen_wall: 5,
                    alive: true,
                    base: 1,
                    chain: vec![Link { epoch: 4, commit_from: 3, prefix_from: 2, n_prefix: 1 }],
                },
                UavView::default(),
            ],
            collected_round: vec![None, Some(2)],
            readiness: vec![Some(Readiness { sink: 0, oldest_pending_at: f64::NAN, ..Readiness::default() }), None],
            current: vec![Some(a), None],
            sent_wall: vec![1, 2],
            dirty: true,
            trigger: Some(Trigger { kind: TriggerKind::Clock, received: 44, published: 40 }),
            dropped: 3,
            started_wall: Some(5),
            improved_wall: 6,
            dispatch_ns: 7,
            refine: true,
        };
        vec![
            Record::Snapshot(Box::new(state)),
            Record::Control(Control { phase: 1, epoch_ns: 10, scale: 2.0, ..Control::default() }),
            Record::Readiness { msg: Readiness { sink: 1, pending: 4, ..Readiness::default() }, recv_wall: 8 },
            Record::Telemetry { msg: t, recv_wall: 9 },
            Record::Step { now: 1.25, wall: 123_456_789 },
            Record::Decision(Box::new(a)),
            Record::End,
            Record::Gap { lost_chunks: 5 },
        ]
    }

    /// NaN != NaN, so compare encodings.
    fn same(a: &Record, b: &Record) -> bool {
        encode_record(a) == encode_record(b)
    }

    #[test]
    fn every_record_kind_round_trips() {
        for r in records() {
            let back = decode_record(&encode_record(&r)).expect("decodes");
            assert!(same(&r, &back), "{r:?} came back as {back:?}");
        }
    }

    #[test]
    fn a_file_round_trips_and_damage_is_named() {
        let h = RecordingHeader {
            format: FORMAT_VERSION,
            abi: datamule_abi::ABI_VERSION,
            info_json: "{}".into(),
            scenario_text: "name = 'x'".into(),
            source: "runs/x".into(),
            started_wall_ns: 1,
        };
        let mut file = Vec::new();
        write_header(&mut file, &h).unwrap();
        for r in records() {
            write_record_bytes(&mut file, &encode_record(&r)).unwrap();
        }
        let mut rd = file.as_slice();
        assert_eq!(read_header(&mut rd).unwrap(), h);
        let mut back = Vec::new();
        while let Some(r) = read_record(&mut rd).unwrap() {
            back.push(r);
        }
        assert_eq!(back.len(), records().len());
        assert!(back.iter().zip(records()).all(|(a, b)| same(a, &b)));

        let cut = &file[..file.len() - 3];
        let mut rd = cut;
        read_header(&mut rd).unwrap();
        let err = std::iter::from_fn(|| Some(read_record(&mut rd))).find_map(|r| r.err()).expect("an error");
        assert!(matches!(err, CodecError::Truncated), "{err}");

        assert!(matches!(read_header(&mut &b"hello world, this is not it"[..]), Err(CodecError::Magic)));
        let mut bad = file.clone();
        bad[MAGIC.len() + 4] = 9; // the header's format number
        assert!(matches!(read_header(&mut bad.as_slice()), Err(CodecError::Version { found: 9 })));
        // An unknown record kind is refused, not misread.
        assert!(matches!(decode_record(&[42]), Err(CodecError::Decode(_))));
    }

    /// The bytes of a recording are a contract (`FORMAT_VERSION`): the same
    /// records must encode to the same bytes in every build, or files
    /// recorded by one build no longer replay in another. These were
    /// checked against the encoding of the previous build (recordings made
    /// by each replayed identically in the other); format 7 adds the
    /// telemetry's `carried_staged_bytes` (the 0 after `carried_bytes`); format 8 the
    /// header's `role`, `_reserved` and 16-byte `tag` (the 18 zeros after `mono_ns`).
    #[test]
    fn the_encoding_is_the_recorded_format() {
        let step = encode_record(&Record::Step { now: 1.25, wall: 300 });
        assert_eq!(step, [4, 0, 0, 0, 0, 0, 0, 244, 63, 251, 44, 1]);
        let t = Telemetry {
            header: Header { sender: 1, incarnation: 2, seq: 300, sim_time: 1.5, mono_ns: 7, ..Header::default() },
            uav: 1,
            phase: 1,
            pos: [1.0, 2.0, 3.0],
            at: -1,
            leg_from: 0,
            leg_to: 5,
            leg_remaining_m: 2.5,
            energy_used: 10.0,
            carried_readings: 3,
            carried_bytes: 768,
            epoch: 9,
            done: 1,
            last_collected: 4,
            epoch_recv_ns: 11,
            ..Telemetry::default()
        };
        let bytes = encode_record(&Record::Telemetry { msg: t, recv_wall: 12 });
        #[rustfmt::skip]
        let want = [
            3, 1, 2, 251, 44, 1, 0, 0, 0, 0, 0, 0, 248, 63, 7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
            0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 240, 63, 0, 0, 0, 0, 0, 0,
            0, 64, 0, 0, 0, 0, 0, 0, 8, 64, 1, 0, 10, 0, 0, 0, 0, 0, 0, 0, 4, 64, 0, 0, 0, 0, 0, 0, 36, 64, 3, 0,
            251, 0, 3, 0, 9, 1, 8, 11, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 12,
        ];
        assert_eq!(bytes, want);
    }
}
