//! Fixed-buffer frame receiver for the firmware: bytes in, frames out.

use core::marker::PhantomData;

use crate::frame::{decode_in_place, MAX_FRAME_LEN};
use crate::wire::{Frame, FrameError, Message};

/// Counters since construction (wrapping); the firmware can report them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct AccumulatorStats {
    /// Frames decoded and handed out.
    pub frames: u32,
    /// Frames rejected, every kind of [`FrameError`] included.
    pub errors: u32,
    /// Of `errors`, those with a CRC mismatch.
    pub crc_errors: u32,
    /// Of `errors`, those longer than the buffer.
    pub oversize: u32,
}

/// Collects wire bytes up to each `0x00` and decodes the frame in place.
/// A damaged or oversize frame costs exactly that frame: reception resyncs
/// at the next delimiter. `N` is the longest frame accepted, delimiter
/// included, as in the host codec (use [`MAX_FRAME_LEN`], the default);
/// longer frames are skipped and reported as [`FrameError::Oversize`].
pub struct Accumulator<const N: usize = MAX_FRAME_LEN> {
    buf: [u8; N],
    len: usize,
    /// Some(wire bytes so far) while skipping an oversize frame.
    skipping: Option<usize>,
    stats: AccumulatorStats,
}

impl<const N: usize> Default for Accumulator<N> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const N: usize> Accumulator<N> {
    pub const fn new() -> Self {
        Accumulator {
            buf: [0; N],
            len: 0,
            skipping: None,
            stats: AccumulatorStats {
                frames: 0,
                errors: 0,
                crc_errors: 0,
                oversize: 0,
            },
        }
    }

    /// Takes one received byte; at a delimiter that closes a frame returns
    /// the decoded frame or why it was rejected. Idle `0x00`s return `None`.
    pub fn push<M: Message>(&mut self, byte: u8) -> Option<Result<Frame<M>, FrameError>> {
        if byte == 0 {
            let result = if let Some(skipped) = self.skipping.take() {
                Err(FrameError::Oversize {
                    len: skipped.saturating_add(1),
                })
            } else if self.len == 0 {
                return None;
            } else {
                let len = core::mem::take(&mut self.len);
                decode_in_place(self.buf.get_mut(..len).unwrap_or(&mut []))
            };
            self.count(&result);
            return Some(result);
        }
        if let Some(skipped) = self.skipping.as_mut() {
            *skipped = skipped.saturating_add(1);
        } else if let (true, Some(slot)) = (self.len + 1 < N, self.buf.get_mut(self.len)) {
            *slot = byte;
            self.len += 1;
        } else {
            self.skipping = Some(core::mem::take(&mut self.len).saturating_add(1));
        }
        None
    }

    /// Iterates over the frames (and errors) that `bytes` completes; a
    /// partial frame at the end stays buffered for the next call.
    pub fn feed<'a, M: Message>(&'a mut self, bytes: &'a [u8]) -> Feed<'a, M, N> {
        Feed {
            acc: self,
            bytes: bytes.iter(),
            _message: PhantomData,
        }
    }

    /// Drops a partially received frame (e.g. after a UART overrun); the
    /// next bytes up to a delimiter are then taken as a fresh frame.
    pub fn reset(&mut self) {
        self.len = 0;
        self.skipping = None;
    }

    /// Bytes of the frame in progress.
    pub fn pending_len(&self) -> usize {
        self.skipping.unwrap_or(self.len)
    }

    pub fn stats(&self) -> AccumulatorStats {
        self.stats
    }

    fn count<M>(&mut self, result: &Result<Frame<M>, FrameError>) {
        let s = &mut self.stats;
        match result {
            Ok(_) => s.frames = s.frames.wrapping_add(1),
            Err(e) => {
                s.errors = s.errors.wrapping_add(1);
                match e {
                    FrameError::Crc { .. } => s.crc_errors = s.crc_errors.wrapping_add(1),
                    FrameError::Oversize { .. } => s.oversize = s.oversize.wrapping_add(1),
                    _ => {}
                }
            }
        }
    }
}

/// Iterator returned by [`Accumulator::feed`].
pub struct Feed<'a, M, const N: usize> {
    acc: &'a mut Accumulator<N>,
    bytes: core::slice::Iter<'a, u8>,
    _message: PhantomData<M>,
}

impl<M: Message, const N: usize> Iterator for Feed<'_, M, N> {
    type Item = Result<Frame<M>, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        for &byte in self.bytes.by_ref() {
            if let Some(result) = self.acc.push(byte) {
                return Some(result);
            }
        }
        None
    }
}
