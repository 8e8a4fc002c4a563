//! Sequences written as step lists: a campaign's `[[sequence]]` tables and
//! the four built-in sequences, in one form.
//!
//! ```toml
//! [[sequence]]
//! name = "hop-3-4"
//! mode = "fast"                  # fast | slow | auto (default fast)
//! glass = "closed"               # simulated glass at the start (optional)
//! steps = [
//!   { move_to = 3, judged = false },          # positioning, not measured
//!   { move_to = 4 },                          # judged, waits until arrived
//!   { clamp = "engage" },                     # or "refuse"
//!   { release = true },
//!   { wait_until = "at-rest" },               # or { wait_ms = 200 }, { wait_ticks = 50 }
//!   { glass = "open" },                       # simulated: virtual device only
//!   { mode = "slow" },
//!   { controller = "state-feedback" },        # a preset or a [[controller]] name
//!   { move_to = 6, during = { after_ms = 300, action = "glass-open" } },
//!   { expect = "travel_time[4->6]", max = 4.0 },
//!   { pause = "Check the pickup cable, then press Enter" },
//! ]
//! ```
//!
//! A run starts with the campaign controller's selection in the
//! sequence's mode; every key is checked, and an error names the step's
//! line. `during.action` is `clamp`, `coast`, `glass-open` or
//! `glass-closed`. An `expect` adds `expect[NAME]`, judged against its own
//! `min` / `max`, to the run (a measurement the run does not have fails).

use sledge_core::model;
use sledge_protocol::{ControllerConfig, ModeRequest, SimCommand};

use sledge_plant::PlantOverrides;

use crate::limits::Limits;
use crate::plan::{
    mode_name, move_timeout_ms, parse_sequence, sequence_mode, ClampExpectation, During,
    DuringAction, Expect, PlanError, RunPlan, SequenceKind, Step, CLAMP_TIMEOUT_MS,
};

/// The built-in sequences, written as definitions (the same parser reads
/// them; a test holds their steps).
pub const BUILTINS: [(&str, &str); 4] = [
    (
        "fast-travel",
        r#"mode = "fast"
steps = [
  { move_to = 1, judged = false },
  { move_to = 6 }, { clamp = "engage" }, { release = true },
  { move_to = 1 }, { clamp = "engage" }, { release = true },
]"#,
    ),
    (
        "slow-travel",
        r#"mode = "slow"
steps = [
  { move_to = 1, judged = false },
  { move_to = 6 }, { clamp = "engage" }, { release = true },
  { move_to = 1 }, { clamp = "engage" }, { release = true },
]"#,
    ),
    (
        "clamp-speed-check",
        r#"mode = "fast"
steps = [
  { move_to = 1, judged = false },
  { move_to = 2 }, { clamp = "engage" }, { release = true },
  { move_to = 3 }, { clamp = "engage" }, { release = true },
  { move_to = 4 }, { clamp = "engage" }, { release = true },
  { move_to = 5 }, { clamp = "engage" }, { release = true },
  { move_to = 6 }, { clamp = "engage" }, { release = true },
  { move_to = 1 }, { clamp = "engage" }, { release = true },
  { move_to = 6, during = { after_ms = 300, action = "clamp" } },
  { clamp = "engage" }, { release = true },
]"#,
    ),
    (
        "glass-open-during-fast",
        r#"mode = "auto"
glass = "closed"
steps = [
  { move_to = 1, judged = false },
  { move_to = 6, during = { after_ms = 300, action = "glass-open" } },
  { clamp = "engage" }, { release = true },
  { glass = "closed" },
]"#,
    ),
];

/// One step as written.
#[derive(Debug, Clone, PartialEq)]
pub enum DefStep {
    Move {
        slot: u8,
        judged: bool,
        during: Option<During>,
    },
    Clamp(ClampExpectation),
    Release,
    WaitMs(u32),
    WaitAtRest,
    Glass(bool),
    Mode(ModeRequest),
    /// A preset or campaign controller, resolved by the caller.
    Controller(String),
    Expect(Expect),
    Pause(String),
}

/// A sequence as written: name, starting mode, glass at the start, steps
/// (each with its 1-based line when read from a file).
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceDef {
    pub name: String,
    pub mode: ModeRequest,
    pub glass_at_start: Option<bool>,
    pub steps: Vec<(DefStep, Option<usize>)>,
}

