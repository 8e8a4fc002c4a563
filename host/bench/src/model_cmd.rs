//! `sledge-bench design`: controller gains from a parameter file (pole
//! placement on the sampled, delayed loop, `sledge_ident::design`), printed
//! with their closed-loop poles and margins, and written as a campaign.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result};
use sledge_ident::design::{self, Design, Designs, Margins, Targets};
use sledge_ident::linear::{self, Measurement};
use sledge_ident::{ParamFile, Plant};
use sledge_protocol::ControllerConfig;

#[derive(clap::Args, Debug, Clone)]
pub struct DesignArgs {
    /// Parameter file (TOML, as `sledge-bench identify` writes it); default:
    /// the paper's values.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Write a campaign (fast and slow travel with both designed controllers) here.
    #[arg(long)]
    pub campaign: Option<PathBuf>,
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
    /// Time from the sample to the new output, µs (the virtual device's 200).
    #[arg(long, default_value_t = 200)]
    pub compute_delay_us: u32,
    /// Print JSON instead of the text report.
    #[arg(long)]
    pub json: bool,
}

impl DesignArgs {
    fn targets(&self) -> Targets {
        Targets {
            pi_omega_n_rad_s: self.pi_wn,
            pi_zeta: self.pi_zeta,
            sf_omega_n_rad_s: self.sf_wn,
            sf_zeta: self.sf_zeta,
            observer_speedup: self.observer_speedup,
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

fn config_lines(c: &ControllerConfig) -> Vec<(&'static str, i64)> {
    match *c {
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
        _ => Vec::new(),
    }
}

/// The campaign with the designed gains: fast and slow travel for each.
pub fn campaign_toml(d: &Designs, origin: &str) -> String {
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
    }
    s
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
    let text = pairs
        .iter()
        .map(|(k, v)| format!("{k}={v}"))
        .collect::<Vec<_>>()
        .join(",");
    text.parse()
}

pub fn design_cmd(args: DesignArgs) -> Result<i32> {
    let (file, origin) = match &args.params {
        Some(p) => (ParamFile::load(p)?, p.display().to_string()),
        None => (ParamFile::nominal(), "the paper's values".to_string()),
    };
    let t = args.targets();
    debug_assert_eq!(t.measurement, Measurement::MeanOverPeriod);
    let d = design::design(&file.plant(), &t).context("design")?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&json(&d))?);
    } else {
        print!("{}", report(&file, &origin, &t, &d));
    }
    if let Some(out) = &args.campaign {
        std::fs::write(out, campaign_toml(&d, &origin))
            .with_context(|| format!("writing {}", out.display()))?;
        if !args.json {
            println!("\ncampaign written to {}", out.display());
        }
    }
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::campaign::Campaign;

    #[test]
    fn the_written_campaign_is_a_valid_campaign_with_the_designed_gains() {
        let d = design::design(&Plant::nominal(), &Targets::default()).unwrap();
        let text = campaign_toml(&d, "a \"quoted\" C:\\path.toml");
        let c = Campaign::parse(&text, "designed.toml").unwrap_or_else(|e| panic!("{e}\n{text}"));
        assert_eq!(c.controllers.len(), 2);
        assert_eq!(c.controllers[0].1, d.pi.config);
        assert_eq!(c.controllers[1].1, d.state_feedback.config);
        assert_eq!(c.plans().len(), 4);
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
}
