//! Property tests: every message of every type survives encode → decode
//! through each receiver, and no input makes a receiver panic.

mod common;

use common::*;
use proptest::prelude::*;
use sledge_protocol::*;

fn check_round_trip<M: Message + Copy + PartialEq + std::fmt::Debug>(seq: u16, msg: M) {
    let wire = wire(seq, &msg);
    assert!(
        wire.len() <= MAX_FRAME_LEN,
        "{} > {MAX_FRAME_LEN}",
        wire.len()
    );
    assert_eq!(wire.last(), Some(&0));
    assert_eq!(encoded_len(seq, &msg), wire.len(), "encoded_len of {msg:?}");
    assert!(
        !wire[..wire.len() - 1].contains(&0),
        "COBS body holds no 0x00"
    );

    let expected = Frame {
        header: Header {
            version: PROTOCOL_VERSION,
            kind: msg.kind(),
            seq,
        },
        message: msg,
    };
    assert_eq!(decode::<M>(&wire), Ok(expected));
    // Trailing delimiter optional.
    assert_eq!(decode::<M>(&wire[..wire.len() - 1]), Ok(expected));

    let mut acc = Accumulator::<MAX_FRAME_LEN>::new();
    let out: Vec<_> = acc.feed::<M>(&wire).collect();
    assert_eq!(out, vec![Ok(expected)]);
    assert_eq!(acc.pending_len(), 0);
}

/// Integers of every varint length (1-5 bytes; an arithmetic shift of a
/// random value keeps its sign and spreads the magnitudes), where `any`
/// alone almost always gives the longest.
fn spread_i32() -> impl Strategy<Value = i32> {
    (0u32..32, any::<i32>()).prop_map(|(b, v)| v >> b)
}

fn spread_i16() -> impl Strategy<Value = i16> {
    (0u32..16, any::<i16>()).prop_map(|(b, v)| v >> b)
}

fn spread_telemetry() -> impl Strategy<Value = Telemetry> {
    (
        telemetry(),
        (0u32..32, spread_i32(), spread_i32(), spread_i32()),
        (spread_i16(), spread_i16(), spread_i16()),
    )
        .prop_map(|(t, (b, p, s, r), (c, v, d))| Telemetry {
            tick: t.tick >> b,
            position_um: p,
            speed_um_s: s,
            speed_setpoint_um_s: r,
            current_ma: c,
            voltage_mv: v,
            duty_permille: d,
            ..t
        })
}

