//! Damaged streams: bit flips, dropped and inserted bytes. Every intact
//! frame after the damage is recovered, every lost one is accounted for by
//! an error, and nothing is mis-decoded. CRC-16 makes a mis-decode of a
//! damaged frame improbable (about 2^-16), not impossible: the seeds are
//! fixed so the run is deterministic.

mod common;

use common::wire;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use sledge_protocol::*;

#[derive(Debug, Clone, Copy)]
enum Damage {
    /// Flip one bit of the byte at the index.
    Flip(usize, u8),
    /// Remove the byte at the index.
    Drop(usize),
    /// Insert a byte before the index.
    Insert(usize, u8),
}

impl Damage {
    fn at(self) -> usize {
        match self {
            Damage::Flip(i, _) | Damage::Drop(i) | Damage::Insert(i, _) => i,
        }
    }
}

struct Stream {
    bytes: Vec<u8>,
    /// Per frame: byte range in the undamaged stream, delimiter included.
    spans: Vec<std::ops::Range<usize>>,
    messages: Vec<DeviceMessage>,
}

fn random_message(rng: &mut Pcg64) -> DeviceMessage {
    let typical = samples::device_typical();
    let worst = samples::device_worst();
    let mut msg = if rng.gen_bool(0.8) {
        typical[rng.gen_range(0..typical.len())].1
    } else {
        worst[rng.gen_range(0..worst.len())].1
    };
    // Vary telemetry so frames differ byte for byte.
    if let DeviceMessage::Telemetry(t) = &mut msg {
        t.tick = rng.gen();
        t.position_um = rng.gen_range(-1_000..200_000);
        t.speed_um_s = rng.gen_range(-900_000..900_000);
        t.current_ma = rng.gen();
    }
    msg
}

fn build_stream(rng: &mut Pcg64, frames: usize) -> Stream {
    let mut s = Stream {
        bytes: Vec::new(),
        spans: Vec::new(),
        messages: Vec::new(),
    };
    for seq in 0..frames {
        let msg = random_message(rng);
        let w = wire(seq as u16, &msg);
        let start = s.bytes.len();
        s.bytes.extend(&w);
        s.spans.push(start..s.bytes.len());
        s.messages.push(msg);
    }
    s
}

fn damage(bytes: &[u8], damages: &[Damage]) -> Vec<u8> {
    // Applied from the back so earlier indices stay valid.
    let mut sorted = damages.to_vec();
    sorted.sort_by_key(|d| std::cmp::Reverse(d.at()));
    let mut out = bytes.to_vec();
    for d in sorted {
        match d {
            Damage::Flip(i, bit) => out[i] ^= 1 << bit,
            Damage::Drop(i) => {
                out.remove(i);
            }
            Damage::Insert(i, b) => out.insert(i, b),
        }
    }
    out
}

/// A frame is intact when no damage touches its bytes nor the delimiter
/// that ends the frame before it (a lost delimiter merges the two).
fn intact(stream: &Stream, damages: &[Damage]) -> Vec<bool> {
    stream
        .spans
        .iter()
        .map(|span| {
            let from = span.start.saturating_sub(1);
            !damages.iter().any(|d| (from..span.end).contains(&d.at()))
        })
        .collect()
}

/// Checks one receiver's output against the stream: `Ok` frames in order,
/// each equal to the frame sent with that seq (no mis-decode); every intact
/// frame present; between two recovered frames with lost ones in between,
/// at least one error.
fn check(stream: &Stream, ok_intact: &[bool], out: &[Result<Frame<DeviceMessage>, FrameError>]) {
    let mut recovered = vec![false; stream.messages.len()];
    let mut last_seq: Option<usize> = None;
    let mut errors_since_last = 0usize;
    for item in out {
        match item {
            Err(_) => errors_since_last += 1,
            Ok(frame) => {
                let seq = frame.header.seq as usize;
                assert!(seq < stream.messages.len(), "mis-decode: seq {seq}");
                assert_eq!(frame.message, stream.messages[seq], "mis-decode of {seq}");
                assert!(last_seq.is_none_or(|l| seq > l), "out of order: {seq}");
                let first_missing = last_seq.map_or(0, |l| l + 1);
                if seq > first_missing {
                    assert!(
                        errors_since_last > 0,
                        "frames {first_missing}..{seq} lost silently"
                    );
                }
                recovered[seq] = true;
                last_seq = Some(seq);
                errors_since_last = 0;
            }
        }
    }
    for (seq, &ok) in ok_intact.iter().enumerate() {
        if ok {
            assert!(recovered[seq], "intact frame {seq} not recovered");
        }
    }
}

fn random_damages(rng: &mut Pcg64, len: usize, count: usize) -> Vec<Damage> {
    let mut used = std::collections::HashSet::new();
    let mut out = Vec::new();
    while out.len() < count {
        let i = rng.gen_range(0..len);
        if !used.insert(i) {
            continue;
        }
        out.push(match rng.gen_range(0..3) {
            0 => Damage::Flip(i, rng.gen_range(0..8)),
            1 => Damage::Drop(i),
            _ => Damage::Insert(i, rng.gen()),
        });
    }
    out
}

