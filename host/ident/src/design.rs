//! Controller design on the sampled, delayed loop (Sec. 6.2): the PI with
//! anti-windup and the observer-based state feedback with integral action,
//! by pole placement on [`SampledPlant`] closed with the firmware's laws
//! exactly as `sledge_core::controller` runs them (inside the limits).
//!
//! # Method
//! Each closed loop is `X(k+1) = A_cl(g) X(k)` with the gains `g` entering
//! through one row vector (`u = F(g)·X`), so `det(zI − A_cl(g))` is affine
//! in `g`. Asking that it vanish at the target poles gives one real
//! equation per real pole and two per complex pair, linear in `g`: as many
//! targets as gains place them *exactly* on the full loop (delays, M/T
//! lag, the firmware observer's nominal model), and the remaining poles
//! fall where the physics puts them; [`Design::poles`] lists all of them,
//! computed from the gains after rounding to the wire's units.
//!
//! * PI (`K_P`, `K_I = K_P·Ts/T_I`): the dominant pair at ω_n, ζ.
//! * State feedback (`k_i`, `k_v`, `k_int`): a pair at ω_n, ζ and a third
//!   real pole, by default the one that makes the slowest remaining pole
//!   fastest ([`ThirdPole::Fastest`]; the shipped preset,
//!   `sledge_core::presets::STATE_FEEDBACK`, keeps the electrical pole
//!   `−R_a/L_a` on the undelayed model, [`ThirdPole::Electrical`]); the
//!   observer gain `L` first, placing `Φ − L·C` of the firmware's observer
//!   model (the compile-time nominal Φ, Γ) at the speed poles × 10
//!   (Sec. 6.2).
//!
//! On the delayed loop the shipped presets are marginal: PI (K_P = 230
//! V/(m/s), T_I = 34 ms) has a pair at 266 rad/s with ζ = 0.14 (gain
//! margin 2.8 dB, phase margin 19°), the state feedback (designed at
//! 150 rad/s without the delays) a pole at z = −0.84 (3.6 dB, 20°); the
//! nonlinear bench still passes with them. The defaults here (100 rad/s,
//! ζ = 0.9 for both) keep ≥ 8 dB and ≥ 40° (`design` prints them), but
//! they are too soft for the profile's braking on a heavier sledge:
//! `sledge-bench design` therefore searches targets and the root-locus
//! factors ([`Targets::pi_kp_factor`], [`Targets::sf_kv_factor`]) and
//! chooses by a closed-loop check with the bench's evaluator.
//!
//! Margins are those of the loop broken at the plant input (the bridge),
//! from its frequency response up to Nyquist.

pub use nalgebra::Complex;
use nalgebra::{DMatrix, DVector};
use sledge_core::controller::Controller;
use sledge_protocol::ControllerConfig;

use crate::linear::{self, Measurement, SampledPlant};
use crate::params::Plant;

/// Anti-windup slope K_a of the designs: the shipped preset's (10, found by
/// trial in the closed-loop bench, `sledge_core::presets`). Pole placement
/// says nothing about it: it acts only while saturated.
pub const KA_PPM: u32 = 10_000_000;

/// Design targets (continuous-time, mapped by z = e^{sTs}).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// PI dominant pair.
    pub pi_omega_n_rad_s: f64,
    pub pi_zeta: f64,
    /// State-feedback speed pair.
    pub sf_omega_n_rad_s: f64,
    pub sf_zeta: f64,
    /// Observer poles = speed pair × this (Sec. 6.2: "10 times faster").
    pub observer_speedup: f64,
    /// Root-locus step after the placement (Sec. 6.2: "the root locus
    /// method is used for further tuning of the P part"): the PI's K_P is
    /// multiplied by this at a fixed T_I (K_I scales with it).
    pub pi_kp_factor: f64,
    /// The same for the state feedback's speed gain k_v (k_i, k_int kept).
    pub sf_kv_factor: f64,
    /// How the state feedback's third gain is used.
    pub sf_third_pole: ThirdPole,
    /// Compute delay between sample and output, s.
    pub compute_delay_s: f64,
    pub measurement: Measurement,
}

