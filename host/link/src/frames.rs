//! Stream splitting, device sequence tracking and the link counters: the
//! bookkeeping that live runs and replays share, kept free of I/O so it can
//! be tested byte by byte.

use bytes::{Bytes, BytesMut};
use serde::{Deserialize, Serialize};
use sledge_protocol::codec::RawFrameCodec;
use sledge_protocol::{decode, DeviceMessage, Frame, FrameError, MAX_FRAME_LEN};
use tokio_util::codec::Decoder;

/// Splits received bytes at each `0x00` into the exact wire bytes of one
/// frame (delimiter included), so the recording holds what came off the
/// wire. The splitting is the protocol crate's [`RawFrameCodec`], the same
/// path as the firmware's accumulator; an over-long run without a
/// delimiter is dropped and reported once the next delimiter resyncs.
///
/// The bytes of an over-long run are kept for [`Splitter::take_garbage`], so
/// the recorder writes every received byte: replay splits the recorded
/// bytes again and recomputes the same counters.
#[derive(Debug, Default)]
pub struct Splitter {
    buf: BytesMut,
    codec: RawFrameCodec,
    /// The codec is dropping an over-long run (its bytes go to `garbage`).
    discarding: bool,
    garbage: BytesMut,
}

impl Splitter {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn extend(&mut self, data: &[u8]) {
        self.buf.extend_from_slice(data);
    }

    /// Next complete frame, or `None` until more bytes arrive. Idle
    /// delimiters (`0x00 0x00`) are skipped.
    pub fn next_frame(&mut self) -> Option<Result<Bytes, FrameError>> {
        // Only an over-long run is dropped by the codec; keep a copy then.
        let snapshot =
            (self.discarding || self.buf.len() >= MAX_FRAME_LEN).then(|| self.buf.clone());
        // The codec's io::Error is for its trait only; it never fails.
        let item = self.codec.decode(&mut self.buf).ok().flatten();
        if let Some(before) = snapshot {
            let consumed = before.len() - self.buf.len();
            match &item {
                Some(Err(FrameError::Oversize { .. })) => {
                    self.garbage.extend_from_slice(&before[..consumed]);
                    self.discarding = false;
                }
                None if consumed > 0 => {
                    self.garbage.extend_from_slice(&before[..consumed]);
                    self.discarding = true;
                }
                _ => {}
            }
        }
        item
    }

    /// Bytes of over-long runs dropped since the last call (for the
    /// recorder); a run may come in several pieces.
    pub fn take_garbage(&mut self) -> Option<Bytes> {
        (!self.garbage.is_empty()).then(|| self.garbage.split().freeze())
    }

    /// Bytes left when the stream ends (a frame cut by EOF), as an error.
    pub fn finish(&mut self) -> Option<FrameError> {
        match self.codec.decode_eof(&mut self.buf) {
            Ok(Some(Err(e))) => Some(e),
            _ => None,
        }
    }
}

/// The one decoding path for device frames, used live and in replay.
pub fn decode_rx(raw: &[u8]) -> Result<Frame<DeviceMessage>, FrameError> {
    decode::<DeviceMessage>(raw)
}

/// What a device sequence number says about the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SeqStep {
    First,
    InOrder,
    /// `lost` frames were skipped (sent by the device, never decoded here).
    Gap {
        lost: u16,
    },
    /// Same or older number: a repeat, or the device restarted its counter.
    Backwards,
}

/// Tracks the device's header sequence numbers to count lost frames.
#[derive(Debug, Default, Clone)]
pub struct SeqTracker {
    last: Option<u16>,
}

