//! The paper's incremental PID (the Ziegler-Nichols preset's law).

use crate::fixed::{add_sat, clamp_sym_i32, mul_i16_i16, sat_i16};
use crate::io::CONTROL_PERIOD_US;

use super::common::{
    q8_plus_coef, saturate, scaled_i16, uv_per_mm_s_to_q8, Coef, GainError, Output, E_MAX,
    Q8_SUM_MAX, U_MAX_Q12,
};

/// Incremental PID in the paper's form (Sec. 6.2):
/// `u(k) = u(k-1) + K_P[(1 + Ts/T_I + T_D/Ts) e(k) − (1 + 2T_D/Ts) e(k-1) + T_D/Ts e(k-2)]`,
/// regrouped as `K_P·Δe + K_P·Ts/T_I·e + K_P·T_D/Ts·Δ²e` (same difference
/// equation, three bounded products). The stored `u(k-1)` is the saturated
/// output, which is the usual velocity-form protection against windup; the
/// paper's PID shows ~25 % oscillation anyway because of its gains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pid {
    /// K_P, Q8 mV per Q4 speed unit.
    pub kp_q8: i16,
    /// K_P·Ts/T_I, Q12 mV per Q4 speed unit per period.
    pub ki: Coef,
    /// K_P·T_D/Ts, Q8 mV per Q4 speed unit.
    pub kd_q8: i16,
    pub(super) e1: i16,
    pub(super) e2: i16,
    pub(super) u_q12: i32,
}

impl Pid {
    /// The law of `ControllerConfig::Pid`, range-checked, at rest.
    pub(super) fn from_gains(
        kp_uv_per_mm_s: i32,
        ti_us: u32,
        td_us: u32,
    ) -> Result<Pid, GainError> {
        let ts = CONTROL_PERIOD_US as i64;
        let kp = kp_uv_per_mm_s as i64;
        if kp < 0 {
            return Err(GainError::OutOfRange);
        }
        let kp_q8 = uv_per_mm_s_to_q8(kp).ok_or(GainError::OutOfRange)?;
        // K_P·Ts/T_I in Q12: kp[µV/(mm/s)]·2/125·16 · Ts/T_I.
        let ki = if ti_us == 0 {
            Coef::default()
        } else {
            Coef::from_q12(kp * 32 * ts, 125 * ti_us as i64).ok_or(GainError::OutOfRange)?
        };
        let kd_q8 = scaled_i16(kp * 2 * td_us as i64, 125 * ts).ok_or(GainError::OutOfRange)?;
        // K_P·Δe + K_P·T_D/Ts·Δ²e must fit `q8_plus_coef` at the
        // largest differences: K_P(1 + T_D/Ts) ≤ 3 kV/(m/s).
        if (kp_q8 as i32 + kd_q8 as i32) > Q8_SUM_MAX / E_MAX {
            return Err(GainError::OutOfRange);
        }
        Ok(Pid {
            kp_q8,
            ki,
            kd_q8,
            e1: 0,
            e2: 0,
            u_q12: 0,
        })
    }

    /// Forgets the dynamic state.
    pub(super) fn reset(&mut self) {
        self.e1 = 0;
        self.e2 = 0;
        self.u_q12 = 0;
    }

    /// One control period on the speed error `e` (Q4).
    #[inline(always)]
    pub(super) fn step_error(&mut self, e: i16) -> Output {
        let de = sat_i16(e as i32 - self.e1 as i32);
        let d2e = sat_i16(e as i32 - 2 * self.e1 as i32 + self.e2 as i32);
        // |kp·de + kd·d2e| ≤ (kp + kd)·2^15 ≤ Q8_SUM_MAX (validated).
        let a = mul_i16_i16(self.kp_q8, de) + mul_i16_i16(self.kd_q8, d2e);
        let du = q8_plus_coef(a, self.ki, e);
        let u_new = add_sat(self.u_q12, du);
        self.u_q12 = clamp_sym_i32(u_new, U_MAX_Q12);
        let out = saturate(u_new);
        self.e2 = self.e1;
        self.e1 = e;
        out
    }
}
