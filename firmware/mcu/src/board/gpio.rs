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
pub(super) const P6_A0: u8 = 1 << 0;

/// Pins to outputs in the safe state, peripherals routed to their pins.
pub fn init_pins() {
    P1OUT.write(0);
    P1DIR.write(P1_LED);
    P1SEL.write(P1_ENC_A | P1_ENC_B);
    // BRAKE high with PWM low = all bridge switches off.
    P4OUT.write(P4_BRAKE);
    P4DIR.write(P4_STROBE | P4_PWM | P4_DIR | P4_BRAKE);
    P4SEL.write(P4_STROBE | P4_PWM);
    P2OUT.write(0);
    P2DIR.write(P2_CLAMPS);
    P2SEL.write(0);
    P3SEL.write(P3_UTXD0 | P3_URXD0);
    P3DIR.write(P3_UTXD0);
    P6SEL.write(P6_A0);
}

/// Glass touch sensor level.
pub fn glass_open() -> bool {
    P2IN.read() & P2_GLASS != 0
}

/// Toggles the heartbeat LED.
pub fn toggle_led() {
    P1OUT.write(P1OUT.read() ^ P1_LED);
}
