//! The fits of the identification experiments (Sec. 4), as pure functions
//! of measured samples, each result with its standard uncertainty (from
//! the least-squares covariance, residual variance times `(XᵀX)⁻¹`, and
//! propagated through the formulas).

use nalgebra::{DMatrix, DVector};

/// A fitted value with its standard uncertainty.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    pub value: f64,
    pub sigma: f64,
}

impl Fit {
    pub fn new(value: f64, sigma: f64) -> Self {
        Self { value, sigma }
    }
}

/// Result of an ordinary least-squares fit `y ≈ X β`.
#[derive(Debug, Clone, PartialEq)]
pub struct Lsq {
    pub beta: Vec<f64>,
    pub sigma: Vec<f64>,
    /// Root-mean-square residual, unit of `y`.
    pub rms: f64,
    pub n: usize,
    pub residuals: Vec<f64>,
}

/// Why a fit has no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("{what}: {n} samples, need at least {need}")]
    TooFew {
        what: &'static str,
        n: usize,
        need: usize,
    },
    #[error("{what}: the samples do not determine the fit (singular)")]
    Singular { what: &'static str },
    #[error("{what}: {message}")]
    Implausible { what: &'static str, message: String },
}

/// Least squares with the uncertainty of each coefficient.
pub fn least_squares(rows: &[Vec<f64>], y: &[f64], what: &'static str) -> Result<Lsq, FitError> {
    let n = rows.len().min(y.len());
    let p = rows.first().map_or(0, |r| r.len());
    if n <= p || p == 0 {
        return Err(FitError::TooFew {
            what,
            n,
            need: p + 1,
        });
    }
    if rows
        .iter()
        .take(n)
        .any(|r| r.len() != p || r.iter().any(|v| !v.is_finite()))
        || y.iter().take(n).any(|v| !v.is_finite())
    {
        return Err(FitError::Implausible {
            what,
            message: "non-finite sample".into(),
        });
    }
    let x = DMatrix::from_fn(n, p, |r, c| rows[r][c]);
    let yv = DVector::from_fn(n, |r, _| y[r]);
    // Column scaling for the normal equations' conditioning.
    let scale: Vec<f64> = (0..p)
        .map(|c| {
            let m = x.column(c).amax();
            if m > 0.0 {
                1.0 / m
            } else {
                1.0
            }
        })
        .collect();
    let xs = DMatrix::from_fn(n, p, |r, c| x[(r, c)] * scale[c]);
    let xtx = xs.transpose() * &xs;
    let inv = xtx.try_inverse().ok_or(FitError::Singular { what })?;
    let bs = &inv * (xs.transpose() * &yv);
    if bs.iter().any(|v| !v.is_finite()) {
        return Err(FitError::Singular { what });
    }
    let res = &yv - &xs * &bs;
    let sse = res.norm_squared();
    let var = sse / (n - p) as f64;
    let beta: Vec<f64> = (0..p).map(|c| bs[c] * scale[c]).collect();
    let sigma: Vec<f64> = (0..p)
        .map(|c| (var * inv[(c, c)]).max(0.0).sqrt() * scale[c])
        .collect();
    Ok(Lsq {
        beta,
        sigma,
        rms: (sse / n as f64).sqrt(),
        n,
        residuals: res.iter().copied().collect(),
    })
}

/// Armature equation in steady state (eq. 1 with di/dt = 0):
/// `u = R_a·i + K_e·ω`, from samples `(u V, i A, ω rad/s)` at constant
/// speed. Returns (R_a Ω, K_e V·s/rad, fit).
pub fn motor(samples: &[(f64, f64, f64)]) -> Result<(Fit, Fit, Lsq), FitError> {
    let rows: Vec<Vec<f64>> = samples.iter().map(|&(_, i, w)| vec![i, w]).collect();
    let y: Vec<f64> = samples.iter().map(|&(u, _, _)| u).collect();
    let l = least_squares(&rows, &y, "motor (u = R_a i + K_e ω)")?;
    let (r, k) = (l.beta[0], l.beta[1]);
    if r <= 0.0 || k <= 0.0 {
        return Err(FitError::Implausible {
            what: "motor",
            message: format!("R_a = {r} Ω, K_e = {k} V·s/rad: not positive"),
        });
    }
    Ok((Fit::new(r, l.sigma[0]), Fit::new(k, l.sigma[1]), l))
}

/// First-order step response from speed samples one period apart under a
/// constant input: the exact discrete form `v(k+1) = α·v(k) + β` (which
/// the M/T means over each period obey too), `τ = −Ts/ln α`,
/// `v_∞ = β/(1 − α)`. Returns (τ s, v_∞, fit).
pub fn first_order_step(v: &[f64], ts_s: f64) -> Result<(Fit, Fit, Lsq), FitError> {
    if v.len() < 4 {
        return Err(FitError::TooFew {
            what: "step response",
            n: v.len(),
            need: 4,
        });
    }
    let rows: Vec<Vec<f64>> = v[..v.len() - 1].iter().map(|&x| vec![x, 1.0]).collect();
    let l = least_squares(&rows, &v[1..], "step response (v⁺ = αv + β)")?;
    let (a, b) = (l.beta[0], l.beta[1]);
    if !(0.0 < a && a < 1.0) {
        return Err(FitError::Implausible {
            what: "step response",
            message: format!("pole α = {a} outside (0, 1): not a first-order rise"),
        });
    }
    let tau = -ts_s / a.ln();
    // dτ/dα = Ts/(α ln²α).
    let tau_sigma = ts_s / (a * a.ln().powi(2)) * l.sigma[0];
    let v_inf = b / (1.0 - a);
    let cov_ab = 0.0; // conservative: the two sigmas added in quadrature
    let v_sigma =
        ((l.sigma[1] / (1.0 - a)).powi(2) + (b / (1.0 - a).powi(2) * l.sigma[0]).powi(2) + cov_ab)
            .sqrt();
    Ok((Fit::new(tau, tau_sigma), Fit::new(v_inf, v_sigma), l))
}

/// Eq. (14): `M_t = m_ex·τ/(τ_ex − τ)` from the time constants without and
/// with a known added mass.
pub fn mass_from_time_constants(tau: Fit, tau_ex: Fit, m_ex_kg: f64) -> Result<Fit, FitError> {
    let d = tau_ex.value - tau.value;
    if d <= 0.0 || m_ex_kg <= 0.0 {
        return Err(FitError::Implausible {
            what: "eq. 14",
            message: format!(
                "τ_ex = {} s is not above τ = {} s (added mass {m_ex_kg} kg)",
                tau_ex.value, tau.value
            ),
        });
    }
    let m = m_ex_kg * tau.value / d;
    let dm_dtau = m_ex_kg * tau_ex.value / (d * d);
    let dm_dtau_ex = -m_ex_kg * tau.value / (d * d);
    Ok(Fit::new(
        m,
        ((dm_dtau * tau.sigma).powi(2) + (dm_dtau_ex * tau_ex.sigma).powi(2)).sqrt(),
    ))
}

/// Force balance of the moving sledge (eq. 8 with eq. 16),
/// `M_t·a = (K_t/r_M)·i − K_f·v − F_c·sgn(v) + F_g`, from samples
/// `(v m/s, a m/s², i A)` with M_t known: fits K_t, K_f, F_c (and the
/// gravity force F_g when `with_gravity`, which needs both directions).
/// The §4.3.1 coast-down is the special case i = 0; with the bridge braking
/// (terminals shorted, as the firmware does at arrival) the measured current
/// carries the motor's share. The uncertainty of M_t is added by refitting
/// at M_t ± σ.
pub fn force_balance(
    samples: &[(f64, f64, f64)],
    mass: Fit,
    r_m_m: f64,
    with_gravity: bool,
) -> Result<ForceFit, FitError> {
    let fit_at = |m: f64| {
        let rows: Vec<Vec<f64>> = samples
            .iter()
            .map(|&(v, _, i)| {
                let mut r = vec![i / r_m_m, -v, -v.signum()];
                if with_gravity {
                    r.push(1.0);
                }
                r
            })
            .collect();
        let y: Vec<f64> = samples.iter().map(|&(_, a, _)| m * a).collect();
        least_squares(&rows, &y, "force balance (M a = K_t i/r − K_f v − F_c)")
    };
    let l = fit_at(mass.value)?;
    let hi = fit_at(mass.value + mass.sigma)?;
    let lo = fit_at((mass.value - mass.sigma).max(1e-6))?;
    let f = |k: usize| {
        let sys = 0.5 * (hi.beta[k] - lo.beta[k]).abs();
        Fit::new(l.beta[k], (l.sigma[k].powi(2) + sys * sys).sqrt())
    };
    Ok(ForceFit {
        k_t: f(0),
        k_viscous: f(1),
        f_coulomb: f(2),
        gravity: with_gravity.then(|| f(3)),
        fit: l,
    })
}

/// The force balance solved for the mass, with the motor force known from
/// the armature fit (K_t = K_e): `K_t·i/r = M·a + K_f·v + F_c·sgn(v) − F_g`
/// over `(v, a, i)` rows. What eq. (14) cannot give where only a light
/// added mass can be moved (a steep bench): returns (M_t, the fit with
/// `k_t` = the given one, its uncertainty from `k_t`'s).
pub fn force_balance_mass(
    samples: &[(f64, f64, f64)],
    k_t: Fit,
    r_m_m: f64,
    with_gravity: bool,
) -> Result<(Fit, ForceFit), FitError> {
    let fit_at = |k: f64| {
        let rows: Vec<Vec<f64>> = samples
            .iter()
            .map(|&(v, a, _)| {
                let mut r = vec![a, v, v.signum()];
                if with_gravity {
                    r.push(-1.0);
                }
                r
            })
            .collect();
        let y: Vec<f64> = samples.iter().map(|&(_, _, i)| k * i / r_m_m).collect();
        least_squares(
            &rows,
            &y,
            "force balance for M (K_t i/r = M a + K_f v + F_c − F_g)",
        )
    };
    let l = fit_at(k_t.value)?;
    let hi = fit_at(k_t.value + k_t.sigma)?;
    let lo = fit_at(k_t.value - k_t.sigma)?;
    let f = |k: usize| {
        let sys = 0.5 * (hi.beta[k] - lo.beta[k]).abs();
        Fit::new(l.beta[k], (l.sigma[k].powi(2) + sys * sys).sqrt())
    };
    let mass = f(0);
    Ok((
        mass,
        ForceFit {
            k_t,
            k_viscous: f(1),
            f_coulomb: f(2),
            gravity: with_gravity.then(|| f(3)),
            fit: l,
        },
    ))
}

/// What [`force_balance`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceFit {
    /// N·m/A.
    pub k_t: Fit,
    /// N/(m/s).
    pub k_viscous: Fit,
    /// N.
    pub f_coulomb: Fit,
    /// N, positive towards the last slot.
    pub gravity: Option<Fit>,
    pub fit: Lsq,
}

