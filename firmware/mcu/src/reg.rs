//! MSP430F149 peripheral registers (SLAU049 "MSP430x1xx Family User's
//! Guide", SLAS272 datasheet), typed. Each register is a constant made with
//! one `unsafe` (the claim that the address is that register); reading and
//! writing it is safe after that: this chip has no DMA and no register
//! whose access can break memory safety (the flash controller, which could
//! erase code, is not listed here). One line per register is easier to
//! check against the manual than a generated API.

use core::ptr::{read_volatile, write_volatile};

/// A byte-wide peripheral register.
#[derive(Clone, Copy)]
pub struct Reg8(u16);

/// A word-wide peripheral register (or a read-only word of info flash).
#[derive(Clone, Copy)]
pub struct Reg16(u16);

impl Reg8 {
    /// # Safety
    /// `addr` is a byte register of this chip whose reads and writes touch
    /// no memory Rust owns.
    pub const unsafe fn at(addr: u16) -> Self {
        Self(addr)
    }

    pub const fn addr(self) -> u16 {
        self.0
    }

    #[inline(always)]
    pub fn read(self) -> u8 {
        // SAFETY: a register of this chip (`at`'s contract).
        unsafe { read_volatile(self.0 as usize as *const u8) }
    }

    #[inline(always)]
    pub fn write(self, value: u8) {
        // SAFETY: as `read`.
        unsafe { write_volatile(self.0 as usize as *mut u8, value) }
    }

    /// Sets bits with one `bis.b` instruction: a read-modify-write in
    /// separate instructions could clear a flag the hardware sets in
    /// between (IFG1 holds the UART flags, for one).
    #[inline(always)]
    pub fn set(self, bits: u8) {
        // SAFETY: as `read`; one instruction on that address.
        unsafe {
            core::arch::asm!("bis.b {b}, 0({a})", a = in(reg) self.0, b = in(reg) bits as u16, options(nostack));
        }
    }

    /// Clears bits with one `bic.b` instruction (see [`Reg8::set`]).
    #[inline(always)]
    pub fn clear(self, bits: u8) {
        // SAFETY: as `set`.
        unsafe {
            core::arch::asm!("bic.b {b}, 0({a})", a = in(reg) self.0, b = in(reg) bits as u16, options(nostack));
        }
    }
}

impl Reg16 {
    /// # Safety
    /// `addr` is an even word register (or readable flash word) of this
    /// chip whose reads and writes touch no memory Rust owns.
    pub const unsafe fn at(addr: u16) -> Self {
        Self(addr)
    }

    pub const fn addr(self) -> u16 {
        self.0
    }

    #[inline(always)]
    pub fn read(self) -> u16 {
        // SAFETY: a register of this chip (`at`'s contract).
        unsafe { read_volatile(self.0 as usize as *const u16) }
    }

    #[inline(always)]
    pub fn write(self, value: u16) {
        // SAFETY: as `read`.
        unsafe { write_volatile(self.0 as usize as *mut u16, value) }
    }

    /// Sets bits with one `bis` (see [`Reg8::set`]).
    #[inline(always)]
    pub fn set(self, bits: u16) {
        // SAFETY: as `read`; one instruction on that address.
        unsafe {
            core::arch::asm!("bis {b}, 0({a})", a = in(reg) self.0, b = in(reg) bits, options(nostack));
        }
    }

    /// Clears bits with one `bic` (see [`Reg8::set`]).
    #[inline(always)]
    pub fn clear(self, bits: u16) {
        // SAFETY: as `set`.
        unsafe {
            core::arch::asm!("bic {b}, 0({a})", a = in(reg) self.0, b = in(reg) bits, options(nostack));
        }
    }
}

