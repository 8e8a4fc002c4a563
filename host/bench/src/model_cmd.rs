//! `sledge-bench design`: controller gains from a parameter file (pole
//! placement on the sampled, delayed loop, `sledge_ident::design`), printed
//! with their closed-loop poles and margins, and written as a campaign.
//!
//! The linear design alone does not know the profile's 15 m/s² braking, the
//! saturation or the measured slot band: at the default targets (100 rad/s,
//! ζ 0.9) the PI reached slot 6 of a 25 % heavier sledge at 0.35 m/s.
//! So by default `design` places a small grid of targets, takes the P part
//! along the root locus (Sec. 6.2), keeps those with margins, and chooses
//! by a closed-loop check: fast travel on the file's plant (the virtual
//! device in lock step, [`crate::sweep::run_one`]) judged by the bench's
//! evaluator, the largest worst-case margin to B&O's limits winning.
//! `--fixed` places the given targets only (still checked).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use sledge_ident::design::{self, Design, Designs, Margins, Targets};
use sledge_ident::linear::{self, Measurement};
use sledge_ident::{ParamFile, Plant};
use sledge_protocol::{ControllerConfig, StopRule};

#[derive(clap::Args, Debug, Clone)]
pub struct DesignArgs {
    /// Parameter file (TOML, as `sledge-bench identify` writes it); default:
    /// the paper's values.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Write a campaign (fast and slow travel with both designed controllers) here.
    #[arg(long)]
    pub campaign: Option<PathBuf>,
    /// Choose the gains for the worst case over this sweep campaign's
    /// plants (both laws; checked on 10 plant seeds of every point); with
    /// `--campaign`, write a sweep of the same plants with the paper's
    /// presets and the chosen controllers.
    #[arg(long, value_name = "SWEEP.toml", conflicts_with = "fixed")]
    pub robust: Option<PathBuf>,
    /// PI: natural frequency of the placed pair, rad/s.
    #[arg(long, default_value_t = Targets::default().pi_omega_n_rad_s)]
    pub pi_wn: f64,
    /// PI: damping of the placed pair.
    #[arg(long, default_value_t = Targets::default().pi_zeta)]
    pub pi_zeta: f64,
    /// State feedback: natural frequency of the placed pair, rad/s.
    #[arg(long, default_value_t = Targets::default().sf_omega_n_rad_s)]
    pub sf_wn: f64,
    /// State feedback: damping of the placed pair.
    #[arg(long, default_value_t = Targets::default().sf_zeta)]
    pub sf_zeta: f64,
    /// Observer poles = state-feedback pair × this.
    #[arg(long, default_value_t = Targets::default().observer_speedup)]
    pub observer_speedup: f64,
    /// PI: K_P after the placement × this, at a fixed T_I (root locus).
    #[arg(long, default_value_t = 1.0)]
    pub pi_kp_factor: f64,
    /// State feedback: k_v after the placement × this (root locus).
    #[arg(long, default_value_t = 1.0)]
    pub sf_kv_factor: f64,
    /// Place exactly these targets; no search over the grid of targets
    /// (the closed-loop check still runs and is reported).
    #[arg(long)]
    pub fixed: bool,
    /// Time from the sample to the new output, µs (the virtual device's 200).
    #[arg(long, default_value_t = 200)]
    pub compute_delay_us: u32,
    /// Print JSON instead of the text report.
    #[arg(long)]
    pub json: bool,
}

impl DesignArgs {
    /// The placement targets the options give.
    pub fn targets(&self) -> Targets {
        Targets {
            pi_omega_n_rad_s: self.pi_wn,
            pi_zeta: self.pi_zeta,
            sf_omega_n_rad_s: self.sf_wn,
            sf_zeta: self.sf_zeta,
            observer_speedup: self.observer_speedup,
            pi_kp_factor: self.pi_kp_factor,
            sf_kv_factor: self.sf_kv_factor,
            compute_delay_s: f64::from(self.compute_delay_us) * 1e-6,
            ..Targets::default()
        }
    }
}

/// Worst case over the corners of the uncertainty box (R_a, K_t, K_e,
/// M_t, K_f at value ± uncertainty): largest pole radius, smallest margins.
#[derive(Debug, Clone, Copy)]
pub struct Robustness {
    pub corners: usize,
    pub radius: f64,
    pub gain_margin_db: f64,
    pub phase_margin_deg: f64,
}

