//! `sledge-bench validate --params FILE RECORDING…` (Sec. 5, Fig. 12):
//! the recorded armature voltage of every control period is replayed
//! through the nonlinear model with the file's parameters (the paper's
//! model: no sensor noise, no friction irregularities), and model and
//! measurement are compared: RMS speed error, the time constant both
//! imply, an overlay plot. A drift above the threshold is a finding
//! (exit 1), so a board that wears or a model that is wrong shows up.
//!
//! Only driven samples are compared and fitted ([`Sample::driven`]): at a
//! stop the M/T estimate decays over several periods while the braked
//! model is at 0, and an end-stop impact is beyond the model; with them the
//! model of the very plant that was recorded showed 5.1 % RMS and a 33 %
//! τ difference, without them 0.55 % and −0.3 %.
//!
//! The model restarts at every start from rest at the recorded position,
//! so position errors do not accumulate between moves. Like the virtual
//! device, a period's new voltage reaches the bridge after the compute
//! delay (300 µs, the image's); the model's speed is its mean over the period, as the
//! M/T estimator measures it.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use sledge_core::io::{ActuatorOutputs, CONTROL_PERIOD_US, PWM_PERIOD_COUNTS};
use sledge_ident::fit;
use sledge_ident::ParamFile;
use sledge_plant::{Plant, PlantParams};
use sledge_protocol::{Flags, SledgeState, Telemetry};

/// The time constant is compared only if the driven speeds span this much
/// (a step; the open-loop steps of `identify` span 0 to 0.6-0.95 m/s, its
/// break-away creep 0.25 m/s), m/s.
pub const MIN_STEP_SPAN_M_S: f64 = 0.4;
/// Fewer driven samples than this (0.2 s of moves) compare nothing.
pub const MIN_DRIVEN_SAMPLES: usize = 50;

#[derive(clap::Args, Debug, Clone)]
pub struct ValidateArgs {
    /// Parameter file of the model (as `identify` writes it).
    #[arg(long)]
    pub params: PathBuf,
    /// Recordings (MCAP) to compare against.
    #[arg(required = true)]
    pub recordings: Vec<PathBuf>,
    /// Drift threshold, %: RMS speed error (of the peak speed) or
    /// time-constant error above it is a finding.
    #[arg(long, default_value_t = 5.0)]
    pub threshold_pct: f64,
    /// Write an overlay plot (SVG) per recording into this folder.
    #[arg(long)]
    pub plot_dir: Option<PathBuf>,
    /// Compute delay of the board, µs.
    #[arg(long, default_value_t = 200)]
    pub compute_delay_us: u32,
    /// Print the result as JSON instead of the text report.
    #[arg(long)]
    pub json: bool,
}

/// Model against measurement for one recording.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Drift {
    pub recording: String,
    pub samples: usize,
    pub peak_speed_m_s: f64,
    pub rms_speed_error_m_s: f64,
    pub rms_speed_error_pct: f64,
    pub rms_current_error_a: f64,
    pub tau_measured_s: Option<f64>,
    pub tau_model_s: Option<f64>,
    pub tau_error_pct: Option<f64>,
    /// Samples the figures are taken over (driven, see [`Sample::driven`]).
    pub driven_samples: usize,
    pub finding: bool,
    /// Why it is a finding (empty if not).
    pub why: Vec<String>,
    #[serde(skip)]
    pub trace: Vec<Sample>,
}

/// One control period, model beside measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub tick: u32,
    pub measured_m_s: f64,
    pub model_m_s: f64,
    pub measured_a: f64,
    pub model_a: f64,
    /// Armature voltage commanded for the period that follows, V.
    pub voltage_v: f64,
    /// The motor drove the sledge through the period ending here (both ends
    /// in a moving state, a voltage applied, clear of the end stops). The
    /// comparison and the τ fits use only these: at a stop the M/T
    /// estimate decays over several periods while the braked model is at 0
    /// already, and an end-stop impact is not in the model's linear part;
    /// both are measurement artefacts, not model drift.
    pub driven: bool,
}

