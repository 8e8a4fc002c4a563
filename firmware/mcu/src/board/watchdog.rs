//! Watchdog timer (WDT+ in watchdog mode).

use crate::reg::*;

/// Watchdog mode from ACLK (32.768 kHz crystal on XIN/XOUT) / 8192 =
/// 250 ms, counter cleared: independent of XT2, so a dead crystal cannot
/// stop it.
const WDT_250MS_ACLK: u16 = WDTPW | WDTCNTCL | WDTSSEL_ACLK | WDTIS_8192;

pub fn watchdog_start() {
    WDTCTL.write(WDT_250MS_ACLK);
}

/// Restart the watchdog interval; the main loop calls this every pass.
#[inline(always)]
pub fn watchdog_kick() {
    WDTCTL.write(WDT_250MS_ACLK);
}
