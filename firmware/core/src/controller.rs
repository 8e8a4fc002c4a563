//! The paper's speed controllers (Sec. 6.2) in fixed point, plus open loop.
//!
//! All laws map a speed reference and a measured speed (Q4, 1/16 mm/s) to an
//! armature voltage in mV, saturated at ±[`U_MAX_MV`] (the 14 V supply).
//! Accumulators are `i32` mV in Q12 so small integral increments survive;
//! gains are `i16` so every product is one 16×16→32 multiply
//! ([`mul_i16_i16`]). Gains arrive on the wire as [`ControllerConfig`] in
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
//! their four products fit `i32` ([`observer::Observer::new`]). Anything
//! else is refused with [`GainError::OutOfRange`] (`Nack(GainsOutOfRange)`).

use sledge_protocol::{ControllerConfig, ControllerKind};

use crate::fixed::{add_sat, clamp_sym_i32, mul_i16_i16, sat_i16, shl_sat};
use crate::io::CONTROL_PERIOD_US;
use crate::model;
use crate::observer;

/// Supply limit of the H-bridge, mV.
pub const U_MAX_MV: i16 = crate::fixed::const_i16(model::SUPPLY_V * 1_000.0);
const U_MAX_Q12: i32 = (U_MAX_MV as i32) << 12;
/// The integrator-like states are kept within ±4 × the supply so nothing can
/// overflow whatever the gains.
const STATE_LIMIT_Q12: i32 = 4 * U_MAX_Q12;

/// Largest |error| a step sees, and |Δe|, |Δ²e|: all are `i16`.
const E_MAX: i32 = 1 << 15;
/// Largest |Q8 sum| of 16×16 products `q8_plus_coef` takes: 3·2^29.
const Q8_SUM_MAX: i32 = 3 << 29;
/// `q8_plus_coef` is exact below this magnitude and saturates, keeping
/// the sign, at or above it.
const EXACT_BELOW_Q12: i32 = (1 << 30) - 16;
// Lossless saturation needs the decisions to be taken below that bound:
// the PID's `u(k-1) + Δu` is clamped at ±U_MAX, the PI's and state
// feedback's states at ±4·U_MAX (the PI's saturated branch also subtracts
// up to 2^27 of leak from the increment).
const _: () = assert!(2 * U_MAX_Q12 + (1 << 12) < EXACT_BELOW_Q12);
const _: () = assert!(2 * STATE_LIMIT_Q12 + (1 << 27) < EXACT_BELOW_Q12);

/// Why a configuration was refused; maps to `NackReason::GainsOutOfRange`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GainError {
    /// A gain does not fit its fixed-point format or is negative where the
    /// law needs it positive.
    OutOfRange,
}

/// Gain in mV per (mm/s) expressed as µV per (mm/s) → Q8 mV per Q4 speed
/// unit: µV/(mm/s) · 1e-3 / 16 · 256 = µV/(mm/s) · 2/125.
fn uv_per_mm_s_to_q8(k: i64) -> Option<i16> {
    i16::try_from((k * 2 + k.signum() * 62) / 125).ok()
}

/// Converts `x` (already a real number scaled by `num/den`) to an `i16`.
/// `|x_num|` must stay below 2^62; `den` may be a saturated product
/// (`i64::MAX`): a true denominator that large makes the quotient round
/// to 0, which is what the saturated one gives.
fn scaled_i16(x_num: i64, den: i64) -> Option<i16> {
    if den == 0 {
        return None;
    }
    let half = den.abs() / 2;
    let r = if (x_num >= 0) == (den > 0) {
        (x_num.abs() + half) / den.abs()
    } else {
        -((x_num.abs() + half) / den.abs())
    };
    i16::try_from(r).ok()
}

/// A gain whose Q12 value may exceed `i16`: stored as `raw << shl` with the
/// smallest shift that fits (0, 4 or 8), so small integral gains keep Q12
/// resolution and large ones (T_I < Ts) still fit; applied by `q8_plus_coef`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Coef {
    pub raw: i16,
    pub shl: u8,
}

impl Coef {
    /// From a Q12 value given as the fraction `num/den`.
    fn from_q12(num: i64, den: i64) -> Option<Coef> {
        for shl in [0u8, 4, 8] {
            if let Some(raw) = scaled_i16(num, den.saturating_mul(1 << shl)) {
                return Some(Coef { raw, shl });
            }
        }
        None
    }
}

