//! Frame encoding and the one decoding path every receiver shares. The
//! header and the errors are in [`crate::wire`]; the sizes come from the
//! message table.

use crate::wire::{unknown, Frame, FrameError, Header, Message, HEADER_LEN};
use crate::PROTOCOL_VERSION;

/// `kind` byte of the header for every message variant, from the message
/// table (`table.rs`): device→host below 0x40, host→device from 0x40.
pub mod kind {
    pub use crate::message::table::kind_table::*;
}

/// CRC-16/IBM-3740 (poly 0x1021, init 0xFFFF); the table is `const`, so on
/// the MCU it sits in flash.
pub const CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_IBM_3740);

pub const CRC_LEN: usize = 2;

pub use crate::message::table::MAX_PAYLOAD_LEN;
/// Header, largest payload and CRC before COBS.
pub const MAX_RAW_LEN: usize = HEADER_LEN + MAX_PAYLOAD_LEN + CRC_LEN;
/// Smallest decoded frame: header and CRC around an empty payload.
pub const MIN_RAW_LEN: usize = HEADER_LEN + CRC_LEN;
/// Largest frame on the wire, COBS overhead and the `0x00` delimiter
/// included: the receive buffer size that never drops a valid frame.
pub const MAX_FRAME_LEN: usize = cobs::max_encoding_length(MAX_RAW_LEN) + 1;
pub use crate::message::table::MAX_HOST_PAYLOAD_LEN;
/// Largest host → device frame on the wire (COBS and delimiter included):
/// the device's receive buffer, about half of [`MAX_FRAME_LEN`] (the
/// device's `Hello` is the largest message).
pub const MAX_HOST_FRAME_LEN: usize =
    cobs::max_encoding_length(HEADER_LEN + MAX_HOST_PAYLOAD_LEN + CRC_LEN) + 1;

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