fn moving(s: SledgeState) -> bool {
    matches!(
        s,
        SledgeState::Accelerating
            | SledgeState::Cruising
            | SledgeState::Decelerating
            | SledgeState::Approaching
    )
}

fn outputs(t: &Telemetry, supply_v: f64) -> ActuatorOutputs {
    let counts = (f64::from(t.voltage_mv) * 1e-3 / supply_v * f64::from(PWM_PERIOD_COUNTS))
        .round()
        .clamp(-f64::from(PWM_PERIOD_COUNTS), f64::from(PWM_PERIOD_COUNTS)) as i16;
    ActuatorOutputs {
        pwm_counts: counts,
        // The core brakes whenever it is not moving and outputs nothing.
        brake: counts == 0 && !moving(t.state),
        clamps_engaged: false,
    }
}

/// Whether `x` (m) is clear of both end stops by more than a millimetre
/// (slots 1 and 6 sit `END_STOP_OVERTRAVEL_M` inside them).
fn clear_of_end_stops(x_m: f64, pitch_m: f64) -> bool {
    let last = f64::from(sledge_core::model::SLOT_COUNT - 1) * pitch_m;
    let margin = sledge_core::model::END_STOP_OVERTRAVEL_M - 1e-3;
    x_m > -margin && x_m < last + margin
}

/// Replays `telemetry` through the model; returns one [`Sample`] per period
/// while the sledge moves, in the recording or in the model.
pub fn replay_model(telemetry: &[Telemetry], base: &PlantParams, delay_us: u32) -> Vec<Sample> {
    let ts = f64::from(CONTROL_PERIOD_US) * 1e-6;
    let delay = delay_us.min(CONTROL_PERIOD_US);
    let mut out = Vec::new();
    let mut plant: Option<Plant> = None;
    let mut prev_out = ActuatorOutputs::default();
    for w in telemetry.windows(2) {
        let (t, next) = (w[0], w[1]);
        // A gap, or a position not yet referenced (homing): resynchronise
        // at the next start from rest.
        if next.tick != t.tick.wrapping_add(1) || !t.flags.contains(Flags::HOMED) {
            plant = None;
            continue;
        }
        let o = outputs(&t, base.supply_v);
        let at_rest = !moving(t.state) && t.speed_um_s == 0;
        if plant.is_none() || (at_rest && moving(next.state)) {
            if !at_rest {
                continue;
            }
            let p = PlantParams {
                initial_position_m: f64::from(t.position_um) * 1e-6,
                ..base.clone()
            };
            plant = Some(Plant::new(p, 0));
            prev_out = o;
        }
        let Some(pl) = plant.as_mut() else { continue };
        let x0 = pl.state().position_m;
        pl.advance(&prev_out, delay);
        pl.advance(&o, CONTROL_PERIOD_US - delay);
        prev_out = o;
        let st = pl.state();
        let model_v = (st.position_m - x0) / ts;
        let meas_v = f64::from(next.speed_um_s) * 1e-6;
        if moving(next.state) || meas_v != 0.0 || model_v.abs() > 1e-4 {
            let x_m = f64::from(next.position_um) * 1e-6;
            let driven = moving(t.state)
                && moving(next.state)
                && t.voltage_mv != 0
                && !st.stuck
                && clear_of_end_stops(x_m, base.slot_pitch_m)
                && clear_of_end_stops(f64::from(t.position_um) * 1e-6, base.slot_pitch_m);
            out.push(Sample {
                tick: next.tick,
                measured_m_s: meas_v,
                model_m_s: model_v,
                measured_a: f64::from(next.current_ma) * 1e-3,
                model_a: st.current_a,
                voltage_v: f64::from(next.voltage_mv) * 1e-3,
                driven,
            });
        }
    }
    out
}

