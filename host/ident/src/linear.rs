//! The sampled, delayed loop the controllers see: the linear model of
//! `sledge_core::model::linear` (eq. 9, viscous friction in the matrix,
//! Coulomb friction left to the integral action) for any [`Plant`],
//! discretised over one control period with the two delays of the real
//! loop:
//!
//! * **compute delay** `d`: the core's outputs for period k reach the
//!   bridge `d` after the sample (`sledge_core::io::OUTPUT_DELAY_US`,
//!   300 µs as the MSP430 image does it; the virtual device holds the old
//!   outputs as long);
//! * **measurement lag**: the M/T estimator reports the mean speed over the
//!   last period (its window's centre is ≈ Ts/2 old), not the speed at the
//!   sample.
//!
//! Discrete state `[i_a (A), v (m/s), m (m/s), u(k−1) (V)]`, where `m(k)` is
//! the mean speed over period k−1 (what the controller measures) and
//! `u(k−1)` the voltage still on the bridge during the compute delay.

use nalgebra::{DMatrix, DVector};

use crate::params::Plant;

/// Control period, s (`sledge_core::model::TS_S`).
pub const TS_S: f64 = sledge_core::model::TS_S;
/// Default compute delay, s (the image's, and the virtual device's).
pub const COMPUTE_DELAY_S: f64 = sledge_core::io::OUTPUT_DELAY_US as f64 * 1e-6;

/// Continuous model, state `[i, v]`, input `u`: (A, B).
pub fn continuous(p: &Plant) -> (DMatrix<f64>, DVector<f64>) {
    let a = DMatrix::from_row_slice(
        2,
        2,
        &[
            -p.r_a_ohm / p.l_a_h,
            -p.k_e_v_s_per_rad / (p.l_a_h * p.r_m_m),
            p.k_t_nm_per_a / (p.r_m_m * p.m_total_kg),
            -p.k_viscous_n_per_m_s / p.m_total_kg,
        ],
    );
    let b = DVector::from_column_slice(&[1.0 / p.l_a_h, 0.0]);
    (a, b)
}

/// Zero-order hold over `h` of the model extended by `q' = v/Ts` (the
/// running mean of the speed over the period): (Φ 3×3, Γ 3).
fn zoh_with_mean(p: &Plant, h: f64, ts: f64) -> (DMatrix<f64>, DVector<f64>) {
    let (a, b) = continuous(p);
    let mut m = DMatrix::<f64>::zeros(4, 4);
    m.view_mut((0, 0), (2, 2)).copy_from(&a);
    m[(2, 1)] = 1.0 / ts;
    m[(0, 3)] = b[0];
    m[(1, 3)] = b[1];
    let e = (m * h).exp();
    (
        e.view((0, 0), (3, 3)).into_owned(),
        e.view((0, 3), (3, 1)).column(0).into_owned(),
    )
}

/// Plain ZOH discretisation of (A, B) over `h`: (Φ 2×2, Γ 2), as the
/// firmware's observer has it (`sledge_core::model::linear::discretise`).
pub fn zoh(p: &Plant, h: f64) -> (DMatrix<f64>, DVector<f64>) {
    let (a, b) = continuous(p);
    let mut m = DMatrix::<f64>::zeros(3, 3);
    m.view_mut((0, 0), (2, 2)).copy_from(&a);
    m[(0, 2)] = b[0];
    m[(1, 2)] = b[1];
    let e = (m * h).exp();
    (
        e.view((0, 0), (2, 2)).into_owned(),
        e.view((0, 2), (2, 1)).column(0).into_owned(),
    )
}

/// The sampled plant with its delays: `X(k+1) = A X(k) + B u(k)`,
/// `y(k) = C X(k)`, state `[i, v, m, u_prev]`.
#[derive(Debug, Clone)]
pub struct SampledPlant {
    pub a: DMatrix<f64>,
    pub b: DVector<f64>,
    /// Row picking what the controller measures.
    pub c: DVector<f64>,
    pub ts_s: f64,
}

/// What the controller's speed input is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Measurement {
    /// The M/T mean over the last period (the firmware's estimator).
    MeanOverPeriod,
    /// The speed at the sample instant (an ideal sensor).
    Instant,
}

