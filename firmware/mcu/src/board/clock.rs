//! Basic Clock: MCLK and SMCLK from the XT2 crystal, the DCO fallback.

use super::IrqCell;
use crate::reg::*;

/// SMCLK (and MCLK) from the 8 MHz XT2 crystal.
pub const SMCLK_HZ: u32 = 8_000_000;

/// Whether the clock fell back to the DCO (XT2 did not start, or failed
/// later: see the NMI handler).
pub static CLOCK_FALLBACK: IrqCell<bool> = IrqCell::new(false);

/// Start XT2 and run MCLK and SMCLK from it. If the oscillator-fault flag
/// does not stay clear within ~50 ms, stay on the DCO at its fastest setting
/// (timing degraded, roughly 4-5 MHz) and return `false`.
pub fn init_clock() -> bool {
    // SAFETY: Basic Clock and SFR registers of this chip.
    unsafe {
        clr8(BCSCTL1, XT2OFF);
        for _ in 0..50u8 {
            clr8(IFG1, OFIFG);
            // ≥ 50 µs with the flag clear (SLAU049 4.2.6); ~1 ms at the
            // ~800 kHz reset DCO.
            delay_loops(256);
            if r8(IFG1) & OFIFG == 0 {
                w8(BCSCTL2, SELM_XT2 | SELS_XT2);
                // A later fault raises the NMI, which falls back then.
                set8(IE1, OFIFG);
                return true;
            }
        }
        fall_back_to_dco();
    }
    CLOCK_FALLBACK.with(|f| *f = true);
    false
}

/// MCLK and SMCLK from the DCO at RSEL = 7, DCO = 7.
///
/// # Safety
/// Changes the clock of every timer.
unsafe fn fall_back_to_dco() {
    w8(BCSCTL2, 0);
    w8(BCSCTL1, XT2OFF | 0x07);
    w8(DCOCTL, 0xE0);
}

pub(super) fn delay_loops(n: u16) {
    for i in 0..n {
        core::hint::black_box(i);
    }
}

/// NMI body. XT2 failed at run time: MCLK switches to the DCO by itself,
/// SMCLK (the timers) does not, so move it too and record the fallback.
/// (The binaries own the vectors, so test images link no driver state.)
pub fn on_nmi() {
    // SAFETY: SFR / clock registers; we are the only NMI context.
    unsafe {
        if r8(IFG1) & OFIFG != 0 {
            fall_back_to_dco();
            clr8(IFG1, OFIFG);
            CLOCK_FALLBACK.with(|f| *f = true);
        }
    }
}