/// The time constant an input-output fit `v⁺ = α·v + b·u + c·sgn(v)`
/// implies (τ = −Ts/ln α; the M/T means obey the same recursion), over
/// consecutive driven samples above 0.04 m/s (below, stiction). With one
/// voltage per direction (a single open-loop step) `u` and `sgn(v)` are
/// collinear: then `v⁺ = α·v + β₊·[v > 0] + β₋·[v < 0]`, the same α.
fn tau_of(trace: &[Sample], model: bool) -> Option<f64> {
    let ts = f64::from(CONTROL_PERIOD_US) * 1e-6;
    let v = |r: &Sample| if model { r.model_m_s } else { r.measured_m_s };
    let mut pairs = Vec::new();
    for w in trace.windows(2) {
        if w[1].tick != w[0].tick.wrapping_add(1)
            || !(w[0].driven && w[1].driven)
            || v(&w[0]).abs() < 0.04
        {
            continue;
        }
        pairs.push((v(&w[0]), w[0].voltage_v, v(&w[1])));
    }
    let y: Vec<f64> = pairs.iter().map(|p| p.2).collect();
    let with_u: Vec<Vec<f64>> = pairs
        .iter()
        .map(|&(v0, u, _)| vec![v0, u, v0.signum()])
        .collect();
    let by_direction: Vec<Vec<f64>> = pairs
        .iter()
        .map(|&(v0, _, _)| {
            vec![
                v0,
                f64::from(u8::from(v0 > 0.0)),
                f64::from(u8::from(v0 < 0.0)),
            ]
        })
        .collect();
    let l = fit::least_squares(&with_u, &y, "input-output fit")
        .or_else(|_| fit::least_squares(&by_direction, &y, "input-output fit"))
        .ok()?;
    let a = l.beta[0];
    (0.0 < a && a < 1.0).then(|| -ts / a.ln())
}

