//! `sledge-bench design --robust SWEEP.toml`: gains for the worst case over
//! a sweep's plants, not for one plant.
//!
//! `design` checks a candidate on the parameter file's plant. A product
//! meets its requirements over production spread, both orientations and a
//! motor change, which a sweep describes; so here every candidate the
//! placement keeps (the same grid and margins as `design`) runs the sweep's
//! sequences on every plant of it, in process, judged and classified as
//! the sweep judges (infeasible runs do not count). The winner has the
//! best worst group (controller × mode) pass rate, then the most passes,
//! then the largest worst margin to a limit, travel time included, so a
//! pass at 0.799 s ranks below one at 0.75 s. It is then checked on
//! [`CHECK_SEEDS`] plant seeds of every point, and a sweep campaign is
//! written: the same `[sweep]` (and `[plant]`, `[limits]`) tables, the
//! paper's presets and the designed controllers.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use rayon::prelude::*;
use sledge_ident::design::{Design, Targets};
use sledge_ident::{ParamFile, Plant};
use sledge_judge::campaign::{Campaign, CampaignController};
use sledge_judge::eval::Measurement;
use sledge_protocol::{ControllerConfig, ModeRequest, StopRule};

use crate::model_cmd::{self, Law};
use crate::sweep::{judge_plan, Outcome};

/// Plant seeds per point of the final check (the "at least 10").
pub const CHECK_SEEDS: u32 = 10;
/// The pass rate every controller × mode group must reach on the check.
pub const GROUP_PASS_TARGET: f64 = 0.95;

/// How one controller did over a set of runs.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Score {
    /// Per mode (fast, slow): passed, failed, infeasible, error.
    pub groups: Vec<(ModeRequest, [usize; 4])>,
    /// Worst relative margin to a limit over the feasible runs (travel
    /// time included; ≤ 0: something failed).
    pub margin: f64,
    /// Per orientation label ("horizontal", "slot 6 up", "slot 1 up") and
    /// mode: passed, failed, infeasible, error.
    pub by_orientation: Vec<((String, ModeRequest), [usize; 4])>,
    /// Each failed run's name and what failed.
    pub fails: Vec<String>,
}

impl Score {
    fn add(list: &mut Vec<(ModeRequest, [usize; 4])>, mode: ModeRequest, slot: usize) {
        match list.iter_mut().find(|(m, _)| *m == mode) {
            Some((_, c)) => c[slot] += 1,
            None => {
                let mut c = [0; 4];
                c[slot] += 1;
                list.push((mode, c));
            }
        }
    }

    /// The lowest pass rate over the feasible runs of a mode (1 without any).
    pub fn worst_group(&self) -> f64 {
        self.groups.iter().map(|(_, c)| rate(c)).fold(1.0, f64::min)
    }

    pub fn passed(&self) -> usize {
        self.groups.iter().map(|(_, c)| c[0]).sum()
    }

    fn key(&self) -> (f64, usize, f64) {
        (self.worst_group(), self.passed(), self.margin)
    }
}

/// Passed over feasible (passed + failed + error); 1 with none.
pub fn rate(c: &[usize; 4]) -> f64 {
    let feasible = c[0] + c[1] + c[3];
    if feasible == 0 {
        1.0
    } else {
        c[0] as f64 / feasible as f64
    }
}

/// A measurement's relative distance to its limits, travel time included
/// (`design`'s own ranking leaves it out: on one plant it always passes).
fn margin(m: &Measurement) -> f64 {
    if m.high.is_none() && m.low.is_none() {
        return f64::INFINITY;
    }
    if !m.value.is_finite() {
        return f64::NEG_INFINITY;
    }
    let mut out = f64::INFINITY;
    if let Some(h) = m.high.filter(|h| *h != 0.0) {
        out = out.min((h - m.value) / h.abs());
    }
    if let Some(l) = m.low.filter(|l| *l != 0.0) {
        out = out.min((m.value - l) / l.abs());
    }
    if m.verdict != sledge_judge::eval::Verdict::Pass {
        out = out.min(0.0);
    }
    out
}

