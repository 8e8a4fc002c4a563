//! Host codecs: `RawFrameCodec` and `FrameCodec`, driven directly and
//! through `tokio_util::codec::FramedRead`.
#![cfg(feature = "codec")]

mod common;

use bytes::{Bytes, BytesMut};
use common::wire;
use futures::StreamExt;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use sledge_protocol::codec::{FrameCodec, RawFrameCodec};
use sledge_protocol::*;
use tokio_util::codec::{Decoder, Encoder, FramedRead};

type HostRx = FrameCodec<DeviceMessage, HostMessage>;

/// Feeds `bytes` in chunks of `chunk` and collects all items, EOF included.
fn drain<D: Decoder>(codec: &mut D, bytes: &[u8], chunk: usize) -> Vec<D::Item>
where
    D::Error: std::fmt::Debug,
{
    let mut buf = BytesMut::new();
    let mut out = Vec::new();
    for c in bytes.chunks(chunk.max(1)) {
        buf.extend_from_slice(c);
        while let Some(item) = codec.decode(&mut buf).unwrap() {
            out.push(item);
        }
    }
    while let Some(item) = codec.decode_eof(&mut buf).unwrap() {
        out.push(item);
    }
    out
}

fn noisy_stream(seed: u64) -> Vec<u8> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut bytes = Vec::new();
    for seq in 0..40u16 {
        let (_, m) = samples::device_typical()[rng.gen_range(0..16)];
        let mut w = wire(seq, &m);
        match rng.gen_range(0..6) {
            0 => {
                let i = rng.gen_range(0..w.len());
                w[i] ^= 1 << rng.gen_range(0..8);
            }
            1 => {
                w.remove(rng.gen_range(0..w.len()));
            }
            2 => w
                .splice(
                    0..0,
                    (0..rng.gen_range(60..300)).map(|_| rng.gen_range(1..=255u8)),
                )
                .for_each(drop),
            _ => {}
        }
        bytes.extend(w);
    }
    bytes
}

/// The codec reports at EOF the partial frame the Accumulator still holds.
fn without_eof(
    mut items: Vec<Result<Frame<DeviceMessage>, FrameError>>,
    pending: usize,
) -> Vec<Result<Frame<DeviceMessage>, FrameError>> {
    if pending > 0 {
        assert_eq!(
            items.pop(),
            Some(Err(FrameError::Truncated { len: pending }))
        );
    }
    items
}

#[test]
fn raw_codec_yields_exact_wire_bytes_of_each_frame() {
    let a = wire(1, &DeviceMessage::Ack(Ack { seq: 9 }));
    let b = wire(2, &DeviceMessage::Telemetry(samples::TYPICAL_TELEMETRY));
    let mut stream = vec![0, 0];
    stream.extend(&a);
    stream.push(0);
    stream.extend(&b);
    for chunk in [1, 3, 64] {
        let out = drain(&mut RawFrameCodec::new(), &stream, chunk);
        assert_eq!(
            out,
            vec![Ok(Bytes::from(a.clone())), Ok(Bytes::from(b.clone()))],
            "chunk {chunk}"
        );
    }
}

#[test]
fn raw_codec_discards_oversize_and_keeps_going() {
    let good = wire(3, &DeviceMessage::Ack(Ack { seq: 3 }));
    for junk in [MAX_FRAME_LEN, MAX_FRAME_LEN + 1, 1_000] {
        let mut stream = vec![0x11u8; junk];
        stream.push(0);
        stream.extend(&good);
        for chunk in [1, 16, 4096] {
            let out = drain(&mut RawFrameCodec::new(), &stream, chunk);
            assert_eq!(
                out,
                vec![
                    Err(FrameError::Oversize { len: junk + 1 }),
                    Ok(Bytes::from(good.clone()))
                ],
                "junk {junk} chunk {chunk}"
            );
        }
    }
    // The longest acceptable frame passes.
    let longest = vec![0x11u8; MAX_FRAME_LEN - 1];
    let mut stream = longest.clone();
    stream.push(0);
    let out = drain(&mut RawFrameCodec::new(), &stream, 5);
    assert_eq!(out, vec![Ok(Bytes::from(stream.clone()))]);
}

#[test]
fn partial_frame_at_eof_is_reported_as_truncated() {
    let w = wire(4, &DeviceMessage::Ack(Ack { seq: 4 }));
    let out = drain(&mut RawFrameCodec::new(), &w[..5], 2);
    assert_eq!(out, vec![Err(FrameError::Truncated { len: 5 })]);
    let out = drain(&mut HostRx::new(), &w[..5], 2);
    assert_eq!(out, vec![Err(FrameError::Truncated { len: 5 })]);
}

#[test]
fn frame_codec_encodes_what_encode_does_and_decodes_it() {
    let mut tx = FrameCodec::<HostMessage, HostMessage>::new();
    let mut buf = BytesMut::new();
    let mut expected = Vec::new();
    for (seq, (_, m)) in samples::host_typical().into_iter().enumerate() {
        tx.encode((seq as u16, m), &mut buf).unwrap();
        expected.extend(wire(seq as u16, &m));
    }
    assert_eq!(&buf[..], &expected[..]);
    let out = drain(&mut tx, &expected, 13);
    let msgs: Vec<HostMessage> = out.into_iter().map(|r| r.unwrap().message).collect();
    let sent: Vec<HostMessage> = samples::host_typical().iter().map(|(_, m)| *m).collect();
    assert_eq!(msgs, sent);
}

/// The codec and the firmware's Accumulator share one decoding core: on a
/// damaged, noisy stream they agree item for item.
#[test]
fn frame_codec_agrees_with_the_accumulator() {
    for seed in 0..50 {
        let stream = noisy_stream(seed);
        let mut acc = Accumulator::<MAX_FRAME_LEN>::new();
        let from_acc: Vec<_> = acc.feed::<DeviceMessage>(&stream).collect();
        for chunk in [1, 9, 256] {
            let from_codec = drain(&mut HostRx::new(), &stream, chunk);
            assert_eq!(
                without_eof(from_codec, acc.pending_len()),
                from_acc,
                "seed {seed} chunk {chunk}"
            );
        }
        assert!(from_acc.iter().any(|r| r.is_ok()));
    }
}

#[test]
fn raw_then_decode_matches_frame_codec() {
    let stream = noisy_stream(1234);
    let raw = drain(&mut RawFrameCodec::new(), &stream, 32);
    let typed = drain(&mut HostRx::new(), &stream, 32);
    let via_raw: Vec<_> = raw
        .into_iter()
        .map(|r| r.and_then(|w| decode::<DeviceMessage>(&w)))
        .collect();
    assert_eq!(via_raw, typed);
}

/// Errors are items, so a `Framed` stream survives damage and ends only at
/// EOF.
#[tokio::test]
async fn framed_read_survives_damage() {
    let stream = noisy_stream(5);
    let mut acc = Accumulator::<MAX_FRAME_LEN>::new();
    let expected: Vec<_> = acc.feed::<DeviceMessage>(&stream).collect();
    let reader: &[u8] = &stream;
    let items: Vec<_> = FramedRead::new(reader, HostRx::new())
        .map(|r| r.expect("no io error"))
        .collect()
        .await;
    assert_eq!(without_eof(items.clone(), acc.pending_len()), expected);
    assert!(items.iter().any(|r| r.is_err()));
}
