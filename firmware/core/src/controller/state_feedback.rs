//! The paper's observer-based state feedback with integral action.

use crate::fixed::{add_sat, clamp_sym_i32, mul_i16_i16, sat_i16, shl_sat};
use crate::io::CONTROL_PERIOD_US;
use crate::observer;

use super::common::{saturate, scaled_i16, uv_per_mm_s_to_q8, GainError, Output, STATE_LIMIT_Q12};

/// Observer-based state feedback with integral action (Sec. 6.2), see
/// [`crate::observer`] for the observer and the fixed-point formats.
/// `u = w − K_i·î + K_v·(r − v̂)`, `w(k+1) = w(k) + K_int·Ts·(r − y)`.
/// The speed gain acts on the error rather than on v̂ alone (the reference
/// enters as `K_v·r`): same closed-loop poles, but the integrator only has
/// to supply the friction and EMF voltage (≈ 12 V at 0.8 m/s) instead of
/// K_v·v (≈ 175 V), so it stays within its limits. The integrator is frozen
/// while the output is saturated in the direction the error pushes
/// (conditional integration anti-windup).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StateFeedback {
    /// K on î, Q10 mV per mA.
    pub k_current_q10: i16,
    /// K on v̂, Q8 mV per Q4 unit.
    pub k_speed_q8: i16,
    /// K_int·Ts, Q12 mV per Q4 unit per period.
    pub k_int_q12: i16,
    pub observer: observer::Observer,
    pub(super) w_q12: i32,
}

impl StateFeedback {
    /// The law of `ControllerConfig::StateFeedback`, range-checked, at rest.
    pub(super) fn from_gains(
        k_current_mv_per_a: i32,
        k_speed_uv_per_mm_s: i32,
        k_integral_uv_per_mm: i32,
        l_current_ua_per_mm_s: i32,
        l_speed_ppm: i32,
    ) -> Result<StateFeedback, GainError> {
        let ts = CONTROL_PERIOD_US as i64;
        // mV/A → Q10 mV/mA: ·1024/1000.
        let k_current_q10 =
            scaled_i16(k_current_mv_per_a as i64 * 1024, 1000).ok_or(GainError::OutOfRange)?;
        let k_speed_q8 =
            uv_per_mm_s_to_q8(k_speed_uv_per_mm_s as i64).ok_or(GainError::OutOfRange)?;
        // µV per mm → per period and Q4 unit, Q12:
        // k·1e-3 mV/mm · Ts[s] / 16 · 4096 = k·Ts_us·256/1e9.
        let k_int_q12 = scaled_i16(k_integral_uv_per_mm as i64 * ts * 256, 1_000_000_000)
            .ok_or(GainError::OutOfRange)?;
        if k_int_q12 <= 0 {
            return Err(GainError::OutOfRange);
        }
        let observer = observer::Observer::new(l_current_ua_per_mm_s, l_speed_ppm)
            .ok_or(GainError::OutOfRange)?;
        Ok(StateFeedback {
            k_current_q10,
            k_speed_q8,
            k_int_q12,
            observer,
            w_q12: 0,
        })
    }

    /// Forgets the dynamic state.
    pub(super) fn reset(&mut self) {
        self.w_q12 = 0;
        self.observer.reset();
    }

    /// One control period: `e` is the saturated `reference − measured`.
    #[inline(always)]
    pub(super) fn step(&mut self, reference_q4: i16, measured_q4: i16, e: i16) -> Output {
        let (i_ma, v_q4) = self.observer.estimate();
        let ev = sat_i16(reference_q4 as i32 - v_q4 as i32);
        // u = w − 4·(K_i·î) + 16·(K_v·ev) as w + 4·(4·(K_v·ev) − K_i·î):
        // each product is ≤ 2^30; if 4·(K_v·ev) clamps, the
        // difference is still ≥ 2^30 − 4 and the outer shift clamps
        // too, and a saturated sum is ≥ 2^31 − 4 − |w|: the output
        // saturates as the exact law's does, same sign.
        // (|K_i·î| ≤ 2^30: its negation fits.)
        let x = add_sat(
            shl_sat::<2>(mul_i16_i16(self.k_speed_q8, ev)),
            -mul_i16_i16(self.k_current_q10, i_ma),
        );
        let out = saturate(add_sat(shl_sat::<2>(x), self.w_q12));
        // Conditional integration: hold w while saturated and the
        // error would drive further into the limit.
        let pushes_out = out.saturated && e != 0 && ((e > 0) == (out.voltage_mv > 0));
        if !pushes_out {
            self.w_q12 = clamp_sym_i32(
                add_sat(self.w_q12, mul_i16_i16(self.k_int_q12, e)),
                STATE_LIMIT_Q12,
            );
        }
        self.observer.update(out.voltage_mv, measured_q4);
        out
    }
}
