//! What the CPU sees of the chip: memory and peripherals behind one trait,
//! so the same CPU runs on the F149 model and on the plain-RAM bus the
//! differential test against mspdebug uses.

use thiserror::Error;

/// A pending interrupt request: its vector (0 = 0xFFE0 … 15 = 0xFFFE) and
/// whether GIE masks it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Irq {
    pub vector: u8,
    /// NMI, oscillator fault and flash access violation (vector 14) are
    /// not masked by GIE; reset (15) never is.
    pub non_maskable: bool,
}

/// Vector of the reset (PUC/POR).
pub const RESET_VECTOR: u8 = 15;

/// Why a memory access failed. Every access the model does not implement
/// is one of these, with its address: never a silent zero.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum BusError {
    #[error("{} of unmapped address 0x{addr:04x}", if *.write { "write" } else { "read" })]
    Unmapped { addr: u16, write: bool },
    #[error("{} of peripheral register 0x{addr:04x}, which the model does not implement", if *.write { "write" } else { "read" })]
    Unimplemented { addr: u16, write: bool },
    #[error("{width}-bit {} of 0x{addr:04x}: {why}", if *.write { "write" } else { "read" })]
    Width {
        addr: u16,
        width: u8,
        write: bool,
        why: &'static str,
    },
    #[error("write to flash at 0x{addr:04x} without the flash controller")]
    FlashWrite { addr: u16 },
    #[error("executing from 0x{addr:04x}, which is not flash or RAM")]
    Execute { addr: u16 },
    #[error("peripheral 0x{addr:04x}: {why}")]
    Peripheral { addr: u16, why: String },
}

/// Memory and peripherals as the CPU addresses them. `now` is the MCLK
/// cycle of the access (the start of the instruction).
pub trait Bus {
    fn read8(&mut self, addr: u16, now: u64) -> Result<u8, BusError>;
    /// `addr` is even (the CPU clears bit 0 of word addresses).
    fn read16(&mut self, addr: u16, now: u64) -> Result<u16, BusError>;
    fn write8(&mut self, addr: u16, value: u8, now: u64) -> Result<(), BusError>;
    /// `addr` is even.
    fn write16(&mut self, addr: u16, value: u16, now: u64) -> Result<(), BusError>;
    /// An instruction or extension word; `addr` is even.
    fn fetch(&mut self, addr: u16) -> Result<u16, BusError>;
    /// The CPU's read of `addr` (a byte, or the word at `addr & !1`) when
    /// it is plain memory: no side effect, no error, no dependence on the
    /// time. `None` (the default) sends the CPU to [`Bus::read8`] or
    /// [`Bus::read16`]. Answered in registers, so the CPU's handlers need
    /// no stack frame for the error they cannot get here.
    #[inline(always)]
    fn mem_read(&self, addr: u16, byte: bool) -> Option<u16> {
        let _ = (addr, byte);
        None
    }
    /// The CPU's write to plain memory, as [`Bus::mem_read`]: true when
    /// done, false (the default) for [`Bus::write8`] or [`Bus::write16`].
    #[inline(always)]
    fn mem_write(&mut self, addr: u16, value: u16, byte: bool) -> bool {
        let _ = (addr, value, byte);
        false
    }
    /// The highest-priority pending interrupt request, masked or not.
    fn pending(&self) -> Option<Irq>;
    /// The CPU accepted `vector` at cycle `now` (clears single-source flags).
    fn acknowledge(&mut self, vector: u8, now: u64);
    /// Brings the peripherals up to cycle `now`; returns the next cycle at
    /// which one of them changes state by itself (`u64::MAX`: never). The
    /// CPU calls this again after any access below 0x0200 that
    /// [`Bus::timed`] says may change the schedule.
    fn advance(&mut self, now: u64) -> u64 {
        let _ = now;
        u64::MAX
    }
    /// Whether an access to peripheral address `addr` (below 0x0200) may
    /// change an interrupt request or the time of the next event, so that
    /// the CPU must call [`Bus::advance`] before its next instruction.
    /// Accesses that return `false` must read state that is current
    /// without an `advance` (nothing happens between two events by
    /// itself) and change nothing the schedule depends on.
    fn timed(&self, addr: u16, write: bool) -> bool {
        let _ = (addr, write);
        true
    }
    /// Whether the word at `addr` (even) never changes while the CPU runs
    /// (flash without a flash controller): the CPU then keeps the decoding
    /// of an instruction there instead of decoding it at every fetch.
    fn immutable(&self, addr: u16) -> bool {
        let _ = addr;
        false
    }
}