/// What a definition becomes in a plan.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Expanded {
    pub steps: Vec<Step>,
    pub sim_setup: Vec<SimCommand>,
    pub expects: Vec<Expect>,
    pub prompts: Vec<String>,
}

fn mode_of(s: &str) -> Result<ModeRequest, String> {
    match s {
        "fast" => Ok(ModeRequest::Fast),
        "slow" => Ok(ModeRequest::Slow),
        "auto" => Ok(ModeRequest::Auto),
        other => Err(format!("mode `{other}`: give fast, slow or auto")),
    }
}

fn glass_of(s: &str) -> Result<bool, String> {
    match s {
        "open" => Ok(true),
        "closed" => Ok(false),
        other => Err(format!("glass `{other}`: give open or closed")),
    }
}

fn int(v: &toml::Value, what: &str, lo: i64, hi: i64) -> Result<i64, String> {
    match v.as_integer() {
        Some(n) if (lo..=hi).contains(&n) => Ok(n),
        _ => Err(format!("{what} = {v}: give a whole number {lo}..={hi}")),
    }
}

fn string<'a>(v: &'a toml::Value, what: &str) -> Result<&'a str, String> {
    v.as_str()
        .ok_or_else(|| format!("{what} = {v}: give a string"))
}

fn number(v: &toml::Value, what: &str) -> Result<f64, String> {
    match v {
        toml::Value::Float(f) if f.is_finite() => Ok(*f),
        toml::Value::Integer(i) => Ok(*i as f64),
        _ => Err(format!("{what} = {v}: give a number")),
    }
}

/// The longest wait a step may ask for, ms (an hour: longer is a typo).
const MAX_WAIT_MS: i64 = 3_600_000;
/// The longest text of a pause or an expected measurement's name.
const MAX_TEXT: usize = 200;

fn text(v: &toml::Value, what: &str) -> Result<String, String> {
    let s = string(v, what)?;
    if s.is_empty() || s.chars().count() > MAX_TEXT || s.chars().any(char::is_control) {
        return Err(format!(
            "{what}: give 1..={MAX_TEXT} characters without control characters"
        ));
    }
    Ok(s.to_string())
}