fn orientation(plan: &sledge_judge::plan::RunPlan) -> String {
    use sledge_plant::{Param, Setting};
    let mut deg = match plan.plant.get(Param::LayoutAngle) {
        Some(Setting::Absolute(d)) => d,
        _ => 0.0,
    };
    for c in &plan.sim_setup {
        if let sledge_protocol::SimCommand::SetLayoutAngle { angle_mdeg } = c {
            deg = f64::from(*angle_mdeg) * 1e-3;
        }
    }
    if deg.abs() < 1.0 {
        "horizontal".into()
    } else if deg > 0.0 {
        format!("slot 6 up ({deg:.0}°)")
    } else {
        format!("slot 1 up ({deg:.0}°)")
    }
}

/// Runs `ctl` over every plant of `sweep` (its sequences, `seeds` plant
/// seeds per point) and scores it.
pub fn score(sweep: &Campaign, ctl: &CampaignController, seeds: u32) -> Score {
    let mut c = sweep.clone();
    c.controllers = vec![ctl.clone()];
    c.repetitions = seeds.max(1);
    // Each worker makes its plan from the index (R7).
    let judged: Vec<_> = (0..c.run_count())
        .into_par_iter()
        .filter_map(|i| c.plan_at(i))
        .map(|p| (judge_plan(&p), p.mode, orientation(&p), p.run_name))
        .collect();
    let mut s = Score {
        margin: f64::INFINITY,
        ..Score::default()
    };
    for (j, mode, orient, name) in judged {
        let slot = match j.outcome {
            Outcome::Pass => 0,
            Outcome::Fail => 1,
            Outcome::Infeasible => 2,
            Outcome::Error => 3,
        };
        Score::add(&mut s.groups, mode, slot);
        match s
            .by_orientation
            .iter_mut()
            .find(|((o, m), _)| *o == orient && *m == mode)
        {
            Some((_, c)) => c[slot] += 1,
            None => {
                let mut c = [0; 4];
                c[slot] += 1;
                s.by_orientation.push(((orient, mode), c));
            }
        }
        if slot == 2 {
            continue;
        }
        let worst = j
            .measurements
            .iter()
            .map(margin)
            .fold(f64::INFINITY, f64::min);
        s.margin = s.margin.min(if slot == 0 { worst } else { worst.min(0.0) });
        if slot != 0 {
            let what: Vec<String> = j
                .measurements
                .iter()
                .filter(|m| m.verdict != sledge_judge::eval::Verdict::Pass)
                .map(|m| format!("{} = {:.3} {}", m.name, m.value, m.unit))
                .chain(j.errors.iter().cloned())
                .take(4)
                .collect();
            s.fails.push(format!("{name}: {}", what.join(", ")));
        }
    }
    s.by_orientation.sort_by(|a, b| a.0 .0.cmp(&b.0 .0));
    s
}

/// The controller a design stands for in a campaign.
fn controller(name: &str, d: &Design, stop_rule: StopRule) -> CampaignController {
    CampaignController {
        name: name.into(),
        config: d.config,
        stop_rule: Some(stop_rule),
    }
}

/// One law's robust choice.
#[derive(Debug, Clone)]
pub struct RobustChoice {
    pub law_name: &'static str,
    pub targets: Targets,
    pub design: Design,
    pub candidates: usize,
    /// On one plant seed per point (the ranking).
    pub screen: Score,
    /// On [`CHECK_SEEDS`] plant seeds per point.
    pub check: Score,
}