/// `16·a + coef·x` in Q12 (`a` a Q8 sum of products, |a| ≤ [`Q8_SUM_MAX`]):
/// exact if the true value is below [`EXACT_BELOW_Q12`] in magnitude, else
/// saturated with its sign and at least that magnitude.
///
/// With `b = raw·x` (|b| ≤ 2^30) the value is `16a + b`, `16(a + b)` or
/// `16(a + 16b)` for a shift of 0, 4 or 8, evaluated inside out with one
/// saturating shift per factor 16 ([`shl_sat`]: exact for |x| < 2^27,
/// else 2^31 − 16 or −2^31) and saturating adds ([`add_sat`]):
/// * shift 0: if `16a` clamps, |16a| ≥ 2^31 so |16a + b| ≥ 2^30, and the
///   computed `2^31 − 16` or `−2^31`, plus `b`, has the same sign and
///   ≥ 2^30 − 16;
/// * shift 4: an add that saturates, or `16(a + b)` that clamps, is
///   ≥ 2^31 both exactly and computed;
/// * shift 8: if `16b` clamps, |a + 16b| ≥ 2^31 − 16 − 3·2^29 ≥ 2^27 both
///   exactly and computed, so the outer shift clamps too, same sign.
///
/// Constant shifts only: a variable 32-bit shift is a `__mspabi_slll` call
/// on the MSP430.
#[inline(always)]
fn q8_plus_coef(a_q8: i32, coef: Coef, x: i16) -> i32 {
    let b = mul_i16_i16(coef.raw, x);
    match coef.shl {
        0 => add_sat(shl_sat::<4>(a_q8), b),
        4 => shl_sat::<4>(add_sat(a_q8, b)),
        _ => shl_sat::<4>(add_sat(a_q8, shl_sat::<4>(b))),
    }
}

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
    e1: i16,
    e2: i16,
    u_q12: i32,
}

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
    e1: i16,
    /// Unsaturated controller output u_c, Q12 mV.
    uc_q12: i32,
}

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
    w_q12: i32,
}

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

/// Output of one control step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Output {
    /// Armature voltage after saturation, mV.
    pub voltage_mv: i16,
    /// The law asked for more than ±14 V.
    pub saturated: bool,
}

fn saturate(u_q12: i32) -> Output {
    let mv = add_sat(u_q12, 1 << 11) >> 12;
    let lim = U_MAX_MV as i32;
    Output {
        voltage_mv: clamp_sym_i32(mv, lim) as i16,
        saturated: mv > lim || mv < -lim,
    }
}