/// Reads one step table; the message names the step's problem.
pub fn parse_step(t: &toml::Table) -> Result<DefStep, String> {
    let keys: Vec<&str> = t.keys().map(String::as_str).collect();
    let only = |allowed: &[&str]| -> Result<(), String> {
        match keys.iter().find(|k| !allowed.contains(k)) {
            Some(k) => Err(format!(
                "`{k}` does not belong in this step (it takes {})",
                allowed.join(", ")
            )),
            None => Ok(()),
        }
    };
    let kind = keys
        .iter()
        .copied()
        .find(|k| {
            [
                "move_to",
                "clamp",
                "release",
                "wait_ms",
                "wait_ticks",
                "wait_until",
                "glass",
                "mode",
                "controller",
                "expect",
                "pause",
            ]
            .contains(k)
        })
        .ok_or_else(|| {
            format!(
                "a step needs one of move_to, clamp, release, wait_ms, wait_ticks, wait_until, glass, mode, controller, expect, pause (got {})",
                if keys.is_empty() { "an empty table".to_string() } else { keys.join(", ") }
            )
        })?;
    let v = &t[kind];
    match kind {
        "move_to" => {
            only(&["move_to", "judged", "during"])?;
            let slot = int(v, "move_to", 1, i64::from(model::SLOT_COUNT))? as u8;
            let judged = match t.get("judged") {
                None => true,
                Some(toml::Value::Boolean(b)) => *b,
                Some(other) => return Err(format!("judged = {other}: give true or false")),
            };
            let during = match t.get("during") {
                None => None,
                Some(toml::Value::Table(d)) => Some(parse_during(d)?),
                Some(other) => {
                    return Err(format!(
                        "during = {other}: give {{ after_ms = N, action = \"clamp\" }}"
                    ))
                }
            };
            Ok(DefStep::Move {
                slot,
                judged,
                during,
            })
        }
        "clamp" => {
            only(&["clamp"])?;
            match string(v, "clamp")? {
                "engage" => Ok(DefStep::Clamp(ClampExpectation::Engage)),
                "refuse" => Ok(DefStep::Clamp(ClampExpectation::Refuse)),
                other => Err(format!("clamp `{other}`: give engage or refuse")),
            }
        }
        "release" => {
            only(&["release"])?;
            match v {
                toml::Value::Boolean(true) => Ok(DefStep::Release),
                _ => Err("release: give release = true".into()),
            }
        }
        "wait_ms" => {
            only(&["wait_ms"])?;
            Ok(DefStep::WaitMs(int(v, "wait_ms", 0, MAX_WAIT_MS)? as u32))
        }
        "wait_ticks" => {
            only(&["wait_ticks"])?;
            let ticks = int(v, "wait_ticks", 0, MAX_WAIT_MS / 4)?;
            Ok(DefStep::WaitMs(
                (ticks as f64 * model::TS_S * 1e3).round() as u32
            ))
        }
        "wait_until" => {
            only(&["wait_until"])?;
            match string(v, "wait_until")? {
                "at-rest" => Ok(DefStep::WaitAtRest),
                other => Err(format!(
                    "wait_until `{other}`: give at-rest (a move already waits until it has arrived; a time is wait_ms or wait_ticks)"
                )),
            }
        }
        "glass" => {
            only(&["glass"])?;
            Ok(DefStep::Glass(glass_of(string(v, "glass")?)?))
        }
        "mode" => {
            only(&["mode"])?;
            Ok(DefStep::Mode(mode_of(string(v, "mode")?)?))
        }
        "controller" => {
            only(&["controller"])?;
            Ok(DefStep::Controller(text(v, "controller")?))
        }
        "expect" => {
            only(&["expect", "min", "max"])?;
            let measurement = text(v, "expect")?;
            let min = t.get("min").map(|m| number(m, "min")).transpose()?;
            let max = t.get("max").map(|m| number(m, "max")).transpose()?;
            if min.is_none() && max.is_none() {
                return Err(format!("expect `{measurement}`: give min, max or both"));
            }
            if let (Some(lo), Some(hi)) = (min, max) {
                if lo > hi {
                    return Err(format!("expect `{measurement}`: min {lo} > max {hi}"));
                }
            }
            Ok(DefStep::Expect(Expect {
                measurement,
                min,
                max,
            }))
        }
        "pause" => {
            only(&["pause"])?;
            Ok(DefStep::Pause(text(v, "pause")?))
        }
        _ => unreachable!("kind is one of the listed keys"),
    }
}

fn parse_during(d: &toml::Table) -> Result<During, String> {
    if let Some(k) = d
        .keys()
        .find(|k| !["after_ms", "action"].contains(&k.as_str()))
    {
        return Err(format!("during: `{k}` is not after_ms or action"));
    }
    let after_ms = match d.get("after_ms") {
        Some(v) => int(v, "during.after_ms", 0, MAX_WAIT_MS)? as u32,
        None => return Err("during: give after_ms".into()),
    };
    let action = match d
        .get("action")
        .map(|a| string(a, "during.action"))
        .transpose()?
    {
        Some("clamp") => DuringAction::Clamp,
        Some("coast") => DuringAction::Coast,
        Some("glass-open") => DuringAction::Sim(SimCommand::SetGlass { open: true }),
        Some("glass-closed") => DuringAction::Sim(SimCommand::SetGlass { open: false }),
        Some(other) => {
            return Err(format!(
                "during.action `{other}`: give clamp, coast, glass-open or glass-closed"
            ))
        }
        None => return Err("during: give action".into()),
    };
    Ok(During { after_ms, action })
}

