//! From the identification runs' telemetry to a parameter file (Sec. 4):
//! which samples of which experiment feed which fit of [`crate::fit`].
//!
//! Experiments (each a segment of 250 Hz telemetry):
//! * **open-loop step** at a constant voltage from rest, in either direction
//!   (without and with a known added mass): the rise gives the time
//!   constant (eq. 12-14), the constant-speed tail `(u, i, ω)` for the
//!   armature equation (R_a, K_e) and eq. (15);
//! * **free coast-down** (§4.3.1): an open-loop move at 14 V, then the
//!   bridge off (`Command::Coast`) until the sledge stops: the deceleration
//!   against speed, from the encoder positions, gives K_f and F_c with no
//!   motor share (the force balance over the rises and eq. 15 are printed
//!   beside it as checks);
//! * **brake**: after arrival the firmware shorts the motor: the
//!   deceleration with the measured braking current (a check only);
//! * **break-away**: a slow voltage ramp from rest until the encoder moves
//!   (static friction, instead of the Newton meter);
//! * **current burst** (not telemetry: `Command::CaptureBurst`, 16 current
//!   samples 50 µs apart after a voltage step from rest): the rise gives
//!   τ_e = L_a/R_a (0.87 ms on the paper's motor, far below the 4 ms
//!   telemetry period), so L_a = τ_e·R_a with R_a from the armature fit.
//!   A device without bursts leaves L_a at the base file's value.
//!
//! What the experiments cannot give is kept from the base file and said
//! so: the shaft radius r_M (geometry: K_e is measured per rad through it),
//! the supply, and the sledge's own mass (gravity acts on it: the
//! identified gravity force F_g gives the layout angle through it).
//! K_t = K_e: the same constant in SI units (Sec. 4.1); the force
//! balance's own K_t is reported beside it as a check.

use crate::fit::{self, Fit, FitError};
use crate::params::{Estimate, ParamFile};

/// One telemetry sample in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub tick: u32,
    /// Measured (M/T) speed, m/s, positive towards the last slot.
    pub speed_m_s: f64,
    pub current_a: f64,
    /// Commanded armature voltage, V.
    pub voltage_v: f64,
    /// The core's state is a moving one (not Idle/Arrived/Fault).
    pub moving: bool,
    pub position_m: f64,
    /// The bridge is off after an acknowledged `Command::Coast` (the core
    /// reports `Decelerating` with no voltage until the sledge stops).
    pub coasting: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Experiment {
    /// Constant voltage from rest (the move's telemetry).
    Step { added_mass_kg: f64 },
    /// Terminals shorted after arrival (the following wait's telemetry).
    Brake { added_mass_kg: f64 },
    /// A slow ramp from rest until the encoder moves.
    BreakAway,
    /// An open-loop move, then the bridge off until the sledge stops.
    CoastDown,
}

/// The samples of one experiment and where they were recorded.
#[derive(Debug, Clone)]
pub struct Segment {
    pub experiment: Experiment,
    pub run: String,
    pub samples: Vec<Sample>,
}

/// One current burst: the armature current after a voltage step from rest.
#[derive(Debug, Clone)]
pub struct BurstRise {
    pub run: String,
    /// The step's armature voltage, V.
    pub voltage_v: f64,
    /// `(time after the step s, current A)`.
    pub samples: Vec<(f64, f64)>,
}

/// A gravity term is kept when it is this many standard errors from 0 …
pub const GRAVITY_SIGNIFICANT_SIGMAS: f64 = 5.0;
/// … and at least this large, N (0.1° of tilt of the 0.25 kg sledge).
pub const GRAVITY_MIN_N: f64 = 0.005;

/// The layout angle (eq. 6, positive lifts the last slot) a gravity force
/// `f_g_n` along the track (positive towards the last slot) means for a
/// sledge of `m_sledge_kg`; `None` if it exceeds the sledge's weight.
pub fn layout_angle_deg(f_g_n: f64, m_sledge_kg: f64, g_m_s2: f64) -> Option<f64> {
    let s = -f_g_n / (m_sledge_kg * g_m_s2);
    (s.abs() <= 1.0).then(|| s.asin().to_degrees())
}