impl SeqTracker {
    pub fn observe(&mut self, seq: u16) -> SeqStep {
        let step = match self.last {
            // The device numbers from 0 after boot and after the `Reset`
            // Ack (which is frame 0): a new count, not a gap.
            _ if seq == 0 => SeqStep::First,
            None => SeqStep::First,
            Some(last) => {
                let delta = seq.wrapping_sub(last);
                if delta == 1 {
                    SeqStep::InOrder
                } else if delta != 0 && delta < 0x8000 {
                    SeqStep::Gap { lost: delta - 1 }
                } else {
                    SeqStep::Backwards
                }
            }
        };
        self.last = Some(seq);
        step
    }

    /// Forget the last number (after a reconnect or a commanded reset).
    pub fn restart(&mut self) {
        self.last = None;
    }
}

/// Link health, recorded at the end of each run and shown in reports.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema,
)]
pub struct LinkCounters {
    pub rx_frames: u64,
    pub rx_bytes: u64,
    pub tx_frames: u64,
    pub tx_bytes: u64,
    pub crc_errors: u64,
    /// COBS, length, oversize, truncation, version, kind or payload errors.
    pub framing_errors: u64,
    /// Device frames missing from the sequence numbering.
    pub lost_frames: u64,
    /// Good frames following one or more bad ones.
    pub resyncs: u64,
    pub reconnects: u64,
    /// Board resets seen (unexpected `Hello`, device tick going backwards).
    pub device_resets: u64,
    /// Command retransmissions after an answer timeout.
    pub retries: u64,
    pub pings: u64,
}

impl LinkCounters {
    /// One line for the terminal.
    pub fn summary(&self) -> String {
        format!(
            "link: {} frames / {} bytes in, {} frames out, {} CRC errors, {} framing errors, \
             {} lost, {} resyncs, {} retries, {} reconnects, {} device resets",
            self.rx_frames,
            self.rx_bytes,
            self.tx_frames,
            self.crc_errors,
            self.framing_errors,
            self.lost_frames,
            self.resyncs,
            self.retries,
            self.reconnects,
            self.device_resets
        )
    }

    /// What happened since `earlier` (a snapshot of the same link).
    pub fn since(&self, earlier: &LinkCounters) -> LinkCounters {
        LinkCounters {
            rx_frames: self.rx_frames.saturating_sub(earlier.rx_frames),
            rx_bytes: self.rx_bytes.saturating_sub(earlier.rx_bytes),
            tx_frames: self.tx_frames.saturating_sub(earlier.tx_frames),
            tx_bytes: self.tx_bytes.saturating_sub(earlier.tx_bytes),
            crc_errors: self.crc_errors.saturating_sub(earlier.crc_errors),
            framing_errors: self.framing_errors.saturating_sub(earlier.framing_errors),
            lost_frames: self.lost_frames.saturating_sub(earlier.lost_frames),
            resyncs: self.resyncs.saturating_sub(earlier.resyncs),
            reconnects: self.reconnects.saturating_sub(earlier.reconnects),
            device_resets: self.device_resets.saturating_sub(earlier.device_resets),
            retries: self.retries.saturating_sub(earlier.retries),
            pings: self.pings.saturating_sub(earlier.pings),
        }
    }
}

/// Counts frames through [`Splitter`] and [`decode_rx`]; shared by the live
/// link and by replay so both report the same figures for the same bytes.
#[derive(Debug, Default, Clone)]
pub struct RxAccounting {
    pub counters: LinkCounters,
    pub seq: SeqTracker,
    in_error: bool,
}