/// Reads a definition's top-level keys (not `name`); the steps' problems
/// come with their index, for the caller to place.
pub fn parse_def(name: &str, t: &toml::Table) -> Result<SequenceDef, Vec<(Option<usize>, String)>> {
    let mut problems = Vec::new();
    let mut def = SequenceDef {
        name: name.to_string(),
        mode: ModeRequest::Fast,
        glass_at_start: None,
        steps: Vec::new(),
    };
    for (k, v) in t {
        match k.as_str() {
            "name" => {}
            "mode" => match string(v, "mode").and_then(mode_of) {
                Ok(m) => def.mode = m,
                Err(e) => problems.push((None, e)),
            },
            "glass" => match string(v, "glass").and_then(glass_of) {
                Ok(g) => def.glass_at_start = Some(g),
                Err(e) => problems.push((None, e)),
            },
            "steps" => match v.as_array() {
                Some(steps) => {
                    for (i, s) in steps.iter().enumerate() {
                        match s.as_table().ok_or_else(|| {
                            format!("step {}: give a table, e.g. {{ move_to = 6 }}", i + 1)
                        }) {
                            Ok(t) => match parse_step(t) {
                                Ok(step) => def.steps.push((step, None)),
                                Err(e) => problems.push((Some(i), format!("step {}: {e}", i + 1))),
                            },
                            Err(e) => problems.push((Some(i), e)),
                        }
                    }
                }
                None => problems.push((None, "steps: give a list of step tables".into())),
            },
            other => problems.push((
                None,
                format!("`{other}` is not a sequence key (name, mode, glass, steps)"),
            )),
        }
    }
    if !t.contains_key("steps") {
        problems.push((None, "a sequence needs steps".into()));
    } else if problems.is_empty()
        && !def
            .steps
            .iter()
            .any(|(s, _)| matches!(s, DefStep::Move { judged: true, .. }))
    {
        problems.push((
            None,
            "a sequence needs at least one judged move (move_to without judged = false)".into(),
        ));
    }
    if problems.is_empty() {
        Ok(def)
    } else {
        Err(problems)
    }
}

/// The built-in sequence `name` as a definition.
pub fn builtin_def(name: &str) -> Option<SequenceDef> {
    let (_, text) = BUILTINS.iter().find(|(n, _)| *n == name)?;
    let t: toml::Table = text.parse().ok()?;
    parse_def(name, &t).ok()
}

impl SequenceDef {
    /// The plan's steps: the controller's selection in the sequence's
    /// mode, then the steps; `resolve` gives a named controller's gains.
    pub fn expand(
        &self,
        controller: ControllerConfig,
        resolve: impl Fn(&str) -> Option<ControllerConfig>,
    ) -> Result<Expanded, String> {
        let mut x = Expanded {
            steps: vec![Step::SetMode(self.mode), Step::SelectController(controller)],
            sim_setup: self
                .glass_at_start
                .map(|open| vec![SimCommand::SetGlass { open }])
                .unwrap_or_default(),
            ..Expanded::default()
        };
        let mut mode = self.mode;
        for (s, _) in &self.steps {
            match s {
                DefStep::Move {
                    slot,
                    judged,
                    during,
                } => x.steps.push(Step::MoveTo {
                    slot: *slot,
                    timeout_ms: move_timeout_ms(if *judged { mode } else { ModeRequest::Slow }),
                    judged: *judged,
                    during: *during,
                }),
                DefStep::Clamp(expect) => x.steps.push(Step::Clamp {
                    expect: *expect,
                    timeout_ms: CLAMP_TIMEOUT_MS,
                }),
                DefStep::Release => x.steps.push(Step::Release),
                DefStep::WaitMs(ms) => x.steps.push(Step::Wait { ms: *ms }),
                DefStep::WaitAtRest => x.steps.push(Step::WaitAtRest),
                DefStep::Glass(open) => x
                    .steps
                    .push(Step::Sim(SimCommand::SetGlass { open: *open })),
                DefStep::Mode(m) => {
                    mode = *m;
                    x.steps.push(Step::SetMode(*m));
                }
                DefStep::Controller(name) => {
                    let c = resolve(name).ok_or_else(|| {
                        format!("controller `{name}` is neither a preset nor a [[controller]] of the campaign")
                    })?;
                    x.steps.push(Step::SelectController(c));
                }
                DefStep::Expect(e) => x.expects.push(e.clone()),
                DefStep::Pause(p) => {
                    x.steps.push(Step::Pause {
                        prompt: x.prompts.len() as u16,
                    });
                    x.prompts.push(p.clone());
                }
            }
        }
        Ok(x)
    }
}

fn check_slot(slot: u8) -> Result<u8, PlanError> {
    if (1..=model::SLOT_COUNT).contains(&slot) {
        Ok(slot)
    } else {
        Err(PlanError::SlotOutOfRange { slot })
    }
}

fn judged_move(slot: u8, mode: ModeRequest) -> Step {
    Step::MoveTo {
        slot,
        timeout_ms: move_timeout_ms(mode),
        judged: true,
        during: None,
    }
}

fn positioning_move(slot: u8) -> Step {
    Step::MoveTo {
        slot,
        timeout_ms: move_timeout_ms(ModeRequest::Slow),
        judged: false,
        during: None,
    }
}