/// `unsafe` once per address, in the tables below.
macro_rules! regs {
    ($ty:ident: $($(#[$m:meta])* $name:ident = $addr:literal;)*) => {
        $(
            $(#[$m])*
            // SAFETY: the address is this register (SLAU049 / SLAS272).
            pub const $name: $ty = unsafe { $ty::at($addr) };
        )*
    };
}

// ---- Special function registers (SLAU049 1.4).
regs! { Reg8:
    IE1 = 0x0000;
    IFG1 = 0x0002;
    ME1 = 0x0004;
}
/// IE1 / IFG1: oscillator fault.
pub const OFIFG: u8 = 0x02;
pub const OFIE: u8 = 0x02;
pub const URXIE0: u8 = 0x40;
pub const UTXIE0: u8 = 0x80;
pub const URXIFG0: u8 = 0x40;
pub const UTXIFG0: u8 = 0x80;
pub const URXE0: u8 = 0x40;
pub const UTXE0: u8 = 0x80;

// ---- Watchdog timer (SLAU049 10.3).
regs! { Reg16:
    WDTCTL = 0x0120;
}
/// Password for writes (a wrong one forces a PUC).
pub const WDTPW: u16 = 0x5A00;
pub const WDTHOLD: u16 = 0x0080;
pub const WDTCNTCL: u16 = 0x0008;
/// Clock source ACLK (else SMCLK).
pub const WDTSSEL_ACLK: u16 = 0x0004;
/// Interval: clock / 8192 (WDTISx = 01).
pub const WDTIS_8192: u16 = 0x0001;

// ---- Basic Clock (SLAU049 4.3).
regs! { Reg8:
    DCOCTL = 0x0056;
    BCSCTL1 = 0x0057;
    BCSCTL2 = 0x0058;
}
pub const XT2OFF: u8 = 0x80;
/// BCSCTL1 RSEL: the fastest of the eight DCO ranges.
pub const RSEL_MAX: u8 = 0x07;
/// DCOCTL DCOx: the fastest of the eight taps in a range (MODx = 0).
pub const DCO_MAX: u8 = 0xE0;
pub const SELM_XT2: u8 = 0x80;
pub const SELS_XT2: u8 = 0x08;

// ---- Digital I/O (SLAU049 9.3).
regs! { Reg8:
    P1OUT = 0x0021;
    P1DIR = 0x0022;
    P1SEL = 0x0026;
    P2IN = 0x0028;
    P2OUT = 0x0029;
    P2DIR = 0x002A;
    P2SEL = 0x002E;
    P3OUT = 0x0019;
    P3DIR = 0x001A;
    P3SEL = 0x001B;
    P4OUT = 0x001D;
    P4DIR = 0x001E;
    P4SEL = 0x001F;
    P6SEL = 0x0037;
}

// ---- USART0 in UART mode (SLAU049 13.3).
regs! { Reg8:
    U0CTL = 0x0070;
    U0TCTL = 0x0071;
    U0RCTL = 0x0072;
    U0MCTL = 0x0073;
    U0BR0 = 0x0074;
    U0BR1 = 0x0075;
    U0RXBUF = 0x0076;
    U0TXBUF = 0x0077;
}
pub const SWRST: u8 = 0x01;
pub const CHAR: u8 = 0x10;
pub const SSEL_SMCLK: u8 = 0x20;
/// Receive error bits of U0RCTL: FE, PE, OE, BRK.
pub const URX_ERRORS: u8 = 0xF0;

// ---- Timer_A3 (SLAU049 11.3).
regs! { Reg16:
    TAIV = 0x012E;
    TACTL = 0x0160;
    TACCTL0 = 0x0162;
    TACCTL1 = 0x0164;
    TACCTL2 = 0x0166;
    TAR = 0x0170;
    TACCR0 = 0x0172;
    TACCR1 = 0x0174;
    TACCR2 = 0x0176;
}
/// TAIV values: the source it acknowledged.
pub const TAIV_CCR1: u16 = 2;
pub const TAIV_CCR2: u16 = 4;

// ---- Timer_B7 (SLAU049 12.3).
regs! { Reg16:
    TBCTL = 0x0180;
    TBR = 0x0190;
    TBCCTL0 = 0x0182;
    TBCCTL1 = 0x0184;
    TBCCTL2 = 0x0186;
    TBCCR0 = 0x0192;
    TBCCR1 = 0x0194;
    TBCCR2 = 0x0196;
}

// Timer control bits shared by Timer_A and Timer_B.
pub const TSSEL_SMCLK: u16 = 0x0200;
pub const ID_DIV8: u16 = 0x00C0;
pub const MC_UP: u16 = 0x0010;
pub const MC_CONTINUOUS: u16 = 0x0020;
pub const TCLR: u16 = 0x0004;
pub const CM_BOTH: u16 = 0xC000;
pub const SCS: u16 = 0x0800;
pub const CAP: u16 = 0x0100;
pub const CCIE: u16 = 0x0010;
pub const CCI: u16 = 0x0008;
pub const OUT: u16 = 0x0004;
pub const COV: u16 = 0x0002;
pub const CCIFG: u16 = 0x0001;
pub const OUTMOD_OUT: u16 = 0x0000;
pub const OUTMOD_SET_RESET: u16 = 0x0060;
pub const OUTMOD_RESET_SET: u16 = 0x00E0;
/// Timer_B compare latch loads when TBR counts to 0: glitch-free updates.
pub const CLLD_ZERO: u16 = 0x0200;

// ---- ADC12 (SLAU049 17.3).
regs! { Reg16:
    ADC12CTL0 = 0x01A0;
    ADC12CTL1 = 0x01A2;
    ADC12IE = 0x01A6;
}
/// Conversion memory control registers ADC12MCTL0..15 (bytes).
pub const ADC12MCTL: [Reg8; 16] = {
    let mut regs = [IE1; 16];
    let mut i = 0;
    while i < 16 {
        // SAFETY: ADC12MCTLx is at 0x0080 + x.
        regs[i] = unsafe { Reg8::at(0x0080 + i as u16) };
        i += 1;
    }
    regs
};
/// Conversion memories ADC12MEM0..15 (words).
pub const ADC12MEM: [Reg16; 16] = {
    let mut regs = [TAR; 16];
    let mut i = 0;
    while i < 16 {
        // SAFETY: ADC12MEMx is at 0x0140 + 2x.
        regs[i] = unsafe { Reg16::at(0x0140 + 2 * i as u16) };
        i += 1;
    }
    regs
};
pub const ADC12ON: u16 = 0x0010;
pub const REFON: u16 = 0x0020;
pub const REF2_5V: u16 = 0x0040;
pub const ENC: u16 = 0x0002;
/// Sample-and-hold 0: 16 ADC12CLK cycles (~3.2 µs on the 5 MHz ADC12OSC).
pub const SHT0_16: u16 = 0x0200;
/// Sample-and-hold source TB.OUT1.
pub const SHS_TBOUT1: u16 = 0x0C00;
pub const SHP: u16 = 0x0200;
pub const CONSEQ_REPEAT_SEQUENCE: u16 = 0x0006;
/// One sequence of channels (MEM0..EOS), one conversion per trigger.
pub const CONSEQ_SEQUENCE: u16 = 0x0002;
pub const MCTL_EOS: u8 = 0x80;
pub const MCTL_SREF_VREF: u8 = 0x10;
/// ADC12MCTLx INCHx: input channel A0.
pub const MCTL_INCH_A0: u8 = 0x00;

// ---- Information flash, segment A (SLAS272 memory map): written when a
// board is programmed, read-only to the image.
regs! { Reg16:
    /// Device id, low word.
    INFO_DEVICE_ID_LO = 0x1080;
    /// Device id, high word (both erased, 0xFFFF: no id).
    INFO_DEVICE_ID_HI = 0x1082;
    /// Board kind: [`INFO_EMULATED_BOARD`] when the emulator's programmer
    /// loaded the image, erased on a real board.
    INFO_BOARD_KIND = 0x1084;
}
/// The value `msp430-emu` writes at [`INFO_BOARD_KIND`].
pub const INFO_EMULATED_BOARD: u16 = 0xEB01;