pub fn drift(
    name: &str,
    telemetry: &[Telemetry],
    base: &PlantParams,
    delay_us: u32,
    threshold_pct: f64,
) -> Drift {
    let trace = replay_model(telemetry, base, delay_us);
    let driven: Vec<&Sample> = trace.iter().filter(|r| r.driven).collect();
    let n = driven.len().max(1) as f64;
    let peak = driven
        .iter()
        .map(|r| r.measured_m_s.abs())
        .fold(0.0, f64::max);
    let rms_v = (driven
        .iter()
        .map(|r| (r.measured_m_s - r.model_m_s).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    let rms_i = (driven
        .iter()
        .map(|r| (r.measured_a - r.model_a).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    // τ is a step response's figure: judged only where the driven speeds
    // span a step (a slow creep's fit is all stiction and Coulomb friction).
    let (lo, hi) = driven.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), r| {
        let v = r.measured_m_s.abs();
        (lo.min(v), hi.max(v))
    });
    let step = hi - lo >= MIN_STEP_SPAN_M_S;
    let tau_m = tau_of(&trace, false).filter(|_| step);
    let tau_s = tau_of(&trace, true).filter(|_| step);
    let tau_err = match (tau_m, tau_s) {
        (Some(m), Some(s)) => Some((s - m) / m * 100.0),
        _ => None,
    };
    let rms_pct = if peak > 0.0 {
        rms_v / peak * 100.0
    } else {
        0.0
    };
    let mut why = Vec::new();
    if rms_pct > threshold_pct {
        why.push(format!(
            "RMS speed error {rms_pct:.1} % of the peak speed > {threshold_pct} %"
        ));
    }
    if let Some(e) = tau_err.filter(|e| e.abs() > threshold_pct) {
        why.push(format!(
            "time-constant error {e:+.1} % beyond ±{threshold_pct} %"
        ));
    }
    Drift {
        recording: name.to_string(),
        samples: trace.len(),
        peak_speed_m_s: peak,
        rms_speed_error_m_s: rms_v,
        rms_speed_error_pct: rms_pct,
        rms_current_error_a: rms_i,
        tau_measured_s: tau_m,
        tau_model_s: tau_s,
        tau_error_pct: tau_err,
        driven_samples: driven.len(),
        finding: !why.is_empty(),
        why,
        trace,
    }
}

/// Fig. 12 style, through plotters: measured and model speed, current and
/// the replayed armature voltage against time, on numeric axes with units.
/// A gap in the trace (between moves) breaks the lines.
pub fn overlay_svg(d: &Drift) -> String {
    use crate::report::chart::{self, Axis, Figure};
    use plotters::prelude::*;
    let (w, h) = (1000u32, 760u32);
    let fig = Figure::new(w, h, &format!("{} — model vs measurement", d.recording));
    let ts = f64::from(CONTROL_PERIOD_US) * 1e-6;
    let t0 = d.trace.first().map_or(0, |r| r.tick);
    let t = |r: &Sample| f64::from(r.tick.wrapping_sub(t0)) * ts;
    // Runs of consecutive periods.
    let mut runs: Vec<&[Sample]> = Vec::new();
    let mut start = 0;
    for k in 1..=d.trace.len() {
        if k == d.trace.len() || d.trace[k].tick != d.trace[k - 1].tick.wrapping_add(1) {
            runs.push(&d.trace[start..k]);
            start = k;
        }
    }
    let time = Axis::from(0.0, d.trace.last().map_or(1.0, t).max(ts), 12.0);
    type Series = (fn(&Sample) -> f64, &'static str, RGBColor);
    let panels: [(&str, &str, &[Series]); 3] = [
        (
            "speed",
            "speed [m/s]",
            &[
                (|r| r.measured_m_s, "measured", chart::BLUE),
                (|r| r.model_m_s, "model", chart::VERMILLION),
            ],
        ),
        (
            "current",
            "current [A]",
            &[
                (|r| r.measured_a, "measured", chart::BLUE),
                (|r| r.model_a, "model", chart::VERMILLION),
            ],
        ),
        (
            "voltage",
            "voltage [V]",
            &[(|r| r.voltage_v, "applied", chart::GREEN)],
        ),
    ];
    let drawn = (|| -> Result<(), DrawingAreaErrorKind<std::io::Error>> {
        let (head, body) = fig.root.split_vertically(40);
        fig.tags.set("title");
        head.draw(&Text::new(
            format!(
                "{} — model vs measurement: RMS speed error {:.1} %, τ error {}",
                d.recording,
                d.rms_speed_error_pct,
                d.tau_error_pct
                    .map_or("n/a".to_string(), |e| format!("{e:+.1} %"))
            ),
            (82, 12),
            ("sans-serif", 17),
        ))?;
        let areas = body.split_evenly((panels.len(), 1));
        for (i, (name, desc, series)) in panels.iter().enumerate() {
            let (lo, hi) = d.trace.iter().fold((0.0f64, 0.0f64), |(lo, hi), r| {
                series
                    .iter()
                    .fold((lo, hi), |(lo, hi), (f, _, _)| (lo.min(f(r)), hi.max(f(r))))
            });
            let y = Axis::nice(lo, hi, 6.0);
            let bottom = i + 1 == panels.len();
            let mut c = ChartBuilder::on(&areas[i])
                .margin_left(10)
                .margin_right(20)
                .margin_top(8)
                .x_label_area_size(if bottom { 44 } else { 24 })
                .y_label_area_size(72)
                .build_cartesian_2d(time.coord(), y.coord())?;
            fig.tags.set("axis");
            let (fx, fy) = (|v: &f64| time.label(*v), |v: &f64| y.label(*v));
            let mut mesh = c.configure_mesh();
            mesh.x_label_formatter(&fx)
                .y_label_formatter(&fy)
                .y_desc(*desc)
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 15))
                .bold_line_style(RGBColor(0xe4, 0xe4, 0xe4));
            if bottom {
                mesh.x_desc("time [s] (driven periods only are compared)");
            }
            mesh.draw()?;
            for (f, label, colour) in series.iter() {
                fig.tags.set(&format!("{name}-{label}"));
                for (k, run) in runs.iter().enumerate() {
                    let pts: Vec<(f64, f64)> = run.iter().map(|r| (t(r), f(r))).collect();
                    let pts = chart::decimate(&pts, time.lo, time.hi, 900);
                    let style = colour.stroke_width(1);
                    let anno = c.draw_series(LineSeries::new(pts, style))?;
                    if k == 0 {
                        anno.label(*label).legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 18, y)], style)
                        });
                    }
                }
            }
            fig.tags.set("legend");
            if !d.trace.is_empty() {
                c.configure_series_labels()
                    .position(SeriesLabelPosition::UpperRight)
                    .background_style(WHITE.mix(0.85))
                    .border_style(chart::GREY)
                    .label_font(("sans-serif", 14))
                    .draw()?;
            }
            fig.tags.clear();
        }
        Ok(())
    })();
    if let Err(e) = drawn {
        tracing::warn!("{}", chart::drawing_error(e));
    }
    fig.finish()
}