/// [`layout_angle_deg`] for a fitted force with standard error `sigma_n`:
/// a vertical bench's F_g may come out a little above the sledge's weight,
/// which within three standard errors is ±90°, not an error.
pub fn layout_angle_of_fit_deg(
    f_g_n: f64,
    sigma_n: f64,
    m_sledge_kg: f64,
    g_m_s2: f64,
) -> Option<f64> {
    let weight = m_sledge_kg * g_m_s2;
    layout_angle_deg(f_g_n, m_sledge_kg, g_m_s2)
        .or_else(|| (f_g_n.abs() - weight <= 3.0 * sigma_n.abs()).then(|| -f_g_n.signum() * 90.0))
}

/// Eq. (14)'s M_t is replaced by the force balance's own when its relative
/// uncertainty is above this (a steep bench, where only a light added mass
/// can be moved: at 90° the paper's sledge holds ≤ 50 g downhill).
pub const EQ14_MAX_REL_SIGMA: f64 = 0.03;

/// The least relative uncertainty taken for the force balance's M_t: its
/// least-squares σ (≈ 0.15 %) counts a thousand serially correlated rows
/// as independent; over noise seeds it scatters ≈ 0.5 %.
pub const FB_MASS_MIN_REL_SIGMA: f64 = 0.005;

/// Speeds below this are not used for slopes: the M/T estimate needs
/// edges (one count per period is ≈ 14 mm/s).
pub const MIN_SPEED_M_S: f64 = 0.04;
/// A sample is at constant speed within this fraction of the fitted v_∞.
const STEADY_BAND: f64 = 0.02;
/// Periods after the start of a rise before the armature equation is used.
const ELECTRICAL_SETTLE_PERIODS: usize = 3;

/// One fit's figures for the report.
#[derive(Debug, Clone)]
pub struct FitLine {
    pub name: String,
    pub samples: usize,
    pub rms: f64,
    pub rms_unit: &'static str,
    pub result: String,
}

/// What `identify` found, beside the file.
#[derive(Debug, Clone, Default)]
pub struct Report {
    pub fits: Vec<FitLine>,
    pub notes: Vec<String>,
}

impl Report {
    pub fn render(&self) -> String {
        let mut s = String::from(
            "fit                                         samples   residual rms      result\n",
        );
        for f in &self.fits {
            s += &format!(
                "{:<44}{:>7}   {:>10.4} {:<6} {}\n",
                f.name, f.samples, f.rms, f.rms_unit, f.result
            );
        }
        for n in &self.notes {
            s += &format!("note: {n}\n");
        }
        s
    }
}

fn est(f: Fit, unit: &str, source: String, runs: &[String]) -> Estimate {
    let mut e = Estimate::new(f.value, f.sigma, unit, source);
    e.runs = runs.to_vec();
    e
}

fn runs_of<'a>(segs: impl Iterator<Item = &'a Segment>) -> Vec<String> {
    let mut v: Vec<String> = segs.map(|s| s.run.clone()).collect();
    v.sort();
    v.dedup();
    v
}

/// The rising part of a step: from the first sample at speed to the last
/// sample of the move, speeds along the direction of travel.
fn rise(seg: &Segment) -> Vec<Sample> {
    let s = &seg.samples;
    let Some(u) = s.iter().find(|x| x.moving).map(|x| x.voltage_v) else {
        return Vec::new();
    };
    let dir = u.signum();
    let start = s
        .iter()
        .position(|x| x.moving && x.speed_m_s * dir >= MIN_SPEED_M_S);
    let Some(start) = start else {
        return Vec::new();
    };
    s[start..]
        .iter()
        .take_while(|x| x.moving && x.voltage_v == u)
        .copied()
        .collect()
}

/// Force-balance rows `(v, a, i)` of one segment: central differences on
/// runs of samples with the same drive, i at the window's centre (the M/T
/// mean is ≈ half a period old).
fn force_rows(samples: &[Sample], ts_s: f64) -> Vec<(f64, f64, f64)> {
    let mut out = Vec::new();
    let mut k = 1;
    while k + 1 < samples.len() {
        let (p, c, n) = (samples[k - 1], samples[k], samples[k + 1]);
        let same = p.voltage_v == c.voltage_v
            && c.voltage_v == n.voltage_v
            && p.moving == c.moving
            && c.moving == n.moving;
        let consecutive = c.tick.wrapping_sub(p.tick) == 1 && n.tick.wrapping_sub(c.tick) == 1;
        let fast = [p, c, n].iter().all(|x| {
            x.speed_m_s.abs() >= MIN_SPEED_M_S && x.speed_m_s.signum() == c.speed_m_s.signum()
        });
        if same && consecutive && fast {
            let a = (n.speed_m_s - p.speed_m_s) / (2.0 * ts_s);
            out.push((c.speed_m_s, a, 0.5 * (p.current_a + c.current_a)));
        }
        k += 1;
    }
    out
}