fn clamp_and_release() -> [Step; 2] {
    [
        Step::Clamp {
            expect: ClampExpectation::Engage,
            timeout_ms: CLAMP_TIMEOUT_MS,
        },
        Step::Release,
    ]
}

fn header(mode: ModeRequest, controller: ControllerConfig) -> Vec<Step> {
    vec![Step::SetMode(mode), Step::SelectController(controller)]
}

/// Move `from` → `to` → `from`, both judged, clamping at each end.
pub fn slot_pair_steps(
    from: u8,
    to: u8,
    mode: ModeRequest,
    controller: ControllerConfig,
) -> Result<Vec<Step>, PlanError> {
    check_slot(from)?;
    check_slot(to)?;
    if from == to {
        return Err(PlanError::EmptyMove { from, to });
    }
    let mut steps = header(mode, controller);
    steps.push(positioning_move(from));
    steps.push(judged_move(to, mode));
    steps.extend(clamp_and_release());
    steps.push(judged_move(from, mode));
    steps.extend(clamp_and_release());
    Ok(steps)
}

/// Builds the steps of a built-in sequence (a written one needs its
/// campaign: [`SequenceDef::expand`]).
pub fn sequence_steps(
    sequence: &SequenceKind,
    mode: ModeRequest,
    controller: ControllerConfig,
) -> Result<Vec<Step>, PlanError> {
    Ok(expanded(sequence, mode, controller)?.steps)
}

fn expanded(
    sequence: &SequenceKind,
    mode: ModeRequest,
    controller: ControllerConfig,
) -> Result<Expanded, PlanError> {
    match sequence {
        SequenceKind::SlotPair { from, to } => Ok(Expanded {
            steps: slot_pair_steps(*from, *to, mode, controller)?,
            ..Default::default()
        }),
        SequenceKind::Defined(name) => Err(PlanError::UnknownSequence(name.clone())),
        builtin => {
            let def = builtin_def(&builtin.name())
                .ok_or_else(|| PlanError::UnknownSequence(builtin.name()))?;
            def.expand(controller, |_| None)
                .map_err(|_| PlanError::UnknownSequence(builtin.name()))
        }
    }
}

/// Builds the plan for one built-in sequence with default limits.
pub fn plan_for(
    sequence: SequenceKind,
    mode: ModeRequest,
    controller_name: &str,
    controller: ControllerConfig,
    repetition: u32,
) -> Result<RunPlan, PlanError> {
    let x = expanded(&sequence, mode, controller)?;
    Ok(plan_of(
        sequence,
        mode,
        controller_name,
        controller,
        repetition,
        x,
    ))
}

/// The plan of an expanded sequence (built-in or written).
pub fn plan_of(
    sequence: SequenceKind,
    mode: ModeRequest,
    controller_name: &str,
    controller: ControllerConfig,
    repetition: u32,
    x: Expanded,
) -> RunPlan {
    let requires_virtual = x.steps.iter().any(|s| {
        matches!(
            s,
            Step::Sim(_)
                | Step::MoveTo {
                    during: Some(During {
                        action: DuringAction::Sim(_),
                        ..
                    }),
                    ..
                }
        )
    });
    RunPlan {
        run_name: format!(
            "{}-{}-{}-r{}",
            sequence.name(),
            mode_name(mode),
            controller_name,
            repetition
        ),
        sequence,
        mode,
        controller_name: controller_name.to_string(),
        controller,
        requires_virtual: requires_virtual || !x.sim_setup.is_empty(),
        sim_setup: x.sim_setup,
        steps: x.steps,
        repetition,
        plant_seed: None,
        plant: PlantOverrides::default(),
        limits: Limits::default(),
        expects: x.expects,
        prompts: x.prompts,
    }
}

