//! Digital I/O: the pin map's directions and functions, glass sensor, LED.

use crate::reg::*;

pub(super) const P1_LED: u8 = 1 << 0;
pub(super) const P1_ENC_A: u8 = 1 << 2;
pub(super) const P1_ENC_B: u8 = 1 << 3;
pub(super) const P4_STROBE: u8 = 1 << 1;
pub(super) const P4_PWM: u8 = 1 << 2;
pub(super) const P4_DIR: u8 = 1 << 3;
pub(super) const P4_BRAKE: u8 = 1 << 4;
pub(super) const P2_GLASS: u8 = 1 << 0;
pub(super) const P2_CLAMPS: u8 = 1 << 1;
pub(super) const P3_UTXD0: u8 = 1 << 4;
pub(super) const P3_URXD0: u8 = 1 << 5;

/// Pins to outputs in the safe state, peripherals routed to their pins.
pub fn init_pins() {
    // SAFETY: port registers of this chip.
    unsafe {
        w8(P1OUT, 0);
        w8(P1DIR, P1_LED);
        w8(P1SEL, P1_ENC_A | P1_ENC_B);
        // BRAKE high with PWM low = all bridge switches off.
        w8(P4OUT, P4_BRAKE);
        w8(P4DIR, P4_STROBE | P4_PWM | P4_DIR | P4_BRAKE);
        w8(P4SEL, P4_STROBE | P4_PWM);
        w8(P2OUT, 0);
        w8(P2DIR, P2_CLAMPS);
        w8(P2SEL, 0);
        w8(P3SEL, P3_UTXD0 | P3_URXD0);
        w8(P3DIR, P3_UTXD0);
        w8(P6SEL, 0x01);
    }
}

/// Glass touch sensor level.
pub fn glass_open() -> bool {
    // SAFETY: port register.
    unsafe { r8(P2IN) & P2_GLASS != 0 }
}

/// Toggles the heartbeat LED.
pub fn toggle_led() {
    // SAFETY: port register.
    unsafe { w8(P1OUT, r8(P1OUT) ^ P1_LED) };
}
