//! The paper's speed controllers (Sec. 6.2) in fixed point, plus open loop.
//!
//! All laws map a speed reference and a measured speed (Q4, 1/16 mm/s) to an
//! armature voltage in mV, saturated at ±[`U_MAX_MV`] (the 14 V supply).
//! Accumulators are `i32` mV in Q12 so small integral increments survive;
//! gains are `i16` so every product is one 16×16→32 multiply
//! ([`mul_i16_i16`](crate::fixed::mul_i16_i16)). Gains arrive on the wire as [`ControllerConfig`] in
//! physical units and are converted once, off the control path, by
//! [`Controller::new`], which also range-checks them.
//!
//! # No overflow, whatever the wire sends
//!
//! Every input of a step is an `i16` (reference, measured speed, their
//! difference saturated; the estimator reports at most ±`i16::MAX`), so
//! every 16×16 product is at most 2^30 in magnitude. What can leave `i32`
//! are the shifts into Q12 and the sums: with the accepted gains an
//! increment can be worth thousands of volts (the Ziegler-Nichols preset's
//! `K_P·Ts/T_I` alone is 47 mV per Q4 unit, 1.5 kV at the largest error).
//! Those steps are evaluated with saturating shifts and adds
//! ([`crate::fixed::shl_sat`], `q8_plus_coef`) ordered so the saturation
//! is **lossless**: the result is exact while it is below 2^30 − 16 in
//! magnitude (≈ 18 × the supply in Q12), and beyond that it keeps the sign
//! and at least that magnitude, where the exact law saturates the output
//! (and the clamped states) in the same direction anyway. So each law
//! computes what the same equations would in unbounded integers, bit for
//! bit (a test checks it against an `i64` evaluation for any accepted
//! gains and any inputs). Where no ordering is lossless, the gains are
//! bounded instead, derived from the formats: the PID's `K_P + K_P·T_D/Ts`
//! (Q8) at most 3·2^14 (`Q8_SUM_MAX`), the observer's rows such that
//! their four products fit `i32` ([`Observer::new`](crate::observer::Observer::new)). Anything
//! else is refused with [`GainError::OutOfRange`] (`Nack(GainsOutOfRange)`).

mod common;
mod pi;
mod pid;
mod state_feedback;
#[cfg(test)]
mod tests;

use sledge_protocol::{ControllerConfig, ControllerKind};

use crate::fixed::sat_i16;

pub use common::{Coef, GainError, Output, U_MAX_MV};
pub use pi::PiAntiWindup;
pub use pid::Pid;
pub use state_feedback::StateFeedback;

/// The law currently driving the motor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    OpenLoop { voltage_mv: i16 },
    Pid(Pid),
    PiAntiWindup(PiAntiWindup),
    StateFeedback(StateFeedback),
}

/// A validated controller: the wire configuration and its fixed-point law.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Controller {
    config: ControllerConfig,
    law: Law,
}

impl Controller {
    /// Open loop at 0 V: the motor off.
    pub const OFF: Controller = Controller {
        config: ControllerConfig::OpenLoop { voltage_mv: 0 },
        law: Law::OpenLoop { voltage_mv: 0 },
    };

    /// Validates `config` and converts its gains into fixed point.
    pub fn new(config: ControllerConfig) -> Result<Self, GainError> {
        let law = match config {
            ControllerConfig::OpenLoop { voltage_mv } => {
                if voltage_mv.unsigned_abs() > U_MAX_MV as u16 {
                    return Err(GainError::OutOfRange);
                }
                Law::OpenLoop { voltage_mv }
            }
            ControllerConfig::Pid {
                kp_uv_per_mm_s,
                ti_us,
                td_us,
            } => Law::Pid(Pid::from_gains(kp_uv_per_mm_s, ti_us, td_us)?),
            ControllerConfig::PiAntiWindup {
                kp_uv_per_mm_s,
                ti_us,
                ka_ppm,
            } => Law::PiAntiWindup(PiAntiWindup::from_gains(kp_uv_per_mm_s, ti_us, ka_ppm)?),
            ControllerConfig::StateFeedback {
                k_current_mv_per_a,
                k_speed_uv_per_mm_s,
                k_integral_uv_per_mm,
                l_current_ua_per_mm_s,
                l_speed_ppm,
            } => Law::StateFeedback(StateFeedback::from_gains(
                k_current_mv_per_a,
                k_speed_uv_per_mm_s,
                k_integral_uv_per_mm,
                l_current_ua_per_mm_s,
                l_speed_ppm,
            )?),
        };
        Ok(Controller { config, law })
    }

    pub fn config(&self) -> ControllerConfig {
        self.config
    }

    pub fn kind(&self) -> ControllerKind {
        self.config.kind()
    }

    pub fn law(&self) -> &Law {
        &self.law
    }

    /// Forgets all dynamic state (at each move start and after a stop).
    pub fn reset(&mut self) {
        match &mut self.law {
            Law::OpenLoop { .. } => {}
            Law::Pid(p) => p.reset(),
            Law::PiAntiWindup(p) => p.reset(),
            Law::StateFeedback(s) => s.reset(),
        }
    }

    /// Forgets the dynamic state and starts from `voltage_mv` (the
    /// feed-forward of gravity, [`crate::load`]): the integrating state
    /// holds it, so the first output is that voltage plus the law's
    /// response, and the integral action need not build it up. 0 V is
    /// [`Self::reset`].
    pub fn reset_to(&mut self, voltage_mv: i16) {
        let q12 = (voltage_mv as i32) << 12;
        match &mut self.law {
            Law::OpenLoop { .. } => {}
            Law::Pid(p) => {
                p.reset();
                p.u_q12 = q12;
            }
            Law::PiAntiWindup(p) => {
                p.reset();
                p.v_q12 = q12;
            }
            Law::StateFeedback(s) => {
                s.reset();
                s.w_q12 = q12;
            }
        }
    }

    /// One control period. `direction` (±1) gives the sign of the open-loop
    /// voltage; closed loops use the signed reference.
    pub fn step(&mut self, reference_q4: i16, measured_q4: i16, direction: i8) -> Output {
        let e = sat_i16(reference_q4 as i32 - measured_q4 as i32);
        match &mut self.law {
            Law::OpenLoop { voltage_mv } => {
                let u = if direction < 0 {
                    -*voltage_mv
                } else {
                    *voltage_mv
                };
                Output {
                    voltage_mv: u,
                    saturated: false,
                }
            }
            Law::Pid(p) => p.step_error(e),
            Law::PiAntiWindup(p) => p.step_error(e),
            Law::StateFeedback(s) => s.step(reference_q4, measured_q4, e),
        }
    }
}
