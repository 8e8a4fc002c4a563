//! Header, frame encoding and the one decoding path every receiver shares.

use crate::PROTOCOL_VERSION;
use serde::{de::DeserializeOwned, Serialize};

/// `kind` byte of the header for every message variant, from the message
/// table (`table.rs`): device→host below 0x40, host→device from 0x40.
pub mod kind {
    pub use crate::table::kind_table::*;
}

/// CRC-16/IBM-3740 (poly 0x1021, init 0xFFFF); the table is `const`, so on
/// the MCU it sits in flash.
pub const CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

pub const HEADER_LEN: usize = 4;
pub const CRC_LEN: usize = 2;

pub use crate::table::MAX_PAYLOAD_LEN;
/// Header, largest payload and CRC before COBS.
pub const MAX_RAW_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;
/// Smallest decoded frame: header and CRC around an empty payload.
pub const MIN_RAW_LEN: usize = HEADER_LEN + CRC_LEN;
/// Largest frame on the wire, COBS overhead and the `0x00` delimiter
/// included: the receive buffer size that never drops a valid frame.
pub const MAX_FRAME_LEN: usize = cobs::max_encoding_length(MAX_RAW_LEN) + 1;
pub use crate::table::MAX_HOST_PAYLOAD_LEN;
/// Largest host → device frame on the wire (COBS and delimiter included):
/// the device's receive buffer, about half of [`MAX_FRAME_LEN`] (the
/// device's `Hello` is the largest message).
pub const MAX_HOST_FRAME_LEN: usize =
    cobs::max_encoding_length(HEADER_LEN + MAX_HOST_PAYLOAD_LEN + CRC_LEN) + 1;

/// Why a frame was not produced or not accepted. `Copy` and allocation-free
/// so the firmware can keep and count them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The bytes between two delimiters are not valid COBS.
    #[error("invalid COBS encoding")]
    Cobs,
    /// Fewer bytes than a header and a CRC.
    #[error("frame shorter than header and CRC")]
    TooShort,
    /// Frame longer than [`MAX_FRAME_LEN`]; `len` wire bytes were discarded
    /// up to and including the next delimiter.
    #[error("oversize frame: {len} wire bytes discarded")]
    Oversize { len: usize },
    /// `expected` is computed over the received header and payload,
    /// `actual` is the CRC the frame carried.
    #[error("CRC mismatch: computed {expected:#06x}, frame carried {actual:#06x}")]
    Crc { expected: u16, actual: u16 },
    #[error("protocol version {got}, expected {PROTOCOL_VERSION}")]
    Version { got: u8 },
    /// Intact frame (CRC good, version right) whose `kind` this direction of
    /// the link does not know. `seq` is the header's, trustworthy because
    /// the CRC passed, so the receiver can answer `Nack(UnknownKind)`.
    #[error("unknown message kind {kind:#04x} (seq {seq})")]
    UnknownKind { kind: u8, seq: u16 },
    /// Intact frame (CRC good) whose payload is not a valid message of
    /// `kind`; `seq` is the header's, for a `Nack(Malformed)`.
    #[error("payload does not deserialize as kind {kind:#04x} (seq {seq})")]
    Deserialize { kind: u8, seq: u16 },
    /// The output buffer cannot hold the encoded frame.
    #[error("output buffer too small")]
    BufferTooSmall,
    /// The stream ended inside a frame of `len` bytes (host codecs only).
    #[error("stream ended inside a frame ({len} bytes)")]
    Truncated { len: usize },
}

/// The fixed 4-byte header; not postcard, so it can be read before the
/// payload is trusted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Header {
    pub version: u8,
    pub kind: u8,
    /// Sender's sequence number; `Ack`/`Nack` echo the command's.
    pub seq: u16,
}

impl Header {
    pub const fn to_bytes(&self) -> [u8; HEADER_LEN] {
        let seq = self.seq.to_le_bytes();
        [self.version, self.kind, seq[0], seq[1]]
    }

