//! Campaign files: which sequences, slot pairs, modes, controllers, how many
//! repetitions, limit overrides and virtual-plant settings, in TOML.
//!
//! ```toml
//! name = "quick"
//! repetitions = 2                      # default 1
//! sequences = ["fast-travel"]          # built-in sequences, each in its own mode
//! slot_pairs = [[1, 6], [2, 4]]        # there and back, in every mode below
//! modes = ["slow", "fast"]             # needed with slot_pairs
//!
//! [[controller]]
//! preset = "pi-anti-windup"            # zn-pid, pi-anti-windup, state-feedback, open-loop
//!
//! [[controller]]
//! name = "soft-pi"                     # custom gains, wire units
//! kind = "pi-anti-windup"
//! kp_uv_per_mm_s = 150000
//! ti_us = 34400
//! ka_ppm = 1000000
//! stop_fast_approach_mm_s = 130        # optional, both or neither: the end of
//! stop_fast_decel_mm_s2 = 4100         # a fast move (`Command::SetStopRule`),
//!                                      # sent after the controller is selected
//!
//! [limits]                             # any field of `eval::Limits`
//! fast_travel_max_s = 0.8
//!
//! [plant]                              # virtual device only
//! seed = 7                             # repetition r uses seed + r - 1
//! added_mass_g = 100
//! layout_angle_mdeg = 0
//! glass_open = false
//! f_coulomb = 1.2                      # any plant parameter: factor (no unit) ...
//! supply_v = 13.0                      # ... or absolute (key with its unit)
//!
//! [[variant]]                          # optional: every run once per variant,
//! name = "light"                       # on top of [plant]
//! m_total = 0.7
//!
//! [validate]                           # optional: the model of a parameter
//! params = "board.toml"                # file against every run (relative to
//! threshold_pct = 5                    # this file); drift = a finding
//! ```
//!
//! The parameter keys are those of `sledge_plant::PlantOverrides` (every
//! field of `host/plant/src/params.rs`, and `compute_delay_us`). Unknown
//! keys are errors. Runs expand controllers × (sequences, then slot pairs ×
//! modes) × variants × repetitions, repetitions innermost. Each run starts a
//! fresh built-in virtual device with its own plant and seed (from power-up:
//! it homes first); plant parameters cannot be sent to a board or to a
//! virtual device on a port.

use std::fmt;
use std::path::Path;

use serde::Deserialize;
use sledge_core::model;
use sledge_plant::{Param, PlantOverrides, Setting};
use sledge_protocol::{ControllerConfig, ModeRequest, SimCommand};
use toml::Spanned;

pub use crate::controller_spec::CampaignController;
use crate::controller_spec::RawController;
use crate::limits::Limits;
use crate::plan::{
    self, controller_preset, mode_name, parse_mode, parse_sequence, RunPlan, SequenceKind,
};
use crate::sequences::{self, SequenceDef};
use crate::sweep_spec::SweepSpec;

/// Most repetitions a campaign may ask for (a typo guard, ~1 day of runs).
pub const MAX_REPETITIONS: u32 = 10_000;

/// `integrator_kind` of a sweep's runs unless its file sets one:
/// `sledge_plant::Integrator::Exact` (within the stated tolerance of the
/// fixed step, `host/virtual/tests/integrators.rs`, several times faster).
pub const SWEEP_INTEGRATOR: f64 = 1.0;

/// Most runs a campaign may expand to, all factors multiplied (a sweep's
/// plant points included): each run is a plan in memory before it runs.
pub const MAX_RUNS: u64 = 1_000_000;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCampaign {
    name: Spanned<String>,
    #[serde(default)]
    description: Option<String>,
    #[serde(default)]
    repetitions: Option<Spanned<i64>>,
    #[serde(default)]
    sequences: Vec<Spanned<String>>,
    #[serde(default)]
    slot_pairs: Vec<Spanned<Vec<i64>>>,
    #[serde(default)]
    modes: Vec<Spanned<String>>,
    #[serde(default, rename = "controller")]
    controllers: Vec<Spanned<RawController>>,
    #[serde(default)]
    limits: Option<Spanned<Limits>>,
    #[serde(default)]
    plant: Option<Spanned<toml::Table>>,
    #[serde(default, rename = "variant")]
    variants: Vec<Spanned<toml::Table>>,
    #[serde(default)]
    sweep: Option<Spanned<toml::Table>>,
    #[serde(default)]
    validate: Option<Spanned<RawValidate>>,
    #[serde(default, rename = "sequence")]
    defined: Vec<Spanned<RawSequence>>,
}

/// A `[[sequence]]` table as written (`crate::sequences` reads its steps).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSequence {
    name: Spanned<String>,
    #[serde(default)]
    mode: Option<String>,
    #[serde(default)]
    glass: Option<String>,
    steps: Vec<Spanned<toml::Table>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawValidate {
    params: String,
    #[serde(default)]
    threshold_pct: Option<f64>,
}

/// `[validate]`: compare every run with the model of a parameter file
/// (`validate_cmd::Validation`); a drift beyond the threshold is a finding.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidateSpec {
    /// As written; [`Campaign::load`] makes it relative to the campaign's folder.
    pub params: std::path::PathBuf,
    pub threshold_pct: f64,
}

/// `validate`'s default drift threshold, %.
pub const DEFAULT_DRIFT_THRESHOLD_PCT: f64 = 5.0;

/// Virtual-plant settings applied before every run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlantSettings {
    pub seed: Option<u64>,
    pub added_mass_g: Option<u16>,
    pub layout_angle_mdeg: Option<i32>,
    pub glass_open: Option<bool>,
    /// Every other key of `[plant]`: parameter variations
    /// (`sledge_plant::PlantOverrides`), the base of every run.
    pub overrides: PlantOverrides,
}

/// One `[[variant]]`: plant variations on top of `[plant]`; every run of
/// the campaign is made once per variant.
#[derive(Debug, Clone, PartialEq)]
pub struct Variant {
    pub name: String,
    pub overrides: PlantOverrides,
}

/// The numeric keys of a TOML table as override pairs; anything else is a
/// problem (the message names the key).
fn override_pairs(table: &toml::Table, skip: &[&str]) -> (Vec<(String, f64)>, Vec<String>) {
    let mut pairs = Vec::new();
    let mut problems = Vec::new();
    for (k, v) in table {
        if skip.contains(&k.as_str()) {
            continue;
        }
        match v {
            toml::Value::Float(f) => pairs.push((k.clone(), *f)),
            toml::Value::Integer(i) => pairs.push((k.clone(), *i as f64)),
            other => problems.push(format!("`{k}` must be a number, not {}", other.type_str())),
        }
    }
    (pairs, problems)
}

fn overrides_of(table: &toml::Table, skip: &[&str]) -> Result<PlantOverrides, Vec<String>> {
    let (pairs, mut problems) = override_pairs(table, skip);
    match PlantOverrides::from_pairs(pairs.iter().map(|(k, v)| (k.as_str(), *v))) {
        Ok(o) if problems.is_empty() => Ok(o),
        Ok(_) => Err(problems),
        Err(errs) => {
            problems.extend(errs.iter().map(ToString::to_string));
            Err(problems)
        }
    }
}