/// Plans for a built-in sequence by name (`campaign` needs a file: see
/// [`crate::campaign`]).
pub fn builtin(
    name: &str,
    controller_name: &str,
    controller: ControllerConfig,
) -> Result<Vec<RunPlan>, PlanError> {
    let sequence = parse_sequence(name)?;
    let mode = sequence_mode(&sequence).unwrap_or(ModeRequest::Slow);
    Ok(vec![plan_for(
        sequence,
        mode,
        controller_name,
        controller,
        1,
    )?])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<SequenceDef, Vec<(Option<usize>, String)>> {
        parse_def("t", &text.parse::<toml::Table>().unwrap())
    }

    #[test]
    fn every_builtin_reads_and_expands() {
        for (name, _) in BUILTINS {
            let d = builtin_def(name).unwrap_or_else(|| panic!("{name}"));
            let x = d
                .expand(ControllerConfig::OpenLoop { voltage_mv: 0 }, |_| None)
                .unwrap();
            assert!(x.steps.len() > 3, "{name}");
        }
    }

    #[test]
    fn fast_travel_is_the_positioning_then_two_judged_moves_with_clamps() {
        let c = ControllerConfig::OpenLoop { voltage_mv: 0 };
        let x = builtin_def("fast-travel")
            .unwrap()
            .expand(c, |_| None)
            .unwrap();
        let fast = move_timeout_ms(ModeRequest::Fast);
        let slow = move_timeout_ms(ModeRequest::Slow);
        let clamp = Step::Clamp {
            expect: ClampExpectation::Engage,
            timeout_ms: CLAMP_TIMEOUT_MS,
        };
        let mv = |slot, judged, timeout_ms| Step::MoveTo {
            slot,
            timeout_ms,
            judged,
            during: None,
        };
        assert_eq!(
            x.steps,
            vec![
                Step::SetMode(ModeRequest::Fast),
                Step::SelectController(c),
                mv(1, false, slow),
                mv(6, true, fast),
                clamp,
                Step::Release,
                mv(1, true, fast),
                clamp,
                Step::Release,
            ]
        );
        assert!(x.sim_setup.is_empty() && x.expects.is_empty());
        let g = builtin_def("glass-open-during-fast")
            .unwrap()
            .expand(c, |_| None)
            .unwrap();
        assert_eq!(g.sim_setup, vec![SimCommand::SetGlass { open: false }]);
        assert_eq!(
            g.steps.last(),
            Some(&Step::Sim(SimCommand::SetGlass { open: false }))
        );
    }

    #[test]
    fn a_written_sequence_expands_every_kind_of_step() {
        let d = parse(
            r#"mode = "slow"
steps = [
  { move_to = 3, judged = false }, { move_to = 4 }, { clamp = "refuse" }, { release = true },
  { wait_ms = 20 }, { wait_ticks = 5 }, { wait_until = "at-rest" }, { glass = "open" },
  { mode = "fast" }, { controller = "other" }, { move_to = 6, during = { after_ms = 100, action = "coast" } },
  { expect = "travel_time[4->6]", max = 0.5 }, { pause = "look" },
]"#,
        )
        .unwrap();
        let other = ControllerConfig::OpenLoop { voltage_mv: 7 };
        let x = d
            .expand(ControllerConfig::OpenLoop { voltage_mv: 0 }, |n| {
                (n == "other").then_some(other)
            })
            .unwrap();
        assert!(x.steps.contains(&Step::Wait { ms: 20 }));
        assert!(x.steps.contains(&Step::WaitAtRest));
        assert!(x.steps.contains(&Step::SelectController(other)));
        assert!(x.steps.contains(&Step::Pause { prompt: 0 }));
        // The move after `mode = "fast"` has the fast timeout.
        assert!(x.steps.contains(&Step::MoveTo {
            slot: 6,
            timeout_ms: move_timeout_ms(ModeRequest::Fast),
            judged: true,
            during: Some(During {
                after_ms: 100,
                action: DuringAction::Coast
            }),
        }));
        assert_eq!(x.prompts, ["look"]);
        assert_eq!(x.expects[0].max, Some(0.5));
        let unknown = d.expand(ControllerConfig::OpenLoop { voltage_mv: 0 }, |_| None);
        assert!(unknown.unwrap_err().contains("`other`"));
    }

    #[test]
    fn malformed_steps_name_the_step_and_the_problem() {
        let e = |steps: &str| {
            parse(&format!("steps = [{{ move_to = 2 }}, {steps}]"))
                .unwrap_err()
                .into_iter()
                .map(|(i, m)| format!("{i:?} {m}"))
                .collect::<Vec<_>>()
                .join("\n")
        };
        assert!(
            e("{ move_to = 7 }").contains("Some(1) step 2: move_to = 7"),
            "{}",
            e("{ move_to = 7 }")
        );
        assert!(e("{ move_to = 2, speed = 3 }").contains("`speed` does not belong"));
        assert!(e("{ clamp = \"maybe\" }").contains("engage or refuse"));
        assert!(e("{ jump = 1 }").contains("a step needs one of"));
        assert!(e("{}").contains("an empty table"));
        assert!(e("{ wait_until = \"arrived\" }").contains("at-rest"));
        assert!(e("{ expect = \"x\" }").contains("min, max or both"));
        assert!(e("{ expect = \"x\", min = 2, max = 1 }").contains("min 2 > max 1"));
        assert!(e("{ pause = \"a\\u0007b\" }").contains("control characters"));
        assert!(e("{ move_to = 2, during = { after_ms = 5 } }").contains("give action"));
        assert!(e("3").contains("give a table"));
        assert!(
            parse("mode = \"turbo\"\nsteps = [{ move_to = 2 }]").unwrap_err()[0]
                .1
                .contains("fast, slow or auto")
        );
        assert!(
            parse("steps = [{ move_to = 2, judged = false }]").unwrap_err()[0]
                .1
                .contains("at least one judged move")
        );
        assert!(parse("mode = \"fast\"").unwrap_err()[0]
            .1
            .contains("needs steps"));
    }
}