impl PiAntiWindup {
    /// The law alone (without a [`Controller`] around it): for a fixed PI
    /// such as homing's, whose configuration never changes, it keeps the
    /// ~40 B of a `Controller` (the largest law and configuration) out of
    /// RAM. `None` if `config` is not a valid PI with anti-windup.
    pub fn new(config: ControllerConfig) -> Option<Self> {
        match Controller::new(config).ok()?.law {
            Law::PiAntiWindup(p) => Some(p),
            _ => None,
        }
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

    /// One control period, as [`Controller::step`].
    #[inline(always)]
    pub fn step(&mut self, reference_q4: i16, measured_q4: i16) -> Output {
        self.step_error(sat_i16(reference_q4 as i32 - measured_q4 as i32))
    }

    /// Forgets the dynamic state, as [`Controller::reset`].
    pub fn reset(&mut self) {
        self.e1 = 0;
        self.uc_q12 = 0;
    }

    #[inline(always)]
    fn step_error(&mut self, e: i16) -> Output {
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

impl Controller {
    /// Open loop at 0 V: the motor off.
    pub const OFF: Controller = Controller {
        config: ControllerConfig::OpenLoop { voltage_mv: 0 },
        law: Law::OpenLoop { voltage_mv: 0 },
    };

    /// Validates `config` and converts its gains into fixed point.
    pub fn new(config: ControllerConfig) -> Result<Self, GainError> {
        let ts = CONTROL_PERIOD_US as i64;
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
            } => {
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
                let kd_q8 =
                    scaled_i16(kp * 2 * td_us as i64, 125 * ts).ok_or(GainError::OutOfRange)?;
                // K_P·Δe + K_P·T_D/Ts·Δ²e must fit `q8_plus_coef` at the
                // largest differences: K_P(1 + T_D/Ts) ≤ 3 kV/(m/s).
                if (kp_q8 as i32 + kd_q8 as i32) > Q8_SUM_MAX / E_MAX {
                    return Err(GainError::OutOfRange);
                }
                Law::Pid(Pid {
                    kp_q8,
                    ki,
                    kd_q8,
                    e1: 0,
                    e2: 0,
                    u_q12: 0,
                })
            }
            ControllerConfig::PiAntiWindup {
                kp_uv_per_mm_s,
                ti_us,
                ka_ppm,
            } => {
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
                let kp_sat_q8 = scaled_i16(kp * 2 * 1_000_000, 125 * one_plus_ka_ppm)
                    .ok_or(GainError::OutOfRange)?;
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
                Law::PiAntiWindup(PiAntiWindup {
                    kp_q8,
                    ki,
                    kp_sat_q8,
                    ki_sat,
                    leak_q15,
                    e1: 0,
                    uc_q12: 0,
                })
            }
            ControllerConfig::StateFeedback {
                k_current_mv_per_a,
                k_speed_uv_per_mm_s,
                k_integral_uv_per_mm,
                l_current_ua_per_mm_s,
                l_speed_ppm,
            } => {
                // mV/A → Q10 mV/mA: ·1024/1000.
                let k_current_q10 = scaled_i16(k_current_mv_per_a as i64 * 1024, 1000)
                    .ok_or(GainError::OutOfRange)?;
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
                Law::StateFeedback(StateFeedback {
                    k_current_q10,
                    k_speed_q8,
                    k_int_q12,
                    observer,
                    w_q12: 0,
                })
            }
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
            Law::Pid(p) => {
                p.e1 = 0;
                p.e2 = 0;
                p.u_q12 = 0;
            }
            Law::PiAntiWindup(p) => {
                p.e1 = 0;
                p.uc_q12 = 0;
            }
            Law::StateFeedback(s) => {
                s.w_q12 = 0;
                s.observer.reset();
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
            Law::Pid(p) => {
                let de = sat_i16(e as i32 - p.e1 as i32);
                let d2e = sat_i16(e as i32 - 2 * p.e1 as i32 + p.e2 as i32);
                // |kp·de + kd·d2e| ≤ (kp + kd)·2^15 ≤ Q8_SUM_MAX (validated).
                let a = mul_i16_i16(p.kp_q8, de) + mul_i16_i16(p.kd_q8, d2e);
                let du = q8_plus_coef(a, p.ki, e);
                let u_new = add_sat(p.u_q12, du);
                p.u_q12 = clamp_sym_i32(u_new, U_MAX_Q12);
                let out = saturate(u_new);
                p.e2 = p.e1;
                p.e1 = e;
                out
            }
            Law::PiAntiWindup(p) => p.step_error(e),
            Law::StateFeedback(s) => {
                let (i_ma, v_q4) = s.observer.estimate();
                let ev = sat_i16(reference_q4 as i32 - v_q4 as i32);
                // u = w − 4·(K_i·î) + 16·(K_v·ev) as w + 4·(4·(K_v·ev) − K_i·î):
                // each product is ≤ 2^30; if 4·(K_v·ev) clamps, the
                // difference is still ≥ 2^30 − 4 and the outer shift clamps
                // too, and a saturated sum is ≥ 2^31 − 4 − |w|: the output
                // saturates as the exact law's does, same sign.
                // (|K_i·î| ≤ 2^30: its negation fits.)
                let x = add_sat(
                    shl_sat::<2>(mul_i16_i16(s.k_speed_q8, ev)),
                    -mul_i16_i16(s.k_current_q10, i_ma),
                );
                let out = saturate(add_sat(shl_sat::<2>(x), s.w_q12));
                // Conditional integration: hold w while saturated and the
                // error would drive further into the limit.
                let pushes_out = out.saturated && e != 0 && ((e > 0) == (out.voltage_mv > 0));
                if !pushes_out {
                    s.w_q12 = clamp_sym_i32(
                        add_sat(s.w_q12, mul_i16_i16(s.k_int_q12, e)),
                        STATE_LIMIT_Q12,
                    );
                }
                s.observer.update(out.voltage_mv, measured_q4);
                out
            }
        }
    }
}

#[cfg(test)]
mod tests {
    extern crate std;

    use super::*;
    use crate::model::linear;

    /// 1 mm/s in Q4 units.
    const MM_S: i16 = 16;

    fn pid(kp_uv: i32, ti_us: u32, td_us: u32) -> Controller {
        Controller::new(ControllerConfig::Pid {
            kp_uv_per_mm_s: kp_uv,
            ti_us,
            td_us,
        })
        .unwrap()
    }

    fn pi(kp_uv: i32, ti_us: u32, ka_ppm: u32) -> Controller {
        Controller::new(ControllerConfig::PiAntiWindup {
            kp_uv_per_mm_s: kp_uv,
            ti_us,
            ka_ppm,
        })
        .unwrap()
    }

    fn volts(c: &mut Controller, r: i16, y: i16) -> i16 {
        c.step(r, y, 1).voltage_mv
    }

    #[test]
    fn pid_proportional_step_by_hand() {
        // K_P = 190 mV per mm/s, e = 50 mm/s: u = 9,500 mV, then constant.
        let mut c = pid(190_000, 0, 0);
        assert_eq!(volts(&mut c, 50 * MM_S, 0), 9_500);
        assert_eq!(volts(&mut c, 50 * MM_S, 0), 9_500);
        // e drops to 20 mm/s: u(k) = u(k-1) + K_P·(20 − 50) = 3,800 mV.
        assert_eq!(volts(&mut c, 20 * MM_S, 0), 3_800);
    }

    #[test]
    fn pid_full_difference_equation_by_hand() {
        // K_P = 100 mV/(mm/s), T_I = 40 ms (Ts/T_I = 0.1), T_D = 8 ms
        // (T_D/Ts = 2), e = 10 mm/s from k = 0 on:
        // u0 = 100·(1 + 0.1 + 2)·10                     = 3,100
        // u1 = u0 + 100·(3.1·10 − (1 + 4)·10)           = 1,200
        // u2 = u1 + 100·(3.1·10 − 5·10 + 2·10)          = 1,300
        // u3 = u2 + 100·(31 − 50 + 20)                  = 1,400
        let mut c = pid(100_000, 40_000, 8_000);
        let u: [i16; 4] = core::array::from_fn(|_| volts(&mut c, 10 * MM_S, 0));
        assert_eq!(u, [3_100, 1_200, 1_300, 1_400]);
    }

    #[test]
    fn pid_integral_only_ramps_by_hand() {
        // K_P = 100, T_I = 40 ms, e = 10: u(k) = 1,100 + 100·k mV.
        let mut c = pid(100_000, 40_000, 0);
        for k in 0..5 {
            assert_eq!(volts(&mut c, 10 * MM_S, 0), 1_100 + 100 * k);
        }
    }

    #[test]
    fn pi_linear_branch_is_eq_17_by_hand() {
        // u0 = 100·(1.1·10 − 0) = 1,100; u1 = 1,100 + 100·(11 − 10) = 1,200;
        // e then drops to 4: u2 = 1,200 + 100·(1.1·4 − 10) = 640.
        let mut c = pi(100_000, 40_000, 10_000_000);
        assert_eq!(volts(&mut c, 10 * MM_S, 0), 1_100);
        assert_eq!(volts(&mut c, 10 * MM_S, 0), 1_200);
        assert_eq!(volts(&mut c, 4 * MM_S, 0), 640);
    }

    fn uc_mv(c: &Controller) -> i32 {
        match c.law() {
            Law::PiAntiWindup(p) => p.uc_q12 >> 12,
            _ => unreachable!(),
        }
    }

    #[test]
    fn pi_saturated_branch_holds_the_excess_at_kp_e_over_ka() {
        // e = 1 m/s held, K_P = 100 mV/(mm/s), T_I = 40 ms, K_a = 10:
        // saturated recursion u_c += K_P/(1+K_a)·Ts/T_I·e − Ts·K_a/((1+K_a)T_I)·(u_c − 14 V)
        // has its fixed point at u_c − 14 V = K_P·e/K_a = 10 V.
        let mut c = pi(100_000, 40_000, 10_000_000);
        for _ in 0..300 {
            let out = c.step(1_000 * MM_S, 0, 1);
            assert_eq!(out.voltage_mv, U_MAX_MV);
            assert!(out.saturated);
        }
        let uc = uc_mv(&c);
        assert!((uc - 24_000).abs() < 150, "{uc}");
        // Without anti-windup (K_a = 0) the same error winds up to the state
        // limit (4 × supply).
        let mut w = pi(100_000, 40_000, 0);
        for _ in 0..300 {
            w.step(1_000 * MM_S, 0, 1);
        }
        assert_eq!(uc_mv(&w), 4 * U_MAX_MV as i32);
    }

    /// Discrete first-order plant from the model (ZOH, L neglected), speed
    /// in m/s; returns the overshoot over a 0.8 m/s reference step.
    fn overshoot_after_saturation(mut c: Controller) -> f64 {
        let a = (-model::TS_S / linear::mechanical_time_constant_s()).exp();
        let gain = linear::force_per_volt_n() / linear::drag_n_per_m_s();
        let (mut v, mut peak) = (0.0f64, 0.0f64);
        for _ in 0..250 {
            let y = (v * 16_000.0) as i16;
            let u = c.step(12_800, y, 1).voltage_mv as f64 / 1e3;
            let coulomb = model::F_COULOMB_N / linear::drag_n_per_m_s();
            v = a * v + (1.0 - a) * (gain * u - coulomb);
            peak = peak.max(v);
        }
        assert!((v - 0.8).abs() < 0.01, "settles at {v}");
        (peak - 0.8) / 0.8
    }

    #[test]
    fn anti_windup_recovers_from_saturation_without_big_overshoot() {
        let with =
            overshoot_after_saturation(Controller::new(crate::presets::PI_ANTI_WINDUP).unwrap());
        let ControllerConfig::PiAntiWindup {
            kp_uv_per_mm_s,
            ti_us,
            ..
        } = crate::presets::PI_ANTI_WINDUP
        else {
            unreachable!()
        };
        let without = overshoot_after_saturation(pi(kp_uv_per_mm_s, ti_us, 0));
        assert!(with < 0.05, "with anti-windup {with}");
        assert!(without > 3.0 * with, "without {without}, with {with}");
    }

    #[test]
    fn state_feedback_first_steps_by_hand() {
        let cfg = crate::presets::STATE_FEEDBACK;
        let ControllerConfig::StateFeedback {
            k_current_mv_per_a,
            k_speed_uv_per_mm_s,
            k_integral_uv_per_mm,
            ..
        } = cfg
        else {
            unreachable!()
        };
        let mut c = Controller::new(cfg).unwrap();
        // k = 0: observer at zero, w = 0: u0 = K_v·r, r = 10 mm/s.
        let kv_mv_per_mm_s = k_speed_uv_per_mm_s as f64 / 1e3;
        let u0 = volts(&mut c, 10 * MM_S, 0) as f64;
        assert!((u0 - kv_mv_per_mm_s * 10.0).abs() <= 1.0, "{u0}");
        // k = 1: w = K_int·Ts·e0; observer predicted î1 = γ1·u0 + l1·(0−0),
        // v̂1 = γ2·u0. u1 = w − K_i·î1 + K_v·(r − v̂1).
        let (_, gamma) = linear::discretise(model::TS_S);
        let i1_a = gamma[0] * u0 / 1e3;
        let v1_mm_s = gamma[1] * u0 / 1e3 * 1e3;
        let w_mv = k_integral_uv_per_mm as f64 / 1e3 * model::TS_S * 10.0;
        let expect = w_mv - k_current_mv_per_a as f64 * i1_a + kv_mv_per_mm_s * (10.0 - v1_mm_s);
        let u1 = volts(&mut c, 10 * MM_S, 0) as f64;
        assert!(
            (u1 - expect).abs() < 0.01 * expect.abs() + 2.0,
            "{u1} vs {expect}"
        );
    }

    #[test]
    fn observer_converges_on_the_model() {
        // Drive the discretised model with a constant 8 V from a state the
        // observer does not know; its error shrinks like its poles (≈ 0.0025
        // per period at 10× ω_n = 1,500 rad/s): negligible within 4 periods.
        let (phi, gamma) = linear::discretise(model::TS_S);
        let mut obs = match Controller::new(crate::presets::STATE_FEEDBACK).unwrap().law {
            Law::StateFeedback(s) => s.observer,
            _ => unreachable!(),
        };
        let (mut i, mut v) = (0.3f64, 0.4f64);
        let u = 8.0;
        for _ in 0..6 {
            obs.update(8_000, (v * 16_000.0) as i16);
            let i_n = phi[0][0] * i + phi[0][1] * v + gamma[0] * u;
            v = phi[1][0] * i + phi[1][1] * v + gamma[1] * u;
            i = i_n;
        }
        let (i_hat, v_hat) = obs.estimate();
        assert!(
            (i_hat as f64 / 1e3 - i).abs() < 0.01,
            "î {i_hat} mA vs {i} A"
        );
        assert!(
            (v_hat as f64 / 16_000.0 - v).abs() < 0.002,
            "v̂ {v_hat} vs {v}"
        );
    }

    #[test]
    fn open_loop_follows_direction_and_range_is_checked() {
        let mut c = Controller::new(ControllerConfig::OpenLoop { voltage_mv: 6_500 }).unwrap();
        assert_eq!(c.step(0, 0, 1).voltage_mv, 6_500);
        assert_eq!(c.step(0, 0, -1).voltage_mv, -6_500);
        assert!(Controller::new(ControllerConfig::OpenLoop {
            voltage_mv: -14_001
        })
        .is_err());
    }

    #[test]
    fn out_of_range_gains_are_refused() {
        let bad = [
            ControllerConfig::Pid {
                kp_uv_per_mm_s: -5,
                ti_us: 0,
                td_us: 0,
            },
            ControllerConfig::Pid {
                kp_uv_per_mm_s: i32::MAX,
                ti_us: 0,
                td_us: 0,
            },
            ControllerConfig::PiAntiWindup {
                kp_uv_per_mm_s: 200_000,
                ti_us: 1_000, // below Ts
                ka_ppm: 0,
            },
            ControllerConfig::StateFeedback {
                k_current_mv_per_a: 0,
                k_speed_uv_per_mm_s: 0,
                k_integral_uv_per_mm: 0, // no integral action
                l_current_ua_per_mm_s: 0,
                l_speed_ppm: 500_000,
            },
            ControllerConfig::StateFeedback {
                k_current_mv_per_a: 0,
                k_speed_uv_per_mm_s: 0,
                k_integral_uv_per_mm: 1_000_000,
                l_current_ua_per_mm_s: 0,
                l_speed_ppm: 2_500_000, // unstable observer
            },
        ];
        for cfg in bad {
            assert_eq!(Controller::new(cfg), Err(GainError::OutOfRange), "{cfg:?}");
        }
        for cfg in [
            crate::presets::PI_ANTI_WINDUP,
            crate::presets::ZIEGLER_NICHOLS_PID,
            crate::presets::STATE_FEEDBACK,
            crate::presets::OPEN_LOOP_SLOW,
        ] {
            assert!(Controller::new(cfg).is_ok(), "{cfg:?}");
        }
    }

    // ----- no gains from the wire overflow: the laws against i64 -----

    /// `saturate` in unbounded integers.
    fn wide_saturate(u_q12: i64) -> Output {
        let mv = (u_q12 + (1 << 11)) >> 12;
        let lim = U_MAX_MV as i64;
        Output {
            voltage_mv: mv.clamp(-lim, lim) as i16,
            saturated: mv > lim || mv < -lim,
        }
    }

    fn wide_coef(c: Coef) -> i64 {
        (c.raw as i64) << c.shl
    }

    fn clamp_wide(x: i64, limit: i32) -> i32 {
        x.clamp(-(limit as i64), limit as i64) as i32
    }

    /// One step of the same difference equations in `i64`, where nothing
    /// can overflow: only the laws' own saturations (of the `i16`
    /// differences, the clamped states, the output). The observer is the
    /// real one (its own sums are bounded by `Observer::new`, and the tests
    /// run with overflow checks).
    fn wide_step(law: &mut Law, reference_q4: i16, measured_q4: i16, direction: i8) -> Output {
        let e = sat_i16(reference_q4 as i32 - measured_q4 as i32);
        let w = |x: i16| x as i64;
        match law {
            Law::OpenLoop { voltage_mv } => Output {
                voltage_mv: if direction < 0 {
                    -*voltage_mv
                } else {
                    *voltage_mv
                },
                saturated: false,
            },
            Law::Pid(p) => {
                let de = sat_i16(e as i32 - p.e1 as i32);
                let d2e = sat_i16(e as i32 - 2 * p.e1 as i32 + p.e2 as i32);
                let du = 16 * (w(p.kp_q8) * w(de) + w(p.kd_q8) * w(d2e)) + wide_coef(p.ki) * w(e);
                let u_new = p.u_q12 as i64 + du;
                p.u_q12 = clamp_wide(u_new, U_MAX_Q12);
                p.e2 = p.e1;
                p.e1 = e;
                wide_saturate(u_new)
            }
            Law::PiAntiWindup(p) => {
                let de = sat_i16(e as i32 - p.e1 as i32);
                let inside = p.uc_q12 > -U_MAX_Q12 && p.uc_q12 < U_MAX_Q12;
                let du = if inside {
                    16 * w(p.kp_q8) * w(de) + wide_coef(p.ki) * w(e)
                } else {
                    let u_sat = clamp_sym_i32(p.uc_q12, U_MAX_Q12);
                    let excess_mv = sat_i16((p.uc_q12 - u_sat) >> 12);
                    16 * w(p.kp_sat_q8) * w(de) + wide_coef(p.ki_sat) * w(e)
                        - ((w(p.leak_q15) * w(excess_mv)) >> 3)
                };
                p.uc_q12 = clamp_wide(p.uc_q12 as i64 + du, STATE_LIMIT_Q12);
                p.e1 = e;
                wide_saturate(p.uc_q12 as i64)
            }
            Law::StateFeedback(s) => {
                let (i_ma, v_q4) = s.observer.estimate();
                let ev = sat_i16(reference_q4 as i32 - v_q4 as i32);
                let u = s.w_q12 as i64 - 4 * w(s.k_current_q10) * w(i_ma)
                    + 16 * w(s.k_speed_q8) * w(ev);
                let out = wide_saturate(u);
                let pushes_out = out.saturated && e != 0 && ((e > 0) == (out.voltage_mv > 0));
                if !pushes_out {
                    s.w_q12 = clamp_wide(s.w_q12 as i64 + w(s.k_int_q12) * w(e), STATE_LIMIT_Q12);
                }
                s.observer.update(out.voltage_mv, measured_q4);
                out
            }
        }
    }

    /// Drives `c` and the `i64` evaluation side by side: identical outputs
    /// and states every step, outputs within the supply.
    fn check_against_wide(mut c: Controller, inputs: &[(i16, i16, i8, u8)]) {
        let mut wide = *c.law();
        for &(r, y, dir, hold) in inputs {
            for _ in 0..hold {
                let out = c.step(r, y, dir);
                let exact = wide_step(&mut wide, r, y, dir);
                assert_eq!(out, exact, "r {r} y {y} {:?}", c.config());
                assert_eq!(c.law(), &wide, "r {r} y {y}");
                assert!(out.voltage_mv.unsigned_abs() <= U_MAX_MV as u16);
            }
        }
    }

    /// Speeds and references at the extremes: the estimator's ±i16::MAX,
    /// i16::MIN (a saturated difference), the cruise speeds, rest.
    fn extreme_speed() -> impl proptest::strategy::Strategy<Value = i16> {
        use proptest::prelude::*;
        prop_oneof![
            3 => prop::sample::select(&[
                i16::MAX, -i16::MAX, i16::MIN, 12_800, -12_800, 2_560, -2_560, 1, -1, 0
            ][..]),
            1 => any::<i16>(),
        ]
    }

    /// Segments `(reference, measured, direction, periods held)`: long
    /// saturations and sign flips.
    fn extreme_inputs(
    ) -> impl proptest::strategy::Strategy<Value = std::vec::Vec<(i16, i16, i8, u8)>> {
        use proptest::prelude::*;
        prop::collection::vec(
            (
                extreme_speed(),
                extreme_speed(),
                prop::sample::select(&[1i8, -1][..]),
                prop_oneof![1u8..=3, 1u8..=80],
            ),
            1..16,
        )
    }

    /// Any wire configuration: the full `i32`/`u32` ranges, mixed with the
    /// ranges around the acceptance limits so that many are accepted.
    fn any_config() -> impl proptest::strategy::Strategy<Value = ControllerConfig> {
        use proptest::prelude::*;
        let i32s = |lo: i32, hi: i32| {
            prop_oneof![
                6 => lo..=hi,
                1 => any::<i32>(),
                1 => prop::sample::select(&[i32::MIN, i32::MAX, 0, -1, 1][..]),
            ]
        };
        let u32s = |lo: u32, hi: u32| {
            prop_oneof![
                2 => lo..=hi,
                1 => any::<u32>(),
                1 => prop::sample::select(&[u32::MAX, 0, 1, 4_000][..]),
            ]
        };
        prop_oneof![
            any::<i16>().prop_map(|voltage_mv| ControllerConfig::OpenLoop { voltage_mv }),
            (
                i32s(0, 2_100_000),
                // T_I < Ts too: the PID's integral coefficient then needs
                // the `<< 8` format.
                prop_oneof![2 => 0u32..=4_000, 1 => u32s(0, 50_000)],
                u32s(0, 20_000)
            )
                .prop_map(|(kp_uv_per_mm_s, ti_us, td_us)| ControllerConfig::Pid {
                    kp_uv_per_mm_s,
                    ti_us,
                    td_us,
                }),
            (
                i32s(0, 2_100_000),
                u32s(3_000, 200_000),
                u32s(0, 100_000_000)
            )
                .prop_map(|(kp_uv_per_mm_s, ti_us, ka_ppm)| {
                    ControllerConfig::PiAntiWindup {
                        kp_uv_per_mm_s,
                        ti_us,
                        ka_ppm,
                    }
                }),
            (
                i32s(-33_000, 33_000),
                i32s(-2_100_000, 2_100_000),
                i32s(-33_000_000, 33_000_000),
                i32s(-16_500, 16_500),
                i32s(-10_000, 1_010_000),
            )
                .prop_map(|(kc, kv, ki, l1, l2)| ControllerConfig::StateFeedback {
                    k_current_mv_per_a: kc,
                    k_speed_uv_per_mm_s: kv,
                    k_integral_uv_per_mm: ki,
                    l_current_ua_per_mm_s: l1,
                    l_speed_ppm: l2,
                }),
        ]
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2_000))]