impl PlantSettings {
    fn sim_setup(&self) -> Vec<SimCommand> {
        let mut cmds = Vec::new();
        if let Some(mass_g) = self.added_mass_g {
            cmds.push(SimCommand::SetAddedMass { mass_g });
        }
        if let Some(angle_mdeg) = self.layout_angle_mdeg {
            cmds.push(SimCommand::SetLayoutAngle { angle_mdeg });
        }
        if let Some(open) = self.glass_open {
            cmds.push(SimCommand::SetGlass { open });
        }
        cmds
    }
}

/// A validated campaign.
#[derive(Debug, Clone, PartialEq)]
pub struct Campaign {
    pub name: String,
    pub description: Option<String>,
    pub repetitions: u32,
    pub sequences: Vec<SequenceKind>,
    pub slot_pairs: Vec<(u8, u8)>,
    pub modes: Vec<ModeRequest>,
    /// Names unique.
    pub controllers: Vec<CampaignController>,
    pub limits: Limits,
    pub plant: PlantSettings,
    /// `[[variant]]` tables, in file order (empty: one run on `[plant]`).
    pub variants: Vec<Variant>,
    /// `[sweep]`: plant points instead of `[[variant]]`s (`sweep::spec`).
    pub sweep: Option<SweepSpec>,
    /// `[validate]`, if given.
    pub validate: Option<ValidateSpec>,
    /// `[[sequence]]` tables: written sequences, run where `sequences`
    /// names them.
    pub defined: Vec<SequenceDef>,
}

/// One problem in a campaign file, with its line when known.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    pub line: Option<usize>,
    pub message: String,
}

#[derive(Debug, thiserror::Error)]
pub enum CampaignError {
    #[error("{path}: cannot read: {error}")]
    Io { path: String, error: std::io::Error },
    /// Syntax, unknown keys, wrong types: toml's message has line and column.
    #[error("{path}: {error}")]
    Parse {
        path: String,
        /// Not a `#[source]`: the message already carries it, and error
        /// printers that walk the chain would print it twice.
        error: toml::de::Error,
    },
    #[error("{}", ProblemList { path, problems })]
    Invalid {
        path: String,
        problems: Vec<Problem>,
    },
}

struct ProblemList<'a> {
    path: &'a str,
    problems: &'a [Problem],
}

impl fmt::Display for ProblemList<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            match p.line {
                Some(line) => write!(f, "{}:{line}: {}", self.path, p.message)?,
                None => write!(f, "{}: {}", self.path, p.message)?,
            }
        }
        Ok(())
    }
}

struct Checker<'a> {
    text: &'a str,
    problems: Vec<Problem>,
}

impl Checker<'_> {
    fn line_of<T>(&self, s: &Spanned<T>) -> usize {
        let before = self.text.get(..s.span().start).unwrap_or(self.text);
        before.matches('\n').count() + 1
    }

    fn at<T>(&mut self, s: &Spanned<T>, message: impl Into<String>) {
        let line = Some(self.line_of(s));
        self.problems.push(Problem {
            line,
            message: message.into(),
        });
    }

    fn general(&mut self, message: impl Into<String>) {
        self.problems.push(Problem {
            line: None,
            message: message.into(),
        });
    }
}

/// Longest name a campaign may give (it becomes part of file names).
pub const MAX_NAME_CHARS: usize = 120;

/// Why a campaign, controller or variant name is refused: names end up in
/// run names, file names, JUnit and the console, where a control character
/// (NUL, ESC, a newline) breaks the XML or forges terminal output.
fn bad_name(name: &str) -> Option<String> {
    if let Some(ch) = name.chars().find(|c| c.is_control()) {
        return Some(format!(
            "control character U+{:04X} in {:?} (names are printed and become file names)",
            u32::from(ch),
            name
        ));
    }
    let n = name.chars().count();
    (n > MAX_NAME_CHARS).then(|| format!("{n} characters; at most {MAX_NAME_CHARS}"))
}

/// Runs a campaign expands to: the product of its factors, saturating (so
/// the limit check cannot overflow).
fn expansion(controllers: usize, sequences: u64, plants: u64, repetitions: u32) -> u64 {
    [
        controllers as u64,
        sequences,
        plants,
        u64::from(repetitions),
    ]
    .iter()
    .try_fold(1u64, |acc, n| acc.checked_mul(*n))
    .unwrap_or(u64::MAX)
}

impl Campaign {
    /// Parses and validates a campaign; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Campaign, CampaignError> {
        let raw: RawCampaign = toml::from_str(text).map_err(|error| CampaignError::Parse {
            path: origin.to_string(),
            error,
        })?;
        let mut c = Checker {
            text,
            problems: Vec::new(),
        };

        let name = raw.name.get_ref().trim().to_string();
        if name.is_empty() {
            c.at(&raw.name, "`name` is empty");
        } else if let Some(why) = bad_name(&name) {
            c.at(&raw.name, format!("`name`: {why}"));
        }
        let repetitions = match &raw.repetitions {
            None => 1,
            Some(r) => match u32::try_from(*r.get_ref()) {
                Ok(n) if (1..=MAX_REPETITIONS).contains(&n) => n,
                _ => {
                    c.at(
                        r,
                        format!(
                            "repetitions = {} must be 1..={MAX_REPETITIONS}",
                            r.get_ref()
                        ),
                    );
                    1
                }
            },
        };

        let mut defined: Vec<SequenceDef> = Vec::new();
        // Names whose definition has problems (already reported).
        let mut broken: Vec<String> = Vec::new();
        for d in &raw.defined {
            let r = d.get_ref();
            let name = r.name.get_ref();
            if let Some(why) = bad_name(name) {
                c.at(&r.name, format!("sequence name: {why}"));
                continue;
            }
            if parse_sequence(name).is_ok() || name == "campaign" {
                c.at(
                    &r.name,
                    format!("sequence `{name}` is a built-in sequence's name: choose another"),
                );
                continue;
            }
            if defined.iter().any(|x| x.name == *name) {
                c.at(&r.name, format!("sequence `{name}` defined twice"));
                continue;
            }
            let mut t = toml::Table::new();
            if let Some(m) = &r.mode {
                t.insert("mode".into(), toml::Value::String(m.clone()));
            }
            if let Some(g) = &r.glass {
                t.insert("glass".into(), toml::Value::String(g.clone()));
            }
            t.insert(
                "steps".into(),
                toml::Value::Array(
                    r.steps
                        .iter()
                        .map(|s| toml::Value::Table(s.get_ref().clone()))
                        .collect(),
                ),
            );
            match sequences::parse_def(name, &t) {
                Ok(mut def) => {
                    for (k, (_, line)) in def.steps.iter_mut().enumerate() {
                        *line = r.steps.get(k).map(|s| c.line_of(s));
                    }
                    defined.push(def);
                }
                Err(problems) => {
                    broken.push(name.clone());
                    for (step, message) in problems {
                        match step.and_then(|i| r.steps.get(i)) {
                            Some(s) => c.at(s, format!("sequence `{name}`: {message}")),
                            None => c.at(&r.name, format!("sequence `{name}`: {message}")),
                        }
                    }
                }
            }
        }