/// The fits, in the order of Sec. 4.
pub fn identify(
    segments: &[Segment],
    bursts: &[BurstRise],
    base: &ParamFile,
    ts_s: f64,
) -> Result<(ParamFile, Report), FitError> {
    let mut rep = Report::default();
    let r_m = base.r_m.value;
    let steps: Vec<&Segment> = segments
        .iter()
        .filter(|s| matches!(s.experiment, Experiment::Step { .. }))
        .collect();

    // 1. Time constants and the constant-speed tails.
    let mut taus: Vec<(f64, Fit)> = Vec::new(); // (added mass, τ)
    let mut motor_rows = Vec::new();
    let mut eq15_rows = Vec::new();
    for seg in &steps {
        let Experiment::Step { added_mass_kg } = seg.experiment else {
            continue;
        };
        let r = rise(seg);
        let dir = r.first().map_or(1.0, |x| x.voltage_v.signum());
        let v: Vec<f64> = r.iter().map(|x| x.speed_m_s * dir).collect();
        let (tau, v_inf, l) = match fit::first_order_step(&v, ts_s) {
            Ok(f) => f,
            Err(e) => {
                rep.notes.push(format!("{}: step skipped: {e}", seg.run));
                continue;
            }
        };
        rep.fits.push(FitLine {
            name: format!(
                "τ at {:+.2} V, +{:.0} g",
                r[0].voltage_v,
                added_mass_kg * 1e3
            ),
            samples: l.n,
            rms: l.rms * 1e3,
            rms_unit: "mm/s",
            result: format!(
                "τ = {:.2} ± {:.2} ms, v∞ = {:.4} m/s",
                tau.value * 1e3,
                tau.sigma * 1e3,
                v_inf.value
            ),
        });
        taus.push((added_mass_kg, tau));
        if added_mass_kg == 0.0 {
            // The armature equation holds on the whole rise once the
            // electrical transient is over (L_a·di/dt is ≈ 0.1 % of u at the
            // mechanical rate); the current at the M/T window's centre.
            for w in r.windows(2).skip(ELECTRICAL_SETTLE_PERIODS) {
                let i_mid = 0.5 * (w[0].current_a + w[1].current_a);
                motor_rows.push((w[1].voltage_v, i_mid, w[1].speed_m_s / r_m));
                if (w[1].speed_m_s * dir - v_inf.value).abs() <= STEADY_BAND * v_inf.value {
                    eq15_rows.push((w[1].speed_m_s, i_mid));
                }
            }
        }
    }

    // 2. Armature equation at constant speed: R_a, K_e.
    let (r_a, k_e, l) = fit::motor(&motor_rows)?;
    rep.fits.push(FitLine {
        name: "armature u = R_a·i + K_e·ω (constant speed)".into(),
        samples: l.n,
        rms: l.rms * 1e3,
        rms_unit: "mV",
        result: format!(
            "R_a = {:.3} ± {:.3} Ω, K_e = {:.5} ± {:.5} V·s/rad",
            r_a.value, r_a.sigma, k_e.value, k_e.sigma
        ),
    });
    let k_t = k_e;

    // 3. M_t by eq. (14): the mean τ without and with the added mass.
    let plain: Vec<Fit> = taus.iter().filter(|t| t.0 == 0.0).map(|t| t.1).collect();
    let loaded: Vec<(f64, Fit)> = taus.iter().filter(|t| t.0 > 0.0).copied().collect();
    if plain.is_empty() || loaded.is_empty() {
        return Err(FitError::TooFew {
            what: "eq. 14 (steps without and with the added mass)",
            n: plain.len().min(loaded.len()),
            need: 1,
        });
    }
    let m_ex = loaded[0].0;
    if loaded.iter().any(|t| (t.0 - m_ex).abs() > 1e-9) {
        return Err(FitError::Implausible {
            what: "eq. 14",
            message: "steps with different added masses".into(),
        });
    }
    // Spread between runs counts: the standard error of the mean.
    let mean = |f: &[Fit]| {
        let n = f.len() as f64;
        let m = f.iter().map(|x| x.value).sum::<f64>() / n;
        let spread = if f.len() > 1 {
            (f.iter().map(|x| (x.value - m).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt()
        } else {
            0.0
        };
        let stat = (f.iter().map(|x| x.sigma.powi(2)).sum::<f64>()).sqrt() / n;
        Fit::new(m, spread.max(stat))
    };
    let tau = mean(&plain);
    let tau_ex = mean(&loaded.iter().map(|t| t.1).collect::<Vec<_>>());
    let m_eq14 = fit::mass_from_time_constants(tau, tau_ex, m_ex)?;
    rep.fits.push(FitLine {
        name: format!("eq. 14, +{:.0} g", m_ex * 1e3),
        samples: plain.len() + loaded.len(),
        rms: 0.0,
        rms_unit: "",
        result: format!(
            "τ = {:.2} ms, τ_ex = {:.2} ms → M_t = {:.4} ± {:.4} kg",
            tau.value * 1e3,
            tau_ex.value * 1e3,
            m_eq14.value,
            m_eq14.sigma
        ),
    });

    // 4. Force balance over the rises (no added mass): K_f, F_c. The
    // braking after arrival and eq. (15) are fitted too and reported as
    // checks: the braking fit is poor on the virtual plant (see the notes
    // in the report), eq. (15) ignores the residual acceleration within
    // the constant-speed band.
    let rows_of = |kind: u8| -> Vec<(f64, f64, f64)> {
        segments
            .iter()
            .filter(|s| match (s.experiment, kind) {
                (Experiment::Step { added_mass_kg: m }, 0)
                | (Experiment::Brake { added_mass_kg: m }, 1) => m == 0.0,
                _ => false,
            })
            .flat_map(|s| force_rows(&s.samples, ts_s))
            .collect()
    };
    let rows = rows_of(0);
    // With a light added mass eq. (14) is imprecise: the rises themselves
    // give M_t once the motor force is known (K_t = K_e).
    let mut m_source = format!("eq. 14 with +{:.0} g", m_ex * 1e3);
    let m_eq14 = match fit::force_balance_mass(&rows, k_t, r_m, true) {
        Ok((m, f))
            if m_eq14.sigma > EQ14_MAX_REL_SIGMA * m_eq14.value && m.sigma < m_eq14.sigma =>
        {
            rep.fits.push(FitLine {
                name: "force balance for M_t, K_t = K_e (rises, both ways)".into(),
                samples: f.fit.n,
                rms: f.fit.rms,
                rms_unit: "N",
                result: format!("M_t = {:.4} ± {:.4} kg", m.value, m.sigma),
            });
            rep.notes.push(format!(
                "M_t from the force balance ({:.4} ± {:.4} kg), not eq. 14 ({:.4} ± {:.4} kg: the +{:.0} g mass is too light for it)",
                m.value, m.sigma, m_eq14.value, m_eq14.sigma, m_ex * 1e3
            ));
            m_source = format!(
                "force balance over the rises with K_t = K_e (eq. 14 with +{:.0} g: {:.4} ± {:.4} kg)",
                m_ex * 1e3,
                m_eq14.value,
                m_eq14.sigma
            );
            m
        }
        Ok((m, f)) => {
            // Both: the inverse-variance mean (the force balance's σ, from
            // serially correlated rows, floored at FB_MASS_MIN_REL_SIGMA).
            let fb = Fit::new(m.value, m.sigma.max(FB_MASS_MIN_REL_SIGMA * m.value));
            let (w1, w2) = (fb.sigma.powi(-2), m_eq14.sigma.powi(-2));
            let mean = Fit::new(
                (fb.value * w1 + m_eq14.value * w2) / (w1 + w2),
                (w1 + w2).sqrt().recip(),
            );
            rep.fits.push(FitLine {
                name: "force balance for M_t, K_t = K_e (rises)".into(),
                samples: f.fit.n,
                rms: f.fit.rms,
                rms_unit: "N",
                result: format!(
                    "M_t = {:.4} ± {:.4} kg → with eq. 14: M_t = {:.4} ± {:.4} kg",
                    m.value, fb.sigma, mean.value, mean.sigma
                ),
            });
            m_source = format!(
                "inverse-variance mean of eq. 14 with +{:.0} g ({:.4} ± {:.4} kg) and the force balance over the rises with K_t = K_e ({:.4} ± {:.4} kg)",
                m_ex * 1e3,
                m_eq14.value,
                m_eq14.sigma,
                fb.value,
                fb.sigma
            );
            mean
        }
        _ => m_eq14,
    };
    if let Ok(f) = fit::force_balance(&rows_of(1), m_eq14, r_m, false) {
        rep.fits.push(FitLine {
            name: "  check: braking after arrival (§4.3.1)".into(),
            samples: f.fit.n,
            rms: f.fit.rms,
            rms_unit: "N",
            result: format!(
                "K_f = {:.3} ± {:.3}, F_c = {:.3} ± {:.3}, K_t = {:.5} (not used)",
                f.k_viscous.value,
                f.k_viscous.sigma,
                f.f_coulomb.value,
                f.f_coulomb.sigma,
                f.k_t.value
            ),
        });
    }
    // The rises run both ways, so a constant force along the track (eq. 6,
    // gravity on a tilted bench) separates from the Coulomb friction, which
    // changes sign with the motion: fitted always, kept when significant.
    let flat = fit::force_balance(&rows, m_eq14, r_m, false)?;
    let tilted = fit::force_balance(&rows, m_eq14, r_m, true).ok();
    let gravity = tilted.as_ref().and_then(|t| {
        let g = t.gravity?;
        (g.value.abs() > GRAVITY_SIGNIFICANT_SIGMAS * g.sigma && g.value.abs() > GRAVITY_MIN_N)
            .then_some(g)
    });
    let fb = match (&tilted, gravity) {
        (Some(t), Some(_)) => t.clone(),
        _ => flat,
    };
    rep.fits.push(FitLine {
        name: if gravity.is_some() {
            "force balance M a = K_t i/r − K_f v − F_c + F_g (rises, both ways)".into()
        } else {
            "force balance M a = K_t i/r − K_f v − F_c (rises)".into()
        },
        samples: fb.fit.n,
        rms: fb.fit.rms,
        rms_unit: "N",
        result: format!(
            "K_f = {:.3} ± {:.3} N·s/m, F_c = {:.3} ± {:.3} N, K_t = {:.5} ± {:.5} (check against K_e)",
            fb.k_viscous.value, fb.k_viscous.sigma, fb.f_coulomb.value, fb.f_coulomb.sigma, fb.k_t.value, fb.k_t.sigma
        ),
    });
    let m_sledge = base.m_sledge.value;
    let g_m_s2 = sledge_core::model::G_M_S2;
    match (gravity, tilted.as_ref().and_then(|t| t.gravity)) {
        (Some(g), _) => {
            let angle = layout_angle_of_fit_deg(g.value, g.sigma, m_sledge, g_m_s2);
            rep.fits.push(FitLine {
                name: "  gravity along the track (eq. 6)".into(),
                samples: fb.fit.n,
                rms: fb.fit.rms,
                rms_unit: "N",
                result: format!(
                    "F_g = {:.3} ± {:.3} N (towards the last slot) → layout angle {:.1}° with m_sledge = {} kg (base file)",
                    g.value,
                    g.sigma,
                    angle.unwrap_or(f64::NAN),
                    m_sledge
                ),
            });
            if angle.is_none() {
                rep.notes.push(format!(
                    "F_g = {:.3} N is more than the base file's sledge weight m_sledge·g = {:.3} N: m_sledge is wrong",
                    g.value,
                    m_sledge * g_m_s2
                ));
            }
        }
        (None, Some(g)) => rep.notes.push(format!(
            "no gravity term: F_g = {:.3} ± {:.3} N is not significant (horizontal bench)",
            g.value, g.sigma
        )),
        (None, None) => {}
    }
    // Eq. (15) at constant speed with K_t = K_e: a second K_f, F_c.
    let eq15 = match fit::constant_speed_friction(&eq15_rows, k_t.value, r_m) {
        Ok((kf15, fc15, l15)) => {
            rep.fits.push(FitLine {
                name: "  check: eq. 15 F_M = K_f v + F_c (±2 % of v∞)".into(),
                samples: l15.n,
                rms: l15.rms,
                rms_unit: "N",
                result: format!(
                    "K_f = {:.3} ± {:.3} N·s/m, F_c = {:.3} ± {:.3} N (not used)",
                    kf15.value, kf15.sigma, fc15.value, fc15.sigma
                ),
            });
            Some((kf15, fc15))
        }
        Err(e) => {
            rep.notes.push(format!(
                "eq. 15 skipped (too few constant-speed samples): {e}"
            ));
            None
        }
    };
    // The free coast-down (§4.3.1): K_f and F_c with no motor share, when
    // the device coasted; else the force balance's.
    let coast_segs: Vec<&Segment> = segments
        .iter()
        .filter(|s| s.experiment == Experiment::CoastDown)
        .collect();
    let stretches: Vec<Vec<(f64, f64)>> = coast_segs
        .iter()
        .filter_map(|s| coast_stretch(&s.samples, ts_s))
        .collect();
    let checks = format!(
        "force balance over the rises {:.3} ± {:.3} N·s/m, {:.3} ± {:.3} N{}",
        fb.k_viscous.value,
        fb.k_viscous.sigma,
        fb.f_coulomb.value,
        fb.f_coulomb.sigma,
        eq15.map_or(String::new(), |(k, f)| format!(
            "; eq. 15 at constant speed {:.3} ± {:.3} N·s/m, {:.3} ± {:.3} N",
            k.value, k.sigma, f.value, f.sigma
        ))
    );
    let coast = if coast_segs.is_empty() {
        rep.notes.push(
            "no free coast-down run (§4.3.1; not run on a tilted bench): K_f and F_c come from the force balance over the rises".into(),
        );
        None
    } else {
        match fit::coast_down(&stretches, m_eq14, gravity.is_some()) {
            Ok(c) => {
                rep.fits.push(FitLine {
                    name: format!(
                        "free coast-down M a = −K_f v − F_c{} (§4.3.1)",
                        if gravity.is_some() { " + F_g" } else { "" }
                    ),
                    samples: c.fit.n,
                    rms: c.fit.rms * 1e6,
                    rms_unit: "µm",
                    result: format!(
                        "K_f = {:.3} ± {:.3} N·s/m, F_c = {:.3} ± {:.3} N{} over {} coast(s), {:.2}..{:.2} m/s, M_t = {:.4} kg",
                        c.k_viscous.value,
                        c.k_viscous.sigma,
                        c.f_coulomb.value,
                        c.f_coulomb.sigma,
                        c.gravity.map_or(String::new(), |g| format!(
                            ", F_g = {:.3} ± {:.3} N",
                            g.value, g.sigma
                        )),
                        c.stretches,
                        c.speed_span_m_s.0,
                        c.speed_span_m_s.1,
                        m_eq14.value
                    ),
                });
                rep.notes.push(
                    "K_f and F_c from the free coast-down (§4.3.1); the force balance over the rises and eq. 15 are checks".into(),
                );
                Some(c)
            }
            Err(e) => {
                rep.notes.push(format!(
                    "free coast-down not fitted ({e}): K_f and F_c come from the force balance over the rises"
                ));
                None
            }
        }
    };
    let (k_viscous, f_coulomb) = match &coast {
        Some(c) => (c.k_viscous, c.f_coulomb),
        None => (fb.k_viscous, fb.f_coulomb),
    };
    if (fb.k_t.value - k_t.value).abs()
        > 3.0 * (fb.k_t.sigma.powi(2) + k_t.sigma.powi(2)).sqrt() + 0.02 * k_t.value
    {
        rep.notes.push(format!(
            "the force balance's K_t = {:.5} differs from K_e = {:.5}: mass or friction model off",
            fb.k_t.value, k_t.value
        ));
    }

    // 5. Break-away.
    let mut fs = Vec::new();
    for seg in segments
        .iter()
        .filter(|s| s.experiment == Experiment::BreakAway)
    {
        let ramp: Vec<(f64, f64, bool)> = seg
            .samples
            .iter()
            .skip_while(|x| !x.moving)
            .map(|x| (x.voltage_v, x.current_a, x.speed_m_s.abs() > 0.0))
            .collect();
        // Uphill the motor overcomes F_s + |F_g|, downhill F_s − |F_g|.
        let up = ramp.iter().map(|x| x.0).sum::<f64>().signum();
        match fit::static_friction(&ramp, k_t.value, r_m) {
            Ok(f) => fs.push(match gravity {
                Some(g) => Fit::new(
                    f.value + up * g.value,
                    (f.sigma.powi(2) + g.sigma.powi(2)).sqrt(),
                ),
                None => f,
            }),
            Err(e) => rep
                .notes
                .push(format!("{}: break-away skipped: {e}", seg.run)),
        }
    }
    let f_static = if fs.is_empty() {
        rep.notes
            .push("no break-away ramp: static friction kept from the base file".into());
        None
    } else {
        let m = mean(&fs);
        rep.fits.push(FitLine {
            name: "break-away (last sample at rest)".into(),
            samples: fs.len(),
            rms: 0.0,
            rms_unit: "",
            result: format!("F_static = {:.3} ± {:.3} N", m.value, m.sigma),
        });
        Some(m)
    };

    let step_runs = runs_of(
        segments
            .iter()
            .filter(|s| matches!(s.experiment, Experiment::Step { .. })),
    );
    let all_runs = runs_of(segments.iter());
    let mut out = base.clone();
    out.description = "identified by sledge-bench identify".into();
    out.r_a = est(
        r_a,
        "ohm",
        "fit u = R_a i + K_e ω at constant speed (eq. 1)".into(),
        &step_runs,
    );
    out.k_e = est(
        k_e,
        "V*s/rad",
        "fit u = R_a i + K_e ω at constant speed (eq. 1)".into(),
        &step_runs,
    );
    out.k_t = est(
        k_t,
        "N*m/A",
        format!(
            "K_t = K_e (SI, Sec. 4.1); force balance gave {:.5} ± {:.5}",
            fb.k_t.value, fb.k_t.sigma
        ),
        &step_runs,
    );
    out.m_total = est(m_eq14, "kg", m_source, &step_runs);
    let (friction_source, friction_runs) = match &coast {
        Some(_) => (
            format!(
                "free coast-down after 14 V (§4.3.1): M_t a = −K_f v − F_c on the encoder positions, M_t = {:.4} kg; checks: {checks}",
                m_eq14.value
            ),
            runs_of(coast_segs.iter().copied()),
        ),
        None => (
            "force balance M a = K_t i/r − K_f v − F_c over the open-loop rises (eq. 8, 16)".into(),
            all_runs,
        ),
    };
    out.k_viscous = est(k_viscous, "N*s/m", friction_source.clone(), &friction_runs);
    out.f_coulomb = est(f_coulomb, "N", friction_source, &friction_runs);
    if let Some(f) = f_static {
        let runs = runs_of(
            segments
                .iter()
                .filter(|s| s.experiment == Experiment::BreakAway),
        );
        out.f_static = est(
            f,
            "N",
            "voltage ramp from rest until the encoder moves".into(),
            &runs,
        );
    }
    out.gravity = gravity.map(|g| {
        est(
            g,
            "N",
            "force balance over the open-loop rises both ways, constant term (eq. 6)".into(),
            &step_runs,
        )
    });
    // 6. L_a from the current bursts, on the samples taken while stiction
    // still holds the sledge (no EMF yet): motor force below F_static
    // (less gravity's help downhill on a tilted bench).
    let f_hold =
        f_static.map_or(base.f_static.value, |f| f.value) - gravity.map_or(0.0, |g| g.value.abs());
    let i_hold_a = 0.95 * f_hold * r_m / k_t.value;
    let l_a = inductance(bursts, r_a, i_hold_a, base, &mut rep);
    if let Some(l) = l_a {
        out.l_a = est(
            l,
            "H",
            "current rise after a voltage step from rest (burst capture): L_a = τ_e·R_a (eq. 1)"
                .into(),
            &runs_of_bursts(bursts),
        );
    }
    let mut kept = vec![
        ("r_m", &mut out.r_m),
        ("supply", &mut out.supply),
        ("m_sledge", &mut out.m_sledge),
    ];
    if l_a.is_none() {
        kept.push(("l_a", &mut out.l_a));
    }
    for (what, e) in kept {
        e.source = format!("kept from the base file ({}): {}", what, e.source);
    }
    Ok((out, rep))
}

/// Encoder speed below which a coast's last samples are dropped, m/s: near
/// the stop a period may end after the sledge stopped (the ODE would run
/// it backwards), and the firmware ends the coast at 20 mm/s.
pub const COAST_MIN_SPEED_M_S: f64 = 0.05;

/// The coasting samples of one coast-down segment as `(t s, x m)`:
/// consecutive periods with the bridge off, until the encoder speed (the
/// position difference over one period) falls below
/// [`COAST_MIN_SPEED_M_S`]. `None` without coasting samples.
fn coast_stretch(samples: &[Sample], ts_s: f64) -> Option<Vec<(f64, f64)>> {
    let start = samples.iter().position(|x| x.coasting)?;
    let mut out: Vec<(f64, f64)> = Vec::new();
    let t0 = samples[start].tick;
    let mut prev: Option<&Sample> = None;
    for x in samples[start..].iter().take_while(|x| x.coasting) {
        if let Some(p) = prev {
            if x.tick.wrapping_sub(p.tick) != 1 {
                break;
            }
            if (x.position_m - p.position_m).abs() < COAST_MIN_SPEED_M_S * ts_s {
                break;
            }
        }
        out.push((f64::from(x.tick.wrapping_sub(t0)) * ts_s, x.position_m));
        prev = Some(x);
    }
    Some(out)
}

fn runs_of_bursts(bursts: &[BurstRise]) -> Vec<String> {
    let mut v: Vec<String> = bursts.iter().map(|b| b.run.clone()).collect();
    v.sort();
    v.dedup();
    v
}

/// L_a = τ_e·R_a from every burst at once (each normalised by its
/// voltage); `None`, with a note, without bursts or when the fit fails.
fn inductance(
    bursts: &[BurstRise],
    r_a: Fit,
    i_hold_a: f64,
    base: &ParamFile,
    rep: &mut Report,
) -> Option<Fit> {
    if bursts.is_empty() {
        rep.notes.push(
            "L_a kept from the base file: no current burst (the device refused `CaptureBurst` or none was run); its 0.9 ms time constant is below the 250 Hz telemetry".into(),
        );
        return None;
    }
    let rows: Vec<(f64, f64)> = bursts
        .iter()
        .filter(|b| b.voltage_v != 0.0)
        .flat_map(|b| {
            b.samples
                .iter()
                .filter(|&&(_, i)| i.abs() < i_hold_a)
                .map(move |&(t, i)| (t, i / b.voltage_v))
        })
        .collect();
    let tau0 = base.l_a.value / r_a.value;
    let g0 = 1.0 / r_a.value;
    // The check: g free too (a gain or drop differing between the burst
    // and the telemetry would show as 1/g ≠ R_a).
    let check = fit::rl_rise(&rows, tau0, g0, true);
    match fit::rl_rise(&rows, tau0, g0, false) {
        Ok((tau, _, l)) => {
            let l_a = tau.value * r_a.value;
            let sigma =
                l_a * ((tau.sigma / tau.value).powi(2) + (r_a.sigma / r_a.value).powi(2)).sqrt();
            rep.fits.push(FitLine {
                name: format!(
                    "current rise, {} burst(s), |i| < {:.2} A (sledge held)",
                    bursts.len(),
                    i_hold_a
                ),
                samples: l.n,
                rms: l.rms * 1e3,
                rms_unit: "mA/V",
                result: format!(
                    "i/u = (1 − e^(−t/τ_e))/R_a: τ_e = {:.4} ± {:.4} ms → L_a = {:.3} ± {:.3} mH",
                    tau.value * 1e3,
                    tau.sigma * 1e3,
                    l_a * 1e3,
                    sigma * 1e3
                ),
            });
            if let Ok((t2, g2, l2)) = check {
                rep.fits.push(FitLine {
                    name: "  check: the same with the gain free".into(),
                    samples: l2.n,
                    rms: l2.rms * 1e3,
                    rms_unit: "mA/V",
                    result: format!(
                        "τ_e = {:.4} ± {:.4} ms, 1/g = {:.3} Ω (R_a {:.3} Ω) (not used)",
                        t2.value * 1e3,
                        t2.sigma * 1e3,
                        1.0 / g2.value,
                        r_a.value
                    ),
                });
            }
            Some(Fit::new(l_a, sigma))
        }
        Err(e) => {
            rep.notes.push(format!(
                "L_a kept from the base file: current rise not fitted: {e}"
            ));
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// eq. (6): F_g = −m_sledge·g·sin Φ, positive Φ lifting the last slot.
    #[test]
    fn layout_angle_inverts_the_gravity_force() {
        let (m, g) = (0.25, 9.806_65);
        for deg in [-90.0, -30.0, 0.0, 20.0, 90.0] {
            let f = -m * g * f64::to_radians(deg).sin();
            let back = layout_angle_deg(f, m, g).unwrap();
            assert!((back - deg).abs() < 1e-6, "{deg} {back}");
        }
        assert_eq!(layout_angle_deg(m * g * 1.01, m, g), None);
        // Within three standard errors of the weight: vertical.
        assert_eq!(
            layout_angle_of_fit_deg(-m * g * 1.01, 0.01, m, g),
            Some(90.0)
        );
        assert_eq!(
            layout_angle_of_fit_deg(m * g * 1.01, 0.01, m, g),
            Some(-90.0)
        );
        assert_eq!(layout_angle_of_fit_deg(m * g * 1.1, 0.01, m, g), None);
        assert_eq!(layout_angle_deg(f64::NAN, m, g), None);
    }
}