/// Eq. (15) at constant speed: `F_M = K_t·i/r_M = K_f·v + F_c`, from
/// `(v m/s, i A)` means of constant-speed runs in one direction: returns
/// (K_f, F_c) as slope and intercept.
pub fn constant_speed_friction(
    samples: &[(f64, f64)],
    k_t: f64,
    r_m_m: f64,
) -> Result<(Fit, Fit, Lsq), FitError> {
    let rows: Vec<Vec<f64>> = samples.iter().map(|&(v, _)| vec![v.abs(), 1.0]).collect();
    let y: Vec<f64> = samples
        .iter()
        .map(|&(v, i)| k_t * i / r_m_m * v.signum())
        .collect();
    let l = least_squares(&rows, &y, "eq. 15 (F_M = K_f v + F_c)")?;
    Ok((
        Fit::new(l.beta[0], l.sigma[0]),
        Fit::new(l.beta[1], l.sigma[1]),
        l,
    ))
}

/// Static friction from a slow ramp of the drive until the encoder moves:
/// the motor force `K_t·i/r_M` of the last sample at rest. The current at
/// rest is smoothed by the fit `i = u/R_a` over the ramp (the sensor is
/// noisy; a stuck motor has no EMF), evaluated at the break-away voltage;
/// the uncertainty is half the last step of the ramp plus that of the fit.
/// `samples`: `(u V, i A, moved)` in time order.
pub fn static_friction(
    samples: &[(f64, f64, bool)],
    k_t: f64,
    r_m_m: f64,
) -> Result<Fit, FitError> {
    let first_moving = samples
        .iter()
        .position(|s| s.2)
        .ok_or(FitError::Implausible {
            what: "break-away",
            message: "the sledge never moved during the ramp".into(),
        })?;
    let still = &samples[..first_moving];
    if still.len() < 3 {
        return Err(FitError::TooFew {
            what: "break-away",
            n: still.len(),
            need: 3,
        });
    }
    // i = g·u through the origin (g = 1/R_a) over the samples at rest.
    let rows: Vec<Vec<f64>> = still.iter().map(|s| vec![s.0]).collect();
    let y: Vec<f64> = still.iter().map(|s| s.1).collect();
    let l = least_squares(&rows, &y, "break-away (i = u/R_a at rest)")?;
    let last = still[still.len() - 1].0;
    let prev = if still.len() >= 2 {
        still[still.len() - 2].0
    } else {
        last
    };
    let g = Fit::new(l.beta[0], l.sigma[0]);
    let f = k_t / r_m_m * g.value * last;
    let step = 0.5 * (k_t / r_m_m * g.value * (last - prev)).abs();
    let fit_sigma = k_t / r_m_m * g.sigma * last.abs();
    Ok(Fit::new(
        f.abs(),
        (step * step + fit_sigma * fit_sigma).sqrt(),
    ))
}