        let mut sequences = Vec::new();
        for s in &raw.sequences {
            if broken.contains(s.get_ref()) {
                continue;
            }
            if defined.iter().any(|d| d.name == *s.get_ref()) {
                let seq = SequenceKind::Defined(s.get_ref().clone());
                if sequences.contains(&seq) {
                    c.at(s, format!("sequence `{}` listed twice", s.get_ref()));
                } else {
                    sequences.push(seq);
                }
                continue;
            }
            match parse_sequence(s.get_ref()) {
                Ok(seq) if sequences.contains(&seq) => {
                    c.at(s, format!("sequence `{}` listed twice", s.get_ref()))
                }
                Ok(seq) => sequences.push(seq),
                Err(plan::PlanError::NotBuiltin(_)) => c.at(
                    s,
                    "`campaign` is not a sequence to list: use `slot_pairs` and `modes`",
                ),
                Err(e) => c.at(s, e.to_string()),
            }
        }

        let mut slot_pairs = Vec::new();
        for p in &raw.slot_pairs {
            let v = p.get_ref();
            if v.len() != 2 {
                c.at(
                    p,
                    format!("slot pair must be [from, to], got {} numbers", v.len()),
                );
                continue;
            }
            let max = i64::from(model::SLOT_COUNT);
            let bad: Vec<i64> = v
                .iter()
                .copied()
                .filter(|s| !(1..=max).contains(s))
                .collect();
            if !bad.is_empty() {
                c.at(
                    p,
                    format!("slot {} out of range 1..={max} in pair {v:?}", bad[0]),
                );
                continue;
            }
            let pair = (v[0] as u8, v[1] as u8);
            if pair.0 == pair.1 {
                c.at(p, format!("slot pair {v:?} does not move"));
            } else if slot_pairs.contains(&pair) {
                c.at(p, format!("slot pair {v:?} listed twice"));
            } else {
                slot_pairs.push(pair);
            }
        }

        let mut modes = Vec::new();
        for m in &raw.modes {
            match parse_mode(m.get_ref()) {
                Ok(mode) if modes.contains(&mode) => {
                    c.at(m, format!("mode `{}` listed twice", m.get_ref()))
                }
                Ok(mode) => modes.push(mode),
                Err(e) => c.at(m, e.to_string()),
            }
        }
        if !raw.slot_pairs.is_empty() && raw.modes.is_empty() {
            c.at(
                &raw.slot_pairs[0],
                "`slot_pairs` need `modes` (e.g. modes = [\"slow\", \"fast\"])",
            );
        }
        if !raw.modes.is_empty() && raw.slot_pairs.is_empty() {
            c.at(
                &raw.modes[0],
                "`modes` apply to `slot_pairs` only (built-in sequences have their own mode)",
            );
        }

        let mut controllers: Vec<CampaignController> = Vec::new();
        // Names seen: a set, so 100k controllers check in linear time (R16).
        let mut names = std::collections::HashSet::new();
        for spec in &raw.controllers {
            match spec.get_ref().controller() {
                Ok(e) if names.contains(&e.name) => {
                    c.at(spec, format!("controller name `{}` used twice", e.name))
                }
                Ok(e) if bad_name(&e.name).is_some() => {
                    let why = bad_name(&e.name).unwrap_or_default();
                    c.at(spec, format!("controller name: {why}"))
                }
                Ok(entry) => {
                    names.insert(entry.name.clone());
                    controllers.push(entry)
                }
                Err(message) => c.at(spec, message),
            }
        }
        if raw.controllers.is_empty() {
            c.general(
                "no controller: add a [[controller]] table (e.g. preset = \"pi-anti-windup\")",
            );
        }
        for d in &defined {
            if !sequences.contains(&SequenceKind::Defined(d.name.clone())) {
                c.general(format!(
                    "sequence `{}` is defined but not listed in `sequences`, so it would never run",
                    d.name
                ));
            }
            for (step, line) in &d.steps {
                if let sequences::DefStep::Controller(name) = step {
                    if !names.contains(name) && controller_preset(name).is_err() {
                        c.problems.push(Problem {
                            line: *line,
                            message: format!(
                                "sequence `{}`: controller `{name}` is neither a preset nor a [[controller]] name",
                                d.name
                            ),
                        });
                    }
                }
            }
        }
        if raw.sequences.is_empty() && raw.slot_pairs.is_empty() {
            c.general("empty campaign: give `sequences` and/or `slot_pairs`");
        }

        let limits = match &raw.limits {
            None => Limits::default(),
            Some(l) => {
                if let Err(e) = l.get_ref().validate("limits") {
                    c.at(l, e.to_string());
                }
                *l.get_ref()
            }
        };

        let mut plant = PlantSettings::default();
        if let Some(p) = &raw.plant {
            let r = p.get_ref();
            match r.get("seed") {
                None => {}
                Some(toml::Value::Integer(s)) if *s >= 0 => plant.seed = Some(*s as u64),
                Some(v) => c.at(p, format!("[plant] seed = {v} must be a whole number ≥ 0")),
            }
            match r.get("glass_open") {
                None => {}
                Some(toml::Value::Boolean(b)) => plant.glass_open = Some(*b),
                Some(v) => c.at(p, format!("[plant] glass_open = {v} must be true or false")),
            }
            match r.get("added_mass_g") {
                None => {}
                Some(toml::Value::Integer(m)) if u16::try_from(*m).is_ok() => {
                    plant.added_mass_g = Some(*m as u16)
                }
                Some(v) => c.at(
                    p,
                    format!(
                        "added_mass_g = {v} must be 0..=65535 (or set `added_mass_kg`, `m_total`)"
                    ),
                ),
            }
            match r.get("layout_angle_mdeg") {
                None => {}
                Some(toml::Value::Integer(a)) if (-90_000..=90_000).contains(a) => {
                    plant.layout_angle_mdeg = Some(*a as i32)
                }
                Some(v) => c.at(p, format!("layout_angle_mdeg = {v} must be -90000..=90000")),
            }
            match overrides_of(
                r,
                &["seed", "glass_open", "added_mass_g", "layout_angle_mdeg"],
            ) {
                Ok(o) => plant.overrides = o,
                Err(problems) => {
                    for m in problems {
                        c.at(p, format!("[plant] {m}"));
                    }
                }
            }
        }
        let mut variants: Vec<Variant> = Vec::new();
        for (i, v) in raw.variants.iter().enumerate() {
            let t = v.get_ref();
            let name = match t.get("name") {
                None => format!("v{}", i + 1),
                Some(toml::Value::String(n)) if !n.trim().is_empty() => n.trim().to_string(),
                Some(other) => {
                    c.at(
                        v,
                        format!("[[variant]] name = {other} must be a non-empty string"),
                    );
                    continue;
                }
            };
            if variants.iter().any(|x| x.name == name) {
                c.at(v, format!("variant name `{name}` used twice"));
                continue;
            }
            if let Some(why) = bad_name(&name) {
                c.at(v, format!("[[variant]] name: {why}"));
                continue;
            }
            match overrides_of(t, &["name"]) {
                Ok(o) => variants.push(Variant { name, overrides: o }),
                Err(problems) => {
                    for m in problems {
                        c.at(v, format!("[[variant]] `{name}`: {m}"));
                    }
                }
            }
        }