fn robustness(file: &ParamFile, d: &Design, t: &Targets) -> Robustness {
    let base = file.plant();
    let u = [
        file.r_a.uncertainty,
        file.k_t.uncertainty,
        file.k_e.uncertainty,
        file.m_total.uncertainty,
        file.k_viscous.uncertainty,
    ];
    let mut out = Robustness {
        corners: 0,
        radius: 0.0,
        gain_margin_db: f64::INFINITY,
        phase_margin_deg: f64::INFINITY,
    };
    let obs = design::firmware_observer_model();
    for mask in 0..32u32 {
        let sgn = |b: u32| if mask & (1 << b) != 0 { 1.0 } else { -1.0 };
        let p = Plant {
            r_a_ohm: base.r_a_ohm + sgn(0) * u[0],
            k_t_nm_per_a: base.k_t_nm_per_a + sgn(1) * u[1],
            k_e_v_s_per_rad: base.k_e_v_s_per_rad + sgn(2) * u[2],
            m_total_kg: base.m_total_kg + sgn(3) * u[3],
            k_viscous_n_per_m_s: (base.k_viscous_n_per_m_s + sgn(4) * u[4]).max(0.0),
            ..base
        };
        let s = linear::SampledPlant::new(&p, linear::TS_S, t.compute_delay_s, t.measurement);
        let l = if let Some((kp, ki)) = design::pi_from_wire(&d.config) {
            design::pi_loop(&s, kp, ki)
        } else if let Some((k, l)) = design::sf_from_wire(&d.config) {
            design::sf_loop(&s, &obs, l, k)
        } else {
            continue;
        };
        let r = design::spectral_radius(&design::eigenvalues(&l.closed()));
        let m = l.margins(linear::TS_S);
        out.corners += 1;
        out.radius = out.radius.max(r);
        out.gain_margin_db = out.gain_margin_db.min(m.gain_margin_db);
        out.phase_margin_deg = out.phase_margin_deg.min(m.phase_margin_deg);
    }
    out
}

fn pole_text(z: &sledge_ident::design::Complex<f64>) -> String {
    let (wn, zeta) = design::s_of(*z, linear::TS_S);
    if z.im.abs() < 1e-9 {
        format!("z = {:.4}  ({wn:.0} rad/s)", z.re)
    } else {
        format!(
            "z = {:.4} ± {:.4}j  (ω_n {wn:.0} rad/s, ζ {zeta:.2})",
            z.re,
            z.im.abs()
        )
    }
}

fn margins_text(m: &Margins) -> String {
    format!(
        "gain margin {:.1} dB at {:.0} rad/s, phase margin {:.1}° at {:.0} rad/s",
        m.gain_margin_db, m.phase_crossover_rad_s, m.phase_margin_deg, m.gain_crossover_rad_s
    )
}

pub fn config_lines(c: &ControllerConfig) -> Vec<(&'static str, i64)> {
    match *c {
        ControllerConfig::OpenLoop { voltage_mv } => vec![("voltage_mv", voltage_mv.into())],
        ControllerConfig::Pid {
            kp_uv_per_mm_s,
            ti_us,
            td_us,
        } => vec![
            ("kp_uv_per_mm_s", kp_uv_per_mm_s.into()),
            ("ti_us", ti_us.into()),
            ("td_us", td_us.into()),
        ],
        ControllerConfig::PiAntiWindup {
            kp_uv_per_mm_s,
            ti_us,
            ka_ppm,
        } => vec![
            ("kp_uv_per_mm_s", kp_uv_per_mm_s.into()),
            ("ti_us", ti_us.into()),
            ("ka_ppm", ka_ppm.into()),
        ],
        ControllerConfig::StateFeedback {
            k_current_mv_per_a,
            k_speed_uv_per_mm_s,
            k_integral_uv_per_mm,
            l_current_ua_per_mm_s,
            l_speed_ppm,
        } => vec![
            ("k_current_mv_per_a", k_current_mv_per_a.into()),
            ("k_speed_uv_per_mm_s", k_speed_uv_per_mm_s.into()),
            ("k_integral_uv_per_mm", k_integral_uv_per_mm.into()),
            ("l_current_ua_per_mm_s", l_current_ua_per_mm_s.into()),
            ("l_speed_ppm", l_speed_ppm.into()),
        ],
    }
}

/// A controller's `kind` as a campaign file writes it.
pub fn config_kind(c: &ControllerConfig) -> &'static str {
    match c {
        ControllerConfig::OpenLoop { .. } => "open-loop",
        ControllerConfig::Pid { .. } => "pid",
        ControllerConfig::PiAntiWindup { .. } => "pi-anti-windup",
        ControllerConfig::StateFeedback { .. } => "state-feedback",
    }
}

/// The campaign with the designed gains and the file's stop rule: fast and
/// slow travel for each; with `validate` (the parameter file, absolute) a
/// `[validate]` table, so every run of it is compared with the model the
/// gains were designed on.
pub fn campaign_toml(
    d: &Designs,
    stop_rule: StopRule,
    origin: &str,
    validate: Option<&std::path::Path>,
) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Written by `sledge-bench design` from {origin}.");
    let _ = writeln!(s, "name = \"designed\"");
    let _ = writeln!(
        s,
        "description = \"pole placement on the sampled, delayed loop from {}\"",
        origin.replace('\\', "/").replace('"', "'")
    );
    let _ = writeln!(s, "sequences = [\"fast-travel\", \"slow-travel\"]");
    for (name, kind, des) in [
        ("designed-pi", "pi-anti-windup", &d.pi),
        ("designed-sf", "state-feedback", &d.state_feedback),
    ] {
        let _ = writeln!(s, "\n[[controller]]\nname = \"{name}\"\nkind = \"{kind}\"");
        for (k, v) in config_lines(&des.config) {
            let _ = writeln!(s, "{k} = {v}");
        }
        let _ = writeln!(
            s,
            "stop_fast_approach_mm_s = {}\nstop_fast_decel_mm_s2 = {}",
            stop_rule.fast_approach_mm_s, stop_rule.fast_decel_mm_s2
        );
    }
    if let Some(p) = validate {
        // A TOML basic string: the path's backslashes and quotes escaped.
        let quoted = toml::Value::String(p.display().to_string()).to_string();
        let _ = writeln!(s, "\n[validate]\nparams = {quoted}");
    }
    s
}

