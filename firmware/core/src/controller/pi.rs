//! The paper's PI with anti-windup (eq. 17), the PI preset's and homing's law.

use sledge_protocol::ControllerConfig;

use crate::fixed::{add_sat, clamp_sym_i32, mul_i16_i16, sat_i16};
use crate::io::CONTROL_PERIOD_US;

use super::common::{
    q8_plus_coef, saturate, scaled_i16, uv_per_mm_s_to_q8, Coef, GainError, Output,
    STATE_LIMIT_Q12, U_MAX_Q12,
};

/// PI with anti-windup (eq. 17 and its saturated branch).
///
/// Inside the limits: `u(k) = u(k-1) + K_P[(1 + Ts/T_I) e(k) − e(k-1)]`.
/// Saturated branch, **interpreted**: printed literally,
/// `u(k+1) = [1 − Ts·K_a/((1+K_a)T_I)]·u(k) + K_P/(1+K_a)·[(1+Ts/T_I)e(k) − e(k-1)]`
/// keeps integrating `e` (only slowed by 1/(1+K_a)) and leaks towards zero,
/// not towards the limit, so with a large error it winds up. Fig. 14 is a
/// back-calculation scheme, whose discretisation has the same coefficients
/// but leaks the *excess over the limit*: we apply the decay term to
/// `u_c(k) − u_sat(k)`. The excess then settles at `K_P·e/K_a` and vanishes
/// as the error does, so recovery from saturation has no integrator overshoot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PiAntiWindup {
    /// K_P, Q8 mV per Q4 unit.
    pub kp_q8: i16,
    /// K_P·Ts/T_I, Q12 mV per Q4 unit per period.
    pub ki: Coef,
    /// K_P/(1+K_a), Q8.
    pub kp_sat_q8: i16,
    /// K_P·Ts/(T_I(1+K_a)), Q12.
    pub ki_sat: Coef,
    /// Ts·K_a/((1+K_a)·T_I), Q15 (dimensionless, < 1).
    pub leak_q15: i16,
    pub(super) e1: i16,
    /// Unsaturated controller output u_c, Q12 mV.
    pub(super) uc_q12: i32,
}

impl PiAntiWindup {
    /// The law alone (without a [`Controller`](super::Controller) around it): for a fixed PI
    /// such as homing's, whose configuration never changes, it keeps the
    /// ~40 B of a `Controller` (the largest law and configuration) out of
    /// RAM. `None` if `config` is not a valid PI with anti-windup.
    pub fn new(config: ControllerConfig) -> Option<Self> {
        match config {
            ControllerConfig::PiAntiWindup {
                kp_uv_per_mm_s,
                ti_us,
                ka_ppm,
            } => Self::from_gains(kp_uv_per_mm_s, ti_us, ka_ppm).ok(),
            _ => None,
        }
    }

    /// The law of `ControllerConfig::PiAntiWindup`, range-checked, at rest.
    pub(super) fn from_gains(
        kp_uv_per_mm_s: i32,
        ti_us: u32,
        ka_ppm: u32,
    ) -> Result<PiAntiWindup, GainError> {
        let ts = CONTROL_PERIOD_US as i64;
        let kp = kp_uv_per_mm_s as i64;
        // T_I below one period would make Ts/T_I > 1: unstable by
        // construction, refused.
        if kp < 0 || (ti_us as i64) < ts {
            return Err(GainError::OutOfRange);
        }
        let ti = ti_us as i64;
        let one_plus_ka_ppm = 1_000_000 + ka_ppm as i64;
        let kp_q8 = uv_per_mm_s_to_q8(kp).ok_or(GainError::OutOfRange)?;
        let ki = Coef::from_q12(kp * 32 * ts, 125 * ti).ok_or(GainError::OutOfRange)?;
        let kp_sat_q8 =
            scaled_i16(kp * 2 * 1_000_000, 125 * one_plus_ka_ppm).ok_or(GainError::OutOfRange)?;
        // The denominators reach 2^71 with T_I and K_a at the top
        // of their u32 ranges: saturated (the quotients then round
        // to 0, exactly). The numerators stay below 2^60.
        let ki_sat = Coef::from_q12(
            kp * 32 * ts * 1_000_000,
            (125 * ti).saturating_mul(one_plus_ka_ppm),
        )
        .ok_or(GainError::OutOfRange)?;
        let leak_q15 = scaled_i16(
            ts * ka_ppm as i64 * 32_768,
            one_plus_ka_ppm.saturating_mul(ti),
        )
        .ok_or(GainError::OutOfRange)?;
        Ok(PiAntiWindup {
            kp_q8,
            ki,
            kp_sat_q8,
            ki_sat,
            leak_q15,
            e1: 0,
            uc_q12: 0,
        })
    }

    /// All gains 0: the output stays 0 V (a `Controller::OFF` for this law).
    pub const OFF: PiAntiWindup = PiAntiWindup {
        kp_q8: 0,
        ki: Coef { raw: 0, shl: 0 },
        kp_sat_q8: 0,
        ki_sat: Coef { raw: 0, shl: 0 },
        leak_q15: 0,
        e1: 0,
        uc_q12: 0,
    };

    /// One control period, as [`Controller::step`](super::Controller::step).
    #[inline(always)]
    pub fn step(&mut self, reference_q4: i16, measured_q4: i16) -> Output {
        self.step_error(sat_i16(reference_q4 as i32 - measured_q4 as i32))
    }

    /// Forgets the dynamic state, as [`Controller::reset`](super::Controller::reset).
    pub fn reset(&mut self) {
        self.e1 = 0;
        self.uc_q12 = 0;
    }

    /// One control period on the speed error `e` (Q4).
    #[inline(always)]
    pub(super) fn step_error(&mut self, e: i16) -> Output {
        let de = sat_i16(e as i32 - self.e1 as i32);
        let inside = self.uc_q12 > -U_MAX_Q12 && self.uc_q12 < U_MAX_Q12;
        // |kp·de| ≤ 2^30 ≤ Q8_SUM_MAX for any i16 gain.
        let du = if inside {
            q8_plus_coef(mul_i16_i16(self.kp_q8, de), self.ki, e)
        } else {
            let u_sat = clamp_sym_i32(self.uc_q12, U_MAX_Q12);
            let excess_mv = sat_i16((self.uc_q12 - u_sat) >> 12);
            // The leak is below 2^27: subtracted from a saturated
            // increment it still drives u_c to its limit.
            add_sat(
                q8_plus_coef(mul_i16_i16(self.kp_sat_q8, de), self.ki_sat, e),
                -(mul_i16_i16(self.leak_q15, excess_mv) >> 3),
            )
        };
        self.uc_q12 = clamp_sym_i32(add_sat(self.uc_q12, du), STATE_LIMIT_Q12);
        self.e1 = e;
        saturate(self.uc_q12)
    }
}