        let mut sweep = None;
        if let Some(t) = &raw.sweep {
            if !raw.variants.is_empty() {
                c.at(t, "give either [sweep] or [[variant]] tables, not both");
            }
            match SweepSpec::parse(t.get_ref(), plant.seed.unwrap_or(0)) {
                Ok(s) => sweep = Some(s),
                Err(problems) => {
                    for m in problems {
                        c.at(t, m);
                    }
                }
            }
        }

        let mut validate = None;
        if let Some(v) = &raw.validate {
            let r = v.get_ref();
            let threshold_pct = r.threshold_pct.unwrap_or(DEFAULT_DRIFT_THRESHOLD_PCT);
            if r.params.trim().is_empty() {
                c.at(v, "[validate] `params` is empty: name a parameter file");
            } else if !(threshold_pct.is_finite() && threshold_pct > 0.0) {
                c.at(
                    v,
                    format!(
                        "[validate] threshold_pct = {threshold_pct}: need a positive percentage"
                    ),
                );
            } else {
                validate = Some(ValidateSpec {
                    params: r.params.clone().into(),
                    threshold_pct,
                });
            }
        }

        // The expansion is a product: bound it before anything expands it.
        let plants = match &sweep {
            Some(s) => s.points(),
            None => variants.len().max(1) as u64,
        };
        let total = expansion(
            controllers.len(),
            sequences.len() as u64 + slot_pairs.len() as u64 * modes.len() as u64,
            plants,
            repetitions,
        );
        if total > MAX_RUNS {
            c.problems.push(Problem {
                line: None,
                message: format!(
                    "the campaign expands to {total} runs (controllers × (sequences + slot pairs × modes) × plants × repetitions), more than {MAX_RUNS}: split it"
                ),
            });
        }