fn choose(
    law: Law,
    plant: &Plant,
    base: &Targets,
    sweep: &Campaign,
    stop_rule: StopRule,
) -> Result<RobustChoice> {
    let (name, law_name) = match law {
        Law::Pi => ("robust-pi", "PI with anti-windup"),
        Law::StateFeedback => ("robust-sf", "state feedback"),
    };
    let (_, kept) = model_cmd::candidates(law, plant, base, false)?;
    if kept.is_empty() {
        bail!("{law_name}: no candidate with the design's margins on this plant");
    }
    let n = kept.len();
    let mut best: Option<(Targets, Design, Score)> = None;
    for (t, d) in kept {
        let s = score(sweep, &controller(name, &d, stop_rule), 1);
        let better = best.as_ref().is_none_or(|(_, _, b)| {
            s.key()
                .partial_cmp(&b.key())
                .is_some_and(|o| o == std::cmp::Ordering::Greater)
        });
        if better {
            best = Some((t, d, s));
        }
    }
    let Some((targets, design, screen)) = best else {
        bail!("{law_name}: no candidate scored");
    };
    let check = score(sweep, &controller(name, &design, stop_rule), CHECK_SEEDS);
    Ok(RobustChoice {
        law_name,
        targets,
        design,
        candidates: n,
        screen,
        check,
    })
}

fn mode_name(m: ModeRequest) -> &'static str {
    match m {
        ModeRequest::Fast => "fast",
        ModeRequest::Slow => "slow",
        ModeRequest::Auto => "auto",
    }
}

fn counts_text(c: &[usize; 4]) -> String {
    format!(
        "{} pass, {} fail, {} infeasible{} ({:.1} % of feasible)",
        c[0],
        c[1],
        c[2],
        if c[3] > 0 {
            format!(", {} error", c[3])
        } else {
            String::new()
        },
        rate(c) * 100.0
    )
}

/// The report of one choice.
pub fn choice_text(c: &RobustChoice) -> String {
    let mut s = String::new();
    let (wn, zeta, f) = match c.design.config {
        ControllerConfig::PiAntiWindup { .. } => model_cmd::law_targets(Law::Pi, &c.targets),
        _ => model_cmd::law_targets(Law::StateFeedback, &c.targets),
    };
    let _ = writeln!(
        s,
        "{}: ω_n {wn} rad/s, ζ {zeta}, gain factor {f} (best of {} candidates by the worst mode's pass rate, then passes, then the worst margin {:+.1} % to a limit, travel time included)",
        c.law_name,
        c.candidates,
        c.screen.margin * 100.0
    );
    for (k, v) in model_cmd::config_lines(&c.design.config) {
        let _ = writeln!(s, "  {k} = {v}");
    }
    let _ = writeln!(s, "  check on {CHECK_SEEDS} plant seeds of every point:");
    for ((orient, mode), counts) in &c.check.by_orientation {
        let _ = writeln!(
            s,
            "    {:5} {orient:22} {}",
            mode_name(*mode),
            counts_text(counts)
        );
    }
    for (mode, counts) in &c.check.groups {
        let _ = writeln!(
            s,
            "    {:5} {:22} {}",
            mode_name(*mode),
            "all",
            counts_text(counts)
        );
    }
    for f in c.check.fails.iter().take(5) {
        let _ = writeln!(s, "    failed: {f}");
    }
    if c.check.fails.len() > 5 {
        let _ = writeln!(s, "    … and {} more failed runs", c.check.fails.len() - 5);
    }
    s
}

/// The tables of `sweep_file` a written campaign keeps: `[sweep]`,
/// `[plant]`, `[limits]`, the sequences.
fn kept_tables(sweep_file: &Path) -> Result<toml::Table> {
    let text = std::fs::read_to_string(sweep_file)
        .with_context(|| format!("reading {}", sweep_file.display()))?;
    let all: toml::Table = text
        .parse()
        .with_context(|| format!("parsing {}", sweep_file.display()))?;
    let mut kept = toml::Table::new();
    for k in [
        "sequences",
        "slot_pairs",
        "modes",
        "repetitions",
        "plant",
        "limits",
        "sweep",
    ] {
        if let Some(v) = all.get(k) {
            kept.insert(k.into(), v.clone());
        }
    }
    Ok(kept)
}