#[cfg(test)]
mod plan_tests {
    use super::*;
    use crate::plan::*;

    fn pi() -> ControllerConfig {
        controller_preset("pi-anti-windup").unwrap()
    }

    fn judged_slots(plan: &RunPlan) -> Vec<u8> {
        plan.steps
            .iter()
            .filter_map(|s| match s {
                Step::MoveTo {
                    slot, judged: true, ..
                } => Some(*slot),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn travel_sequences_go_one_to_six_and_back() {
        for (name, mode) in [
            ("slow-travel", ModeRequest::Slow),
            ("fast-travel", ModeRequest::Fast),
        ] {
            let plans = builtin(name, "pi-anti-windup", pi()).unwrap();
            assert_eq!(plans.len(), 1);
            let plan = &plans[0];
            assert_eq!(plan.mode, mode);
            assert_eq!(plan.steps[0], Step::SetMode(mode));
            assert_eq!(plan.steps[1], Step::SelectController(pi()));
            assert_eq!(judged_slots(plan), vec![6, 1]);
            assert!(!plan.requires_virtual);
        }
    }

    #[test]
    fn clamp_check_visits_every_slot_and_clamps_mid_move() {
        let plan = &builtin("clamp-speed-check", "pi", pi()).unwrap()[0];
        assert_eq!(judged_slots(plan), vec![2, 3, 4, 5, 6, 1, 6]);
        let mid = plan
            .steps
            .iter()
            .filter(|s| {
                matches!(
                    s,
                    Step::MoveTo {
                        during: Some(During {
                            action: DuringAction::Clamp,
                            ..
                        }),
                        ..
                    }
                )
            })
            .count();
        assert_eq!(mid, 1);
        assert!(!plan.requires_virtual);
    }

    #[test]
    fn glass_sequence_needs_the_virtual_device() {
        let plan = &builtin("glass-open-during-fast", "pi", pi()).unwrap()[0];
        assert!(plan.requires_virtual);
        assert_eq!(plan.mode, ModeRequest::Auto);
        assert_eq!(plan.sim_setup, vec![SimCommand::SetGlass { open: false }]);
    }

    #[test]
    fn bad_names_and_slots_are_errors() {
        assert!(matches!(
            builtin("warp-speed", "pi", pi()),
            Err(PlanError::UnknownSequence(_))
        ));
        assert!(matches!(
            builtin("campaign", "pi", pi()),
            Err(PlanError::NotBuiltin(_))
        ));
        assert_eq!(
            slot_pair_steps(0, 3, ModeRequest::Slow, pi()),
            Err(PlanError::SlotOutOfRange { slot: 0 })
        );
        assert_eq!(
            slot_pair_steps(2, 7, ModeRequest::Slow, pi()),
            Err(PlanError::SlotOutOfRange { slot: 7 })
        );
        assert_eq!(
            slot_pair_steps(3, 3, ModeRequest::Slow, pi()),
            Err(PlanError::EmptyMove { from: 3, to: 3 })
        );
        assert!(controller_preset("bang-bang").is_err());
    }

    #[test]
    fn plans_round_trip_through_json() {
        let plan = builtin("glass-open-during-fast", "pi", pi())
            .unwrap()
            .remove(0);
        let text = serde_json::to_string(&plan).unwrap();
        let back: RunPlan = serde_json::from_str(&text).unwrap();
        assert_eq!(back, plan);
    }
}
