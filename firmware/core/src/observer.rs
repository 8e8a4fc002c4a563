//! Full-order observer of `[i_a, speed]` from the measured speed (Sec. 6.2).
//!
//! Prediction form on the ZOH-discretised model of [`crate::model::linear`]:
//! `x̂(k+1) = Φ x̂(k) + Γ u(k) + L (y(k) − v̂(k))`. Fixed point:
//! î in mA and v̂ in Q4 speed units (`i16`), u in mV; Φ and Γ in Q15 of
//! those units (computed by the compiler from `model`), L_current in Q12 mA
//! per Q4 unit, L_speed in Q14.

use crate::fixed::{const_i16, dot4_plus, sat_shr15};
use crate::io::CONTROL_PERIOD_US;
use crate::model;

/// Q4 speed units per m/s.
const Q4_PER_M_S: f64 = 16_000.0;

const DISCRETE: ([[f64; 2]; 2], [f64; 2]) =
    model::linear::discretise(CONTROL_PERIOD_US as f64 * 1e-6);

/// Φ and Γ in the observer's units, Q15: `[φ11, φ12, γ1, φ21, φ22, γ2]`.
pub const PHI_GAMMA_Q15: [i16; 6] = {
    let (phi, gamma) = DISCRETE;
    let q = 32_768.0;
    [
        const_i16(phi[0][0] * q),
        // A per m/s → mA per Q4 unit
        const_i16(phi[0][1] * 1_000.0 / Q4_PER_M_S * q),
        // A per V → mA per mV
        const_i16(gamma[0] * q),
        // m/s per A → Q4 per mA
        const_i16(phi[1][0] * Q4_PER_M_S / 1_000.0 * q),
        const_i16(phi[1][1] * q),
        // m/s per V → Q4 per mV
        const_i16(gamma[1] * Q4_PER_M_S / 1_000.0 * q),
    ]
};

/// Whether a row of [`Observer::update`] (four 16×16 products and the
/// rounding half) fits `i32` with every operand at its `i16` extreme.
const fn row_fits(coefs: [i16; 4]) -> bool {
    let mut sum: i64 = 1 << 14;
    let mut k = 0;
    while k < 4 {
        sum += coefs[k].unsigned_abs() as i64 * (1 << 15);
        k += 1;
    }
    sum <= i32::MAX as i64
}

/// Observer state and gains.
///
/// The update is written as `x̂⁺ = (Φ − L C) x̂ + Γ u + L y`: the innovation
/// is folded into the matrix once, at configuration time, so each row is
/// four 16×16 products summed in Q15 and one shift (the step's cost is
/// dominated by the multiplies).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Observer {
    /// L on the current row, Q15 mA per Q4 unit.
    pub l_current_q15: i16,
    /// L on the speed row, Q15 (0 < L < 1).
    pub l_speed_q15: i16,
    /// φ12 − l1 and φ22 − l2, Q15.
    phi12_minus_l: i16,
    phi22_minus_l: i16,
    i_ma: i16,
    v_q4: i16,
}

impl Observer {
    /// From wire gains: µA per mm/s and ppm. `None` if out of range.
    pub fn new(l_current_ua_per_mm_s: i32, l_speed_ppm: i32) -> Option<Self> {
        // µA/(mm/s) → mA per Q4 unit: ·1e-3 / 16; Q15: ·32768/16000 = ·256/125.
        let l1 = (l_current_ua_per_mm_s as i64 * 256 + 62) / 125;
        let l2 = (l_speed_ppm as i64 * 32_768 + 500_000) / 1_000_000;
        // The speed-row gain must lie in (0, 1): Q15, and every sensible
        // design (deadbeat is ≈ φ22 ≈ 0.96) does.
        if l2 <= 0 || l2 >= 32_768 {
            return None;
        }
        let l1 = i16::try_from(l1).ok()?;
        let l2 = l2 as i16;
        let [p11, p12, g1, p21, p22, g2] = PHI_GAMMA_Q15;
        let phi12_minus_l = i16::try_from(p12 as i32 - l1 as i32).ok()?;
        let phi22_minus_l = i16::try_from(p22 as i32 - l2 as i32).ok()?;
        // Each row of `update` sums four products and the rounding half;
        // with every operand at its `i16` extreme that must fit `i32`. The
        // speed row always does (l2 < 1); the current row limits l1 to
        // −31,828..30,670 (Q15 mA per Q4 unit, ≈ ±15 mA per mm/s), 27× the
        // preset's.
        if !row_fits([p11, phi12_minus_l, g1, l1]) || !row_fits([p21, phi22_minus_l, g2, l2]) {
            return None;
        }
        Some(Observer {
            l_current_q15: l1,
            l_speed_q15: l2,
            phi12_minus_l,
            phi22_minus_l,
            i_ma: 0,
            v_q4: 0,
        })
    }