/// A sweep campaign: `sweep_file`'s plants, the paper's presets and the
/// robust controllers.
pub fn campaign_toml(
    sweep_file: &Path,
    name: &str,
    choices: &[RobustChoice],
    stop_rule: StopRule,
) -> Result<String> {
    let kept = kept_tables(sweep_file)?;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Written by `sledge-bench design --robust {}`: its plants, the paper's presets",
        sweep_file.display()
    );
    let _ = writeln!(
        s,
        "# and the controllers chosen for the worst case over them."
    );
    let _ = writeln!(s, "name = {}", toml::Value::String(name.into()));
    let _ = writeln!(
        s,
        "description = \"the paper's presets against controllers designed for the worst case over these plants\""
    );
    let mut head = toml::Table::new();
    let mut tables = toml::Table::new();
    for (k, v) in kept {
        if v.is_table() {
            tables.insert(k, v);
        } else {
            head.insert(k, v);
        }
    }
    s += &toml::to_string(&head).context("writing the campaign")?;
    for preset in ["zn-pid", "pi-anti-windup", "state-feedback"] {
        let _ = writeln!(s, "\n[[controller]]\npreset = \"{preset}\"");
    }
    for c in choices {
        let (name, kind) = match c.design.config {
            ControllerConfig::PiAntiWindup { .. } => ("robust-pi", "pi-anti-windup"),
            _ => ("robust-sf", "state-feedback"),
        };
        let _ = writeln!(s, "\n[[controller]]\nname = \"{name}\"\nkind = \"{kind}\"");
        for (k, v) in model_cmd::config_lines(&c.design.config) {
            let _ = writeln!(s, "{k} = {v}");
        }
        let _ = writeln!(
            s,
            "stop_fast_approach_mm_s = {}\nstop_fast_decel_mm_s2 = {}",
            stop_rule.fast_approach_mm_s, stop_rule.fast_decel_mm_s2
        );
    }
    s.push('\n');
    s += &toml::to_string(&tables).context("writing the campaign")?;
    Ok(s)
}

