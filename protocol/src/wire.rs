//! What every layer of the wire shares: the header, the errors, the
//! [`Message`] trait a direction's table implements, and the postcard
//! helpers its payloads are written with. The bottom of the crate, so that
//! the messages, their table and the framing can all use it.

use crate::PROTOCOL_VERSION;
use serde::{de::DeserializeOwned, Serialize};

pub const HEADER_LEN: usize = 4;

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
    /// Frame longer than [`MAX_FRAME_LEN`](crate::MAX_FRAME_LEN); `len` wire
    /// bytes were discarded up to and including the next delimiter.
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
    /// Header `kind` of this value's variant (see [`kind`](crate::kind)).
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