/// The model of a parameter file, ready to be compared with runs: what
/// `validate` does per recording and `run --validate FILE` (or a
/// campaign's `[validate]`) per run, so a board that wears or a model that
/// is wrong shows up in every campaign's report.
#[derive(Debug, Clone)]
pub struct Validation {
    pub params: PathBuf,
    pub threshold_pct: f64,
    plant: PlantParams,
    delay_us: u32,
}

impl Validation {
    /// Reads the parameter file; a bad file or threshold is an error
    /// naming it (before anything runs).
    pub fn load(params: &Path, threshold_pct: f64, compute_delay_us: u32) -> Result<Validation> {
        if !(threshold_pct.is_finite() && threshold_pct > 0.0) {
            anyhow::bail!("drift threshold {threshold_pct} %: need a positive percentage");
        }
        let file = ParamFile::load(params)?;
        let mut plant = PlantParams::ideal();
        let mut delay_us = compute_delay_us;
        crate::model_cmd::file_overrides(&file)?
            .apply(&mut plant, &mut delay_us)
            .with_context(|| format!("{} as a plant", params.display()))?;
        Ok(Validation {
            params: params.to_path_buf(),
            threshold_pct,
            plant,
            delay_us,
        })
    }

    /// The model of one run: the file's plant with what the plan did to
    /// the simulated plant (identify's added mass); a board's
    /// operator-placed mass is not recorded.
    fn model_for(&self, plan: &sledge_judge::plan::RunPlan) -> PlantParams {
        let mut model = self.plant.clone();
        for sim in &plan.sim_setup {
            if let sledge_protocol::SimCommand::SetAddedMass { mass_g } = sim {
                model.added_mass_kg = f64::from(*mass_g) * 1e-3;
            }
        }
        model
    }

    /// Model against one run's telemetry.
    pub fn drift(
        &self,
        name: &str,
        plan: &sledge_judge::plan::RunPlan,
        telemetry: &[Telemetry],
    ) -> Drift {
        drift(
            name,
            telemetry,
            &self.model_for(plan),
            self.delay_us,
            self.threshold_pct,
        )
    }

    /// Adds the comparison to a judged run: a note with the figures, and
    /// a finding if the run drifts from the model beyond the threshold (a
    /// finding, not a verdict: the sledge did what it did; the model of it
    /// is what is off).
    pub fn annotate(
        &self,
        result: &mut sledge_judge::eval::RunResult,
        data: &sledge_judge::eval::RunData,
    ) {
        let d = self.drift(&result.plan.run_name, &result.plan, &data.telemetry);
        let file = self.params.display();
        if d.driven_samples < MIN_DRIVEN_SAMPLES {
            result.notes.push(format!(
                "validate against {file}: not comparable ({} driven samples, fewer than {MIN_DRIVEN_SAMPLES})",
                d.driven_samples
            ));
            return;
        }
        let tau = d
            .tau_error_pct
            .map_or("n/a (no step)".into(), |e| format!("{e:+.1} %"));
        result.notes.push(format!(
            "validate against {file}: RMS speed error {:.2} % of {:.3} m/s, τ error {tau}, over {} driven samples (threshold ±{} %)",
            d.rms_speed_error_pct, d.peak_speed_m_s, d.driven_samples, self.threshold_pct
        ));
        if d.finding {
            result.findings.push(format!(
                "the run drifts from the model of {file}: {} (`sledge-bench validate --params {file} RECORDING --plot-dir DIR` overlays them)",
                d.why.join("; ")
            ));
        }
    }
}