proptest! {
    /// Telemetry's length is counted from its fields (`Telemetry::payload_len`),
    /// not by postcard: it must be postcard's, at every varint length.
    #[test]
    fn telemetry_length_from_the_fields_is_postcards(seq in any::<u16>(), t in spread_telemetry()) {
        let msg = DeviceMessage::Telemetry(t);
        let mut buf = [0u8; MAX_PAYLOAD_LEN];
        let n = msg.serialize_payload(&mut buf).unwrap();
        prop_assert_eq!(msg.payload_len(), n, "{:?}", t);
        prop_assert_eq!(postcard::to_slice(&t, &mut [0u8; 64]).unwrap().len(), n);
        prop_assert_eq!(encoded_len(seq, &msg), wire(seq, &msg).len());
    }

    #[test]
    fn device_messages_round_trip(seq in any::<u16>(), msg in device_message()) {
        check_round_trip(seq, msg);
    }

    #[test]
    fn host_messages_round_trip(seq in any::<u16>(), msg in host_message()) {
        check_round_trip(seq, msg);
    }

    #[test]
    fn payload_round_trips_and_fits_max_payload(msg in device_message()) {
        let mut buf = [0u8; MAX_PAYLOAD_LEN];
        let n = msg.serialize_payload(&mut buf).unwrap();
        let header = Header { version: PROTOCOL_VERSION, kind: msg.kind(), seq: 0 };
        prop_assert_eq!(DeviceMessage::deserialize_payload(&header, &buf[..n]), Ok(msg));
    }

    /// A stream of many frames, cut into arbitrary chunks, yields every frame
    /// in order: frames straddling `feed` calls are reassembled.
    #[test]
    fn chunked_stream_yields_every_frame(
        msgs in prop::collection::vec(host_message(), 1..20),
        cuts in prop::collection::vec(1usize..40, 1..40),
    ) {
        let mut stream = Vec::new();
        for (i, m) in msgs.iter().enumerate() {
            stream.extend(wire(i as u16, m));
        }
        let mut acc = Accumulator::<MAX_FRAME_LEN>::new();
        let mut out = Vec::new();
        let mut rest = &stream[..];
        let mut cut = cuts.iter().cycle();
        while !rest.is_empty() {
            let n = (*cut.next().unwrap()).min(rest.len());
            let (chunk, tail) = rest.split_at(n);
            out.extend(acc.feed::<HostMessage>(chunk));
            rest = tail;
        }
        let got: Vec<_> = out.into_iter().map(|r| r.unwrap().message).collect();
        prop_assert_eq!(got, msgs);
        prop_assert_eq!(acc.stats().errors, 0);
    }

    /// Arbitrary bytes: decode returns (never panics), and anything it
    /// accepts re-encodes to the same bytes (no second spelling of a frame).
    #[test]
    fn decode_of_arbitrary_bytes_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        if let Ok(frame) = decode::<DeviceMessage>(&bytes) {
            let again = wire(frame.header.seq, &frame.message);
            let body = bytes.strip_suffix(&[0]).unwrap_or(&bytes);
            prop_assert_eq!(&again[..again.len() - 1], body);
        }
        let _ = decode::<HostMessage>(&bytes);
    }

    /// Arbitrary bytes with many delimiters through the accumulator: no
    /// panic, and its counters add up to what it returned.
    #[test]
    fn accumulator_on_arbitrary_bytes_never_panics(
        bytes in prop::collection::vec(prop_oneof![Just(0u8), any::<u8>()], 0..400),
    ) {
        let mut acc = Accumulator::<MAX_FRAME_LEN>::new();
        let out: Vec<_> = acc.feed::<HostMessage>(&bytes).collect();
        let ok = out.iter().filter(|r| r.is_ok()).count() as u32;
        prop_assert_eq!(acc.stats().frames, ok);
        prop_assert_eq!(acc.stats().errors, out.len() as u32 - ok);
        prop_assert!(acc.pending_len() <= bytes.len());
    }

    /// Valid COBS around arbitrary payloads with a correct CRC: reaches the
    /// deserialiser, which must reject or accept without panicking.
    #[test]
    fn valid_crc_arbitrary_payload_never_panics(
        k in prop_oneof![Just(kind::HELLO), Just(kind::TELEMETRY), Just(kind::EVENT),
                         Just(kind::ACK), Just(kind::NACK), Just(kind::COMMAND), Just(kind::SIM), any::<u8>()],
        seq in any::<u16>(),
        payload in prop::collection::vec(any::<u8>(), 0..MAX_PAYLOAD_LEN),
    ) {
        let header = Header { version: PROTOCOL_VERSION, kind: k, seq };
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode_raw(&header, &payload, &mut buf).unwrap();
        match decode::<DeviceMessage>(&buf[..n]) {
            Ok(f) => prop_assert!(DeviceMessage::is_known_kind(f.header.kind)),
            Err(FrameError::UnknownKind { kind, seq: s }) => {
                prop_assert!(!DeviceMessage::is_known_kind(kind));
                prop_assert_eq!(s, seq);
            }
            Err(FrameError::Deserialize { kind, seq: s }) => {
                prop_assert_eq!(kind, k);
                prop_assert_eq!(s, seq);
            }
            Err(e) => prop_assert!(false, "unexpected {:?}", e),
        }
        let _ = decode::<HostMessage>(&buf[..n]);
    }
}
