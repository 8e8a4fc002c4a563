//! Mailbox layout of the MSP430 `pil` image (`firmware/mcu/src/bin/pil.rs`),
//! shared word for word with its host harness (`host/fw-sim`): both depend
//! on this crate. All fields are `u16` arrays: no padding, little-endian on
//! both sides.
#![forbid(unsafe_code)]
#![no_std]

/// Control periods per batch. RAM is the limit: the device is ~0.8 KB and
/// the deepest stack (building a controller) ~0.9 KB of the 2 KB.
pub const BATCH: usize = 1;
/// Words per input record: encoder_count lo, hi, edge_interval_us,
/// since_edge_us, current_ma, flags (bit 0 glass open) | rx byte count << 8.
pub const IN_WORDS: usize = 6;
/// Words per output record: pwm_counts, flags (bit 0 brake, bit 1 clamps).
pub const OUT_WORDS: usize = 2;
/// Bytes the host may deliver per batch (fed before each period's tick).
pub const RX_CAP: usize = 40;
/// Bytes of wire frames the image can return per batch.
pub const TX_CAP: usize = 128;
/// Words of cycle figures per period in measure mode: receive, tick,
/// poll_transmit calls (all of them), the most expensive poll_transmit.
pub const CYCLE_WORDS: usize = 4;

/// Status words: [0] frames that did not fit TX_CAP, [1] batches run,
/// [2] deepest stack seen, bytes below the top of RAM.
pub const STATUS_WORDS: usize = 4;

/// Identity both sides give the device in the PIL run.
pub const DEVICE_ID: u32 = 0x5049_4C01;
pub const BUILD_ID: u32 = 0x0000_0149;
pub const VERSION: (u8, u8, u8) = (0, 1, 0);

/// The [`sledge_core::Identity`] built from the constants above, the same
/// on both sides so the Hello frames compare byte for byte.
pub fn identity() -> sledge_core::Identity {
    sledge_core::Identity {
        device_id: DEVICE_ID,
        device_kind: sledge_protocol::DeviceKind::Board,
        build_id: BUILD_ID,
        firmware_version: sledge_protocol::FirmwareVersion {
            major: VERSION.0,
            minor: VERSION.1,
            patch: VERSION.2,
        },
    }
}

/// Controllers timed at boot, in this order: open loop, PID, PI with
/// anti-windup, state feedback (`PIL_STEP_CYCLES`: max, mean per kind).
pub const STEP_KINDS: usize = 4;
/// Calls per controller in that measurement.
pub const STEP_CALLS: usize = 16;