    pub fn reset(&mut self) {
        self.i_ma = 0;
        self.v_q4 = 0;
    }

    /// Current estimate `(î mA, v̂ Q4)` for this period.
    pub fn estimate(&self) -> (i16, i16) {
        (self.i_ma, self.v_q4)
    }

    /// Predicts the next period from the applied voltage and this period's
    /// measured speed. Eight 16×16 multiplies, two shifts. Cannot overflow
    /// for any operands: [`Observer::new`] bounds the gains.
    pub fn update(&mut self, u_mv: i16, y_q4: i16) {
        let [p11, _, g1, p21, _, g2] = PHI_GAMMA_Q15;
        let x = [self.i_ma, self.v_q4, u_mv, y_q4];
        // Each row with its rounding half, on the multiplier's accumulator.
        let i_next = dot4_plus(
            1 << 14,
            [p11, self.phi12_minus_l, g1, self.l_current_q15],
            x,
        );
        let v_next = dot4_plus(1 << 14, [p21, self.phi22_minus_l, g2, self.l_speed_q15], x);
        self.i_ma = sat_shr15(i_next);
        self.v_q4 = sat_shr15(v_next);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `update` with every operand at the `i16` extreme that drives
    /// the chosen row's sum furthest towards `sign` (overflow checks are
    /// on in tests: an overflow panics).
    fn worst_update(mut o: Observer, current_row: bool, sign: i32) -> Observer {
        let [p11, _, g1, p21, _, g2] = PHI_GAMMA_Q15;
        let coefs = if current_row {
            [p11, o.phi12_minus_l, g1, o.l_current_q15]
        } else {
            [p21, o.phi22_minus_l, g2, o.l_speed_q15]
        };
        let at = |c: i16| {
            if (c as i32) * sign >= 0 {
                i16::MAX
            } else {
                i16::MIN
            }
        };
        o.i_ma = at(coefs[0]);
        o.v_q4 = at(coefs[1]);
        o.update(at(coefs[2]), at(coefs[3]));
        o
    }

    proptest::proptest! {
        /// Any accepted gains: no operands make a row overflow.
        #[test]
        fn accepted_gains_never_overflow(
            l_current in proptest::prop_oneof![
                proptest::prelude::any::<i32>(),
                -16_000i32..16_000,
            ],
            l_speed in proptest::prop_oneof![
                proptest::prelude::any::<i32>(),
                1i32..1_000_000,
            ],
        ) {
            if let Some(o) = Observer::new(l_current, l_speed) {
                for row in [true, false] {
                    for sign in [1, -1] {
                        worst_update(o, row, sign);
                    }
                }
            }
        }
    }

    #[test]
    fn the_current_gain_bound_is_the_i32_row_limit() {
        // Q15 l1 = 30,669 and −31,827 are accepted; 30,671 and −31,829,
        // one µA per mm/s further, would sum past i32::MAX.
        for (ua, ok) in [
            (14_975, true),
            (14_976, false),
            (-15_541, true),
            (-15_542, false),
        ] {
            assert_eq!(Observer::new(ua, 983_382).is_some(), ok, "{ua}");
        }
        let o = worst_update(Observer::new(14_975, 983_382).unwrap(), true, 1);
        assert_eq!(o.i_ma, i16::MAX);
    }
}
