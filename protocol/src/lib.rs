//! The sledge wire protocol: one crate shared by the MSP430 firmware, the
//! virtual device and the host bench.
//!
//! Frame on the wire: `COBS(header ‖ postcard(payload) ‖ CRC-16) ‖ 0x00`.
//!
//! * header: 4 bytes, `version: u8, kind: u8, seq: u16` (little-endian),
//! * payload: postcard of the inner struct of the message variant that
//!   `kind` names (see [`kind`]),
//! * CRC-16/IBM-3740 over header and payload, little-endian, checked before
//!   anything is deserialised,
//! * one `0x00` delimiter; idle `0x00`s between frames are ignored.
//!
//! Nothing here allocates or panics on input; it builds for `msp430-none-elf`.
#![forbid(unsafe_code)]
#![no_std]

#[cfg(feature = "std")]
extern crate std;

mod accumulator;
#[cfg(feature = "codec")]
pub mod codec;
mod frame;
pub mod lockstep;
pub mod message;
pub mod samples;
mod schema;
mod wire;

pub use accumulator::{Accumulator, AccumulatorStats, Feed};
pub use frame::{
    decode, decode_in_place, encode, encode_raw, encoded_len, kind, CRC, CRC_LEN, MAX_FRAME_LEN,
    MAX_HOST_FRAME_LEN, MAX_HOST_PAYLOAD_LEN, MAX_PAYLOAD_LEN, MAX_RAW_LEN, MIN_RAW_LEN,
};
pub use message::*;
pub use schema::{Incompatible, SCHEMA_DESCRIPTION, SCHEMA_FINGERPRINT};
pub use wire::{Frame, FrameError, Header, Message, HEADER_LEN};

/// Wire protocol version carried in every header; bump on any wire change.
pub const PROTOCOL_VERSION: u8 = 1;

/// The board's USART0 rate, baud (8N1: 10 bits per byte); the virtual
/// device's UART model and the host's port default to it.
pub const DEFAULT_BAUD: u32 = 115_200;