/// The stop rule of a parameter file (the gravity term counted downhill).
pub fn file_stop_rule(f: &ParamFile) -> Result<StopRule, sledge_ident::stop::StopRuleError> {
    sledge_ident::stop::stop_rule(&f.plant(), f.gravity.as_ref().map_or(0.0, |g| g.value))
}

fn stop_rule_text(r: &StopRule) -> String {
    let e = sledge_core::profile::FAST.end;
    let per_mm_s2 =
        f64::from(sledge_core::profile::Approach::from_rule(200, 10_000).stop_c_q4sq_per_count)
            / 10_000.0;
    format!(
        "end of a fast move (sent after each controller selection): approach {} mm/s, stop rule a_stop = (F_c − |F_g| + drag·v_app/2)/M_t = {} mm/s² (the firmware's compiled: {} mm/s, {:.0} mm/s²; the coast from the approach speed takes {:.0} % of the {:.1} mm approach)",
        r.fast_approach_mm_s,
        r.fast_decel_mm_s2,
        e.approach_q4 / 16,
        f64::from(e.stop_c_q4sq_per_count) / per_mm_s2,
        sledge_ident::stop::COAST_SHARE_OF_APPROACH * 100.0,
        f64::from(sledge_core::profile::FAST.approach_counts) * sledge_core::model::metres_per_count() * 1e3,
    )
}

