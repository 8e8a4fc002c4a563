//! Golden wire bytes of every message variant: any change to the wire (a
//! field, a variant, the header, the CRC or the framing) breaks this test.
//! If the change is intended, bump `PROTOCOL_VERSION` and regenerate the
//! vectors (the order is `samples::*_typical()` then `*_worst()`, seq from
//! 0x0100 counting up; variants added later take the next free seq, so the
//! vectors of the older ones never change).

mod common;

use sledge_protocol::*;

fn unhex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).expect("golden hex"))
        .collect()
}

/// (sample name, header seq, wire bytes)
const DEVICE_GOLDEN: &[(&str, u16, &str)] = &[
    ("hello", 0x0100, "03 01 01 08 01 01 8d e0 b7 f7 05 02 01 08 e0 d3 e2 f3 02 c9 02 17 a0 1f fa 01 02 02 c0 b8 02 c0 b8 02 a0 c2 1e f0 a8 02 f4 03 3a 68 00"),
    ("telemetry", 0x0101, "1f 01 02 01 01 c8 df 02 b0 cc 0b c8 bc 61 80 d4 61 ec 04 90 99 01 f8 0a 01 02 03 04 30 13 90 00"),
    ("event-homed", 0x0102, "07 01 03 02 01 ac 02 03 e7 1b 00"),
    ("event-move-started", 0x0103, "0d 01 03 03 01 e8 07 01 01 06 01 81 c9 00"),
    ("event-move-finished", 0x0104, "0f 01 03 04 01 e2 09 02 06 e8 07 c0 3e 86 6e 00"),
    ("event-clamp-engaged", 0x0105, "08 01 03 05 01 94 0a 03 03 c3 d9 00"),
    ("event-clamp-refused", 0x0106, "0d 01 03 06 01 9e 0a 04 e0 dc 2a 99 2c 00"),
    ("event-clamp-released", 0x0107, "0a 01 03 07 01 f8 0a 05 b2 63 00"),
    ("event-glass-opened", 0x0108, "0a 01 03 08 01 dc 0b 06 1f 5f 00"),
    ("event-glass-closed", 0x0109, "0a 01 03 09 01 c0 0c 07 fa 4a 00"),
    ("event-mode-changed", 0x010a, "08 01 03 0a 01 dd 0b 08 03 e1 6a 00"),
    ("event-fault", 0x010b, "08 01 03 0b 01 d0 0f 09 03 36 f9 00"),
    ("event-fault-cleared", 0x010c, "0a 01 03 0c 01 b4 10 0a d6 fa 00"),
    ("ack", 0x010d, "08 01 04 0d 01 11 dc 02 00"),
    ("nack", 0x010e, "0a 01 05 0e 01 12 02 07 34 88 00"),
    ("burst", 0x0128, "11 01 07 28 01 c4 13 e0 da 01 cf 86 03 d0 86 03 08 11 92 01 a0 02 a6 03 a6 04 a0 05 94 06 82 07 c5 95 00"),
    ("hello", 0x010f, "46 01 01 0f 01 ff ff ff ff ff 0f ff ff ff ff ff ff ff 0f ff ff ff ff 0f 01 ff ff ff ff 0f ff ff 03 02 03 ff ff ff ff 0f ff ff ff ff 0f ff ff ff ff 0f ff ff ff ff 0f ff ff ff ff 0f ff ff ff ff 0f ff ff 03 1f c6 00"),
    ("telemetry", 0x0110, "29 01 02 10 01 ff ff ff ff 0f ff ff ff ff 0f ff ff ff ff 0f ff ff ff ff 0f ff ff 03 ff ff 03 ff ff 03 01 03 08 ff ff 3d b9 00"),
    ("event", 0x0111, "18 01 03 11 01 ff ff ff ff 0f 02 ff ff ff ff ff 0f ff ff ff ff 0f 6e 6c 00"),
    ("ack", 0x0112, "0a 01 04 12 01 ff ff 03 9c 85 00"),
    ("nack", 0x0113, "10 01 05 13 01 ff ff 03 07 ff ff ff ff 0f 82 05 00"),
    ("burst", 0x0129, "32 01 07 29 01 ff ff ff ff 0f ff ff 03 ff ff ff ff 0f ff ff ff ff 0f ff ff ff 03 ff ff 03 ff ff 03 ff ff 03 ff ff 03 ff ff 03 ff ff 03 ff ff 03 ac ca 00"),
];