/// Central-difference acceleration of a sampled speed, m/s² (one fewer
/// sample at each end): `a(k) = (v(k+1) − v(k−1))/(2Ts)`.
pub fn acceleration(v: &[f64], ts_s: f64) -> Vec<f64> {
    v.windows(3).map(|w| (w[2] - w[0]) / (2.0 * ts_s)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Deterministic pseudo-noise in [−1, 1].
    fn noise(k: usize) -> f64 {
        ((k as f64 * 12.9898).sin() * 43_758.545_3).fract() * 2.0 - 1.0
    }

    #[test]
    fn motor_fit_recovers_r_a_and_k_e_with_honest_uncertainty() {
        let (r, k) = (12.3, 0.0654);
        let samples: Vec<_> = (0..60)
            .map(|j| {
                let w = -110.0 + 220.0 * j as f64 / 59.0;
                let i = 0.3 * w.signum() + 0.0004 * w + 0.005 * noise(j);
                (r * i + k * w, i, w)
            })
            .collect();
        let (rf, kf, l) = motor(&samples).unwrap();
        assert!((rf.value - r).abs() < 4.0 * rf.sigma + 1e-9, "{rf:?}");
        assert!((kf.value - k).abs() < 4.0 * kf.sigma + 1e-9, "{kf:?}");
        assert!(rf.sigma > 0.0 && rf.sigma < 0.05 * r);
        assert!(l.rms < 1e-9, "u is exact given i: {}", l.rms);
        // Garbage: non-finite or too few samples are errors.
        assert!(motor(&samples[..2]).is_err());
        assert!(motor(&[(f64::NAN, 1.0, 1.0); 5]).is_err());
        assert!(motor(&[(1.0, 0.0, 0.0); 5]).is_err());
    }

    proptest! {
        /// Exact first-order responses: τ and v_∞ come back whatever the
        /// (physical) values, from any starting speed.
        #[test]
        fn step_fit_is_exact_on_first_order_data(tau in 0.02f64..0.5, v_inf in 0.05f64..2.0, v0 in 0.0f64..0.5) {
            let ts = 0.004;
            let a = (-ts / tau).exp();
            let mut v = vec![v0 * v_inf];
            for _ in 0..80 {
                let x = *v.last().unwrap();
                v.push(a * x + (1.0 - a) * v_inf);
            }
            let (t, vi, _) = first_order_step(&v, ts).unwrap();
            prop_assert!((t.value - tau).abs() < 1e-6 * tau);
            prop_assert!((vi.value - v_inf).abs() < 1e-6 * v_inf);
        }
    }

    #[test]
    fn step_fit_refuses_what_is_not_a_rise() {
        let ts = 0.004;
        assert!(first_order_step(&[1.0, 1.0], ts).is_err());
        let growing: Vec<f64> = (0..20).map(|k| 1.1f64.powi(k)).collect();
        assert!(matches!(
            first_order_step(&growing, ts),
            Err(FitError::Implausible { .. })
        ));
    }

    #[test]
    fn eq14_recovers_the_mass_and_propagates_the_uncertainty() {
        // τ ∝ mass: M = 0.6, m_ex = 0.2.
        let tau = Fit::new(0.12, 0.0);
        let tau_ex = Fit::new(0.16, 0.0);
        let m = mass_from_time_constants(tau, tau_ex, 0.2).unwrap();
        assert!((m.value - 0.6).abs() < 1e-12 && m.sigma == 0.0);
        let m =
            mass_from_time_constants(Fit::new(0.12, 0.001), Fit::new(0.16, 0.001), 0.2).unwrap();
        // ∂M/∂τ = 0.2·0.16/0.04² = 20, ∂M/∂τ_ex = −15: σ = 0.001·25.
        assert!((m.sigma - 0.025).abs() < 1e-12, "{m:?}");
        assert!(mass_from_time_constants(tau_ex, tau, 0.2).is_err());
    }

    #[test]
    fn force_balance_recovers_k_t_friction_and_gravity() {
        let (m, kt, r, kf, fc, fg) = (0.7, 0.066, 0.0091, 1.6, 2.5, -1.2);
        let samples: Vec<_> = (0..200)
            .map(|j| {
                let v = if j % 2 == 0 { 1.0 } else { -1.0 } * (0.05 + 0.9 * (j as f64 / 199.0));
                let i = 0.6 * noise(j + 7);
                let a = (kt * i / r - kf * v - fc * v.signum() + fg) / m;
                (v, a, i)
            })
            .collect();
        let f = force_balance(&samples, Fit::new(m, 0.0), r, true).unwrap();
        assert!((f.k_t.value - kt).abs() < 1e-9);
        assert!((f.k_viscous.value - kf).abs() < 1e-9);
        assert!((f.f_coulomb.value - fc).abs() < 1e-9);
        assert!((f.gravity.unwrap().value - fg).abs() < 1e-9);
        // A mass uncertainty shows in every estimate's sigma.
        let f = force_balance(&samples, Fit::new(m, 0.07), r, true).unwrap();
        assert!(
            f.k_t.sigma > 0.05 * kt && f.k_t.sigma < 0.15 * kt,
            "{:?}",
            f.k_t
        );
    }

    #[test]
    fn eq15_gives_slope_and_intercept() {
        let (kt, r, kf, fc) = (0.059, 0.0091, 1.25, 2.98);
        let samples: Vec<_> = [0.2, 0.4, 0.6, -0.3, -0.8]
            .iter()
            .map(|&v: &f64| (v, (kf * v + fc * v.signum()) * r / kt))
            .collect();
        let (k, f, _) = constant_speed_friction(&samples, kt, r).unwrap();
        assert!((k.value - kf).abs() < 1e-9 && (f.value - fc).abs() < 1e-9);
    }

    #[test]
    fn break_away_is_the_force_of_the_last_sample_at_rest() {
        let (kt, r, ra, fs) = (0.059, 0.0091, 11.1, 4.6);
        let u_break = fs * ra * r / kt;
        let mut samples = Vec::new();
        let mut u = 0.0;
        let mut k = 0;
        while u < 14.0 {
            let i = u / ra + 0.002 * noise(k);
            samples.push((u, i, u > u_break));
            u += 0.035;
            k += 1;
        }
        let f = static_friction(&samples, kt, r).unwrap();
        let step_n = kt / r * 0.035 / ra;
        assert!((f.value - fs).abs() < step_n + 3.0 * f.sigma, "{f:?}");
        assert!(f.sigma < 0.02 * fs, "{f:?}");
        let never: Vec<_> = samples.iter().map(|&(u, i, _)| (u, i, false)).collect();
        assert!(static_friction(&never, kt, r).is_err());
    }

    #[test]
    fn acceleration_is_the_central_difference() {
        let v: Vec<f64> = (0..5).map(|k| 2.0 * k as f64 * 0.004).collect();
        let a = acceleration(&v, 0.004);
        assert_eq!(a.len(), 3);
        assert!(a.iter().all(|x| (x - 2.0).abs() < 1e-12));
    }
}
