//! The paper's PI with anti-windup (eq. 17), the PI preset's and homing's law.

use sledge_protocol::ControllerConfig;

use crate::fixed::{add_sat, clamp_sym_i32, mul_i16_i16, sat_i16};
use crate::io::CONTROL_PERIOD_US;

use super::common::{
    q8_plus_coef, saturate, scaled_i16, uv_per_mm_s_to_q8, Coef, GainError, Output,
    EXACT_BELOW_Q12, U_MAX_Q12,
};

/// The PI's state `v` is kept within ±6 × the supply (84 V): its excess
/// over the limit is then ≤ 70 V, an `i16` in 4 mV units, and the decay of
/// that excess (< 70 V in Q12) leaves room for the lossless saturation.
pub(super) const V_LIMIT_Q12: i32 = 6 * U_MAX_Q12;
// A saturated increment (≥ EXACT_BELOW) minus |v| minus the decay still
// reaches the limit on the increment's side.
const _: () = assert!(2 * V_LIMIT_Q12 + (V_LIMIT_Q12 - U_MAX_Q12) < EXACT_BELOW_Q12);
const _: () = assert!((V_LIMIT_Q12 - U_MAX_Q12) >> 14 <= i16::MAX as i32);

/// PI with anti-windup, eq. 17, with the branch decided on the output being
/// computed.
///
/// Eq. 17 as printed: inside the limits
/// `u(k) = u(k-1) + K_P[(1 + Ts/T_I) e(k) − e(k-1)]`; beyond them
/// `u(k+1) = [1 − Ts·K_a/((1+K_a)T_I)]·u(k) + K_P/(1+K_a)·[(1+Ts/T_I)e(k) − e(k-1)]`.
/// Our reading:
/// * the decay acts on the *excess* `d = u_c − u_sat` over the limit, not
///   on `u` (which would leak towards 0 V and, with a large error, wind
///   up): Fig. 14 is a back-calculation, a dead zone of slope K_a on u_c
///   fed back into the PI;
/// * both lines are then one law, `v(k) = v(k-1) − Ts·K_a/T_I·d(k-1) +
///   K_P[(1 + Ts/T_I) e(k) − e(k-1)]` in `v = u_c + K_a·d`: inside, `d = 0`
///   and `v = u_c` (the first line); beyond, `d = (v − u_sat)/(1+K_a)` and
///   substituting gives the second line coefficient for coefficient. So
///   which line applies is a property of the *new* u_c, and `v` tells it.
///
/// We keep `v`, update it with the full K_P and K_P·Ts/T_I every period,
/// decay its excess by `Ts·K_a/((1+K_a)T_I)` per period, and output
/// `sat(v)` (the same voltage as `sat(u_c)`). Settled at the limit, the
/// excess of u_c is `K_P·e/K_a` (that of v `(1+K_a)` times it); when the
/// error turns, the output leaves the rail as soon as `K_P·Δe` exceeds
/// that, at full gain. Choosing the line from the *previous* u_c (before
/// issue 22) gave the period that leaves the rail 1/(1+K_a) of K_P·Δe,
/// and the velocity form never makes the rest up: at −30 % mass in slow
/// mode the speed oscillated ~100 % about its reference.
/// The clamp of `v` at ±84 V binds only beyond errors of
/// `70 V·K_a/((1+K_a)K_P)` (0.28 m/s at the preset gains) and then only
/// shortens the unwinding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PiAntiWindup {
    /// K_P, Q8 mV per Q4 unit.
    pub kp_q8: i16,
    /// K_P·Ts/T_I, Q12 mV per Q4 unit per period.
    pub ki: Coef,
    /// Ts·K_a/((1+K_a)·T_I), Q15 (dimensionless, < 1): the decay of the
    /// excess over the limit per period.
    pub leak_q15: i16,
    pub(super) e1: i16,
    /// `v = u_c + K_a·(u_c − u_sat)`, Q12 mV: u_c itself inside the limits.
    pub(super) v_q12: i32,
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
        // The denominator reaches 2^64 with T_I and K_a at the top of
        // their u32 ranges: saturated (the quotient then rounds to 0,
        // exactly).
        let leak_q15 = scaled_i16(
            ts * ka_ppm as i64 * 32_768,
            one_plus_ka_ppm.saturating_mul(ti),
        )
        .ok_or(GainError::OutOfRange)?;
        Ok(PiAntiWindup {
            kp_q8,
            ki,
            leak_q15,
            e1: 0,
            v_q12: 0,
        })
    }

    /// All gains 0: the output stays 0 V (a `Controller::OFF` for this law).
    pub const OFF: PiAntiWindup = PiAntiWindup {
        kp_q8: 0,
        ki: Coef { raw: 0, shl: 0 },
        leak_q15: 0,
        e1: 0,
        v_q12: 0,
    };

    /// One control period, as [`Controller::step`](super::Controller::step).
    #[inline(always)]
    pub fn step(&mut self, reference_q4: i16, measured_q4: i16) -> Output {
        self.step_error(sat_i16(reference_q4 as i32 - measured_q4 as i32))
    }

    /// Forgets the dynamic state, as [`Controller::reset`](super::Controller::reset).
    pub fn reset(&mut self) {
        self.e1 = 0;
        self.v_q12 = 0;
    }

    /// One control period on the speed error `e` (Q4).
    #[inline(always)]
    pub(super) fn step_error(&mut self, e: i16) -> Output {
        let de = sat_i16(e as i32 - self.e1 as i32);
        // The excess of v(k-1) over the limit, 4 mV units (≤ 70 V: fits).
        let excess_4mv = ((self.v_q12 - clamp_sym_i32(self.v_q12, U_MAX_Q12)) >> 14) as i16;
        // |kp·de| ≤ 2^30 ≤ Q8_SUM_MAX for any i16 gain. The decay,
        // Q15 · 4 mV → Q12 mV, is below the excess (< 70 V): subtracted
        // from a saturated increment it still drives v to its limit.
        let du = add_sat(
            q8_plus_coef(mul_i16_i16(self.kp_q8, de), self.ki, e),
            -(mul_i16_i16(self.leak_q15, excess_4mv) >> 1),
        );
        self.v_q12 = clamp_sym_i32(add_sat(self.v_q12, du), V_LIMIT_Q12);
        self.e1 = e;
        saturate(self.v_q12)
    }
}