impl SampledPlant {
    pub fn new(p: &Plant, ts_s: f64, delay_s: f64, measurement: Measurement) -> Self {
        let d = delay_s.clamp(0.0, ts_s);
        let (phi1, g1) = zoh_with_mean(p, d, ts_s);
        let (phi2, g2) = zoh_with_mean(p, ts_s - d, ts_s);
        let phi = &phi2 * &phi1;
        let g_prev = &phi2 * &g1;
        let mut a = DMatrix::<f64>::zeros(4, 4);
        // Only [i, v] of the sampled state drive the next one: the mean
        // restarts at 0 each period.
        for r in 0..3 {
            for c in 0..2 {
                a[(r, c)] = phi[(r, c)];
            }
            a[(r, 3)] = g_prev[r];
        }
        let mut b = DVector::<f64>::zeros(4);
        for r in 0..3 {
            b[r] = g2[r];
        }
        b[3] = 1.0;
        let mut c = DVector::<f64>::zeros(4);
        match measurement {
            Measurement::MeanOverPeriod => c[2] = 1.0,
            Measurement::Instant => c[1] = 1.0,
        }
        Self { a, b, c, ts_s }
    }

    /// Steady-state speed per volt of the sampled model, (m/s)/V.
    pub fn dc_gain(&self) -> f64 {
        let n = self.a.nrows();
        let m = DMatrix::<f64>::identity(n, n) - &self.a;
        match m.lu().solve(&self.b) {
            Some(x) => self.c.dot(&x),
            None => f64::NAN,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sledge_core::model;

    #[test]
    fn zoh_matches_the_core_discretisation() {
        let (phi, gamma) = zoh(&Plant::nominal(), TS_S);
        let (cphi, cgamma) = model::linear::discretise(TS_S);
        for r in 0..2 {
            for c in 0..2 {
                assert!((phi[(r, c)] - cphi[r][c]).abs() < 1e-9 * cphi[r][c].abs().max(1.0));
            }
            assert!((gamma[r] - cgamma[r]).abs() < 1e-9 * cgamma[r].abs().max(1e-3));
        }
    }

    #[test]
    fn delays_do_not_change_the_steady_state() {
        let p = Plant::nominal();
        let k = model::linear::force_per_volt_n() / model::linear::drag_n_per_m_s();
        for (d, meas) in [
            (0.0, Measurement::Instant),
            (COMPUTE_DELAY_S, Measurement::MeanOverPeriod),
            (TS_S, Measurement::MeanOverPeriod),
        ] {
            let g = SampledPlant::new(&p, TS_S, d, meas).dc_gain();
            assert!((g - k).abs() < 1e-9 * k, "{d} {g} {k}");
        }
    }

    /// A unit step from rest through the sampled model against fine
    /// integration of the continuous model with the delay and the mean.
    #[test]
    fn sampled_model_matches_fine_integration() {
        let p = Plant::nominal();
        let s = SampledPlant::new(&p, TS_S, COMPUTE_DELAY_S, Measurement::MeanOverPeriod);
        let (a, b) = continuous(&p);
        let mut x = DVector::<f64>::zeros(4);
        let (mut i, mut v) = (0.0, 0.0);
        let n = 40_000;
        let h = TS_S / n as f64;
        let mut u_prev = 0.0;
        for k in 0..10 {
            let u = if k >= 1 { 1.0 } else { 0.0 };
            x = &s.a * &x + &s.b * u;
            let mut mean = 0.0;
            for j in 0..n {
                let uu = if (j as f64 * h) < COMPUTE_DELAY_S {
                    u_prev
                } else {
                    u
                };
                let di = a[(0, 0)] * i + a[(0, 1)] * v + b[0] * uu;
                let dv = a[(1, 0)] * i + a[(1, 1)] * v;
                mean += (v + 0.5 * h * dv) * h / TS_S;
                i += h * di;
                v += h * dv;
            }
            u_prev = u;
            assert!((x[0] - i).abs() < 2e-5, "{k} i {} {i}", x[0]);
            assert!((x[1] - v).abs() < 2e-6, "{k} v {} {v}", x[1]);
            assert!((x[2] - mean).abs() < 2e-6, "{k} m {} {mean}", x[2]);
        }
    }
}