    pub const fn from_bytes(bytes: [u8; HEADER_LEN]) -> Self {
        Header {
            version: bytes[0],
            kind: bytes[1],
            seq: u16::from_le_bytes([bytes[2], bytes[3]]),
        }
    }
}

/// A message set that travels in frames: one direction of the link.
pub trait Message: Sized {
    /// Header `kind` of this value's variant (see [`kind`]).
    fn kind(&self) -> u8;
    /// Whether `kind` names a variant of this set.
    fn is_known_kind(kind: u8) -> bool;
    /// Postcard of the inner struct into `out`; returns its length.
    fn serialize_payload(&self, out: &mut [u8]) -> Result<usize, FrameError>;
    /// Length of [`Message::serialize_payload`]'s output, without writing it.
    fn payload_len(&self) -> usize;
    /// Inverse of [`Message::serialize_payload`] for the message `header`
    /// announces; trailing bytes are an error. `header.seq` only goes into
    /// the [`FrameError::Deserialize`]/[`FrameError::UnknownKind`] errors.
    fn deserialize_payload(header: &Header, payload: &[u8]) -> Result<Self, FrameError>;
}

/// One decoded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame<M> {
    pub header: Header,
    pub message: M,
}

pub(crate) fn ser<T: Serialize>(value: &T, out: &mut [u8]) -> Result<usize, FrameError> {
    postcard::to_slice(value, out)
        .map(|used| used.len())
        .map_err(|_| FrameError::BufferTooSmall)
}

pub(crate) fn ser_len<T: Serialize + 'static>(value: &T) -> usize {
    // Telemetry, 250 frames a second, is counted from its fields: postcard's
    // size pass went through serde field by field (a twentieth of a sweep
    // run's CPU time). `Any` resolves at compile time per type.
    if let Some(t) = (value as &dyn core::any::Any).downcast_ref::<crate::Telemetry>() {
        return t.payload_len();
    }
    // The size flavour cannot fail: it only counts.
    postcard::experimental::serialized_size(value).unwrap_or(0)
}

/// Bytes of `v` as a postcard varint (LEB128: 7 bits a byte).
#[inline(always)]
pub(crate) const fn varint_len_u32(v: u32) -> usize {
    // (v | 1) has 1..=32 significant bits: 1 + (bits - 1) / 7 bytes.
    (1 + (31 - (v | 1).leading_zeros()) / 7) as usize
}

/// Bytes of `v` as a postcard zigzag varint.
#[inline(always)]
pub(crate) const fn varint_len_i32(v: i32) -> usize {
    varint_len_u32(((v << 1) ^ (v >> 31)) as u32)
}

/// Bytes of `v` as a postcard zigzag varint (a u16 varint: 1-3 bytes).
#[inline(always)]
pub(crate) const fn varint_len_i16(v: i16) -> usize {
    varint_len_u32(((v << 1) ^ (v >> 15)) as u16 as u32)
}

pub(crate) fn de<T: DeserializeOwned>(header: &Header, payload: &[u8]) -> Result<T, FrameError> {
    match postcard::take_from_bytes(payload) {
        Ok((value, [])) => Ok(value),
        _ => Err(FrameError::Deserialize {
            kind: header.kind,
            seq: header.seq,
        }),
    }
}

pub(crate) fn unknown(header: &Header) -> FrameError {
    FrameError::UnknownKind {
        kind: header.kind,
        seq: header.seq,
    }
}

/// Encodes `msg` with sequence number `seq` into `out` as one whole wire
/// frame, trailing `0x00` included; returns the number of bytes written.
/// `out` of [`MAX_FRAME_LEN`] bytes always suffices.
pub fn encode<M: Message>(seq: u16, msg: &M, out: &mut [u8]) -> Result<usize, FrameError> {
    let mut payload = [0u8; MAX_PAYLOAD_LEN];
    let len = msg.serialize_payload(&mut payload)?;
    let header = Header {
        version: PROTOCOL_VERSION,
        kind: msg.kind(),
        seq,
    };
    encode_raw(&header, payload.get(..len).unwrap_or(&[]), out)
}