impl RxAccounting {
    /// Accounts one frame out of the splitter; returns the decoded frame.
    pub fn account(
        &mut self,
        item: Result<Bytes, FrameError>,
    ) -> Result<(Bytes, Frame<DeviceMessage>), (Option<Bytes>, FrameError)> {
        let result = match item {
            Ok(raw) => {
                self.counters.rx_bytes += raw.len() as u64;
                match decode_rx(&raw) {
                    Ok(frame) => Ok((raw, frame)),
                    Err(e) => Err((Some(raw), e)),
                }
            }
            Err(e) => {
                if let FrameError::Oversize { len } | FrameError::Truncated { len } = e {
                    self.counters.rx_bytes += len as u64;
                }
                Err((None, e))
            }
        };
        match &result {
            Ok((_, frame)) => {
                self.counters.rx_frames += 1;
                if std::mem::take(&mut self.in_error) {
                    self.counters.resyncs += 1;
                }
                // Sim-only truth frames come beside the device's own
                // numbered stream, not in it.
                let truth = matches!(frame.message, DeviceMessage::Truth(_));
                if !truth {
                    if let SeqStep::Gap { lost } = self.seq.observe(frame.header.seq) {
                        self.counters.lost_frames += u64::from(lost);
                    }
                }
            }
            Err((_, e)) => {
                self.in_error = true;
                match e {
                    FrameError::Crc { .. } => self.counters.crc_errors += 1,
                    _ => self.counters.framing_errors += 1,
                }
            }
        }
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sledge_protocol::{encode, Ack, Telemetry, MAX_FRAME_LEN};

    fn telemetry(tick: u32) -> DeviceMessage {
        DeviceMessage::Telemetry(Telemetry {
            tick,
            position_um: 1,
            speed_um_s: 2,
            speed_setpoint_um_s: 3,
            current_ma: 4,
            voltage_mv: 5,
            duty_permille: 6,
            mode: sledge_protocol::Mode::Fast,
            controller: sledge_protocol::ControllerKind::PiAntiWindup,
            state: sledge_protocol::SledgeState::Cruising,
            target_slot: 6,
            flags: sledge_protocol::Flags(0),
        })
    }

    fn wire(seq: u16, msg: &DeviceMessage) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(seq, msg, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn drain(split: &mut Splitter, acc: &mut RxAccounting) -> Vec<u16> {
        let mut seqs = vec![];
        while let Some(item) = split.next_frame() {
            if let Ok((_, f)) = acc.account(item) {
                seqs.push(f.header.seq);
            }
        }
        seqs
    }

    #[test]
    fn splitter_keeps_exact_wire_bytes_across_reads() {
        let a = wire(1, &telemetry(10));
        let b = wire(2, &DeviceMessage::Ack(Ack { seq: 7 }));
        let mut all = a.clone();
        all.extend_from_slice(&b);
        let mut split = Splitter::new();
        // Byte-at-a-time delivery must give the same frames.
        let mut frames = vec![];
        for byte in &all {
            split.extend(&[*byte]);
            while let Some(f) = split.next_frame() {
                frames.push(f.unwrap());
            }
        }
        assert_eq!(frames.len(), 2);
        assert_eq!(&frames[0][..], &a[..]);
        assert_eq!(&frames[1][..], &b[..]);
    }

    #[test]
    fn counts_crc_framing_resync_and_gaps() {
        let mut stream = vec![0u8, 0u8]; // idle delimiters
        stream.extend(wire(1, &telemetry(1)));
        let mut bad = wire(2, &telemetry(2));
        bad[3] ^= 0x55; // corrupt a payload byte: CRC error
        stream.extend(&bad);
        stream.extend([0x13, 0x37, 0x00]); // garbage: framing error
        stream.extend(wire(3, &telemetry(3)));
        stream.extend(wire(7, &telemetry(7))); // seq 4..6 lost
        let mut split = Splitter::new();
        split.extend(&stream);
        let mut acc = RxAccounting::default();
        assert_eq!(drain(&mut split, &mut acc), vec![1, 3, 7]);
        let c = acc.counters;
        assert_eq!(c.rx_frames, 3);
        assert_eq!(c.crc_errors, 1);
        assert_eq!(c.framing_errors, 1);
        assert_eq!(c.resyncs, 1);
        // seq 2 was the corrupted frame, 4..6 never arrived.
        assert_eq!(c.lost_frames, 1 + 3);
        assert_eq!(c.rx_bytes, stream.len() as u64 - 2);
    }

    #[test]
    fn oversize_garbage_is_dropped_and_stream_recovers() {
        let mut split = Splitter::new();
        let noise = vec![0xAAu8; MAX_FRAME_LEN * 3];
        for chunk in noise.chunks(17) {
            split.extend(chunk);
            assert!(split.next_frame().is_none());
        }
        split.extend(&[0]);
        split.extend(&wire(9, &telemetry(9)));
        let mut acc = RxAccounting::default();
        match split.next_frame() {
            Some(Err(FrameError::Oversize { len })) => assert_eq!(len, noise.len() + 1),
            other => panic!("{other:?}"),
        }
        assert_eq!(drain(&mut split, &mut acc), vec![9]);
        assert!(split.finish().is_none());
        split.extend(&[1, 2, 3]);
        assert_eq!(split.finish(), Some(FrameError::Truncated { len: 3 }));
    }

    #[test]
    fn a_device_restarting_its_numbering_at_zero_is_not_a_gap() {
        // The `Reset` Ack is device frame 0 (issue 9, defect 6: 43,485 → 0
        // was counted as ~22,000 lost frames).
        let mut split = Splitter::new();
        for seq in [43_483u16, 43_484, 43_485, 0, 1, 2] {
            split.extend(&wire(seq, &telemetry(u32::from(seq))));
        }
        let mut acc = RxAccounting::default();
        assert_eq!(drain(&mut split, &mut acc).len(), 6);
        assert_eq!(acc.counters.lost_frames, 0);
        let mut t = SeqTracker::default();
        t.observe(43_485);
        assert_eq!(t.observe(0), SeqStep::First);
        assert_eq!(t.observe(1), SeqStep::InOrder);
    }

    #[test]
    fn every_byte_of_an_over_long_run_is_kept_and_resplitting_it_counts_the_same() {
        // Live: noise without a delimiter (in pieces), then a good frame.
        let mut stream = wire(1, &telemetry(1));
        stream.extend(vec![0xAAu8; MAX_FRAME_LEN * 5]);
        stream.push(0);
        stream.extend(wire(2, &telemetry(2)));
        stream.extend(vec![0x55u8; MAX_FRAME_LEN + 3]);
        stream.push(0);
        stream.extend(wire(3, &telemetry(3)));
        let mut split = Splitter::new();
        let mut live = RxAccounting::default();
        let mut recorded: Vec<u8> = vec![];
        for chunk in stream.chunks(37) {
            split.extend(chunk);
            while let Some(item) = split.next_frame() {
                if let Some(g) = split.take_garbage() {
                    recorded.extend_from_slice(&g);
                }
                match live.account(item) {
                    Ok((raw, _)) => recorded.extend_from_slice(&raw),
                    Err((Some(raw), _)) => recorded.extend_from_slice(&raw),
                    Err((None, _)) => {}
                }
            }
            if let Some(g) = split.take_garbage() {
                recorded.extend_from_slice(&g);
            }
        }
        assert_eq!(recorded, stream, "every byte is recorded, in order");
        assert_eq!(live.counters.framing_errors, 2);
        // Replay: the recorded bytes split again give the same counters.
        let mut again = Splitter::new();
        again.extend(&recorded);
        let mut replay = RxAccounting::default();
        assert_eq!(drain(&mut again, &mut replay), vec![1, 2, 3]);
        assert_eq!(replay.counters, live.counters);
    }

    #[test]
    fn sequence_tracker_handles_wrap_and_restart() {
        let mut t = SeqTracker::default();
        assert_eq!(t.observe(65534), SeqStep::First);
        assert_eq!(t.observe(65535), SeqStep::InOrder);
        assert_eq!(t.observe(1), SeqStep::Gap { lost: 1 });
        assert_eq!(t.observe(1), SeqStep::Backwards);
        t.restart();
        assert_eq!(t.observe(500), SeqStep::First);
    }
}
