//! What the laws share: the supply and state limits, the fixed-point
//! formats of their gains and the saturating `16·a + coef·x` they are
//! evaluated with, and the output saturation. A leaf: it imports no other
//! law module, so the laws depend on it and never on each other.

use crate::fixed::{add_sat, clamp_sym_i32, mul_i16_i16, shl_sat};
use crate::model;

/// Supply limit of the H-bridge, mV.
pub const U_MAX_MV: i16 = crate::fixed::const_i16(model::SUPPLY_V * 1_000.0);
pub(super) const U_MAX_Q12: i32 = (U_MAX_MV as i32) << 12;
/// The integrator-like states are kept within ±4 × the supply so nothing can
/// overflow whatever the gains.
pub(super) const STATE_LIMIT_Q12: i32 = 4 * U_MAX_Q12;

/// Largest |error| a step sees, and |Δe|, |Δ²e|: all are `i16`.
pub(super) const E_MAX: i32 = 1 << 15;
/// Largest |Q8 sum| of 16×16 products `q8_plus_coef` takes: 3·2^29.
pub(super) const Q8_SUM_MAX: i32 = 3 << 29;
/// `q8_plus_coef` is exact below this magnitude and saturates, keeping
/// the sign, at or above it.
pub(super) const EXACT_BELOW_Q12: i32 = (1 << 30) - 16;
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
pub(super) fn uv_per_mm_s_to_q8(k: i64) -> Option<i16> {
    i16::try_from((k * 2 + k.signum() * 62) / 125).ok()
}

/// Converts `x` (already a real number scaled by `num/den`) to an `i16`.
/// `|x_num|` must stay below 2^62; `den` may be a saturated product
/// (`i64::MAX`): a true denominator that large makes the quotient round
/// to 0, which is what the saturated one gives.
pub(super) fn scaled_i16(x_num: i64, den: i64) -> Option<i16> {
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
    pub(super) fn from_q12(num: i64, den: i64) -> Option<Coef> {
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
pub(super) fn q8_plus_coef(a_q8: i32, coef: Coef, x: i16) -> i32 {
    let b = mul_i16_i16(coef.raw, x);
    match coef.shl {
        0 => add_sat(shl_sat::<4>(a_q8), b),
        4 => shl_sat::<4>(add_sat(a_q8, b)),
        _ => shl_sat::<4>(add_sat(a_q8, shl_sat::<4>(b))),
    }
}

/// Output of one control step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Output {
    /// Armature voltage after saturation, mV.
    pub voltage_mv: i16,
    /// The law asked for more than ±14 V.
    pub saturated: bool,
}

pub(super) fn saturate(u_q12: i32) -> Output {
    let mv = add_sat(u_q12, 1 << 11) >> 12;
    let lim = U_MAX_MV as i32;
    Output {
        voltage_mv: clamp_sym_i32(mv, lim) as i16,
        saturated: mv > lim || mv < -lim,
    }
}