const HOST_GOLDEN: &[(&str, u16, &str)] = &[
    ("ping", 0x0114, "05 01 40 14 01 07 ee ff 83 06 42 71 00"),
    ("get-info", 0x0115, "08 01 40 15 01 01 42 5e 00"),
    ("set-mode", 0x0116, "09 01 40 16 01 02 01 95 27 00"),
    ("move-to", 0x0117, "09 01 40 17 01 03 03 52 42 00"),
    ("stop", 0x0118, "08 01 40 18 01 04 b6 4c 00"),
    ("emergency-stop", 0x0119, "08 01 40 19 01 05 a7 6b 00"),
    ("select-controller", 0x011a, "11 01 40 1a 01 06 01 b0 ea 01 e0 d4 03 d0 0f 2a 13 00"),
    ("set-telemetry-rate", 0x011b, "09 01 40 1b 01 07 32 d6 e7 00"),
    ("set-watchdog", 0x011c, "0a 01 40 1c 01 08 f4 03 bd 9c 00"),
    ("clamp", 0x011d, "08 01 40 1d 01 09 eb 76 00"),
    ("release", 0x011e, "08 01 40 1e 01 0a d8 1f 00"),
    ("reset", 0x011f, "08 01 40 1f 01 0b c9 38 00"),
    ("sim-set-glass", 0x0120, "05 01 41 20 01 04 01 d6 e0 00"),
    ("sim-added-mass", 0x0121, "09 01 41 21 01 01 32 63 a3 00"),
    ("sim-layout-angle", 0x0122, "0b 01 41 22 01 02 a0 fe 0a 09 c6 00"),
    ("sim-inject-fault", 0x0123, "11 01 41 23 01 03 03 a0 8d 06 c0 a9 07 c8 01 4b 88 00"),
    ("sim-clear-faults", 0x0124, "08 01 41 24 01 04 c6 8a 00"),
    ("set-stop-rule", 0x0125, "0c 01 40 25 01 0c 82 01 84 20 05 28 00"),
    ("capture-burst", 0x012a, "0b 01 40 2a 01 0d e0 da 01 20 c1 00"),
    ("coast", 0x012b, "08 01 40 2b 01 0e 09 71 00"),
    ("command", 0x0126, "22 01 40 26 01 06 03 ff ff ff ff 0f ff ff ff ff 0f ff ff ff ff 0f ff ff ff ff 0f ff ff ff ff 0f 07 e3 00"),
    ("sim", 0x0127, "16 01 41 27 01 03 03 ff ff ff ff 0f ff ff ff ff 0f ff ff 03 b6 9d 00"),
];

fn check<M: Message + PartialEq + std::fmt::Debug>(
    samples: Vec<(&'static str, M)>,
    golden: &[(&str, u16, &str)],
) {
    assert_eq!(samples.len(), golden.len(), "one golden vector per sample");
    for ((name, msg), (gname, seq, hex)) in samples.into_iter().zip(golden) {
        assert_eq!(name, *gname);
        let expected = unhex(hex);
        assert_eq!(common::wire(*seq, &msg), expected, "encoding of {name}");
        let frame: Frame<M> = decode(&expected).expect(name);
        assert_eq!(frame.header.seq, *seq);
        assert_eq!(frame.header.version, PROTOCOL_VERSION);
        assert_eq!(frame.header.kind, msg.kind());
        assert_eq!(frame.message, msg, "decoding of {name}");
    }
}

#[test]
fn device_messages_match_golden_bytes() {
    let samples = samples::device_typical()
        .into_iter()
        .chain(samples::device_worst())
        .collect();
    check::<DeviceMessage>(samples, DEVICE_GOLDEN);
}

#[test]
fn host_messages_match_golden_bytes() {
    let samples = samples::host_typical()
        .into_iter()
        .chain(samples::host_worst())
        .collect();
    check::<HostMessage>(samples, HOST_GOLDEN);
}

#[test]
fn header_layout_is_fixed_little_endian() {
    let h = Header {
        version: 1,
        kind: kind::TELEMETRY,
        seq: 0xBEEF,
    };
    assert_eq!(h.to_bytes(), [0x01, 0x02, 0xEF, 0xBE]);
    assert_eq!(Header::from_bytes(h.to_bytes()), h);
}

#[test]
fn crc_is_crc16_ibm_3740() {
    // The catalogue check value of the algorithm, independent of this crate.
    assert_eq!(CRC.checksum(b"123456789"), 0x29B1);
}

#[test]
fn kind_table_is_pinned() {
    let kinds = [
        kind::HELLO,
        kind::TELEMETRY,
        kind::EVENT,
        kind::ACK,
        kind::NACK,
        kind::TRUTH,
        kind::BURST,
        kind::COMMAND,
        kind::SIM,
    ];
    assert_eq!(
        kinds,
        [0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x40, 0x41]
    );
    // The table is in the fingerprint.
    assert!(SCHEMA_DESCRIPTION.ends_with(
        "device: Hello=0x01 Telemetry=0x02 Event=0x03 Ack=0x04 Nack=0x05 Truth=0x06 Burst=0x07; \
         host: Command=0x40 Sim=0x41"
    ));
}

/// Pinned so a schema change is a deliberate edit here (and a protocol
/// version bump), never an accident.
#[test]
fn schema_fingerprint_is_pinned() {
    // v1 plus `DeviceKind::EmulatedBoard`, the sim-only `Truth` frame
    // (kind 0x06) and `SimCommand::SetTruth`, each added as the last
    // variant so that frames and recordings made before still decode (no
    // version bump: nothing older changes meaning); then
    // `Command::SetStopRule` (issue 13), appended last the same way; then
    // `Command::CaptureBurst` and the `Burst` frame (kind 0x07, issue 13);
    // then `Command::Coast` (issue 13, the free coast-down).
    assert_eq!(SCHEMA_FINGERPRINT, 0xdbc2_57e9);
    assert!(SCHEMA_DESCRIPTION.starts_with("sledge-protocol v1;"));
}

#[test]
fn hello_compatibility_check() {
    let mut hello = samples::TYPICAL_HELLO;
    hello.schema_fingerprint = SCHEMA_FINGERPRINT;
    assert_eq!(hello.check_compatible(), Ok(()));
    hello.schema_fingerprint ^= 1;
    assert_eq!(
        hello.check_compatible(),
        Err(Incompatible::Schema {
            device: SCHEMA_FINGERPRINT ^ 1,
            host: SCHEMA_FINGERPRINT
        })
    );
    hello.protocol_version = 2;
    assert_eq!(
        hello.check_compatible(),
        Err(Incompatible::Version { device: 2, host: 1 })
    );
}
