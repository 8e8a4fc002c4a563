//! Timer_B7: the H-bridge PWM, the ADC's sample strobe, the bridge's
//! direction and brake pins and the clamps.

use sledge_core::io::{ActuatorOutputs, PWM_PERIOD_COUNTS};

use super::gpio::{P2_CLAMPS, P4_BRAKE, P4_DIR};
use super::IrqCell;
use crate::reg::*;

/// Motor off (bridge switches open), clamps released. Safe from any
/// context, including the panic handler.
pub fn safe_state() {
    TBCCTL2.write(OUTMOD_OUT);
    P4OUT.write((P4OUT.read() & !(P4_DIR)) | P4_BRAKE);
    P2OUT.clear(P2_CLAMPS);
}

/// Timer_B in up mode at SMCLK: period `PWM_PERIOD_COUNTS` = 20 kHz. TB2 is
/// the PWM (reset/set: high from 0 to TBCCR2), TB1 (set/reset) rises at
/// TBCCR1 and triggers the ADC in the middle of the on-time, where the
/// armature current equals its period average.
pub fn init_pwm() {
    TBCTL.write(TCLR);
    TBCCR0.write((PWM_PERIOD_COUNTS - 1) as u16);
    TBCCR1.write(1);
    TBCCTL1.write(OUTMOD_SET_RESET | CLLD_ZERO);
    TBCCR2.write(0);
    TBCCTL2.write(OUTMOD_OUT);
    TBCTL.write(TSSEL_SMCLK | MC_UP);
}

/// Direction of the last drive, for the sign of the (unsigned) current.
pub(super) static DRIVE_FORWARD: IrqCell<bool> = IrqCell::new(true);

/// Applies the core's outputs to the bridge and the clamps. The compare
/// registers are double-buffered (CLLD), so a new duty starts with the next
/// PWM period.
pub fn apply(out: &ActuatorOutputs) {
    let duty = out.pwm_counts.unsigned_abs().min(PWM_PERIOD_COUNTS as u16);
    if out.brake || duty == 0 {
        // LMD18200: BRAKE high with PWM high shorts the motor (brake), with
        // PWM low opens every switch (coast: `Command::Coast`). PWM low with
        // BRAKE low would short it through the high sides.
        TBCCTL2.write(if out.brake {
            OUTMOD_OUT | OUT
        } else {
            OUTMOD_OUT
        });
        P4OUT.set(P4_BRAKE);
    } else {
        if out.pwm_counts > 0 {
            P4OUT.set(P4_DIR);
        } else if out.pwm_counts < 0 {
            P4OUT.clear(P4_DIR);
        }
        if duty >= PWM_PERIOD_COUNTS as u16 {
            TBCCTL2.write(OUTMOD_OUT | OUT);
        } else {
            TBCCR2.write(duty);
            TBCCTL2.write(OUTMOD_RESET_SET | CLLD_ZERO);
        }
        P4OUT.clear(P4_BRAKE);
    }
    TBCCR1.write((duty / 2).clamp(1, PWM_PERIOD_COUNTS as u16 - 2));
    if out.clamps_engaged {
        P2OUT.set(P2_CLAMPS);
    } else {
        P2OUT.clear(P2_CLAMPS);
    }
    if out.pwm_counts != 0 {
        DRIVE_FORWARD.set(out.pwm_counts > 0);
    }
}
