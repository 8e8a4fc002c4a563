//! Board support for the BeoSound 9000 sledge on an MSP430F149: startup,
//! vector table, drivers and the `__mspabi_*` helpers LLVM calls. Every
//! decision lives in `sledge-core`; this crate only moves bits between the
//! core and the pins.
#![no_std]
#![feature(abi_msp430_interrupt, asm_experimental_arch)]
// Each unsafe operation states its own SAFETY, even inside an `unsafe fn`.
#![deny(unsafe_op_in_unsafe_fn)]

pub mod board;
pub mod cpu;
pub mod harness;
pub mod hwmult;
pub mod mspabi;
pub mod reg;
pub mod rt;

/// First 32 bits of the git revision the image was built from (0 if the
/// build had no git), reported in `Hello`.
pub const BUILD_ID: u32 = match u32::from_str_radix(env!("SLEDGE_BUILD_ID"), 16) {
    Ok(id) => id,
    Err(_) => 0,
};

/// Crate version as (major, minor, patch).
pub const VERSION: (u8, u8, u8) = (
    parse_u8(env!("CARGO_PKG_VERSION_MAJOR")),
    parse_u8(env!("CARGO_PKG_VERSION_MINOR")),
    parse_u8(env!("CARGO_PKG_VERSION_PATCH")),
);

const fn parse_u8(s: &str) -> u8 {
    match u8::from_str_radix(s, 10) {
        Ok(v) => v,
        Err(_) => 0,
    }
}