/// Wire length of [`encode`]'s frame for `msg`, trailing `0x00` included,
/// without encoding it: an in-process receiver that takes the message as a
/// value (the sweeps' lock step) still needs the bytes it occupies on the
/// line. COBS adds exactly one byte to anything shorter than 254 bytes
/// (every zero becomes a code byte, plus the leading one); longer frames,
/// whose overhead depends on where the zeros are, are encoded.
pub fn encoded_len<M: Message>(seq: u16, msg: &M) -> usize {
    let raw_len = HEADER_LEN + msg.payload_len() + CRC_LEN;
    if raw_len < 254 {
        return raw_len + 2;
    }
    let mut out = [0u8; MAX_FRAME_LEN];
    encode(seq, msg, &mut out).unwrap_or(0)
}

/// Frames arbitrary header and payload bytes; for tests, fuzzing and tools
/// that must send what a correct peer never would (bad version, unknown kind).
pub fn encode_raw(header: &Header, payload: &[u8], out: &mut [u8]) -> Result<usize, FrameError> {
    let mut raw = [0u8; MAX_RAW_LEN];
    let body_len = HEADER_LEN + payload.len();
    let raw_len = body_len + CRC_LEN;
    let raw = raw.get_mut(..raw_len).ok_or(FrameError::BufferTooSmall)?;
    let (body, crc) = raw.split_at_mut(body_len);
    let (head, pay) = body.split_at_mut(HEADER_LEN);
    head.copy_from_slice(&header.to_bytes());
    pay.copy_from_slice(payload);
    crc.copy_from_slice(&CRC.checksum(body).to_le_bytes());
    let n = cobs::try_encode(raw, out).map_err(|_| FrameError::BufferTooSmall)?;
    *out.get_mut(n).ok_or(FrameError::BufferTooSmall)? = 0;
    Ok(n + 1)
}

/// Decodes one frame from its wire bytes (`0x00` delimiter optional).
pub fn decode<M: Message>(wire: &[u8]) -> Result<Frame<M>, FrameError> {
    let body = match wire.split_last() {
        Some((0, rest)) => rest,
        _ => wire,
    };
    if body.len() >= MAX_FRAME_LEN {
        return Err(FrameError::Oversize { len: wire.len() });
    }
    let mut buf = [0u8; MAX_FRAME_LEN];
    let buf = buf
        .get_mut(..body.len())
        .ok_or(FrameError::BufferTooSmall)?;
    buf.copy_from_slice(body);
    decode_in_place(buf)
}

/// Decodes the COBS bytes of one frame (no delimiter) in place. The single
/// path behind [`decode`], the [`crate::Accumulator`] and the host codecs:
/// COBS, length, CRC, version and kind are checked before deserialising.
pub fn decode_in_place<M: Message>(cobs_body: &mut [u8]) -> Result<Frame<M>, FrameError> {
    if cobs_body.is_empty() {
        return Err(FrameError::TooShort);
    }
    // The cobs decoder stops silently at a 0x00; inside a frame it is damage.
    if cobs_body.contains(&0) {
        return Err(FrameError::Cobs);
    }
    let n = cobs::decode_in_place(cobs_body).map_err(|_| FrameError::Cobs)?;
    let raw = cobs_body.get(..n).ok_or(FrameError::Cobs)?;
    if raw.len() < MIN_RAW_LEN {
        return Err(FrameError::TooShort);
    }
    let (body, crc) = raw.split_at(raw.len() - CRC_LEN);
    let actual = u16::from_le_bytes([crc[0], crc[1]]);
    let expected = CRC.checksum(body);
    if expected != actual {
        return Err(FrameError::Crc { expected, actual });
    }
    let (head, payload) = body.split_at(HEADER_LEN);
    let header = Header::from_bytes([head[0], head[1], head[2], head[3]]);
    if header.version != PROTOCOL_VERSION {
        return Err(FrameError::Version {
            got: header.version,
        });
    }
    if !M::is_known_kind(header.kind) {
        return Err(unknown(&header));
    }
    let message = M::deserialize_payload(&header, payload)?;
    Ok(Frame { header, message })
}