fn report(file: &ParamFile, origin: &str, t: &Targets, d: &Designs) -> String {
    let p = file.plant();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "plant from {origin}: τ = {:.1} ms (L_a neglected), electrical pole {:.0} rad/s, loop: Ts = {} ms, compute delay {:.0} µs, speed = M/T mean over the period",
        p.time_constant_s() * 1e3,
        p.r_a_ohm / p.l_a_h,
        linear::TS_S * 1e3,
        t.compute_delay_s * 1e6
    );
    for (title, des) in [
        ("PI with anti-windup", &d.pi),
        (
            "observer-based state feedback with integral action",
            &d.state_feedback,
        ),
    ] {
        let _ = writeln!(s, "\n{title}");
        let _ = writeln!(
            s,
            "  gains (SI):   {}",
            des.gains_si
                .iter()
                .map(|(n, v, u)| format!("{n} = {v:.5} {u}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let _ = writeln!(
            s,
            "  gains (wire): {}",
            config_lines(&des.config)
                .iter()
                .map(|(n, v)| format!("{n} = {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        for z in &des.placed {
            let _ = writeln!(s, "  placed:       {}", pole_text(z));
        }
        if des.proportional_factor != 1.0 {
            let _ = writeln!(
                s,
                "  root locus:   proportional gain × {:.2} after the placement (the placed poles moved with it)",
                des.proportional_factor
            );
        }
        let _ = writeln!(s, "  closed loop ({} poles, wire gains):", des.poles.len());
        for z in des.poles.iter().filter(|z| z.im >= -1e-12) {
            let _ = writeln!(s, "    {}", pole_text(z));
        }
        let _ = writeln!(s, "  margins:      {}", margins_text(&des.margins));
        let r = robustness(file, des, t);
        let _ = writeln!(
            s,
            "  ± uncertainty ({} corners of R_a, K_t, K_e, M_t, K_f): largest |z| {:.4}, gain margin ≥ {:.1} dB, phase margin ≥ {:.1}°{}",
            r.corners,
            r.radius,
            r.gain_margin_db,
            r.phase_margin_deg,
            if r.radius >= 1.0 { "  UNSTABLE at a corner" } else { "" }
        );
    }
    let _ = writeln!(
        s,
        "\nobserver (firmware's nominal model): {}",
        d.observer_poles
            .iter()
            .filter(|z| z.im >= -1e-12)
            .map(pole_text)
            .collect::<Vec<_>>()
            .join("; ")
    );
    s
}

fn json(d: &Designs) -> serde_json::Value {
    let one = |des: &Design| {
        serde_json::json!({
            "wire": config_lines(&des.config).into_iter().collect::<std::collections::BTreeMap<_, _>>(),
            "si": des.gains_si.iter().map(|(n, v, u)| serde_json::json!({"name": n, "value": v, "unit": u})).collect::<Vec<_>>(),
            "poles": des.poles.iter().map(|z| [z.re, z.im]).collect::<Vec<_>>(),
            "placed": des.placed.iter().map(|z| [z.re, z.im]).collect::<Vec<_>>(),
            "gain_margin_db": des.margins.gain_margin_db,
            "phase_margin_deg": des.margins.phase_margin_deg,
            "gain_crossover_rad_s": des.margins.gain_crossover_rad_s,
            "phase_crossover_rad_s": des.margins.phase_crossover_rad_s,
        })
    };
    serde_json::json!({
        "pi_anti_windup": one(&d.pi),
        "state_feedback": one(&d.state_feedback),
        "observer_poles": d.observer_poles.iter().map(|z| [z.re, z.im]).collect::<Vec<_>>(),
    })
}

/// A parameter file as plant settings (absolute values) for the virtual
/// device, through the one plant-variation mechanism
/// (`sledge_plant::PlantOverrides`).
pub fn params_overrides(path: &std::path::Path) -> Result<sledge_plant::PlantOverrides> {
    Ok(file_overrides(&ParamFile::load(path)?)?)
}

pub fn file_overrides(
    f: &ParamFile,
) -> Result<sledge_plant::PlantOverrides, sledge_plant::OverrideError> {
    let pairs = [
        ("r_a_ohm", f.r_a.value),
        ("l_a_h", f.l_a.value),
        ("k_t_nm_per_a", f.k_t.value),
        ("k_e_v_s_per_rad", f.k_e.value),
        ("r_m_m", f.r_m.value),
        ("m_total_kg", f.m_total.value),
        ("m_sledge_kg", f.m_sledge.value),
        ("f_static_n", f.f_static.value),
        ("f_coulomb_n", f.f_coulomb.value),
        ("k_viscous_n_per_m_s", f.k_viscous.value),
        ("supply_v", f.supply.value),
    ];
    let mut text = pairs
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(",");
    // A gravity term (a tilted bench) is the plant's layout angle through
    // the sledge's mass (eq. 6); one beyond the sledge's weight is refused
    // by the angle's range check.
    if let Some(g) = &f.gravity {
        let angle = sledge_ident::identify::layout_angle_of_fit_deg(
            g.value,
            g.uncertainty,
            f.m_sledge.value,
            sledge_core::model::G_M_S2,
        )
        .unwrap_or(if g.value < 0.0 { 91.0 } else { -91.0 });
        text.push_str(&format!(",layout_angle_deg={angle}"));
    }
    text.parse()
}

/// Smallest linear margins a candidate must keep on the file's plant to be
/// checked in closed loop (classical floors: 6 dB, 30°).
const MIN_GAIN_MARGIN_DB: f64 = 6.0;
const MIN_PHASE_MARGIN_DEG: f64 = 30.0;
/// Largest pole radius of a candidate (a slower loop is not a design).
const MAX_POLE_RADIUS: f64 = 0.95;

/// The grid `design` searches: ω_n (rad/s) × ζ × root-locus factor on the
/// proportional gain, both laws.
const SEARCH_OMEGA_N: [f64; 5] = [80.0, 100.0, 120.0, 140.0, 160.0];
const SEARCH_ZETA: [f64; 3] = [0.9, 0.7, 0.5];
const SEARCH_FACTOR: [f64; 4] = [1.0, 1.5, 2.0, 3.0];

/// Which of the two laws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Law {
    Pi,
    StateFeedback,
}

/// Plant noise seeds of the closed-loop check: the arrival speed and the
/// rest depend on the tick the brake fires on, which noise (and, over the
/// PTY, where in a period a command lands) moves; one seed ranks, the best
/// few are checked at all and judged by their worst.
const CHECK_SEEDS: [u64; 3] = [0, 1, 2];
/// The host's answer to `MoveFinished` (the clamp request) is held back
/// this long in the check, ms. In lock step the clamp would land in the
/// next period and stop the still-coasting sledge at once, so the rest
/// and end-stop contact the check judges would be better than the bench's:
/// over the PTY the clamp came 19 and 43 periods after `MoveFinished` in a
/// fast-travel recording. 60 ms: the shorted motor stops the sledge from
/// the approach speed before it, so the move is judged as if there were no
/// clamp, as on the bench.
pub const CHECK_HOST_LATENCY_MS: u32 = 60;
/// How many of the best candidates on the first seed are checked on all.
const CHECK_FINALISTS: usize = 4;

/// One run of the closed-loop check.
#[derive(Debug, Clone)]
pub struct CheckRun {
    pub sequence: String,
    pub seed: u64,
    pub verdict: sledge_judge::eval::Verdict,
    /// The worst relative margin to a limit over the run's measurements
    /// other than travel time (0.1 = 10 % inside the limit; ≤ 0 = failed).
    /// Travel time is left out of the ranking (it must pass): the profile
    /// sets it, every candidate is within a few ms, and it would always be
    /// the smallest margin; arrival speed, rest and overshoot are what the
    /// gains change.
    pub margin: f64,
    /// Measured travel times and arrival speeds, `name = value unit`.
    pub figures: Vec<String>,
    /// What failed, if anything.
    pub failed: Vec<String>,
}

/// The closed-loop check of one design on one plant.
#[derive(Debug, Clone)]
pub struct Check {
    pub runs: Vec<CheckRun>,
}

impl Check {
    pub fn passed(&self) -> bool {
        !self.runs.is_empty()
            && self
                .runs
                .iter()
                .all(|r| r.verdict == sledge_judge::eval::Verdict::Pass)
    }
    pub fn margin(&self) -> f64 {
        self.runs
            .iter()
            .map(|r| r.margin)
            .fold(f64::INFINITY, f64::min)
    }
}

/// The relative distance of a measurement to its limits (only limits away
/// from 0: a count that must be 0 has no scale, its verdict speaks).
fn relative_margin(m: &sledge_judge::eval::Measurement) -> f64 {
    let mut out = f64::INFINITY;
    if m.name.starts_with("travel_time") {
        return out;
    }
    if !m.value.is_finite() {
        return f64::NEG_INFINITY;
    }
    if let Some(h) = m.high.filter(|h| *h != 0.0) {
        out = out.min((h - m.value) / h.abs());
    }
    if let Some(l) = m.low.filter(|l| *l != 0.0) {
        out = out.min((m.value - l) / l.abs());
    }
    out
}

/// Runs `config` through `sequences` on `plant` (the virtual device in lock
/// step) and judges each run with the bench's evaluator: the measured slot
/// crossing, arrival speed, rest, end-stop contact, oscillation.
pub fn closed_loop_check(
    plant: &sledge_plant::PlantOverrides,
    stop_rule: Option<StopRule>,
    config: ControllerConfig,
    sequences: &[sledge_judge::plan::SequenceKind],
    seeds: &[u64],
) -> Check {
    use sledge_judge::plan::sequence_mode;
    use sledge_judge::sequences::plan_for;
    let name = match config {
        ControllerConfig::PiAntiWindup { .. } => "pi-anti-windup",
        _ => "state-feedback",
    };
    let runs = sequences
        .iter()
        .flat_map(|seq| seeds.iter().map(move |&seed| (seq.clone(), seed)))
        .map(|(seq, seed)| {
            let mode = sequence_mode(&seq).unwrap_or(sledge_protocol::ModeRequest::Fast);
            let Ok(mut plan) = plan_for(seq.clone(), mode, name, config, 1) else {
                return CheckRun {
                    sequence: seq.name(),
                    seed,
                    verdict: sledge_judge::eval::Verdict::Error,
                    margin: f64::NEG_INFINITY,
                    figures: Vec::new(),
                    failed: vec!["no plan".into()],
                };
            };
            plan.plant = plant.clone();
            plan.plant_seed = Some(seed);
            if let Some(rule) = stop_rule {
                plan.set_stop_rule(rule);
            }
            // The clamp request after each move, delayed as over a link.
            let mut steps = Vec::with_capacity(plan.steps.len() + 4);
            for s in plan.steps.drain(..) {
                if matches!(s, sledge_judge::plan::Step::Clamp { .. }) {
                    steps.push(sledge_judge::plan::Step::Wait {
                        ms: CHECK_HOST_LATENCY_MS,
                    });
                }
                steps.push(s);
            }
            plan.steps = steps;
            let (r, _, _, _) = crate::sweep::run_one(&plan, false);
            let margin = r
                .measurements
                .iter()
                .map(relative_margin)
                .fold(f64::INFINITY, f64::min);
            let figures = r
                .measurements
                .iter()
                .filter(|m| {
                    m.name.starts_with("travel_time[") || m.name.starts_with("arrival_speed[")
                })
                .map(|m| format!("{} = {:.3} {}", m.name, m.value, m.unit))
                .collect();
            let mut failed: Vec<String> = r
                .measurements
                .iter()
                .filter(|m| m.verdict != sledge_judge::eval::Verdict::Pass)
                .map(|m| format!("{} = {:.3} {}", m.name, m.value, m.unit))
                .collect();
            failed.extend(r.errors.iter().cloned());
            CheckRun {
                sequence: seq.name(),
                seed,
                verdict: r.verdict,
                margin: if r.verdict == sledge_judge::eval::Verdict::Pass {
                    margin
                } else {
                    margin.min(0.0)
                },
                figures,
                failed,
            }
        })
        .collect();
    Check { runs }
}

/// A design chosen by the closed-loop check, with what it was chosen over.
#[derive(Debug, Clone)]
pub struct Chosen {
    pub design: Design,
    pub targets: Targets,
    /// Candidates placed / kept by the margins / checked in closed loop
    /// and passing.
    pub placed: usize,
    pub kept: usize,
    pub passed: usize,
    pub check: Check,
}

pub(crate) fn law_targets(law: Law, t: &Targets) -> (f64, f64, f64) {
    match law {
        Law::Pi => (t.pi_omega_n_rad_s, t.pi_zeta, t.pi_kp_factor),
        Law::StateFeedback => (t.sf_omega_n_rad_s, t.sf_zeta, t.sf_kv_factor),
    }
}

pub(crate) fn with_law_targets(law: Law, base: &Targets, wn: f64, zeta: f64, f: f64) -> Targets {
    let mut t = *base;
    match law {
        Law::Pi => {
            t.pi_omega_n_rad_s = wn;
            t.pi_zeta = zeta;
            t.pi_kp_factor = f;
        }
        Law::StateFeedback => {
            t.sf_omega_n_rad_s = wn;
            t.sf_zeta = zeta;
            t.sf_kv_factor = f;
        }
    }
    t
}

/// Places every target of the grid (or only `base` if `fixed`) and keeps
/// the stable ones with margins (all placed ones if `fixed`): how many were
/// placed, and those kept.
pub(crate) fn candidates(
    law: Law,
    plant: &Plant,
    base: &Targets,
    fixed: bool,
) -> Result<(usize, Vec<(Targets, Design)>)> {
    let mut grid: Vec<Targets> = vec![*base];
    if !fixed {
        for wn in SEARCH_OMEGA_N {
            for zeta in SEARCH_ZETA {
                for f in SEARCH_FACTOR {
                    grid.push(with_law_targets(law, base, wn, zeta, f));
                }
            }
        }
    }
    let pick = |d: &Designs| match law {
        Law::Pi => d.pi.clone(),
        Law::StateFeedback => d.state_feedback.clone(),
    };
    let placed: Vec<(Targets, Design)> = grid
        .iter()
        .filter_map(|t| design::design(plant, t).ok().map(|d| (*t, pick(&d))))
        .collect();
    if placed.is_empty() {
        // The base targets' own error says why.
        design::design(plant, base).context("design")?;
    }
    let n_placed = placed.len();
    let kept: Vec<(Targets, Design)> = placed
        .into_iter()
        .filter(|(_, d)| {
            fixed
                || (design::spectral_radius(&d.poles) <= MAX_POLE_RADIUS
                    && d.margins.gain_margin_db >= MIN_GAIN_MARGIN_DB
                    && d.margins.phase_margin_deg >= MIN_PHASE_MARGIN_DEG)
        })
        .collect();
    Ok((n_placed, kept))
}

/// Places every target of the grid (or only `base` if `fixed`), keeps the
/// stable ones with margins, checks them in closed loop on `plant` (fast
/// travel; slow travel too for the winner) and returns the one with the
/// largest worst-case margin to the limits.
fn choose(
    law: Law,
    plant: &Plant,
    overrides: &sledge_plant::PlantOverrides,
    stop_rule: Option<StopRule>,
    base: &Targets,
    fixed: bool,
) -> Result<Chosen> {
    use rayon::prelude::*;
    use sledge_judge::plan::SequenceKind;
    let (n_placed, kept) = candidates(law, plant, base, fixed)?;
    let n_kept = kept.len();
    let rank = |a: &Check, b: &Check| {
        (a.passed(), a.margin())
            .partial_cmp(&(b.passed(), b.margin()))
            .unwrap_or(std::cmp::Ordering::Equal)
    };
    let mut checked: Vec<(Targets, Design, Check)> = kept
        .into_par_iter()
        .map(|(t, d)| {
            let c = closed_loop_check(
                overrides,
                stop_rule,
                d.config,
                &[SequenceKind::FastTravel],
                &CHECK_SEEDS[..1],
            );
            (t, d, c)
        })
        .collect();
    let n_passed = checked.iter().filter(|(_, _, c)| c.passed()).count();
    checked.sort_by(|a, b| rank(&b.2, &a.2));
    checked.truncate(CHECK_FINALISTS);
    let finalists: Vec<(Targets, Design, Check)> = checked
        .into_par_iter()
        .map(|(t, d, mut c)| {
            c.runs.extend(
                closed_loop_check(
                    overrides,
                    stop_rule,
                    d.config,
                    &[SequenceKind::FastTravel],
                    &CHECK_SEEDS[1..],
                )
                .runs,
            );
            (t, d, c)
        })
        .collect();
    let best = finalists
        .into_iter()
        .max_by(|a, b| rank(&a.2, &b.2))
        .ok_or_else(|| {
            anyhow::anyhow!(
                "no design with gain margin ≥ {MIN_GAIN_MARGIN_DB} dB, phase margin ≥ {MIN_PHASE_MARGIN_DEG}° and poles within |z| ≤ {MAX_POLE_RADIUS} on this plant"
            )
        })?;
    let (t, d, mut check) = best;
    check.runs.extend(
        closed_loop_check(
            overrides,
            stop_rule,
            d.config,
            &[SequenceKind::SlowTravel],
            &CHECK_SEEDS[..1],
        )
        .runs,
    );
    Ok(Chosen {
        design: d,
        targets: t,
        placed: n_placed,
        kept: n_kept,
        passed: n_passed,
        check,
    })
}

fn chosen_text(title: &str, c: &Chosen, fixed: bool) -> String {
    let mut s = String::new();
    let (wn, zeta, f) = match c.design.config {
        ControllerConfig::PiAntiWindup { .. } => law_targets(Law::Pi, &c.targets),
        _ => law_targets(Law::StateFeedback, &c.targets),
    };
    let _ = writeln!(
        s,
        "{title}: {} ω_n {wn:.0} rad/s, ζ {zeta:.2}, proportional gain × {f:.2} along the root locus{}",
        if fixed { "targets as given:" } else { "chosen by the closed-loop check:" },
        if fixed {
            String::new()
        } else {
            format!(
                " ({} targets placed, {} with ≥ {MIN_GAIN_MARGIN_DB} dB / {MIN_PHASE_MARGIN_DEG}° and |z| ≤ {MAX_POLE_RADIUS}, {} passing fast travel)",
                c.placed, c.kept, c.passed
            )
        }
    );
    for r in &c.check.runs {
        let _ = writeln!(
            s,
            "  {} (seed {}) on the file's plant: {} (worst margin to a limit but travel time {:.0} %): {}{}",
            r.sequence,
            r.seed,
            r.verdict.as_str(),
            r.margin * 100.0,
            r.figures.join(", "),
            if r.failed.is_empty() {
                String::new()
            } else {
                format!("; failed: {}", r.failed.join(", "))
            }
        );
    }
    s
}

fn check_json(c: &Chosen) -> serde_json::Value {
    serde_json::json!({
        "passed": c.check.passed(),
        "margin": c.check.margin(),
        "candidates_placed": c.placed,
        "candidates_kept": c.kept,
        "candidates_passed": c.passed,
        "proportional_factor": c.design.proportional_factor,
        "runs": c.check.runs.iter().map(|r| serde_json::json!({
            "sequence": r.sequence,
            "seed": r.seed,
            "verdict": r.verdict.as_str(),
            "margin": r.margin,
            "figures": r.figures,
            "failed": r.failed,
        })).collect::<Vec<_>>(),
    })
}

pub fn design_cmd(args: DesignArgs) -> Result<i32> {
    let (file, origin) = match &args.params {
        Some(p) => (ParamFile::load(p)?, p.display().to_string()),
        None => (ParamFile::nominal(), "the paper's values".to_string()),
    };
    let t = args.targets();
    debug_assert_eq!(t.measurement, Measurement::MeanOverPeriod);
    // The base targets must place: their error is the clearest message.
    design::design(&file.plant(), &t).context("design")?;
    let overrides = file_overrides(&file).context("the parameter file as a plant")?;
    let plant = file.plant();
    let stop_rule = file_stop_rule(&file).context("the parameter file's stop rule")?;
    let pi = choose(Law::Pi, &plant, &overrides, Some(stop_rule), &t, args.fixed)?;
    let sf = choose(
        Law::StateFeedback,
        &plant,
        &overrides,
        Some(stop_rule),
        &t,
        args.fixed,
    )?;
    let observer = design::design(&plant, &sf.targets).context("design")?;
    let d = Designs {
        pi: pi.design.clone(),
        state_feedback: sf.design.clone(),
        observer_poles: observer.observer_poles,
    };
    if args.json {
        let mut j = json(&d);
        j["pi_anti_windup"]["check"] = check_json(&pi);
        j["state_feedback"]["check"] = check_json(&sf);
        j["stop_rule"] = serde_json::json!({
            "fast_approach_mm_s": stop_rule.fast_approach_mm_s,
            "fast_decel_mm_s2": stop_rule.fast_decel_mm_s2,
        });
        crate::say!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        let _ = crate::console::out(&report(&file, &origin, &t, &d));
        crate::say!("\n{}", stop_rule_text(&stop_rule));
        crate::say!(
            "\nclosed-loop check (virtual device in lock step with the file's plant, judged by the bench's evaluator):"
        );
        let _ = crate::console::out(&chosen_text("PI with anti-windup", &pi, args.fixed));
        let _ = crate::console::out(&chosen_text("state feedback", &sf, args.fixed));
    }
    if let Some(out) = &args.campaign {
        let params = match &args.params {
            Some(p) => Some(
                std::fs::canonicalize(p).with_context(|| format!("locating {}", p.display()))?,
            ),
            None => None,
        };
        std::fs::write(
            out,
            campaign_toml(&d, stop_rule, &origin, params.as_deref()),
        )
        .with_context(|| format!("writing {}", out.display()))?;
        if !args.json {
            crate::say!("\ncampaign written to {}", out.display());
        }
    }
    let failed: Vec<&str> = [("PI", &pi), ("state feedback", &sf)]
        .into_iter()
        .filter(|(_, c)| !c.check.passed())
        .map(|(n, _)| n)
        .collect();
    if failed.is_empty() {
        Ok(0)
    } else {
        crate::note!(
            "design: {} failed the closed-loop check on the file's plant (see the report): the gains are written but not expected to pass",
            failed.join(" and ")
        );
        Ok(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sledge_judge::campaign::Campaign;

    #[test]
    fn the_written_campaign_is_a_valid_campaign_with_the_designed_gains() {
        let d = design::design(&Plant::nominal(), &Targets::default()).unwrap();
        let rule = file_stop_rule(&ParamFile::nominal()).unwrap();
        let text = campaign_toml(
            &d,
            rule,
            "a \"quoted\" C:\\path.toml",
            Some(std::path::Path::new("/a \"quoted\" dir/b.toml")),
        );
        let c = Campaign::parse(&text, "designed.toml").unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(c.controllers.len(), 2);
        assert_eq!(c.controllers[0].config, d.pi.config);
        assert_eq!(c.controllers[1].config, d.state_feedback.config);
        assert!(c.controllers.iter().all(|c| c.stop_rule == Some(rule)));
        assert_eq!(
            c.validate.as_ref().map(|v| v.params.clone()),
            Some("/a \"quoted\" dir/b.toml".into())
        );
        let plans = c.plans();
        assert_eq!(plans.len(), 4);
        // Every plan sends the rule right after its controller selection.
        for p in &plans {
            let i = p
                .steps
                .iter()
                .position(|s| matches!(s, sledge_judge::plan::Step::SelectController(_)))
                .unwrap();
            assert_eq!(p.steps[i + 1], sledge_judge::plan::Step::SetStopRule(rule));
        }
    }

    #[test]
    fn a_parameter_file_becomes_the_virtual_plant() {
        let mut f = ParamFile::nominal();
        f.m_total.value = 0.7;
        f.r_a.value = 12.5;
        let o = file_overrides(&f).unwrap();
        let mut p = sledge_plant::PlantParams::default();
        let mut delay = 200;
        o.apply(&mut p, &mut delay).unwrap();
        assert_eq!(p.m_total_kg, 0.7);
        assert_eq!(p.r_a_ohm, 12.5);
        assert_eq!(
            p.k_viscous_n_per_m_s,
            sledge_core::model::K_VISCOUS_N_PER_M_S
        );
        assert_eq!(delay, 200);
        // The nominal file is the default plant.
        let mut q = sledge_plant::PlantParams::default();
        file_overrides(&ParamFile::nominal())
            .unwrap()
            .apply(&mut q, &mut delay)
            .unwrap();
        assert_eq!(q, sledge_plant::PlantParams::default());
    }

    #[test]
    fn nominal_parameters_are_robust_to_their_own_uncertainty() {
        let f = ParamFile::nominal();
        let t = Targets::default();
        let d = design::design(&f.plant(), &t).unwrap();
        for des in [&d.pi, &d.state_feedback] {
            let r = robustness(&f, des, &t);
            assert_eq!(r.corners, 32);
            assert!(r.radius < 1.0 && r.gain_margin_db > 6.0, "{r:?}");
        }
    }

    /// The parameter file of a simulated plant (what a perfect
    /// identification would write).
    fn file_of(p: &sledge_plant::PlantParams) -> ParamFile {
        let mut f = ParamFile::nominal();
        for (e, v) in [
            (&mut f.r_a, p.r_a_ohm),
            (&mut f.k_t, p.k_t_nm_per_a),
            (&mut f.k_e, p.k_e_v_s_per_rad),
            (&mut f.m_total, p.m_total_kg),
            (&mut f.f_static, p.f_static_n),
            (&mut f.f_coulomb, p.f_coulomb_n),
            (&mut f.k_viscous, p.k_viscous_n_per_m_s),
        ] {
            e.value = v;
        }
        f
    }

    /// The designed gains in closed loop (core + nonlinear plant in lock
    /// step), judged by the bench's evaluator from the measured track: the
    /// slot crossing in the 1 mm band, the arrival speed there, the rest,
    /// end-stop contact, oscillation. With the file's stop rule both laws
    /// pass fast and slow travel on the paper's plant and on the 25 %
    /// heavier, less frictional plant of the e2e test. With the firmware's
    /// compiled rule the state feedback's best on that plant arrived at
    /// 0.27-0.30 m/s and coasted into the end stop (notes of issue 13).
    #[test]
    fn designed_gains_pass_the_measured_judgement() {
        let t = Targets::default();
        let nominal = sledge_plant::PlantParams::default();
        let n = nominal.clone();
        let perturbed = sledge_plant::PlantParams {
            m_total_kg: n.m_total_kg * 1.25,
            f_coulomb_n: n.f_coulomb_n * 0.8,
            f_static_n: n.f_static_n * 0.85,
            k_viscous_n_per_m_s: n.k_viscous_n_per_m_s * 1.3,
            r_a_ohm: n.r_a_ohm * 1.15,
            k_t_nm_per_a: n.k_t_nm_per_a * 1.1,
            k_e_v_s_per_rad: n.k_e_v_s_per_rad * 1.1,
            ..n
        };
        for (name, p, laws) in [
            ("nominal", &nominal, &[Law::Pi, Law::StateFeedback][..]),
            ("perturbed", &perturbed, &[Law::Pi, Law::StateFeedback][..]),
        ] {
            let f = file_of(p);
            let o = file_overrides(&f).unwrap();
            let rule = Some(file_stop_rule(&f).unwrap());
            for &law in laws {
                let c = choose(law, &f.plant(), &o, rule, &t, false).unwrap();
                let sequences: Vec<&str> =
                    c.check.runs.iter().map(|r| r.sequence.as_str()).collect();
                assert!(
                    sequences.contains(&"fast-travel") && sequences.contains(&"slow-travel"),
                    "{sequences:?}"
                );
                assert!(c.check.passed(), "{name} {law:?}: {:#?}", c.check.runs);
                // Not just inside: clear of the limits (arrival, rest, overshoot).
                assert!(
                    c.check.margin() > 0.2,
                    "{name} {law:?}: {:#?}",
                    c.check.runs
                );
                // The same gains in the campaign file.
                let d = design::design(&f.plant(), &c.targets).unwrap();
                let again = match law {
                    Law::Pi => d.pi.config,
                    Law::StateFeedback => d.state_feedback.config,
                };
                assert_eq!(again, c.design.config);
            }
        }
        // The old default (placement only) on the perturbed plant: since
        // the firmware learns its load at homing it passes too, but the
        // search (which places it first) keeps at least its margin.
        let f = file_of(&perturbed);
        let o = file_overrides(&f).unwrap();
        let rule = Some(file_stop_rule(&f).unwrap());
        let old = choose(Law::Pi, &f.plant(), &o, rule, &t, true).unwrap();
        let chosen = choose(Law::Pi, &f.plant(), &o, rule, &t, false).unwrap();
        assert!(
            chosen.check.margin() >= old.check.margin(),
            "{} < {}",
            chosen.check.margin(),
            old.check.margin()
        );
        // And the compiled stop rule fails the state feedback there: the
        // check tells the rules apart too.
        let compiled = choose(Law::StateFeedback, &f.plant(), &o, None, &t, false).unwrap();
        assert!(!compiled.check.passed(), "{:#?}", compiled.check.runs);
    }
}