pub fn validate_cmd(args: ValidateArgs) -> Result<i32> {
    if !(args.threshold_pct.is_finite() && args.threshold_pct > 0.0) {
        anyhow::bail!(
            "--threshold-pct {}: need a positive percentage",
            args.threshold_pct
        );
    }
    let v = Validation::load(&args.params, args.threshold_pct, args.compute_delay_us)?;
    let mut drifts = Vec::new();
    for path in &args.recordings {
        let r = sledge_record::replay::load(path)
            .with_context(|| format!("reading {}", path.display()))?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let d = v.drift(&name, &r.plan, &r.data.telemetry);
        if let Some(dir) = &args.plot_dir {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
            let out = dir.join(Path::new(&name).with_extension("validate.svg"));
            std::fs::write(&out, overlay_svg(&d))
                .with_context(|| format!("writing {}", out.display()))?;
        }
        drifts.push(d);
    }
    let thin: Vec<&Drift> = drifts
        .iter()
        .filter(|d| d.driven_samples < MIN_DRIVEN_SAMPLES)
        .collect();
    if args.json {
        crate::say!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "params": args.params.display().to_string(),
                "threshold_pct": args.threshold_pct,
                "min_driven_samples": MIN_DRIVEN_SAMPLES,
                "runs": drifts,
            }))?
        );
    } else {
        crate::say!(
            "model {} against {} recording(s); drift threshold ±{} % (RMS speed error of the peak speed, time-constant error), over driven samples only",
            args.params.display(),
            drifts.len(),
            args.threshold_pct
        );
        for d in &drifts {
            crate::say!(
                "{}: {} samples, {} driven; RMS speed error {:.4} m/s = {:.2} % of {:.3} m/s; RMS current error {:.3} A; τ measured {}, model {} ({}): {}",
                d.recording,
                d.samples,
                d.driven_samples,
                d.rms_speed_error_m_s,
                d.rms_speed_error_pct,
                d.peak_speed_m_s,
                d.rms_current_error_a,
                d.tau_measured_s.map_or("n/a".into(), |t| format!("{:.1} ms", t * 1e3)),
                d.tau_model_s.map_or("n/a".into(), |t| format!("{:.1} ms", t * 1e3)),
                d.tau_error_pct.map_or("n/a".into(), |e| format!("{e:+.1} %")),
                if d.finding {
                    format!("DRIFT ({})", d.why.join("; "))
                } else if d.driven_samples < MIN_DRIVEN_SAMPLES {
                    "not comparable".to_string()
                } else {
                    "ok".to_string()
                }
            );
        }
    }
    let drifted = drifts.iter().filter(|d| d.finding).count();
    if drifted > 0 {
        crate::note!(
            "validate: {drifted} of {} recording(s) drift from the model of {} beyond ±{} %",
            drifts.len(),
            args.params.display(),
            args.threshold_pct
        );
        return Ok(1);
    }
    if !thin.is_empty() {
        crate::note!(
            "validate: nothing to compare in {}: fewer than {MIN_DRIVEN_SAMPLES} driven samples (moves with the motor driving, clear of the end stops)",
            thin.iter()
                .map(|d| d.recording.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
        return Ok(2);
    }
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sledge_core::DeviceConfig;
    use sledge_protocol::{Command, ControllerConfig, DeviceMessage, HostMessage};
    use sledge_virtual::{SimConfig, Simulation};

    /// Telemetry of open-loop moves 1 → 5 → 1 on `plant`, in process.
    fn telemetry_of(plant: PlantParams) -> Vec<Telemetry> {
        let mut s = Simulation::new(SimConfig {
            plant,
            seed: 1,
            device: DeviceConfig {
                controller: ControllerConfig::OpenLoop { voltage_mv: 11_200 },
                watchdog_ms: 0,
                ..DeviceConfig::default()
            },
            baud: None,
            ..SimConfig::default()
        });
        let mut out = Vec::new();
        let take = |s: &mut Simulation, out: &mut Vec<Telemetry>| {
            for m in s.take_messages().into_iter().flatten() {
                if let DeviceMessage::Telemetry(t) = m.message {
                    out.push(t);
                }
            }
        };
        assert!(s.run_until(5_000, |s| s.device().state() == SledgeState::Idle));
        for slot in [5, 1, 5] {
            s.send(&HostMessage::Command(Command::MoveTo { slot }))
                .unwrap();
            for _ in 0..500 {
                s.step_period();
                take(&mut s, &mut out);
            }
        }
        out
    }

    #[test]
    fn the_model_of_the_plant_itself_has_no_drift_a_wrong_mass_has() {
        let truth = PlantParams::default();
        let tel = telemetry_of(truth.clone());
        assert!(tel.len() > 1_000);
        let model = PlantParams::ideal();
        let same = drift("same", &tel, &model, 200, 5.0);
        let summary = |d: &Drift| {
            format!(
                "{} samples ({} driven), rms {:.2} %, τ {:?} vs {:?}",
                d.samples, d.driven_samples, d.rms_speed_error_pct, d.tau_measured_s, d.tau_model_s
            )
        };
        eprintln!("same: {}", summary(&same));
        assert!(!same.finding, "{}", summary(&same));
        assert!(
            same.rms_speed_error_pct < 2.0,
            "{}",
            same.rms_speed_error_pct
        );
        assert!(
            same.tau_error_pct.unwrap().abs() < 3.0,
            "{:?}",
            same.tau_error_pct
        );
        let heavy = PlantParams {
            m_total_kg: truth.m_total_kg * 1.3,
            k_viscous_n_per_m_s: truth.k_viscous_n_per_m_s * 1.3,
            ..PlantParams::ideal()
        };
        let off = drift("off", &tel, &heavy, 200, 5.0);
        eprintln!("heavy: {}", summary(&off));
        assert!(off.finding, "{}", summary(&off));
        assert!(
            off.why.iter().any(|w| w.contains("time-constant error")),
            "{:?}",
            off.why
        );
        assert!(off.tau_error_pct.unwrap() > 5.0, "{:?}", off.tau_error_pct);
        let svg = overlay_svg(&off);
        if std::env::var_os("SLEDGE_DUMP_PLOTS").is_some() {
            std::fs::write("/tmp/overlay.svg", &svg).unwrap();
        }
        for class in [
            "speed-measured",
            "speed-model",
            "current-measured",
            "current-model",
            "voltage-applied",
        ] {
            assert!(svg.contains(&format!("<g class=\"{class}\">")), "{class}");
        }
        // Numeric axes with units, round ticks.
        use crate::report::chart::check;
        let axis = check::texts_in(&svg, "axis");
        for unit in ["speed [m/s]", "current [A]", "voltage [V]"] {
            assert!(axis.iter().any(|t| t == unit), "{unit}: {axis:?}");
        }
        assert!(axis.iter().any(|t| t.starts_with("time [s]")), "{axis:?}");
        let axes = check::axes(&axis);
        assert!(axes.len() >= 6, "{axes:?}");
        for a in axes {
            assert!(a.len() >= 3 && check::round_steps(&a), "{a:?}");
        }
        let legend = check::texts_in(&svg, "legend");
        assert!(legend.iter().any(|t| t == "model") && legend.iter().any(|t| t == "measured"));
        // Nothing to compare: no finding, no panic.
        let empty = drift("empty", &[], &model, 200, 5.0);
        assert_eq!(empty.samples, 0);
        assert!(!empty.finding);
        assert!(overlay_svg(&empty).ends_with("</svg>\n"));
    }
}
