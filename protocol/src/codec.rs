//! Host side: `tokio_util::codec` framing over the same decoding path as the
//! firmware's [`crate::Accumulator`].
//!
//! Items are `Result`s because a decoder `Err` ends a `Framed` stream: a
//! damaged frame must cost that frame only. (tokio-serial's `SerialFramed`
//! drops partial frames on every read error, hence `tokio_util::codec::Framed`.)

use std::io;
use std::marker::PhantomData;

use bytes::{Buf, BufMut, Bytes, BytesMut};
use tokio_util::codec::{Decoder, Encoder};

use crate::frame::{decode_in_place, encode, MAX_FRAME_LEN};
use crate::wire::{Frame, FrameError, Message};

/// Splits the byte stream at `0x00` delimiters into the exact wire bytes of
/// each frame, delimiter included, without validating them (the recorder
/// keeps damaged frames too; validate with [`crate::decode`]). Frames longer
/// than [`MAX_FRAME_LEN`] are discarded up to the next delimiter and reported
/// as [`FrameError::Oversize`]; idle `0x00`s yield nothing.
#[derive(Debug, Default)]
pub struct RawFrameCodec {
    /// Bytes of `src` already searched for a delimiter.
    scanned: usize,
    /// Some(wire bytes dropped so far) while discarding an oversize frame.
    discarding: Option<usize>,
}

impl RawFrameCodec {
    pub fn new() -> Self {
        Self::default()
    }
}

impl Decoder for RawFrameCodec {
    type Item = Result<Bytes, FrameError>;
    type Error = io::Error;

    fn decode(&mut self, src: &mut BytesMut) -> Result<Option<Self::Item>, io::Error> {
        loop {
            let delimiter = src
                .get(self.scanned..)
                .and_then(|rest| rest.iter().position(|&b| b == 0))
                .map(|i| i + self.scanned);
            if let Some(dropped) = self.discarding {
                match delimiter {
                    Some(end) => {
                        src.advance(end + 1);
                        self.scanned = 0;
                        self.discarding = None;
                        let len = dropped.saturating_add(end + 1);
                        return Ok(Some(Err(FrameError::Oversize { len })));
                    }
                    None => {
                        self.discarding = Some(dropped.saturating_add(src.len()));
                        src.clear();
                        self.scanned = 0;
                        return Ok(None);
                    }
                }
            }
            match delimiter {
                Some(0) => {
                    // Idle delimiter between frames.
                    src.advance(1);
                    self.scanned = 0;
                }
                Some(end) => {
                    self.scanned = 0;
                    let wire = src.split_to(end + 1).freeze();
                    if wire.len() > MAX_FRAME_LEN {
                        let len = wire.len();
                        return Ok(Some(Err(FrameError::Oversize { len })));
                    }
                    return Ok(Some(Ok(wire)));
                }
                None if src.len() >= MAX_FRAME_LEN => {
                    // Even with its delimiter next this frame is too long.
                    self.discarding = Some(src.len());
                    src.clear();
                    self.scanned = 0;
                    return Ok(None);
                }
                None => {
                    self.scanned = src.len();
                    src.reserve(MAX_FRAME_LEN.saturating_sub(src.len()));
                    return Ok(None);
                }
            }
        }
    }

    fn decode_eof(&mut self, src: &mut BytesMut) -> Result<Option<Self::Item>, io::Error> {
        if let Some(item) = self.decode(src)? {
            return Ok(Some(item));
        }
        let partial = src.len() + self.discarding.take().unwrap_or(0);
        src.clear();
        self.scanned = 0;
        Ok((partial > 0).then_some(Err(FrameError::Truncated { len: partial })))
    }
}

/// Passes already-framed wire bytes through (replay, fault injection).
impl Encoder<Bytes> for RawFrameCodec {
    type Error = io::Error;

    fn encode(&mut self, wire: Bytes, dst: &mut BytesMut) -> Result<(), io::Error> {
        dst.extend_from_slice(&wire);
        Ok(())
    }
}

/// Typed frames: decodes `In` (e.g. [`crate::DeviceMessage`] on the host),
/// encodes `(seq, Out)` (e.g. `(u16, HostMessage)`).
pub struct FrameCodec<In, Out> {
    raw: RawFrameCodec,
    _types: PhantomData<fn(Out) -> In>,
}

impl<In, Out> Default for FrameCodec<In, Out> {
    fn default() -> Self {
        FrameCodec {
            raw: RawFrameCodec::new(),
            _types: PhantomData,
        }
    }
}

impl<In, Out> FrameCodec<In, Out> {
    pub fn new() -> Self {
        Self::default()
    }
}

impl<In: Message, Out> FrameCodec<In, Out> {
    fn typed(item: Option<Result<Bytes, FrameError>>) -> Option<Result<Frame<In>, FrameError>> {
        item.map(|raw| {
            raw.and_then(|wire| {
                let mut buf = [0u8; MAX_FRAME_LEN];
                let body = wire.get(..wire.len().saturating_sub(1)).unwrap_or(&[]);
                let buf = buf
                    .get_mut(..body.len())
                    .ok_or(FrameError::BufferTooSmall)?;
                buf.copy_from_slice(body);
                decode_in_place(buf)
            })
        })
    }
}

impl<In: Message, Out> Decoder for FrameCodec<In, Out> {
    type Item = Result<Frame<In>, FrameError>;
    type Error = io::Error;

    fn decode(&mut self, src: &mut BytesMut) -> Result<Option<Self::Item>, io::Error> {
        self.raw.decode(src).map(Self::typed)
    }

    fn decode_eof(&mut self, src: &mut BytesMut) -> Result<Option<Self::Item>, io::Error> {
        self.raw.decode_eof(src).map(Self::typed)
    }
}

impl<In, Out: Message> Encoder<(u16, Out)> for FrameCodec<In, Out> {
    type Error = io::Error;

    fn encode(&mut self, (seq, msg): (u16, Out), dst: &mut BytesMut) -> Result<(), io::Error> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(seq, &msg, &mut buf).map_err(io::Error::other)?;
        dst.reserve(n);
        dst.put_slice(buf.get(..n).unwrap_or(&[]));
        Ok(())
    }
}