fn run_accumulator(
    bytes: &[u8],
) -> (
    Vec<Result<Frame<DeviceMessage>, FrameError>>,
    AccumulatorStats,
) {
    let mut acc = Accumulator::<MAX_FRAME_LEN>::new();
    let out: Vec<_> = bytes
        .chunks(7)
        .flat_map(|c| acc.feed::<DeviceMessage>(c).collect::<Vec<_>>())
        .collect();
    (out, acc.stats())
}

/// Sequence numbers of the frames that decoded.
fn ok_seqs(out: &[Result<Frame<DeviceMessage>, FrameError>]) -> Vec<u16> {
    out.iter()
        .filter_map(|r| r.as_ref().ok())
        .map(|f| f.header.seq)
        .collect()
}

#[test]
fn damaged_streams_recover_every_intact_frame() {
    let mut total_damaged = 0usize;
    let mut total_errors = 0u32;
    for seed in 0..200u64 {
        let mut rng = Pcg64::seed_from_u64(seed);
        let stream = build_stream(&mut rng, 60);
        let damages = random_damages(&mut rng, stream.bytes.len(), 1 + (seed as usize % 8));
        let bytes = damage(&stream.bytes, &damages);
        let ok = intact(&stream, &damages);
        let (out, stats) = run_accumulator(&bytes);
        check(&stream, &ok, &out);
        let errs = out.iter().filter(|r| r.is_err()).count() as u32;
        assert_eq!(stats.errors, errs);
        assert_eq!(stats.frames as usize, out.len() - errs as usize);
        total_damaged += ok.iter().filter(|o| !**o).count();
        total_errors += errs;
    }
    // The damage did land: many frames lost, each reported.
    assert!(total_damaged > 500, "{total_damaged}");
    assert!(total_errors > 500, "{total_errors}");
}

#[test]
fn every_single_bit_flip_of_a_frame_is_an_error() {
    let msg = DeviceMessage::Telemetry(samples::TYPICAL_TELEMETRY);
    let w = wire(77, &msg);
    let next = wire(78, &msg);
    for i in 0..w.len() {
        for bit in 0..8 {
            let mut bytes = damage(&w, &[Damage::Flip(i, bit)]);
            bytes.extend(&next);
            let (out, _) = run_accumulator(&bytes);
            let oks = ok_seqs(&out);
            if i == w.len() - 1 {
                // Flipped delimiter: both frames merge into one bad frame.
                assert_eq!(oks, Vec::<u16>::new(), "bit {bit}");
            } else {
                // The damaged frame never decodes; the next one always does.
                assert_eq!(oks, vec![78], "byte {i} bit {bit}");
            }
            assert!(
                out.iter().any(|r| r.is_err()),
                "byte {i} bit {bit} silently lost"
            );
        }
    }
}

#[test]
fn every_single_dropped_byte_is_an_error() {
    let msg = DeviceMessage::Hello(samples::TYPICAL_HELLO);
    let w = wire(1, &msg);
    let next = wire(2, &DeviceMessage::Ack(Ack { seq: 1 }));
    for i in 0..w.len() {
        let mut bytes = damage(&w, &[Damage::Drop(i)]);
        bytes.extend(&next);
        let (out, _) = run_accumulator(&bytes);
        let oks = ok_seqs(&out);
        if i == w.len() - 1 {
            // Dropped delimiter: the two frames merge into one bad frame.
            assert_eq!(oks, Vec::<u16>::new());
        } else {
            assert_eq!(oks, vec![2], "drop at {i}");
        }
        assert!(out.iter().any(|r| r.is_err()), "drop at {i}");
    }
}

#[test]
fn receiver_joining_mid_frame_resyncs_at_the_next_delimiter() {
    let mut rng = Pcg64::seed_from_u64(99);
    let stream = build_stream(&mut rng, 10);
    for cut in 1..stream.spans[2].end {
        let (out, _) = run_accumulator(&stream.bytes[cut..]);
        let first_whole = stream.spans.iter().position(|s| s.start >= cut).unwrap();
        let oks = ok_seqs(&out);
        assert_eq!(
            oks,
            (first_whole as u16..10).collect::<Vec<_>>(),
            "cut {cut}"
        );
        // The tail of a cut frame is an error (or nothing, when the cut
        // left only its delimiter).
        assert!(out.len() - oks.len() <= 1, "cut {cut}");
    }
}

#[test]
fn garbage_between_frames_costs_no_intact_frame() {
    let mut rng = Pcg64::seed_from_u64(7);
    let stream = build_stream(&mut rng, 30);
    let mut bytes = Vec::new();
    for span in &stream.spans {
        // Noise, including long zero-free runs (oversize) and lone 0x00s.
        let n = rng.gen_range(0..200);
        bytes.extend((0..n).map(|_| rng.gen::<u8>()));
        bytes.push(0);
        bytes.extend(&stream.bytes[span.clone()]);
    }
    let (out, stats) = run_accumulator(&bytes);
    assert_eq!(ok_seqs(&out), (0..30).collect::<Vec<_>>());
    for (seq, frame) in out.iter().filter_map(|r| r.ok()).enumerate() {
        assert_eq!(frame.message, stream.messages[seq]);
    }
    assert!(stats.errors > 0 && stats.oversize > 0);
}
