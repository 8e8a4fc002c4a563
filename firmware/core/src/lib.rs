//! Everything the sledge firmware decides, free of registers. The MSP430
//! binary and the virtual device both run exactly this code.
#![no_std]
// The MSP430 build uses inline assembly for the hardware multiplier
// (`fixed::mul_i16_i16`); the Debian toolchain builds it with RUSTC_BOOTSTRAP.
#![cfg_attr(target_arch = "msp430", feature(asm_experimental_arch))]
// Unsafe only where `fixed` drives the MSP430's hardware multiplier by
// inline assembly (each such function allows it); the host build has none.
#![deny(unsafe_code)]
#![deny(unsafe_op_in_unsafe_fn)]

pub mod burst;
pub mod controller;
#[cfg(test)]
mod design;
pub mod device;
pub mod estimator;
pub mod fixed;
pub mod io;
pub mod load;
pub mod model;
pub mod observer;
pub mod presets;
pub mod profile;

pub use burst::{BurstSource, NoBurst};
pub use device::{
    Device, DeviceConfig, HomingMode, Identity, LinkStats, PendingSelect, PreparedSelect,
};
pub use io::{ActuatorOutputs, SensorInputs};