/// `design --robust`: returns the exit code (1 when a group of the check
/// stays below [`GROUP_PASS_TARGET`]).
pub fn run(
    sweep_file: &Path,
    params: Option<&Path>,
    base: &Targets,
    out: Option<&PathBuf>,
    json: bool,
) -> Result<i32> {
    let (file, origin) = match params {
        Some(p) => (ParamFile::load(p)?, p.display().to_string()),
        None => (ParamFile::nominal(), "the paper's values".to_string()),
    };
    let sweep = Campaign::load(sweep_file)?;
    if sweep.sweep.is_none() {
        bail!(
            "{}: has no [sweep] table: `design --robust` chooses over a sweep's plants (docs/sweeps.md)",
            sweep_file.display()
        );
    }
    let plant = file.plant();
    let stop_rule = model_cmd::file_stop_rule(&file).context("the parameter file's stop rule")?;
    crate::note!(
        "design --robust: placing on {origin}, judging every candidate over the {} plants of {}",
        sweep.sweep.as_ref().map_or(0, |s| s.points()),
        sweep_file.display()
    );
    let choices = [Law::Pi, Law::StateFeedback]
        .into_iter()
        .map(|law| choose(law, &plant, base, &sweep, stop_rule))
        .collect::<Result<Vec<_>>>()?;
    if json {
        let j: Vec<serde_json::Value> = choices
            .iter()
            .map(|c| {
                serde_json::json!({
                    "law": c.law_name,
                    "config": model_cmd::config_lines(&c.design.config)
                        .into_iter()
                        .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
                        .collect::<serde_json::Map<_, _>>(),
                    "candidates": c.candidates,
                    "screen_margin": c.screen.margin,
                    "check_seeds": CHECK_SEEDS,
                    "check": c.check.groups.iter().map(|(m, k)| serde_json::json!({
                        "mode": mode_name(*m),
                        "pass": k[0], "fail": k[1], "infeasible": k[2], "error": k[3],
                        "pass_rate_of_feasible": rate(k),
                    })).collect::<Vec<_>>(),
                })
            })
            .collect();
        crate::say!("{}", serde_json::to_string_pretty(&j)?);
    } else {
        for c in &choices {
            let _ = crate::console::out(&choice_text(c));
        }
    }
    if let Some(out) = out {
        let text = campaign_toml(
            sweep_file,
            &format!("{}-robust", sweep.name),
            &choices,
            stop_rule,
        )?;
        std::fs::write(out, text).with_context(|| format!("writing {}", out.display()))?;
        if !json {
            crate::say!("campaign written to {}", out.display());
        }
    }
    let short: Vec<String> = choices
        .iter()
        .flat_map(|c| {
            c.check
                .groups
                .iter()
                .filter(|(_, k)| rate(k) < GROUP_PASS_TARGET)
                .map(move |(m, k)| {
                    format!("{} {} {:.1} %", c.law_name, mode_name(*m), rate(k) * 100.0)
                })
        })
        .collect();
    if short.is_empty() {
        Ok(0)
    } else {
        crate::note!(
            "design --robust: below {:.0} % of the feasible runs: {}",
            GROUP_PASS_TARGET * 100.0,
            short.join(", ")
        );
        Ok(1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rate_counts_only_feasible_runs() {
        assert_eq!(rate(&[9, 1, 5, 0]), 0.9);
        assert_eq!(rate(&[0, 0, 3, 0]), 1.0);
        assert_eq!(rate(&[1, 0, 0, 1]), 0.5);
    }

    #[test]
    fn travel_time_counts_in_the_margin() {
        let m = Measurement::check("travel_time[1->6]".into(), 0.79, "s", None, Some(0.8));
        assert!((margin(&m) - 0.0125).abs() < 1e-9, "{}", margin(&m));
        let nan = Measurement::check("travel_time[1->6]".into(), f64::NAN, "s", None, Some(0.8));
        assert_eq!(margin(&nan), f64::NEG_INFINITY);
        let free = Measurement::check("time_to_rest[1->6]".into(), 3.0, "s", None, None);
        assert_eq!(margin(&free), f64::INFINITY);
    }

    #[test]
    fn the_written_campaign_keeps_the_sweep_and_adds_the_controllers() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("s.toml");
        std::fs::write(
            &src,
            "name = \"s\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"zn-pid\"\n[limits]\nfast_travel_max_s = 0.8\n[sweep]\nseed = 3\n[sweep.grid]\nlayout_angle_deg = [-90, 0, 90]\n",
        )
        .unwrap();
        let d = sledge_ident::design::design(&Plant::nominal(), &Targets::default()).unwrap();
        let rule = model_cmd::file_stop_rule(&ParamFile::nominal()).unwrap();
        let choice = |design: Design, law_name| RobustChoice {
            law_name,
            targets: Targets::default(),
            design,
            candidates: 1,
            screen: Score::default(),
            check: Score::default(),
        };
        let text = campaign_toml(
            &src,
            "s-robust",
            &[choice(d.pi, "PI"), choice(d.state_feedback, "SF")],
            rule,
        )
        .unwrap();
        let c = Campaign::parse(&text, "written").unwrap_or_else(|e| panic!("{e}\n{text}"));
        let names: Vec<&str> = c.controllers.iter().map(|c| c.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "zn-pid",
                "pi-anti-windup",
                "state-feedback",
                "robust-pi",
                "robust-sf"
            ]
        );
        assert_eq!(c.sweep.as_ref().map(|s| s.points()), Some(3));
        assert_eq!(c.sweep.as_ref().map(|s| s.seed), Some(3));
        assert_eq!(c.name, "s-robust");
    }
}
