//! An instruction-level emulator of the MSP430F149: the CPU with the cycle
//! counts of TI's SLAU049 tables, the chip's peripherals (`f149`), and the
//! loading of the ELF `cargo xtask firmware` builds. `std`, no `unsafe`.
//!
//! The CPU is generic over a [`Bus`]: [`f149::Chip`] is the
//! microcontroller, [`flat::FlatBus`] is the plain memory of mspdebug's
//! simulator, which the differential test runs the same images on.
#![forbid(unsafe_code)]

pub mod bus;
pub mod cpu;
pub mod elf;
pub mod f149;
pub mod flat;
pub mod hwmult;

pub use bus::{Bus, BusError, Irq};
pub use cpu::{Cpu, EmuError, Event, Stats, Timing};
pub use elf::{ElfError, Image};
