//! Exact zero-order-hold discretisation of the linear part of the plant.
//!
//! Between two events (zero crossings, end stops) the plant is linear in the
//! state `[i_a, v, x]` with the armature voltage `u` and the non-viscous force
//! `F` (Coulomb, gravity) held constant over the sub-step:
//!
//! ```text
//! di/dt = -(R/L)·i - (K_e/(L·r))·v + u/L          (eq. 1, 3)
//! dv/dt = (K_t/(r·M))·i - (K_f/M)·v + F/M          (eq. 8, 16)
//! dx/dt = v
//! ```
//!
//! so one sub-step is `X' = Φ·X + Γ·[u, F]` with `[Φ Γ] = expm(h·[A B; 0 0])`,
//! exact for any step length. That is cheaper and more accurate than RK4 and
//! cannot go unstable; the nonlinear friction is re-evaluated every sub-step.

use crate::params::PlantParams;

/// One sub-step's transition for the three linear regimes the plant can be in.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Disc {
    pub h_s: f64,
    /// Moving, bridge driving: rows i, v, x; columns i, v, x, u, F.
    pub full: [[f64; 5]; 3],
    /// Sledge stuck (v = 0): i' = e_el·i + (1 - e_el)·u/R.
    pub e_el: f64,
    /// Bridge open, i = 0: v' = v∞ + (v - v∞)·e_m, with v∞ = F/K_f.
    pub e_m: f64,
}

impl Disc {
    /// Moving with the bridge driving: (i, v, x) after `h_s` from the state
    /// `s` = [i, v, x, u, F].
    #[inline]
    pub fn moving(&self, s: &[f64; 5]) -> (f64, f64, f64) {
        let row =
            |r: &[f64; 5]| r[0] * s[0] + r[1] * s[1] + r[2] * s[2] + r[3] * s[3] + r[4] * s[4];
        (row(&self.full[0]), row(&self.full[1]), row(&self.full[2]))
    }
}

/// Continuous-time coefficients for a given total mass.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Coeffs {
    pub r_over_l: f64,
    pub ke_over_lr: f64,
    pub inv_l: f64,
    pub kt_over_rm: f64,
    pub kf_over_m: f64,
    pub inv_m: f64,
    pub inv_r: f64,
}

impl Coeffs {
    pub fn new(p: &PlantParams, mass_kg: f64) -> Self {
        Self {
            r_over_l: p.r_a_ohm / p.l_a_h,
            ke_over_lr: p.k_e_v_s_per_rad / (p.l_a_h * p.r_m_m),
            inv_l: 1.0 / p.l_a_h,
            kt_over_rm: p.k_t_nm_per_a / (p.r_m_m * mass_kg),
            kf_over_m: p.k_viscous_n_per_m_s / mass_kg,
            inv_m: 1.0 / mass_kg,
            inv_r: 1.0 / p.r_a_ohm,
        }
    }

    pub fn disc(&self, h_s: f64) -> Disc {
        let mut a = [[0.0; 5]; 5];
        a[0][0] = -self.r_over_l;
        a[0][1] = -self.ke_over_lr;
        a[0][3] = self.inv_l;
        a[1][0] = self.kt_over_rm;
        a[1][1] = -self.kf_over_m;
        a[1][4] = self.inv_m;
        a[2][1] = 1.0;
        for row in a.iter_mut() {
            for c in row.iter_mut() {
                *c *= h_s;
            }
        }
        let e = expm5(&a);
        Disc {
            h_s,
            full: [e[0], e[1], e[2]],
            e_el: (-self.r_over_l * h_s).exp(),
            e_m: (-self.kf_over_m * h_s).exp(),
        }
    }
}

type M5 = [[f64; 5]; 5];

fn mul5(a: &M5, b: &M5) -> M5 {
    let mut c = [[0.0; 5]; 5];
    for i in 0..5 {
        for k in 0..5 {
            let aik = a[i][k];
            if aik == 0.0 {
                continue;
            }
            for j in 0..5 {
                c[i][j] += aik * b[k][j];
            }
        }
    }
    c
}

/// Matrix exponential by scaling and squaring with a Taylor series: the
/// scaled norm is kept below 0.5, where 16 terms are exact to machine precision.
fn expm5(a: &M5) -> M5 {
    let norm = a
        .iter()
        .map(|r| r.iter().map(|v| v.abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let mut squarings = 0u32;
    let mut scale = 1.0;
    while norm * scale > 0.5 && squarings < 60 {
        scale *= 0.5;
        squarings += 1;
    }
    let mut s = [[0.0; 5]; 5];
    for (i, row) in s.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][j] * scale;
        }
    }
    let mut result = [[0.0; 5]; 5];
    let mut term = [[0.0; 5]; 5];
    for i in 0..5 {
        result[i][i] = 1.0;
        term[i][i] = 1.0;
    }
    for k in 1..=16 {
        term = mul5(&term, &s);
        let inv_k = 1.0 / k as f64;
        for row in term.iter_mut() {
            for v in row.iter_mut() {
                *v *= inv_k;
            }
        }
        for i in 0..5 {
            for j in 0..5 {
                result[i][j] += term[i][j];
            }
        }
    }
    for _ in 0..squarings {
        result = mul5(&result, &result);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn electrical_row_matches_the_closed_form_with_the_rotor_held() {
        // With v = 0 held (huge mass), i(h) = u/R·(1 - e^{-hR/L}).
        let p = PlantParams::default();
        let c = Coeffs::new(&p, 1e12);
        let h = 1e-3;
        let d = c.disc(h);
        let u = 10.0;
        let i = d.full[0][3] * u;
        let expect = u / p.r_a_ohm * (1.0 - (-h * p.r_a_ohm / p.l_a_h).exp());
        assert!((i - expect).abs() < 1e-9 * expect.abs(), "{i} vs {expect}");
        assert!((d.e_el - (-h * p.r_a_ohm / p.l_a_h).exp()).abs() < 1e-15);
    }

    #[test]
    fn steps_compose() {
        // Φ(2h) = Φ(h)², a property of the exponential, not of the numbers.
        let p = PlantParams::default();
        let c = Coeffs::new(&p, p.m_total_kg);
        let d1 = c.disc(50e-6);
        let d2 = c.disc(100e-6);
        let x0 = [0.3, 0.5, 0.01];
        let w = [12.0, -2.98];
        let step = |d: &Disc, x: [f64; 3]| {
            let mut y = [0.0; 3];
            for (r, yr) in y.iter_mut().enumerate() {
                *yr = d.full[r][0] * x[0]
                    + d.full[r][1] * x[1]
                    + d.full[r][2] * x[2]
                    + d.full[r][3] * w[0]
                    + d.full[r][4] * w[1];
            }
            y
        };
        let a = step(&d1, step(&d1, x0));
        let b = step(&d2, x0);
        for k in 0..3 {
            assert!((a[k] - b[k]).abs() < 1e-12, "{a:?} vs {b:?}");
        }
    }
}