        /// Any configuration is refused, or its controller, driven at the
        /// extremes, never overflows (overflow checks are on in tests),
        /// stays within the supply and equals the law in `i64`.
        #[test]
        fn any_accepted_gains_are_exact_and_within_the_supply(
            cfg in any_config(),
            inputs in extreme_inputs(),
        ) {
            if let Ok(c) = Controller::new(cfg) {
                check_against_wide(c, &inputs);
            }
        }
    }

    #[test]
    fn presets_are_exact_at_the_extremes() {
        let flips: std::vec::Vec<(i16, i16, i8, u8)> = [
            (12_800, -i16::MAX, 1, 60),
            (-12_800, i16::MAX, -1, 60),
            (12_800, -i16::MAX, 1, 1),
            (-12_800, i16::MAX, -1, 1),
            (0, i16::MIN, 1, 5),
            (12_800, 12_000, 1, 100),
        ]
        .into_iter()
        .cycle()
        .take(40)
        .collect();
        for cfg in [
            crate::presets::PI_ANTI_WINDUP,
            crate::presets::ZIEGLER_NICHOLS_PID,
            crate::presets::STATE_FEEDBACK,
            crate::presets::OPEN_LOOP_SLOW,
        ] {
            check_against_wide(Controller::new(cfg).unwrap(), &flips);
        }
    }

    #[test]
    fn reviewers_high_gain_pid_saturates_instead_of_wrapping() {
        // K_P = 1 kV/(m/s), T_I = 1 ms: K_P·Ts/T_I·e reaches 2^37 in Q12 at
        // the largest error. Before: `<< 8` wrapped, the sum panicked (or
        // flipped sign in release). Now it saturates towards the error.
        // From the second period of each segment on (the first may be
        // dominated by K_P·Δe), the output sits on the rail of the error.
        let segments = [
            (12_800, -i16::MAX),
            (-12_800, i16::MAX),
            (2_560, 0),
            (-2_560, 0),
        ];
        let mut c = pid(1_000_000, 1_000, 0);
        for (r, y) in segments.repeat(3) {
            c.step(r, y, 1);
            for _ in 0..20 {
                let out = c.step(r, y, 1);
                assert!(out.saturated);
                assert_eq!(
                    out.voltage_mv,
                    U_MAX_MV * (r as i32 - y as i32).signum() as i16
                );
            }
        }
        let flips: std::vec::Vec<_> = segments.iter().map(|&(r, y)| (r, y, 1, 7)).collect();
        check_against_wide(pid(1_000_000, 1_000, 0), &flips.repeat(10));
        // K_P = 2 kV/(m/s), T_I = Ts/8: K_P·Ts/T_I·e clamps already in its
        // `<< 8` (2^36 at the largest error).
        let c = pid(2_000_000, 500, 0);
        assert_eq!(
            c.law,
            Law::Pid(Pid {
                ki: Coef {
                    raw: 16_000,
                    shl: 8
                },
                ..match c.law {
                    Law::Pid(p) => p,
                    _ => unreachable!(),
                }
            })
        );
        check_against_wide(c, &flips.repeat(10));
        // The accepted edge of the PID's proportional + derivative range,
        // K_P(1 + T_D/Ts) = 3 kV/(m/s) in Q8: 32,000 + 17,152 = 3·2^14.
        let edge = pid(2_000_000, 1_000, 2_144);
        let Law::Pid(p) = edge.law() else {
            unreachable!()
        };
        assert_eq!(p.kp_q8 as i32 + p.kd_q8 as i32, Q8_SUM_MAX / E_MAX);
        let flips = [(i16::MAX, i16::MIN, 1, 3), (i16::MIN, i16::MAX, 1, 3)];
        check_against_wide(edge, &flips.repeat(20));
    }

    /// The state-feedback preset with another observer current gain.
    fn state_feedback_with_l_current(l_current_ua_per_mm_s: i32) -> ControllerConfig {
        let ControllerConfig::StateFeedback {
            k_current_mv_per_a,
            k_speed_uv_per_mm_s,
            k_integral_uv_per_mm,
            l_speed_ppm,
            ..
        } = crate::presets::STATE_FEEDBACK
        else {
            unreachable!()
        };
        ControllerConfig::StateFeedback {
            k_current_mv_per_a,
            k_speed_uv_per_mm_s,
            k_integral_uv_per_mm,
            l_current_ua_per_mm_s,
            l_speed_ppm,
        }
    }

    #[test]
    fn gains_whose_steps_could_overflow_are_refused() {
        // Accepted before, overflowing at extreme inputs: K_P·Δe + K_P·T_D/Ts·Δ²e
        // beyond i32 (one Q8 unit over the edge), and an observer current
        // row whose four products exceed i32.
        for cfg in [
            ControllerConfig::Pid {
                kp_uv_per_mm_s: 2_000_000,
                ti_us: 1_000,
                td_us: 2_145,
            },
            ControllerConfig::Pid {
                kp_uv_per_mm_s: 2_000_000,
                ti_us: 0,
                td_us: 4_000,
            },
            state_feedback_with_l_current(14_976),
            state_feedback_with_l_current(-15_542),
        ] {
            assert_eq!(Controller::new(cfg), Err(GainError::OutOfRange), "{cfg:?}");
        }
        for l in [14_975, -15_541] {
            let c = Controller::new(state_feedback_with_l_current(l)).unwrap();
            let flips = [(i16::MAX, i16::MIN, 1, 40), (i16::MIN, i16::MAX, 1, 40)];
            check_against_wide(c, &flips.repeat(5));
        }
    }

    #[test]
    fn extreme_integral_times_do_not_overflow_the_conversion() {
        // 125·T_I·(1 + K_a) reached 2^71: an i64 overflow in `new`.
        let c = Controller::new(ControllerConfig::PiAntiWindup {
            kp_uv_per_mm_s: 2_000_000,
            ti_us: u32::MAX,
            ka_ppm: u32::MAX,
        })
        .unwrap();
        let Law::PiAntiWindup(p) = c.law() else {
            unreachable!()
        };
        // K_P·Ts/(T_I(1 + K_a)) and Ts·K_a/((1 + K_a)T_I) round to 0,
        // K_P/(1 + K_a) = 0.47 mV/(mm/s) = 7.4 in Q8.
        assert_eq!((p.ki_sat, p.leak_q15, p.kp_sat_q8), (Coef::default(), 0, 7));
    }
}
