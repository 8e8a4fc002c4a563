//! Watchdog timer (WDT+ in watchdog mode).

use crate::reg::*;

/// Watchdog from ACLK (32.768 kHz crystal on XIN/XOUT) / 8192 = 250 ms:
/// independent of XT2, so a dead crystal cannot stop it.
pub fn watchdog_start() {
    // WDTSSEL (ACLK) | WDTCNTCL | WDTIS0 (/8192).
    // SAFETY: WDTCTL with the right password.
    unsafe { w16(WDTCTL, WDTPW | WDTCNTCL | 0x0004 | 0x0001) };
}

/// Restart the watchdog interval; the main loop calls this every pass.
#[inline(always)]
pub fn watchdog_kick() {
    // SAFETY: as watchdog_start.
    unsafe { w16(WDTCTL, WDTPW | WDTCNTCL | 0x0004 | 0x0001) };
}
