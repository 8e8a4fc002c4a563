//! Timer_B7: the H-bridge PWM, the ADC's sample strobe, the bridge's
//! direction and brake pins and the clamps.

use sledge_core::io::{ActuatorOutputs, PWM_PERIOD_COUNTS};

use super::gpio::{P2_CLAMPS, P4_BRAKE, P4_DIR};
use super::IrqCell;
use crate::reg::*;

/// Motor off (bridge switches open), clamps released. Safe from any
/// context, including the panic handler.
pub fn safe_state() {
    // SAFETY: port and Timer_B registers of this chip.
    unsafe {
        w16(TBCCTL2, OUTMOD_OUT);
        w8(P4OUT, (r8(P4OUT) & !(P4_DIR)) | P4_BRAKE);
        clr8(P2OUT, P2_CLAMPS);
    }
}

/// Timer_B in up mode at SMCLK: period `PWM_PERIOD_COUNTS` = 20 kHz. TB2 is
/// the PWM (reset/set: high from 0 to TBCCR2), TB1 (set/reset) rises at
/// TBCCR1 and triggers the ADC in the middle of the on-time, where the
/// armature current equals its period average.
pub fn init_pwm() {
    // SAFETY: Timer_B registers of this chip.
    unsafe {
        w16(TBCTL, TCLR);
        w16(TBCCR0, (PWM_PERIOD_COUNTS - 1) as u16);
        w16(TBCCR1, 1);
        w16(TBCCTL1, OUTMOD_SET_RESET | CLLD_ZERO);
        w16(TBCCR2, 0);
        w16(TBCCTL2, OUTMOD_OUT);
        w16(TBCTL, TSSEL_SMCLK | MC_UP);
    }
}

/// Direction of the last drive, for the sign of the (unsigned) current.
pub(super) static DRIVE_FORWARD: IrqCell<bool> = IrqCell::new(true);

/// Applies the core's outputs to the bridge and the clamps. The compare
/// registers are double-buffered (CLLD), so a new duty starts with the next
/// PWM period.
pub fn apply(out: &ActuatorOutputs) {
    let duty = out.pwm_counts.unsigned_abs().min(PWM_PERIOD_COUNTS as u16);
    // SAFETY: port and Timer_B registers of this chip.
    unsafe {
        if out.brake {
            // LMD18200: BRAKE high with PWM high shorts the motor.
            w16(TBCCTL2, OUTMOD_OUT | OUT);
            set8(P4OUT, P4_BRAKE);
        } else {
            if out.pwm_counts > 0 {
                set8(P4OUT, P4_DIR);
            } else if out.pwm_counts < 0 {
                clr8(P4OUT, P4_DIR);
            }
            if duty == 0 {
                w16(TBCCTL2, OUTMOD_OUT);
            } else if duty >= PWM_PERIOD_COUNTS as u16 {
                w16(TBCCTL2, OUTMOD_OUT | OUT);
            } else {
                w16(TBCCR2, duty);
                w16(TBCCTL2, OUTMOD_RESET_SET | CLLD_ZERO);
            }
            clr8(P4OUT, P4_BRAKE);
        }
        w16(TBCCR1, (duty / 2).clamp(1, PWM_PERIOD_COUNTS as u16 - 2));
        if out.clamps_engaged {
            set8(P2OUT, P2_CLAMPS);
        } else {
            clr8(P2OUT, P2_CLAMPS);
        }
    }
    if out.pwm_counts != 0 {
        DRIVE_FORWARD.with(|f| *f = out.pwm_counts > 0);
    }
}
