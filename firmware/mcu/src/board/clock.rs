//! Basic Clock: MCLK and SMCLK from the XT2 crystal, the DCO fallback.

use super::NmiFlag;
use crate::reg::*;

/// SMCLK (and MCLK) from the 8 MHz XT2 crystal.
pub const SMCLK_HZ: u32 = 8_000_000;

/// Whether the clock fell back to the DCO (XT2 did not start, or failed
/// later: see the NMI handler).
/// Set by the NMI too, hence an [`NmiFlag`].
pub static CLOCK_FALLBACK: NmiFlag = NmiFlag::new();

/// Tries for the oscillator-fault flag to stay clear (~1 ms each at the
/// reset DCO): ~50 ms.
const XT2_START_TRIES: u8 = 50;
/// ≥ 50 µs with the flag clear (SLAU049 4.2.6); ~1 ms at the ~800 kHz
/// reset DCO.
const OFIFG_SETTLE_LOOPS: u16 = 256;

/// Start XT2 and run MCLK and SMCLK from it. If the oscillator-fault flag
/// does not stay clear within ~50 ms, stay on the DCO at its fastest setting
/// (timing degraded, roughly 4-5 MHz) and return `false`.
pub fn init_clock() -> bool {
    BCSCTL1.clear(XT2OFF);
    for _ in 0..XT2_START_TRIES {
        IFG1.clear(OFIFG);
        delay_loops(OFIFG_SETTLE_LOOPS);
        if IFG1.read() & OFIFG == 0 {
            BCSCTL2.write(SELM_XT2 | SELS_XT2);
            // A later fault raises the NMI, which falls back then.
            IE1.set(OFIE);
            return true;
        }
    }
    fall_back_to_dco();
    CLOCK_FALLBACK.raise();
    false
}

/// MCLK and SMCLK from the DCO at its fastest setting (RSEL = 7, DCO =
/// 7). Changes the clock of every timer.
fn fall_back_to_dco() {
    BCSCTL2.write(0);
    BCSCTL1.write(XT2OFF | RSEL_MAX);
    DCOCTL.write(DCO_MAX);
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
    if IFG1.read() & OFIFG != 0 {
        fall_back_to_dco();
        IFG1.clear(OFIFG);
        CLOCK_FALLBACK.raise();
    }
}
