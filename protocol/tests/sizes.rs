//! Size budgets: the receive buffer and the UART. Figures are printed by
//! `cargo run -p sledge-protocol --example sizes`.

mod common;

use common::wire;
use sledge_protocol::*;

/// 115200 baud, 8N1 = 10 bit times per byte.
const UART_BYTES_PER_S: usize = 115_200 / 10;
const CONTROL_PERIODS_PER_S: usize = 250;
const UART_BYTES_PER_PERIOD: usize = UART_BYTES_PER_S / CONTROL_PERIODS_PER_S;

#[test]
fn largest_frame_fits_max_frame_len_exactly() {
    let lens: Vec<usize> = samples::device_worst()
        .iter()
        .map(|(_, m)| wire(u16::MAX, m).len())
        .chain(
            samples::host_worst()
                .iter()
                .map(|(_, m)| wire(u16::MAX, m).len()),
        )
        .collect();
    let largest = *lens.iter().max().unwrap();
    assert!(largest <= MAX_FRAME_LEN);
    // The bound is tight: the worst Hello reaches it, so the firmware's
    // receive buffer is not larger than needed.
    assert_eq!(largest, MAX_FRAME_LEN);
}

/// The device's receive buffer holds host frames only: every worst-case
/// host message fits `MAX_HOST_FRAME_LEN` (one of them exactly), and an
/// accumulator of that size decodes each of them.
#[test]
fn largest_host_frame_fits_max_host_frame_len_exactly() {
    let worst = samples::host_worst();
    let largest = worst
        .iter()
        .map(|(_, m)| wire(u16::MAX, m).len())
        .max()
        .unwrap();
    assert_eq!(largest, MAX_HOST_FRAME_LEN);
    const { assert!(MAX_HOST_FRAME_LEN < MAX_FRAME_LEN) };
    let mut acc = Accumulator::<MAX_HOST_FRAME_LEN>::new();
    for (name, m) in &worst {
        let frames: Vec<_> = acc.feed::<HostMessage>(&wire(u16::MAX, m)).collect();
        assert_eq!(frames.len(), 1, "{name}");
        assert_eq!(frames[0].as_ref().map(|f| f.message), Ok(*m), "{name}");
    }
}

/// `encoded_len` (the in-process lock step's frame length) is the wire
/// length for every sample, worst cases included.
#[test]
fn encoded_len_is_the_wire_length() {
    for (name, m) in samples::device_worst()
        .iter()
        .chain(&samples::device_typical())
    {
        for seq in [0, 0x00ff, u16::MAX] {
            assert_eq!(encoded_len(seq, m), wire(seq, m).len(), "{name}");
        }
    }
    for (name, m) in samples::host_worst().iter().chain(&samples::host_typical()) {
        assert_eq!(encoded_len(7, m), wire(7, m).len(), "{name}");
    }
}

#[test]
fn worst_case_samples_are_the_longest_encodings() {
    // A typical message never encodes longer than the worst case of its kind.
    let worst = |k: u8| {
        samples::device_worst()
            .iter()
            .filter(|(_, m)| m.kind() == k)
            .map(|(_, m)| wire(0, m).len())
            .max()
            .unwrap()
    };
    for (name, m) in samples::device_typical() {
        assert!(wire(0, &m).len() <= worst(m.kind()), "{name}");
    }
    let mut payload = [0u8; MAX_PAYLOAD_LEN];
    let n = DeviceMessage::Hello(samples::WORST_HELLO)
        .serialize_payload(&mut payload)
        .unwrap();
    assert_eq!(
        n, MAX_PAYLOAD_LEN,
        "MaxSize bound is met by the worst Hello"
    );
}

#[test]
fn worst_case_telemetry_every_period_leaves_uart_room() {
    assert_eq!(UART_BYTES_PER_PERIOD, 46);
    let telemetry = wire(
        u16::MAX,
        &DeviceMessage::Telemetry(samples::WORST_TELEMETRY),
    )
    .len();
    assert!(telemetry <= UART_BYTES_PER_PERIOD, "{telemetry} B");

    // What is left per second at 250 Hz telemetry must carry a burst of
    // worst-case events and acks/nacks: 10 of each per second.
    let spare_per_s = (UART_BYTES_PER_PERIOD - telemetry) * CONTROL_PERIODS_PER_S;
    let worst = |name: &str| {
        samples::device_worst()
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, m)| wire(u16::MAX, m).len())
            .unwrap()
    };
    let burst = 10 * (worst("event") + worst("nack"));
    assert!(
        burst <= spare_per_s,
        "burst {burst} B/s > spare {spare_per_s} B/s"
    );
}

#[test]
fn typical_telemetry_and_an_ack_fit_one_period() {
    let typical = wire(1, &DeviceMessage::Telemetry(samples::TYPICAL_TELEMETRY)).len();
    let ack = wire(1, &DeviceMessage::Ack(Ack { seq: 1 })).len();
    assert!(
        typical + ack <= UART_BYTES_PER_PERIOD,
        "{typical} + {ack} B"
    );
}