        if !c.problems.is_empty() {
            return Err(CampaignError::Invalid {
                path: origin.to_string(),
                problems: c.problems,
            });
        }
        Ok(Campaign {
            name,
            description: raw.description,
            repetitions,
            sequences,
            slot_pairs,
            modes,
            controllers,
            limits,
            validate,
            plant,
            variants,
            sweep,
            defined,
        })
    }

    pub fn load(path: &Path) -> Result<Campaign, CampaignError> {
        Ok(Campaign::read(path)?.0)
    }

    /// [`Campaign::load`], with the file's bytes (what a recording keeps of
    /// its campaign): the file is read once.
    pub fn read(path: &Path) -> Result<(Campaign, Vec<u8>), CampaignError> {
        let origin = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|error| CampaignError::Io {
            path: origin.clone(),
            error,
        })?;
        let text = std::str::from_utf8(&bytes).map_err(|e| CampaignError::Io {
            path: origin.clone(),
            error: std::io::Error::new(std::io::ErrorKind::InvalidData, e),
        })?;
        let mut c = Campaign::parse(text, &origin)?;
        if let (Some(v), Some(dir)) = (&mut c.validate, path.parent()) {
            v.params = dir.join(&v.params);
        }
        Ok((c, bytes))
    }

    /// How many runs [`Campaign::plans`] gives, without expanding them
    /// (at most [`MAX_RUNS`]: `parse` refuses more).
    pub fn run_count(&self) -> u64 {
        let plants = match &self.sweep {
            Some(s) => s.points(),
            None => self.variants.len().max(1) as u64,
        };
        expansion(
            self.controllers.len(),
            self.sequences.len() as u64 + self.slot_pairs.len() as u64 * self.modes.len() as u64,
            plants,
            self.repetitions,
        )
    }

    /// Every run of the campaign, in execution order. Large campaigns are
    /// better walked with [`Campaign::plan_iter`] or [`Campaign::plan_at`]:
    /// this holds them all at once (R7).
    pub fn plans(&self) -> Vec<RunPlan> {
        self.plan_iter().collect()
    }

    /// Every run of the campaign, in execution order, made one at a time.
    pub fn plan_iter(&self) -> impl Iterator<Item = RunPlan> + '_ {
        let work = self.work();
        (0..self.run_count()).filter_map(move |i| self.plan_in(&work, i))
    }

    /// Run `index` of [`Campaign::plans`], made alone: a sweep or a merge
    /// walks a campaign of a million runs without holding its plans.
    pub fn plan_at(&self, index: u64) -> Option<RunPlan> {
        self.plan_in(&self.work(), index)
    }

    /// What each controller runs: the sequences, then every slot pair in
    /// every mode.
    fn work(&self) -> Vec<(SequenceKind, ModeRequest)> {
        let mut work: Vec<(SequenceKind, ModeRequest)> = Vec::new();
        for seq in &self.sequences {
            let mode = match seq {
                SequenceKind::Defined(name) => self.def(name).map_or(ModeRequest::Fast, |d| d.mode),
                _ => plan::sequence_mode(seq).unwrap_or(ModeRequest::Slow),
            };
            work.push((seq.clone(), mode));
        }
        for &(from, to) in &self.slot_pairs {
            for &mode in &self.modes {
                work.push((SequenceKind::SlotPair { from, to }, mode));
            }
        }
        work
    }

    /// The plants a run can have: the sweep's points, the variants, or
    /// the campaign's plant alone.
    fn variant_count(&self) -> u64 {
        match &self.sweep {
            Some(s) => s.points(),
            None => self.variants.len().max(1) as u64,
        }
    }

    fn variant_at(&self, k: u64) -> Option<std::borrow::Cow<'_, Variant>> {
        use std::borrow::Cow;
        match &self.sweep {
            Some(s) => {
                let width = s.points().saturating_sub(1).to_string().len();
                Some(Cow::Owned(Variant {
                    name: format!("p{k:0width$}"),
                    overrides: s.point(k),
                }))
            }
            None if self.variants.is_empty() => Some(Cow::Owned(Variant {
                name: String::new(),
                overrides: PlantOverrides::default(),
            })),
            None => self
                .variants
                .get(usize::try_from(k).ok()?)
                .map(Cow::Borrowed),
        }
    }

    /// Run `index`, in the order controller, work, plant, repetition.
    fn plan_in(&self, work: &[(SequenceKind, ModeRequest)], index: u64) -> Option<RunPlan> {
        let reps = u64::from(self.repetitions);
        let plants = self.variant_count();
        if reps == 0 || plants == 0 || work.is_empty() || index >= self.run_count() {
            return None;
        }
        let rep = u32::try_from(index % reps).ok()? + 1;
        let rest = index / reps;
        let k = rest % plants;
        let rest = rest / plants;
        let (seq, mode) = &work[usize::try_from(rest % work.len() as u64).ok()?];
        let ctl = self
            .controllers
            .get(usize::try_from(rest / work.len() as u64).ok()?)?;
        let variant = self.variant_at(k)?;
        // Validated in `parse`: slots in range and distinct.
        let mut p = self.plan_for(seq, *mode, &ctl.name, ctl.config, rep).ok()?;
        if let Some(rule) = ctl.stop_rule {
            p.set_stop_rule(rule);
        }
        // Plant settings first, then what the sequence itself needs.
        let mut sim = self.plant.sim_setup();
        sim.append(&mut p.sim_setup);
        p.plant = self.plant.overrides.merged(&variant.overrides);
        if self.sweep.is_some() && p.plant.get(Param::Integrator).is_none() {
            // Sweeps integrate exactly unless told otherwise; in the plan,
            // so `run --campaign --only` (the reproduce command over the
            // PTY) does too.
            let _ = p
                .plant
                .set(Param::Integrator, Setting::Absolute(SWEEP_INTEGRATOR));
        }
        p.requires_virtual |= !sim.is_empty() || !p.plant.is_empty();
        p.sim_setup = sim;
        p.plant_seed = match &self.sweep {
            Some(s) => Some(s.run_seed(k, rep)),
            None => self.plant.seed.map(|s| s.wrapping_add(u64::from(rep - 1))),
        };
        p.limits = self.limits;
        p.run_name = if variant.name.is_empty() {
            format!("{}/{}", self.name, p.run_name)
        } else {
            format!("{}/{}/{}", self.name, variant.name, p.run_name)
        };
        Some(p)
    }

    fn def(&self, name: &str) -> Option<&SequenceDef> {
        self.defined.iter().find(|d| d.name == name)
    }

    /// One run's plan: a built-in sequence, or a written one with its
    /// controller steps resolved against presets and this campaign.
    fn plan_for(
        &self,
        seq: &SequenceKind,
        mode: ModeRequest,
        name: &str,
        config: ControllerConfig,
        rep: u32,
    ) -> Result<RunPlan, String> {
        let SequenceKind::Defined(def_name) = seq else {
            return sequences::plan_for(seq.clone(), mode, name, config, rep)
                .map_err(|e| e.to_string());
        };
        let def = self
            .def(def_name)
            .ok_or_else(|| format!("no sequence `{def_name}`"))?;
        let x = def.expand(config, |n| {
            self.controllers
                .iter()
                .find(|c| c.name == n)
                .map(|c| c.config)
                .or_else(|| controller_preset(n).ok())
        })?;
        Ok(sequences::plan_of(seq.clone(), mode, name, config, rep, x))
    }

    /// What `sledge-bench check` prints for a valid file.
    pub fn summary(&self) -> String {
        let mut out = format!(
            "campaign `{}`: {} runs ({} controller(s) × {} sequence(s) + {} slot pair(s) × {} mode(s), × {} repetition(s))\n",
            self.name,
            self.run_count(),
            self.controllers.len(),
            self.sequences.len(),
            self.slot_pairs.len(),
            self.modes.len(),
            self.repetitions
        );
        for ctl in &self.controllers {
            out += &format!("  controller {}: {:?}\n", ctl.name, ctl.config);
            if let Some(r) = ctl.stop_rule {
                out += &format!(
                    "    end of a fast move: approach {} mm/s, stop rule {} mm/s²\n",
                    r.fast_approach_mm_s, r.fast_decel_mm_s2
                );
            }
        }
        if self.modes.is_empty() {
            out += "  modes: (built-in sequences only)\n";
        } else {
            let modes: Vec<&str> = self.modes.iter().map(|m| mode_name(*m)).collect();
            out += &format!("  modes: {}\n", modes.join(", "));
        }
        // Controllers and repetitions don't change it: the first of each.
        let (work, reps) = (self.work(), u64::from(self.repetitions));
        let firsts = work.len() as u64 * self.variant_count();
        if (0..firsts).any(|j| {
            self.plan_in(&work, j * reps)
                .is_some_and(|p| p.requires_virtual)
        }) {
            out += "  needs the virtual device (plant settings or simulated glass)\n";
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MINIMAL: &str = r#"
name = "t"
sequences = ["fast-travel"]
[[controller]]
preset = "pi-anti-windup"
"#;

    /// Every index names the run `plans()` has there, made alone (a sweep
    /// walks the campaign that way, R7): controllers outermost, then the
    /// sequences and slot pairs, the plants, and repetitions innermost.
    #[test]
    fn a_run_made_alone_is_the_run_at_its_index() {
        let text = "name = \"mix\"\nrepetitions = 3\nsequences = [\"fast-travel\", \"clamp-speed-check\"]\n\
             slot_pairs = [[1, 6], [4, 2]]\nmodes = [\"slow\", \"fast\"]\n\
             [[controller]]\npreset = \"pi\"\n[[controller]]\nname = \"sf\"\npreset = \"state-feedback\"\n\
             [[variant]]\nname = \"heavy\"\nm_total = 1.2\n[[variant]]\nname = \"light\"\nm_total = 0.8\n";
        let sweep = format!(
            "repetitions = 2\n{MINIMAL}[sweep]\nsamples = 5\n[sweep.random]\nm_total = {{ uniform = [0.9, 1.1] }}\n"
        );
        for (text, runs) in [(text.to_string(), 2 * 6 * 2 * 3), (sweep, 5 * 2)] {
            let c = Campaign::parse(&text, "t.toml").unwrap();
            let all = c.plans();
            assert_eq!(all.len(), runs);
            assert_eq!(c.run_count(), runs as u64);
            for (i, p) in all.iter().enumerate() {
                assert_eq!(c.plan_at(i as u64).as_ref(), Some(p), "run {i}");
            }
            assert_eq!(c.plan_at(runs as u64), None);
            assert_eq!(c.plan_at(u64::MAX), None);
            let names: std::collections::HashSet<&str> =
                all.iter().map(|p| p.run_name.as_str()).collect();
            assert_eq!(names.len(), runs, "run names are unique");
            // Repetitions vary fastest, the controller slowest.
            assert_eq!((all[0].repetition, all[1].repetition), (1, 2));
            assert_eq!(
                all[0].controller_name != all[runs - 1].controller_name,
                c.controllers.len() > 1
            );
        }
    }

    #[test]
    fn the_total_number_of_runs_is_bounded_before_expanding() {
        // Each factor is within its own limit; the product is not.
        let mut text = String::from("name = \"big\"\nrepetitions = 10000\nsequences = [\"fast-travel\", \"slow-travel\"]\nslot_pairs = [");
        for a in 1..=6 {
            for b in 1..=6 {
                if a != b {
                    text += &format!("[{a}, {b}], ");
                }
            }
        }
        text += "]\nmodes = [\"slow\", \"fast\"]\n";
        for i in 0..4 {
            text += &format!("\n[[controller]]\nname = \"c{i}\"\npreset = \"state-feedback\"\n");
        }
        let msg = problems(&text);
        assert!(msg.contains("expands to"), "{msg}");
        assert!(msg.contains(&MAX_RUNS.to_string()), "{msg}");
    }

    /// A sweep's plans integrate exactly unless the file says otherwise
    /// (so the reproduce command does too); other campaigns keep the
    /// device's default.
    #[test]
    fn sweep_plans_carry_the_exact_integrator_unless_the_file_sets_one() {
        let kinds = |extra: &str| -> Vec<Option<Setting>> {
            let c = Campaign::parse(&format!("{MINIMAL}{extra}"), "t.toml").unwrap();
            c.plans()
                .iter()
                .map(|p| p.plant.get(Param::Integrator))
                .collect()
        };
        let sweep = "[sweep]\nsamples = 3\n[sweep.random]\nm_total = { uniform = [0.9, 1.1] }\n";
        assert_eq!(
            kinds(sweep),
            vec![Some(Setting::Absolute(SWEEP_INTEGRATOR)); 3]
        );
        let fixed = format!("[plant]\nintegrator_kind = 0\n{sweep}");
        assert_eq!(kinds(&fixed), vec![Some(Setting::Absolute(0.0)); 3]);
        assert_eq!(kinds(""), vec![None]);
        assert_eq!(
            kinds("[[variant]]\nname = \"light\"\nm_total = 0.8\n"),
            vec![None]
        );
    }

    fn problems(text: &str) -> String {
        match Campaign::parse(text, "c.toml") {
            Ok(c) => panic!("accepted: {c:?}"),
            Err(e) => e.to_string(),
        }
    }

    const WRITTEN: &str = r#"name = "w"
sequences = ["fast-travel", "hop"]

[[controller]]
preset = "pi-anti-windup"

[[controller]]
name = "soft"
kind = "open-loop"
voltage_mv = 3000

[[sequence]]
name = "hop"
mode = "slow"
steps = [
  { move_to = 3, judged = false },
  { move_to = 4 },
  { controller = "state-feedback" },
  { move_to = 3 },
  { expect = "travel_time[4->3]", max = 2.0 },
]
"#;

    #[test]
    fn a_written_sequence_expands_into_plans_with_its_steps() {
        let c = Campaign::parse(WRITTEN, "w.toml").unwrap();
        assert_eq!(c.run_count(), 4);
        let plans = c.plans();
        let hop: Vec<&RunPlan> = plans
            .iter()
            .filter(|p| p.sequence == SequenceKind::Defined("hop".into()))
            .collect();
        assert_eq!(hop.len(), 2);
        assert_eq!(hop[0].mode, ModeRequest::Slow);
        assert_eq!(hop[0].run_name, "w/hop-slow-pi-anti-windup-r1");
        assert_eq!(hop[0].expects.len(), 1);
        let sf = crate::plan::controller_preset("state-feedback").unwrap();
        assert!(hop[0]
            .steps
            .contains(&crate::plan::Step::SelectController(sf)));
        // The built-in sequence next to it is unchanged.
        let fast = plans
            .iter()
            .find(|p| p.sequence == SequenceKind::FastTravel)
            .unwrap();
        assert!(fast.expects.is_empty());
    }

    #[test]
    fn a_malformed_written_sequence_names_the_line_of_its_step() {
        let msg = problems(&WRITTEN.replace("{ move_to = 4 }", "{ move_to = 9 }"));
        assert!(
            msg.contains("c.toml:17:") && msg.contains("move_to = 9"),
            "{msg}"
        );
        assert!(
            !msg.contains("unknown sequence"),
            "one problem, said once: {msg}"
        );
        let msg = problems(&WRITTEN.replace("\"state-feedback\" }", "\"nobody\" }"));
        assert!(
            msg.contains("c.toml:18:") && msg.contains("`nobody`"),
            "{msg}"
        );
        let msg = problems(&WRITTEN.replace("\"fast-travel\", \"hop\"", "\"fast-travel\""));
        assert!(msg.contains("defined but not listed"), "{msg}");
        let msg = problems(&WRITTEN.replace("name = \"hop\"", "name = \"fast-travel\""));
        assert!(msg.contains("built-in sequence's name"), "{msg}");
        let msg = problems(&WRITTEN.replace("mode = \"slow\"", "speed = 3"));
        assert!(msg.contains("speed"), "{msg}");
    }

    #[test]
    fn control_characters_and_overlong_names_are_refused_with_their_line() {
        for (text, what) in [
            ("name = \"a\\u001b[2Jb\"", "U+001B"),
            ("name = \"a\\nPASS\"", "U+000A"),
            ("name = \"a\\u0000\"", "U+0000"),
        ] {
            let msg = problems(&MINIMAL.replace("name = \"t\"", text));
            assert!(msg.contains(what) && msg.contains("c.toml:2:"), "{msg}");
        }
        let long = format!("name = \"{}\"", "x".repeat(MAX_NAME_CHARS + 1));
        assert!(problems(&MINIMAL.replace("name = \"t\"", &long)).contains("at most"));
        let msg = problems(&format!("{MINIMAL}[[variant]]\nname = \"v\\u0007\"\n"));
        assert!(msg.contains("U+0007"), "{msg}");
        let msg = problems(&MINIMAL.replace(
            "preset = \"pi-anti-windup\"",
            "preset = \"pi-anti-windup\"\nname = \"p\\tq\"",
        ));
        assert!(msg.contains("U+0009"), "{msg}");
    }

    #[test]
    fn minimal_campaign_expands_to_one_run() {
        let c = Campaign::parse(MINIMAL, "c.toml").unwrap();
        let plans = c.plans();
        assert_eq!(plans.len(), 1);
        assert_eq!(plans[0].sequence, SequenceKind::FastTravel);
        assert_eq!(plans[0].mode, ModeRequest::Fast);
        assert_eq!(plans[0].limits, Limits::default());
        assert!(plans[0].run_name.starts_with("t/fast-travel"));
        assert!(!plans[0].requires_virtual);
    }

    #[test]
    fn cross_product_with_custom_gains_limits_and_plant() {
        let text = r#"
name = "x"
repetitions = 3
sequences = ["glass-open-during-fast"]
slot_pairs = [[1, 6], [3, 2]]
modes = ["slow", "fast"]

[[controller]]
preset = "zn-pid"

[[controller]]
name = "soft-pi"
kind = "pi-anti-windup"
kp_uv_per_mm_s = 150000
ti_us = 34400
ka_ppm = 1000000

[limits]
fast_travel_max_s = 0.9

[plant]
seed = 10
added_mass_g = 200
layout_angle_mdeg = 90000
"#;
        let c = Campaign::parse(text, "x.toml").unwrap();
        let plans = c.plans();
        // 2 controllers × (1 sequence + 2 pairs × 2 modes) × 3 repetitions.
        assert_eq!(plans.len(), 2 * 5 * 3);
        let names: std::collections::HashSet<_> = plans.iter().map(|p| &p.run_name).collect();
        assert_eq!(names.len(), plans.len(), "run names must be unique");
        let soft: Vec<_> = plans
            .iter()
            .filter(|p| p.controller_name == "soft-pi")
            .collect();
        assert_eq!(soft.len(), 15);
        assert_eq!(
            soft[0].controller,
            ControllerConfig::PiAntiWindup {
                kp_uv_per_mm_s: 150_000,
                ti_us: 34_400,
                ka_ppm: 1_000_000
            }
        );
        assert!(plans.iter().all(|p| p.limits.fast_travel_max_s == 0.9));
        assert!(plans.iter().all(|p| p.requires_virtual));
        assert_eq!(
            plans[0].sim_setup[..2],
            [
                SimCommand::SetAddedMass { mass_g: 200 },
                SimCommand::SetLayoutAngle { angle_mdeg: 90_000 }
            ]
        );
        assert_eq!(
            plans
                .iter()
                .take(3)
                .map(|p| p.plant_seed)
                .collect::<Vec<_>>(),
            [Some(10), Some(11), Some(12)]
        );
        assert!(plans
            .iter()
            .any(|p| p.sequence == SequenceKind::SlotPair { from: 3, to: 2 }
                && p.mode == ModeRequest::Fast));
        assert!(c.summary().contains("30 runs"), "{}", c.summary());
    }

    #[test]
    fn plant_parameters_and_variants_expand_per_run() {
        let text = format!(
            "name = \"t\"\nrepetitions = 2\n{}[plant]\nseed = 5\nf_coulomb = 1.2\nsupply_v = 13\n\
             [[variant]]\nname = \"light\"\nm_total = 0.7\n[[variant]]\nm_total = 1.3\nsupply = 1.0\n",
            MINIMAL.replace("name = \"t\"", "")
        );
        let c = Campaign::parse(&text, "c.toml").unwrap_or_else(|e| panic!("{e}"));
        let plans = c.plans();
        assert_eq!(plans.len(), 2 * 2);
        assert!(plans.iter().all(|p| p.requires_virtual));
        assert_eq!(
            plans[0].plant.to_text(),
            "m_total=0.7,f_coulomb=1.2,supply_v=13"
        );
        assert!(plans[0].run_name.starts_with("t/light/fast-travel"));
        assert_eq!(
            plans[2].plant.to_text(),
            "m_total=1.3,f_coulomb=1.2,supply=1"
        );
        assert!(
            plans[2].run_name.starts_with("t/v2/"),
            "{}",
            plans[2].run_name
        );
        assert_eq!(
            plans.iter().map(|p| p.plant_seed).collect::<Vec<_>>(),
            [Some(5), Some(6), Some(5), Some(6)]
        );
        // The plan carries them through JSON (the MCAP run record).
        let json = serde_json::to_string(&plans[0]).unwrap();
        let back: RunPlan = serde_json::from_str(&json).unwrap();
        assert_eq!(back, plans[0]);
        // A plan without variations serialises as before (no `plant` key).
        let plain = Campaign::parse(MINIMAL, "c.toml").unwrap().plans();
        assert!(!serde_json::to_string(&plain[0])
            .unwrap()
            .contains("\"plant\""));
    }

    #[test]
    fn bad_plant_parameters_are_reported_with_their_table() {
        let msg = problems(&format!("{MINIMAL}[plant]\nmass = 0.7\n"));
        assert!(
            msg.contains("c.toml:6: [plant] unknown plant parameter `mass`"),
            "{msg}"
        );
        let msg = problems(&format!("{MINIMAL}[plant]\nm_total = \"x\"\n"));
        assert!(msg.contains("must be a number"), "{msg}");
        let msg = problems(&format!("{MINIMAL}[plant]\nm_total_kg = -1\n"));
        assert!(msg.contains("m_total_kg"), "{msg}");
        let msg = problems(&format!("{MINIMAL}[plant]\nseed = -1\n"));
        assert!(msg.contains("seed"), "{msg}");
        let msg = problems(&format!(
            "{MINIMAL}[[variant]]\nname = \"a\"\n[[variant]]\nname = \"a\"\n"
        ));
        assert!(msg.contains("variant name `a` used twice"), "{msg}");
        let msg = problems(&format!("{MINIMAL}[[variant]]\nlayout_angle = 1\n"));
        assert!(msg.contains("give `layout_angle_deg`"), "{msg}");
    }

    #[test]
    fn unknown_key_is_reported_with_its_line() {
        let msg = problems("name = \"t\"\nsequences = [\"fast-travel\"]\nrepetition = 2\n");
        assert!(msg.contains("repetition"), "{msg}");
        assert!(msg.contains("line 3"), "{msg}");
        let msg = problems(&format!("{MINIMAL}kp = 3\n"));
        assert!(msg.contains("kp"), "{msg}");
        let msg = problems(&MINIMAL.replace("preset = ", "presett = "));
        assert!(msg.contains("presett"), "{msg}");
    }

    #[test]
    fn slot_out_of_range_names_the_line() {
        let text = "name = \"t\"\nslot_pairs = [\n  [1, 6],\n  [2, 9],\n]\nmodes = [\"fast\"]\n[[controller]]\npreset = \"pi\"\n";
        let msg = problems(text);
        assert!(msg.contains("c.toml:4: slot 9 out of range 1..=6"), "{msg}");
        let msg = problems(&text.replace("[2, 9]", "[2, 2]"));
        assert!(msg.contains("does not move"), "{msg}");
        let msg = problems(&text.replace("[2, 9]", "[2, 3, 4]"));
        assert!(msg.contains("[from, to]"), "{msg}");
        let msg = problems(&text.replace("[2, 9]", "[-1, 3]"));
        assert!(msg.contains("slot -1 out of range"), "{msg}");
    }

    #[test]
    fn validate_table_is_checked_and_made_relative_to_the_campaign() {
        let base = "name = \"t\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi\"\n";
        let c = Campaign::parse(
            &format!("{base}[validate]\nparams = \"b.toml\"\n"),
            "c.toml",
        )
        .unwrap();
        assert_eq!(
            c.validate,
            Some(ValidateSpec {
                params: "b.toml".into(),
                threshold_pct: DEFAULT_DRIFT_THRESHOLD_PCT
            })
        );
        assert!(Campaign::parse(base, "c.toml").unwrap().validate.is_none());
        for (t, want) in [
            ("[validate]\nparams = \"\"\n", "`params` is empty"),
            (
                "[validate]\nparams = \"b.toml\"\nthreshold_pct = 0\n",
                "need a positive percentage",
            ),
            (
                "[validate]\nparams = \"b.toml\"\nthreshold_pct = -3\n",
                "need a positive percentage",
            ),
            (
                "[validate]\nparams = \"b.toml\"\nthreshold_pct = nan\n",
                "need a positive percentage",
            ),
            (
                "[validate]\nparams = \"b.toml\"\nthreshold = 3\n",
                "unknown field `threshold`",
            ),
            ("[validate]\nthreshold_pct = 3\n", "missing field `params`"),
        ] {
            let msg = problems(&format!("{base}{t}"));
            assert!(msg.contains(want), "{t}: {msg}");
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(
            &path,
            format!("{base}[validate]\nparams = \"b.toml\"\nthreshold_pct = 2.5\n"),
        )
        .unwrap();
        let v = Campaign::load(&path).unwrap().validate.unwrap();
        assert_eq!(v.params, dir.path().join("b.toml"));
        assert_eq!(v.threshold_pct, 2.5);
    }

    #[test]
    fn a_stop_rule_is_sent_after_the_selection_and_checked() {
        let base = "name = \"t\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"sf\"\n";
        let c = Campaign::parse(
            &format!("{base}stop_fast_approach_mm_s = 130\nstop_fast_decel_mm_s2 = 4100\n"),
            "c.toml",
        )
        .unwrap();
        let rule = sledge_protocol::StopRule {
            fast_approach_mm_s: 130,
            fast_decel_mm_s2: 4_100,
        };
        assert_eq!(c.controllers[0].stop_rule, Some(rule));
        let steps = &c.plans()[0].steps;
        let i = steps
            .iter()
            .position(|s| matches!(s, plan::Step::SelectController(_)))
            .unwrap();
        assert_eq!(steps[i + 1], plan::Step::SetStopRule(rule));
        assert_eq!(
            steps
                .iter()
                .filter(|s| matches!(s, plan::Step::SetStopRule(_)))
                .count(),
            steps
                .iter()
                .filter(|s| matches!(s, plan::Step::SelectController(_)))
                .count()
        );
        assert!(c
            .summary()
            .contains("approach 130 mm/s, stop rule 4100 mm/s²"));
        // Without the keys: no rule step (the firmware's compiled end).
        let c = Campaign::parse(base, "c.toml").unwrap();
        assert!(!c.plans()[0]
            .steps
            .iter()
            .any(|s| matches!(s, plan::Step::SetStopRule(_))));
        for (extra, want) in [
            ("stop_fast_approach_mm_s = 130\n", "give both"),
            ("stop_fast_decel_mm_s2 = 4100\n", "give both"),
            (
                "stop_fast_approach_mm_s = 301\nstop_fast_decel_mm_s2 = 4100\n",
                "`stop_fast_approach_mm_s` = 301 is outside 20..=300 mm/s",
            ),
            (
                "stop_fast_approach_mm_s = 130\nstop_fast_decel_mm_s2 = -1\n",
                "`stop_fast_decel_mm_s2` = -1 is outside 500..=30000 mm/s²",
            ),
            (
                "stop_fast_approach_mm_s = 130\nstop_fast_decel_mm_s2 = 99999999999\n",
                "is outside 500..=30000",
            ),
        ] {
            let msg = problems(&format!("{base}{extra}"));
            assert!(
                msg.contains("c.toml:3:") && msg.contains(want),
                "{extra}: {msg}"
            );
        }
    }

    #[test]
    fn gains_out_of_range_and_malformed_controllers() {
        let base = "name = \"t\"\nsequences = [\"slow-travel\"]\n[[controller]]\n";
        let msg = problems(&format!(
            "{base}name = \"hot\"\nkind = \"open-loop\"\nvoltage_mv = 20000\n"
        ));
        assert!(
            // The line of the table's `[[controller]]` header.
            msg.contains("c.toml:3:") && msg.contains("gains out of range"),
            "{msg}"
        );
        let msg = problems(&format!(
            "{base}name = \"neg\"\nkind = \"pid\"\nkp_uv_per_mm_s = -5\nti_us = 0\ntd_us = 0\n"
        ));
        assert!(msg.contains("gains out of range"), "{msg}");
        let msg = problems(&format!(
            "{base}name = \"big\"\nkind = \"pid\"\nkp_uv_per_mm_s = 1\nti_us = 5000000000\ntd_us = 0\n"
        ));
        assert!(msg.contains("out of range for its type"), "{msg}");
        let msg = problems(&format!(
            "{base}name = \"p\"\nkind = \"pid\"\nkp_uv_per_mm_s = 1\n"
        ));
        assert!(msg.contains("missing `ti_us`"), "{msg}");
        let msg = problems(&format!(
            "{base}name = \"p\"\nkind = \"pid\"\nkp_uv_per_mm_s = 1\nti_us = 0\ntd_us = 0\nka_ppm = 1\n"
        ));
        assert!(msg.contains("`ka_ppm` does not belong"), "{msg}");
        let msg = problems(&format!("{base}kind = \"pid\"\n"));
        assert!(msg.contains("needs a `name`"), "{msg}");
        let msg = problems(&format!("{base}preset = \"bang-bang\"\n"));
        assert!(
            msg.contains("unknown controller preset `bang-bang`"),
            "{msg}"
        );
        let msg = problems(&format!("{base}preset = \"pi\"\nkp_uv_per_mm_s = 3\n"));
        assert!(msg.contains("not both"), "{msg}");
        let msg = problems(&format!("{base}name = \"x\"\nkind = \"fuzzy\"\n"));
        assert!(msg.contains("unknown kind `fuzzy`"), "{msg}");
        let msg = problems(&format!(
            "{base}preset = \"pi\"\n[[controller]]\npreset = \"pi\"\n"
        ));
        assert!(
            msg.contains("c.toml:5: controller name `pi` used twice"),
            "{msg}"
        );
    }

    #[test]
    fn empty_and_inconsistent_campaigns_are_errors() {
        let msg = problems("name = \"t\"\n");
        assert!(msg.contains("empty campaign"), "{msg}");
        assert!(msg.contains("no controller"), "{msg}");
        let msg =
            problems("name = \"t\"\nslot_pairs = [[1, 2]]\n[[controller]]\npreset = \"pi\"\n");
        assert!(
            msg.contains("c.toml:2:") && msg.contains("need `modes`"),
            "{msg}"
        );
        let msg = problems(&MINIMAL.replace("name = \"t\"", "name = \"t\"\nrepetitions = 0"));
        assert!(msg.contains("repetitions = 0 must be"), "{msg}");
        let msg = problems(&MINIMAL.replace("fast-travel", "warp"));
        assert!(msg.contains("c.toml:3: unknown sequence `warp`"), "{msg}");
        let msg = problems(&MINIMAL.replace("\"fast-travel\"", "\"campaign\""));
        assert!(msg.contains("not a sequence to list"), "{msg}");
        let msg = problems(&format!("{MINIMAL}[limits]\nclamp_speed_max_m_s = -1.0\n"));
        assert!(
            msg.contains("c.toml:6:") && msg.contains("clamp_speed_max_m_s"),
            "{msg}"
        );
        let msg = problems(&format!("{MINIMAL}[limits]\nclamp_speed = 1.0\n"));
        assert!(msg.contains("clamp_speed"), "{msg}");
        let msg = problems(&format!("{MINIMAL}[plant]\nlayout_angle_mdeg = 100000\n"));
        assert!(msg.contains("layout_angle_mdeg"), "{msg}");
        let msg = problems("this is not toml");
        assert!(msg.contains("c.toml"), "{msg}");
    }

    #[test]
    fn example_campaigns_in_the_repository_are_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../campaigns");
        let mut seen = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let c = Campaign::load(&path).unwrap_or_else(|e| panic!("{e}"));
                let plans = c.plans();
                assert!(!plans.is_empty(), "{}", path.display());
                assert_eq!(c.run_count(), plans.len() as u64, "{}", path.display());
                seen += 1;
            }
        }
        assert!(seen >= 2, "expected the quick and the full campaign");
        let quick = Campaign::load(&dir.join("quick.toml")).unwrap();
        assert!(quick.plans().len() <= 4, "quick must stay quick");
        let tight = Limits::load(&dir.join("limits/tight.toml")).unwrap();
        assert!(tight.fast_travel_max_s < Limits::default().fast_travel_max_s);
    }
}
