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

/// The armature current's rise after a voltage step from rest (eq. 1 with
/// the sledge still held by stiction, so no EMF): `i/u = g·(1 − e^{−t/τ})`
/// with `g = 1/R_a` and the electrical time constant `τ = L_a/R_a`, from
/// samples `(t s after the step, i/u A/V)` of one or more bursts, by
/// Gauss-Newton from `tau0_s`, `g0`. With `fit_g` both are fitted (a
/// voltage drop in the bridge or a gain error of the current sense then
/// moves `g`, not `τ`, but over a window shorter than τ the two are
/// strongly correlated); without, `g` stays `g0` (g = 1/R_a from the
/// armature fit: the same current sensor and commanded voltage, so the
/// same drop and gain) and only `τ` is fitted, about three times more
/// precisely. Returns (τ s, g A/V, fit of the last iteration).
pub fn rl_rise(
    samples: &[(f64, f64)],
    tau0_s: f64,
    g0: f64,
    fit_g: bool,
) -> Result<(Fit, Fit, Lsq), FitError> {
    const WHAT: &str = "current rise (i/u = g(1 − e^{−t/τ}))";
    let used: Vec<(f64, f64)> = samples.iter().copied().filter(|&(t, _)| t > 0.0).collect();
    if used.len() < 4 {
        return Err(FitError::TooFew {
            what: WHAT,
            n: used.len(),
            need: 4,
        });
    }
    if !(tau0_s > 0.0 && g0 > 0.0) {
        return Err(FitError::Implausible {
            what: WHAT,
            message: format!("start τ = {tau0_s} s, g = {g0} A/V: not positive"),
        });
    }
    if used.iter().map(|&(_, y)| y).sum::<f64>() <= 0.0 {
        return Err(FitError::Implausible {
            what: WHAT,
            message: "the current does not rise with the voltage (sense sign?)".into(),
        });
    }
    // In the rate θ = 1/τ the model is smooth for every θ > 0.
    let (mut g, mut theta) = (g0, 1.0 / tau0_s);
    let mut last = None;
    for _ in 0..50 {
        let rows: Vec<Vec<f64>> = used
            .iter()
            .map(|&(t, _)| {
                let e = (-t * theta).exp();
                if fit_g {
                    vec![g * t * e, 1.0 - e]
                } else {
                    vec![g * t * e]
                }
            })
            .collect();
        let r: Vec<f64> = used
            .iter()
            .map(|&(t, y)| y - g * (1.0 - (-t * theta).exp()))
            .collect();
        let l = least_squares(&rows, &r, WHAT)?;
        let dtheta = l.beta[0];
        let dg = if fit_g { l.beta[1] } else { 0.0 };
        // Damped: never more than halve or double the rate in one step.
        let dtheta = dtheta.clamp(-0.5 * theta, theta);
        g += dg;
        theta += dtheta;
        let done = dtheta.abs() <= 1e-10 * theta && dg.abs() <= 1e-10 * g.abs();
        last = Some(l);
        if done {
            break;
        }
    }
    let l = last.ok_or(FitError::Singular { what: WHAT })?;
    if !(g > 0.0 && theta > 0.0 && theta.is_finite()) {
        return Err(FitError::Implausible {
            what: WHAT,
            message: format!("g = {g} A/V, τ = {} s: not a rise", 1.0 / theta),
        });
    }
    let tau = 1.0 / theta;
    // dτ/dθ = −1/θ².
    let tau_sigma = l.sigma[0] / (theta * theta);
    let g_sigma = if fit_g { l.sigma[1] } else { 0.0 };
    Ok((Fit::new(tau, tau_sigma), Fit::new(g, g_sigma), l))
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

/// The free coast-down (Sec. 4.3.1): with the bridge off the motor adds no
/// force, so `M_t·a = −K_f·v − F_c·sgn(v) + F_g` ("deceleration against
/// speed") on the coasting sledge. Fitted on the encoder positions, not on
/// a differentiated speed: integrated twice from each stretch's first
/// sample `t₀`,
///
/// ```text
/// x(t) = x₀ + v₀·(t − t₀) − (K_f/M)·∫(x − x₀)dt + (F_g/M − sgn·F_c/M)·(t − t₀)²/2
/// ```
///
/// which is linear in the shared K_f/M, F_c/M (and F_g/M) and in each
/// stretch's x₀, v₀; the integral is the trapezoid over the measured
/// positions (the quantisation noise averages out in it). `stretches`:
/// `(t s, x m)` samples of each coast in time order; the direction of each
/// is that of its travel. M_t's uncertainty is propagated (K_f and F_c
/// scale with it). F_g needs stretches both ways (`with_gravity`).
pub fn coast_down(
    stretches: &[Vec<(f64, f64)>],
    mass: Fit,
    with_gravity: bool,
) -> Result<CoastFit, FitError> {
    const WHAT: &str = "free coast-down (M a = −K_f v − F_c)";
    let used: Vec<&Vec<(f64, f64)>> = stretches.iter().filter(|s| s.len() >= 8).collect();
    if used.is_empty() {
        return Err(FitError::TooFew {
            what: WHAT,
            n: stretches.iter().map(Vec::len).max().unwrap_or(0),
            need: 8,
        });
    }
    let shared = if with_gravity { 3 } else { 2 };
    let p = 2 * used.len() + shared;
    let mut rows = Vec::new();
    let mut y = Vec::new();
    let mut dirs = Vec::new();
    for (j, s) in used.iter().enumerate() {
        let (t0, x0) = s[0];
        let dir = (s[s.len() - 1].1 - x0).signum();
        dirs.push(dir);
        let mut integral = 0.0;
        for k in 0..s.len() {
            if k > 0 {
                let (ta, xa) = s[k - 1];
                let (tb, xb) = s[k];
                integral += 0.5 * ((xa - x0) + (xb - x0)) * (tb - ta);
            }
            let tau = s[k].0 - t0;
            let mut r = vec![0.0; p];
            r[2 * j] = 1.0;
            r[2 * j + 1] = tau;
            r[2 * used.len()] = -integral;
            r[2 * used.len() + 1] = -dir * 0.5 * tau * tau;
            if with_gravity {
                r[2 * used.len() + 2] = 0.5 * tau * tau;
            }
            rows.push(r);
            y.push(s[k].1);
        }
    }
    if with_gravity && !(dirs.contains(&1.0) && dirs.contains(&-1.0)) {
        return Err(FitError::Implausible {
            what: WHAT,
            message: "the gravity term needs coasts both ways".into(),
        });
    }
    let l = least_squares(&rows, &y, WHAT)?;
    let b = 2 * used.len();
    let scaled = |k: usize| {
        let (q, sq) = (l.beta[b + k], l.sigma[b + k]);
        Fit::new(
            q * mass.value,
            ((sq * mass.value).powi(2) + (q * mass.sigma).powi(2)).sqrt(),
        )
    };
    let (k_viscous, f_coulomb) = (scaled(0), scaled(1));
    if k_viscous.value <= 0.0 || f_coulomb.value <= 0.0 {
        return Err(FitError::Implausible {
            what: WHAT,
            message: format!(
                "K_f = {:.3} N·s/m, F_c = {:.3} N: not positive",
                k_viscous.value, f_coulomb.value
            ),
        });
    }
    let speeds = used
        .iter()
        .map(|s| {
            // The first and last two samples' mean speeds: the span covered.
            let v = |a: (f64, f64), b: (f64, f64)| ((b.1 - a.1) / (b.0 - a.0)).abs();
            let n = s.len();
            (v(s[0], s[2]), v(s[n - 3], s[n - 1]))
        })
        .fold((0.0f64, f64::INFINITY), |(hi, lo), (a, b)| {
            (hi.max(a), lo.min(b))
        });
    Ok(CoastFit {
        k_viscous,
        f_coulomb,
        gravity: with_gravity.then(|| scaled(2)),
        stretches: used.len(),
        speed_span_m_s: (speeds.1, speeds.0),
        fit: l,
    })
}

/// What [`coast_down`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct CoastFit {
    /// N/(m/s).
    pub k_viscous: Fit,
    /// N.
    pub f_coulomb: Fit,
    /// N, positive towards the last slot.
    pub gravity: Option<Fit>,
    /// Coasts used (each at least 8 samples).
    pub stretches: usize,
    /// Lowest and highest speed covered, m/s (from the positions).
    pub speed_span_m_s: (f64, f64),
    /// Residuals in m (positions).
    pub fit: Lsq,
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
    #[test]
    fn rl_rise_recovers_tau_and_gain_from_noisy_bursts() {
        use rand::SeedableRng;
        use rand_distr::{Distribution, Normal};
        let (r_a, l_a) = (12.0, 11.5e-3);
        let tau = l_a / r_a;
        let noise = Normal::new(0.0, 5e-3).unwrap();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let mut samples = Vec::new();
        for u in [14.0, -14.0, 14.0, -14.0] {
            for k in 0..16 {
                let t = 25e-6 + 50e-6 * f64::from(k);
                let i = u / r_a * (1.0 - (-t / tau).exp()) + noise.sample(&mut rng);
                samples.push((t, i / u));
            }
        }
        // Started 40 % off.
        let (t2, g, l) = rl_rise(&samples, 0.6 * tau, 1.0 / 11.1, true).unwrap();
        assert!((t2.value - tau).abs() < 3.0 * t2.sigma, "{t2:?} vs {tau}");
        assert!(t2.sigma < 0.03 * tau, "{t2:?}");
        assert!((g.value - 1.0 / r_a).abs() < 3.0 * g.sigma, "{g:?}");
        assert_eq!(l.n, 64);
        // With g known, τ alone: more precise.
        let (t1, g1, _) = rl_rise(&samples, 0.6 * tau, 1.0 / r_a, false).unwrap();
        assert_eq!(g1.value, 1.0 / r_a);
        assert!((t1.value - tau).abs() < 3.0 * t1.sigma, "{t1:?} vs {tau}");
        assert!(t1.sigma < 0.5 * t2.sigma, "{t1:?} {t2:?}");
        // Too few samples after the step; a start that is not a rise.
        assert!(matches!(
            rl_rise(&samples[..3], tau, 0.1, true),
            Err(FitError::TooFew { .. })
        ));
        assert!(rl_rise(&samples, -1.0, 0.1, true).is_err());
        let falling: Vec<(f64, f64)> = samples.iter().map(|&(t, y)| (t, -y)).collect();
        assert!(rl_rise(&falling, tau, 0.1, true).is_err());
        assert!(rl_rise(&falling, tau, 0.1, false).is_err());
    }

    use super::*;
    use proptest::prelude::*;

    /// Deterministic pseudo-noise in [−1, 1].
    fn noise(k: usize) -> f64 {
        ((k as f64 * 12.9898).sin() * 43_758.545_3).fract() * 2.0 - 1.0
    }

    /// Coasts of `M a = −K_f v − F_c sgn v + F_g` (exact solution), sampled
    /// at 250 Hz and quantised to the encoder's 57.2 µm counts.
    fn coasts(m: f64, k_f: f64, f_c: f64, f_g: f64, starts: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
        let count = 2.0 * std::f64::consts::PI * 9.1e-3 / 1000.0;
        starts
            .iter()
            .map(|&(x0, v0)| {
                let dir = v0.signum();
                let tau = m / k_f;
                let c = (f_c - dir * f_g) / k_f;
                let w0 = v0.abs();
                (0..)
                    .map(|k| f64::from(k) * 0.004 + 0.0013)
                    .map(|t: f64| {
                        let w = (w0 + c) * (-t / tau).exp() - c;
                        let d = tau * (w0 + c) * (1.0 - (-t / tau).exp()) - c * t;
                        (t + 1.0, ((x0 + dir * d) / count).floor() * count, w)
                    })
                    .take_while(|&(_, _, w)| w > 0.05)
                    .map(|(t, x, _)| (t, x))
                    .collect()
            })
            .collect()
    }

    #[test]
    fn coast_down_recovers_viscous_and_coulomb_friction_from_quantised_positions() {
        let (m, k_f, f_c) = (0.7125, 1.625, 2.384);
        let mass = Fit::new(m, 0.005 * m);
        let s = coasts(m, k_f, f_c, 0.0, &[(0.28, 0.97), (0.22, -0.97), (0.3, 0.9)]);
        let f = coast_down(&s, mass, false).unwrap();
        assert_eq!(f.stretches, 3);
        for (got, want) in [(f.k_viscous, k_f), (f.f_coulomb, f_c)] {
            assert!((got.value - want).abs() < 0.01 * want, "{got:?} vs {want}");
            assert!(
                (got.value - want).abs() < 4.0 * got.sigma,
                "{got:?} vs {want}"
            );
            // M_t's 0.5 % is in the uncertainty.
            assert!(got.sigma >= 0.005 * got.value, "{got:?}");
        }
        assert!(f.fit.rms < 30e-6, "{} m", f.fit.rms);
        assert!(
            f.speed_span_m_s.1 > 0.85 && f.speed_span_m_s.0 < 0.1,
            "{:?}",
            f.speed_span_m_s
        );
        // A tilted bench: the gravity term from coasts both ways.
        let s = coasts(m, k_f, f_c, -0.8, &[(0.28, 0.97), (0.22, -0.97)]);
        let f = coast_down(&s, mass, true).unwrap();
        let g = f.gravity.unwrap();
        assert!((g.value + 0.8).abs() < 0.03, "{g:?}");
        assert!(
            (f.f_coulomb.value - f_c).abs() < 0.02 * f_c,
            "{:?}",
            f.f_coulomb
        );
        // Without it, gravity is taken for friction: one way only it
        // cannot be told apart.
        assert!(coast_down(&s[..1], mass, true).is_err());
        // Too short; a coast that does not slow down.
        assert!(matches!(
            coast_down(&[s[0][..5].to_vec()], mass, false),
            Err(FitError::TooFew { .. })
        ));
        let steady: Vec<(f64, f64)> = (0..40)
            .map(|k| (f64::from(k) * 0.004, 0.4 * f64::from(k) * 0.004))
            .collect();
        assert!(coast_down(&[steady], mass, false).is_err());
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