impl Default for Targets {
    fn default() -> Self {
        Self {
            pi_omega_n_rad_s: 100.0,
            pi_zeta: 0.9,
            sf_omega_n_rad_s: 100.0,
            sf_zeta: 0.9,
            observer_speedup: 10.0,
            pi_kp_factor: 1.0,
            sf_kv_factor: 1.0,
            sf_third_pole: ThirdPole::Fastest,
            compute_delay_s: linear::COMPUTE_DELAY_S,
            measurement: Measurement::MeanOverPeriod,
        }
    }
}

/// The state feedback's third placed pole.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThirdPole {
    /// The real pole that makes the slowest other pole fastest.
    Fastest,
    /// The plant's electrical pole `−R_a/L_a` (the undelayed textbook
    /// design of `sledge_core::design`).
    Electrical,
}

/// Why no design came out.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum DesignError {
    #[error("{0}: the pole-placement equations are singular (the loop is not controllable by these gains)")]
    Singular(&'static str),
    #[error("{what}: the designed gains {gains} do not fit the firmware's ranges (it would answer GainsOutOfRange)")]
    OutOfRange { what: &'static str, gains: String },
    #[error("{what}: closed loop unstable with the rounded gains (largest |z| = {radius:.4})")]
    Unstable { what: &'static str, radius: f64 },
    #[error("bad target: {0}")]
    Target(String),
}

/// Stability margins of the loop broken at the plant input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margins {
    /// Smallest gain margin, dB (∞ if the phase never crosses −180°).
    pub gain_margin_db: f64,
    /// Frequency of that phase crossover, rad/s.
    pub phase_crossover_rad_s: f64,
    /// Smallest phase margin, degrees.
    pub phase_margin_deg: f64,
    /// Gain crossover frequency, rad/s.
    pub gain_crossover_rad_s: f64,
}

/// One designed controller.
#[derive(Debug, Clone)]
pub struct Design {
    pub config: ControllerConfig,
    /// Every closed-loop pole of the full loop with the wire gains.
    pub poles: Vec<Complex<f64>>,
    /// The poles that were placed (one of each conjugate pair), before the
    /// root-locus step.
    pub placed: Vec<Complex<f64>>,
    /// The root-locus step on the proportional gain after the placement
    /// (1 = none: the placed poles are poles of the loop).
    pub proportional_factor: f64,
    pub margins: Margins,
    /// The gains before rounding, SI units, named.
    pub gains_si: Vec<(&'static str, f64, &'static str)>,
}

/// The two designs for one plant.
#[derive(Debug, Clone)]
pub struct Designs {
    pub pi: Design,
    pub state_feedback: Design,
    /// Observer poles placed (eig(Φ − L C) of the firmware's model).
    pub observer_poles: Vec<Complex<f64>>,
}

/// z = e^{sTs} of a continuous pole.
pub fn z_of(s: Complex<f64>, ts: f64) -> Complex<f64> {
    (s * ts).exp()
}

fn pair(omega_n: f64, zeta: f64, ts: f64) -> Result<Complex<f64>, DesignError> {
    if !(omega_n.is_finite() && omega_n > 0.0 && (0.0..1.0).contains(&zeta)) {
        return Err(DesignError::Target(format!(
            "ω_n = {omega_n} rad/s, ζ = {zeta}: need ω_n > 0 and 0 ≤ ζ < 1"
        )));
    }
    if omega_n * ts > 2.5 {
        return Err(DesignError::Target(format!(
            "ω_n = {omega_n} rad/s is beyond what a {ts} s period can place (ω_n·Ts ≤ 2.5)"
        )));
    }
    Ok(z_of(
        Complex::new(-zeta * omega_n, omega_n * (1.0 - zeta * zeta).sqrt()),
        ts,
    ))
}

fn char_at(a: &DMatrix<f64>, z: Complex<f64>) -> Complex<f64> {
    let n = a.nrows();
    let m = DMatrix::<Complex<f64>>::from_fn(n, n, |r, c| {
        let id = if r == c { z } else { Complex::new(0.0, 0.0) };
        id - Complex::new(a[(r, c)], 0.0)
    });
    m.determinant()
}

/// Solves for gains `g` (as many as real equations the targets give) so
/// that `det(zI − build(g))` vanishes at every target; `build` must be
/// affine in `g` through a rank-one term (checked by the caller's pole
/// check). A target with a non-zero imaginary part stands for its pair.
pub fn place(
    n_gains: usize,
    targets: &[Complex<f64>],
    build: impl Fn(&[f64]) -> DMatrix<f64>,
    what: &'static str,
) -> Result<Vec<f64>, DesignError> {
    let mut rows: Vec<(Vec<f64>, f64)> = Vec::new();
    let zero = vec![0.0; n_gains];
    let a0 = build(&zero);
    for &z in targets {
        let f0 = char_at(&a0, z);
        let fj: Vec<Complex<f64>> = (0..n_gains)
            .map(|j| {
                let mut g = zero.clone();
                g[j] = 1.0;
                char_at(&build(&g), z) - f0
            })
            .collect();
        rows.push((fj.iter().map(|c| c.re).collect(), -f0.re));
        if z.im.abs() > 1e-12 {
            rows.push((fj.iter().map(|c| c.im).collect(), -f0.im));
        }
    }
    if rows.len() != n_gains {
        return Err(DesignError::Target(format!(
            "{what}: {} equations for {n_gains} gains",
            rows.len()
        )));
    }
    // Column scaling: the gains span many decades (mV/A to V/m).
    let m = DMatrix::from_fn(n_gains, n_gains, |r, c| rows[r].0[c]);
    let rhs = DVector::from_fn(n_gains, |r, _| rows[r].1);
    let scale: Vec<f64> = (0..n_gains)
        .map(|c| {
            let s = m.column(c).amax();
            if s > 0.0 {
                1.0 / s
            } else {
                1.0
            }
        })
        .collect();
    let ms = DMatrix::from_fn(n_gains, n_gains, |r, c| m[(r, c)] * scale[c]);
    let x = ms.lu().solve(&rhs).ok_or(DesignError::Singular(what))?;
    let g: Vec<f64> = (0..n_gains).map(|c| x[c] * scale[c]).collect();
    if g.iter().any(|v| !v.is_finite()) {
        return Err(DesignError::Singular(what));
    }
    Ok(g)
}

/// Eigenvalues of a real square matrix, sorted by decreasing magnitude.
pub fn eigenvalues(a: &DMatrix<f64>) -> Vec<Complex<f64>> {
    let mut v: Vec<Complex<f64>> = a.complex_eigenvalues().iter().copied().collect();
    v.sort_by(|x, y| y.norm().total_cmp(&x.norm()));
    v
}

/// A loop as the controller closes it: `X(k+1) = A_ol X + B_in u_in`,
/// `u_out = F X`, closed by `u_in = u_out`.
#[derive(Debug, Clone)]
pub struct Loop {
    pub a_ol: DMatrix<f64>,
    pub b_in: DVector<f64>,
    pub f: DVector<f64>,
}

impl Loop {
    pub fn closed(&self) -> DMatrix<f64> {
        &self.a_ol + &self.b_in * self.f.transpose()
    }

    /// Open-loop frequency response `L(e^{jωTs}) = −F (zI − A_ol)⁻¹ B_in`.
    pub fn open_loop(&self, omega: f64, ts: f64) -> Complex<f64> {
        let n = self.a_ol.nrows();
        let z = Complex::new(0.0, omega * ts).exp();
        let m = DMatrix::<Complex<f64>>::from_fn(n, n, |r, c| {
            let id = if r == c { z } else { Complex::new(0.0, 0.0) };
            id - Complex::new(self.a_ol[(r, c)], 0.0)
        });
        let b = DVector::<Complex<f64>>::from_fn(n, |r, _| Complex::new(self.b_in[r], 0.0));
        match m.lu().solve(&b) {
            Some(x) => -x
                .iter()
                .zip(self.f.iter())
                .map(|(xi, fi)| xi * *fi)
                .sum::<Complex<f64>>(),
            None => Complex::new(f64::INFINITY, 0.0),
        }
    }

    /// Gain and phase margins from a log-spaced sweep up to Nyquist.
    pub fn margins(&self, ts: f64) -> Margins {
        let n = 6_000;
        let w_lo: f64 = 0.05;
        let w_hi = std::f64::consts::PI / ts * 0.9999;
        let mut out = Margins {
            gain_margin_db: f64::INFINITY,
            phase_crossover_rad_s: f64::NAN,
            phase_margin_deg: f64::INFINITY,
            gain_crossover_rad_s: f64::NAN,
        };
        let mut prev: Option<(f64, f64, f64)> = None; // (ω, |L| dB, unwrapped phase deg)
        for k in 0..=n {
            let w = w_lo * (w_hi / w_lo).powf(k as f64 / n as f64);
            let l = self.open_loop(w, ts);
            let mag_db = 20.0 * l.norm().log10();
            let mut ph = l.arg().to_degrees();
            if let Some((_, _, p0)) = prev {
                while ph - p0 > 180.0 {
                    ph -= 360.0;
                }
                while ph - p0 < -180.0 {
                    ph += 360.0;
                }
            }
            if let Some((w0, m0, p0)) = prev {
                let lerp = |y0: f64, y1: f64, t: f64| y0 + (y1 - y0) * t;
                if (m0 > 0.0) != (mag_db > 0.0) {
                    let t = m0 / (m0 - mag_db);
                    let phase = lerp(p0, ph, t);
                    // Distance to the nearest −180° + k·360°.
                    let pm = (phase + 180.0).rem_euclid(360.0);
                    let pm = if pm > 180.0 { pm - 360.0 } else { pm };
                    if pm.abs() < out.phase_margin_deg.abs() {
                        out.phase_margin_deg = pm;
                        out.gain_crossover_rad_s = lerp(w0, w, t);
                    }
                }
                let k0 = ((p0 + 180.0) / 360.0).floor();
                let k1 = ((ph + 180.0) / 360.0).floor();
                if k0 != k1 {
                    let edge = k0.max(k1) * 360.0 - 180.0;
                    let t = (edge - p0) / (ph - p0);
                    let gm = -lerp(m0, mag_db, t);
                    if gm.abs() < out.gain_margin_db.abs() {
                        out.gain_margin_db = gm;
                        out.phase_crossover_rad_s = lerp(w0, w, t);
                    }
                }
            }
            prev = Some((w, mag_db, ph));
        }
        out
    }
}

/// The PI loop (inside the limits): `u(k) = u(k−1) + (K_P + K_I) e(k) −
/// K_P e(k−1)`. State `[X, u_c(k−1), y(k−1)]`; `u_c(k−1)` is the
/// controller's own previous output (in the closed loop the same as the
/// plant's delayed input).
pub fn pi_loop(s: &SampledPlant, kp: f64, ki: f64) -> Loop {
    let np = s.a.nrows();
    let n = np + 2;
    let (iu, iy) = (np, np + 1);
    let mut f = DVector::<f64>::zeros(n);
    // e = −y (reference 0).
    for c in 0..np {
        f[c] = -(kp + ki) * s.c[c];
    }
    f[iu] = 1.0;
    f[iy] = kp;
    let mut a = DMatrix::<f64>::zeros(n, n);
    a.view_mut((0, 0), (np, np)).copy_from(&s.a);
    for c in 0..n {
        a[(iu, c)] = f[c];
    }
    for c in 0..np {
        a[(iy, c)] = s.c[c];
    }
    let mut b = DVector::<f64>::zeros(n);
    b.rows_mut(0, np).copy_from(&s.b);
    Loop {
        a_ol: a,
        b_in: b,
        f,
    }
}

/// The state-feedback loop as `sledge_core::controller::StateFeedback`
/// runs it: `u = w − k_i·î − k_v·v̂` (reference 0), `w(k+1) = w(k) +
/// k_int·Ts·(r − y)`, observer `x̂(k+1) = Φ_o x̂ + Γ_o u + L (y − v̂)` with
/// the firmware's model (Φ_o, Γ_o). The integrator state is kept as
/// `w/k_int` so the gains enter through `F` only. State `[X, î, v̂, w/k_int]`.
pub fn sf_loop(
    s: &SampledPlant,
    obs: &(DMatrix<f64>, DVector<f64>),
    l: [f64; 2],
    k: [f64; 3],
) -> Loop {
    let (phi_o, gam_o) = obs;
    let np = s.a.nrows();
    let n = np + 3;
    let (ii, iv, iw) = (np, np + 1, np + 2);
    let mut f = DVector::<f64>::zeros(n);
    f[ii] = -k[0];
    f[iv] = -k[1];
    f[iw] = k[2];
    let mut a = DMatrix::<f64>::zeros(n, n);
    a.view_mut((0, 0), (np, np)).copy_from(&s.a);
    for (row, lr) in [(ii, l[0]), (iv, l[1])] {
        let r = row - np;
        a[(row, ii)] = phi_o[(r, 0)];
        a[(row, iv)] = phi_o[(r, 1)] - lr;
        for c in 0..np {
            a[(row, c)] += lr * s.c[c];
        }
        // The observer is fed the controller's output.
        for c in 0..n {
            a[(row, c)] += gam_o[r] * f[c];
        }
    }
    a[(iw, iw)] = 1.0;
    for c in 0..np {
        a[(iw, c)] = -s.ts_s * s.c[c];
    }
    let mut b = DVector::<f64>::zeros(n);
    b.rows_mut(0, np).copy_from(&s.b);
    Loop {
        a_ol: a,
        b_in: b,
        f,
    }
}

/// Largest pole magnitude.
pub fn spectral_radius(poles: &[Complex<f64>]) -> f64 {
    poles.iter().map(|p| p.norm()).fold(0.0, f64::max)
}

/// PI gains in SI units (V/(m/s), V/(m/s) per period) → the wire.
pub fn pi_wire(kp: f64, ki: f64) -> Option<ControllerConfig> {
    let kp_uv = (kp * 1e3).round();
    let ti_us = (kp * linear::TS_S / ki * 1e6).round();
    if !(0.0..=i32::MAX as f64).contains(&kp_uv) || !(0.0..=u32::MAX as f64).contains(&ti_us) {
        return None;
    }
    Some(ControllerConfig::PiAntiWindup {
        kp_uv_per_mm_s: kp_uv as i32,
        ti_us: ti_us as u32,
        ka_ppm: KA_PPM,
    })
}

/// Back from the wire: (K_P, K_I) in SI units.
pub fn pi_from_wire(c: &ControllerConfig) -> Option<(f64, f64)> {
    match *c {
        ControllerConfig::PiAntiWindup {
            kp_uv_per_mm_s,
            ti_us,
            ..
        } if ti_us > 0 => {
            let kp = f64::from(kp_uv_per_mm_s) * 1e-3;
            Some((kp, kp * linear::TS_S / (f64::from(ti_us) * 1e-6)))
        }
        _ => None,
    }
}

/// State-feedback gains in SI units → the wire (`sledge_core::design`'s
/// conversion): k_i V/A, k_v V/(m/s), k_int V/m, l1 A/(m/s), l2 1.
pub fn sf_wire(k: [f64; 3], l: [f64; 2]) -> Option<ControllerConfig> {
    let fit = |x: f64| {
        let r = x.round();
        (r.is_finite() && r >= i32::MIN as f64 && r <= i32::MAX as f64).then_some(r as i32)
    };
    Some(ControllerConfig::StateFeedback {
        k_current_mv_per_a: fit(k[0] * 1e3)?,
        k_speed_uv_per_mm_s: fit(k[1] * 1e3)?,
        k_integral_uv_per_mm: fit(k[2] * 1e3)?,
        l_current_ua_per_mm_s: fit(l[0] * 1e3)?,
        l_speed_ppm: fit(l[1] * 1e6)?,
    })
}

/// Back from the wire: ([k_i, k_v, k_int], [l1, l2]) in SI units.
pub fn sf_from_wire(c: &ControllerConfig) -> Option<([f64; 3], [f64; 2])> {
    match *c {
        ControllerConfig::StateFeedback {
            k_current_mv_per_a,
            k_speed_uv_per_mm_s,
            k_integral_uv_per_mm,
            l_current_ua_per_mm_s,
            l_speed_ppm,
        } => Some((
            [
                f64::from(k_current_mv_per_a) * 1e-3,
                f64::from(k_speed_uv_per_mm_s) * 1e-3,
                f64::from(k_integral_uv_per_mm) * 1e-3,
            ],
            [
                f64::from(l_current_ua_per_mm_s) * 1e-3,
                f64::from(l_speed_ppm) * 1e-6,
            ],
        )),
        _ => None,
    }
}

fn check_wire(
    what: &'static str,
    c: Option<ControllerConfig>,
    si: &str,
) -> Result<ControllerConfig, DesignError> {
    match c {
        Some(c) if Controller::new(c).is_ok() => Ok(c),
        Some(c) => Err(DesignError::OutOfRange {
            what,
            gains: format!("{c:?}"),
        }),
        None => Err(DesignError::OutOfRange {
            what,
            gains: si.to_string(),
        }),
    }
}

/// The firmware observer's model: the nominal plant, ZOH over Ts (what
/// `sledge_core::observer::PHI_GAMMA_Q15` is compiled from).
pub fn firmware_observer_model() -> (DMatrix<f64>, DVector<f64>) {
    linear::zoh(&Plant::nominal(), linear::TS_S)
}

/// Designs both controllers for `plant`.
pub fn design(plant: &Plant, t: &Targets) -> Result<Designs, DesignError> {
    let ts = linear::TS_S;
    let s = SampledPlant::new(plant, ts, t.compute_delay_s, t.measurement);

    // PI: the dominant pair.
    let p_pi = pair(t.pi_omega_n_rad_s, t.pi_zeta, ts)?;
    for (f, what) in [
        (t.pi_kp_factor, "K_P factor"),
        (t.sf_kv_factor, "k_v factor"),
    ] {
        if !(f.is_finite() && (0.1..=10.0).contains(&f)) {
            return Err(DesignError::Target(format!("{what} {f}: need 0.1..=10")));
        }
    }
    let g = place(2, &[p_pi], |g| pi_loop(&s, g[0], g[1]).closed(), "PI")?;
    let g = [g[0] * t.pi_kp_factor, g[1] * t.pi_kp_factor];
    let si = format!("K_P = {} V/(m/s), K_I = {} V/(m/s) per period", g[0], g[1]);
    let pi_cfg = check_wire("PI", pi_wire(g[0], g[1]), &si)?;
    let (kp_w, ki_w) = pi_from_wire(&pi_cfg).ok_or(DesignError::Singular("PI"))?;
    let pi_l = pi_loop(&s, kp_w, ki_w);
    let pi_poles = eigenvalues(&pi_l.closed());
    let r = spectral_radius(&pi_poles);
    if r >= 1.0 {
        return Err(DesignError::Unstable {
            what: "PI",
            radius: r,
        });
    }
    let pi = Design {
        config: pi_cfg,
        poles: pi_poles,
        placed: vec![p_pi],
        proportional_factor: t.pi_kp_factor,
        margins: pi_l.margins(ts),
        gains_si: vec![
            ("K_P", g[0], "V/(m/s)"),
            ("T_I", g[0] * ts / g[1], "s"),
            ("K_a", f64::from(KA_PPM) * 1e-6, "1"),
        ],
    };

    // Observer on the firmware's model.
    let obs = firmware_observer_model();
    let p_sf = pair(t.sf_omega_n_rad_s, t.sf_zeta, ts)?;
    let s_sf = Complex::new(
        -t.sf_zeta * t.sf_omega_n_rad_s,
        t.sf_omega_n_rad_s * (1.0 - t.sf_zeta * t.sf_zeta).sqrt(),
    );
    let p_obs = z_of(s_sf * t.observer_speedup, ts);
    let l = place(
        2,
        &[p_obs],
        |l| {
            let mut m = obs.0.clone();
            m[(0, 1)] -= l[0];
            m[(1, 1)] -= l[1];
            m
        },
        "observer",
    )?;
    let l = [l[0], l[1]];
    let (k, q) = match t.sf_third_pole {
        ThirdPole::Fastest => place_sf(&s, &obs, l, p_sf)?,
        ThirdPole::Electrical => {
            let q = Complex::new((-plant.r_a_ohm / plant.l_a_h * ts).exp(), 0.0);
            let k = place(
                3,
                &[p_sf, q],
                |k| sf_loop(&s, &obs, l, [k[0], k[1], k[2]]).closed(),
                "state feedback",
            )?;
            (k, q)
        }
    };
    let k = [k[0], k[1] * t.sf_kv_factor, k[2]];
    let si = format!("k = {k:?}, L = {l:?}");
    let sf_cfg = check_wire("state feedback", sf_wire([k[0], k[1], k[2]], l), &si)?;
    let (kw, lw) = sf_from_wire(&sf_cfg).ok_or(DesignError::Singular("state feedback"))?;
    let sf_l = sf_loop(&s, &obs, lw, kw);
    let sf_poles = eigenvalues(&sf_l.closed());
    let r = spectral_radius(&sf_poles);
    if r >= 1.0 {
        return Err(DesignError::Unstable {
            what: "state feedback",
            radius: r,
        });
    }
    let mut obs_m = obs.0.clone();
    obs_m[(0, 1)] -= lw[0];
    obs_m[(1, 1)] -= lw[1];
    let state_feedback = Design {
        config: sf_cfg,
        poles: sf_poles,
        placed: vec![p_sf, q],
        proportional_factor: t.sf_kv_factor,
        margins: sf_l.margins(ts),
        gains_si: vec![
            ("k_current", k[0], "V/A"),
            ("k_speed", k[1], "V/(m/s)"),
            ("k_integral", k[2], "V/m"),
            ("l_current", l[0], "A/(m/s)"),
            ("l_speed", l[1], "1"),
        ],
    };
    Ok(Designs {
        pi,
        state_feedback,
        observer_poles: eigenvalues(&obs_m),
    })
}

/// State feedback has three gains for a loop of seven states: the speed
/// pair is placed exactly, and the third condition is a real pole `q`
/// chosen so that the slowest of all the *other* poles is as fast as
/// possible (a grid over (−0.6, 0.95), then golden-section refinement).
/// Placing it at the electrical pole instead, as the undelayed design does,
/// leaves a free pole outside the unit circle once the delays are in.
fn place_sf(
    s: &SampledPlant,
    obs: &(DMatrix<f64>, DVector<f64>),
    l: [f64; 2],
    p: Complex<f64>,
) -> Result<(Vec<f64>, Complex<f64>), DesignError> {
    let solve = |q: f64| -> Option<(f64, Vec<f64>)> {
        let k = place(
            3,
            &[p, Complex::new(q, 0.0)],
            |k| sf_loop(s, obs, l, [k[0], k[1], k[2]]).closed(),
            "state feedback",
        )
        .ok()?;
        let poles = eigenvalues(&sf_loop(s, obs, l, [k[0], k[1], k[2]]).closed());
        // The slowest pole other than the placed pair.
        let mut rest: Vec<f64> = poles.iter().map(|z| z.norm()).collect();
        for target in [p, p.conj()] {
            if let Some((i, _)) = poles
                .iter()
                .enumerate()
                .min_by(|a, b| (a.1 - target).norm().total_cmp(&(b.1 - target).norm()))
            {
                rest[i] = 0.0;
            }
        }
        Some((rest.iter().copied().fold(0.0, f64::max), k))
    };
    let (lo, hi, n) = (-0.6, 0.95, 155);
    let grid = |j: usize| lo + (hi - lo) * j as f64 / n as f64;
    let mut best: Option<(f64, usize)> = None;
    for j in 0..=n {
        if let Some((r, _)) = solve(grid(j)) {
            if best.is_none_or(|(b, _)| r < b) {
                best = Some((r, j));
            }
        }
    }
    let (_, j) = best.ok_or(DesignError::Singular("state feedback"))?;
    let (mut a, mut b) = (grid(j.saturating_sub(1)), grid((j + 1).min(n)));
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    let cost = |q: f64| solve(q).map_or(f64::INFINITY, |(r, _)| r);
    for _ in 0..40 {
        let (x1, x2) = (b - phi * (b - a), a + phi * (b - a));
        if cost(x1) < cost(x2) {
            b = x2;
        } else {
            a = x1;
        }
    }
    let q = 0.5 * (a + b);
    let (_, k) = solve(q).ok_or(DesignError::Singular("state feedback"))?;
    Ok((k, Complex::new(q, 0.0)))
}

/// Continuous-equivalent natural frequency (rad/s) and damping of a z-pole.
pub fn s_of(z: Complex<f64>, ts: f64) -> (f64, f64) {
    let s = z.ln() / ts;
    let wn = s.norm();
    let zeta = if wn > 0.0 { -s.re / wn } else { 1.0 };
    (wn, zeta)
}

#[cfg(test)]
mod tests;
