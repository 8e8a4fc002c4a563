//! Test sequences as data.
//!
//! A [`RunPlan`] is everything the runner needs to drive one run and
//! everything the evaluator needs to judge it. It is serialisable because the
//! runner stores it in the MCAP run record: replay re-judges a recording from
//! the plan it was made with, not from whatever the code builds today.
//!
//! Execution contract for the runner:
//! 1. send every [`RunPlan::sim_setup`] command (virtual device only; a board
//!    answers `Nack(NotSupported)`, and a plan with [`RunPlan::requires_virtual`]
//!    cannot run there),
//! 2. execute [`RunPlan::steps`] in order, recording one
//!    [`StepOutcome`](crate::eval::StepOutcome) per step, index for index.

use serde::{Deserialize, Serialize};
use sledge_core::model::{self, demands};
use sledge_core::presets;
use sledge_plant::PlantOverrides;
use sledge_protocol::{ControllerConfig, ModeRequest, SimCommand, StopRule};

use crate::limits::Limits;

/// Which test a plan implements; decides which measurements the evaluator takes.
#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SequenceKind {
    /// Slot 1 → 6 and back in slow mode.
    SlowTravel,
    /// Slot 1 → 6 and back in fast mode.
    FastTravel,
    /// Slot by slot in fast mode, clamping at each; plus a clamp requested
    /// mid-move at full speed, which the device must refuse.
    ClampSpeedCheck,
    /// Fast move 1 → 6 with the glass cover opened mid-move: the sledge must
    /// drop to slow speed.
    GlassOpenDuringFast,
    /// One slot pair there and back, as expanded from a campaign.
    SlotPair { from: u8, to: u8 },
    /// A campaign's `[[sequence]]` of this name ([`crate::sequence_def`]).
    Defined(String),
}

impl SequenceKind {
    /// CLI / campaign name.
    pub fn name(&self) -> String {
        match self {
            SequenceKind::SlowTravel => "slow-travel".into(),
            SequenceKind::FastTravel => "fast-travel".into(),
            SequenceKind::ClampSpeedCheck => "clamp-speed-check".into(),
            SequenceKind::GlassOpenDuringFast => "glass-open-during-fast".into(),
            SequenceKind::SlotPair { from, to } => format!("slot-pair-{from}-{to}"),
            SequenceKind::Defined(name) => name.clone(),
        }
    }
}

/// What to expect from a clamp request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClampExpectation {
    /// At rest on a slot: the clamps must engage.
    Engage,
    /// Above the clamp speed limit: the device must refuse (`Nack` or a
    /// `ClampRefused` event).
    Refuse,
}

/// A command sent while a move is in progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct During {
    /// Delay after the `MoveTo` was acknowledged, ms.
    pub after_ms: u32,
    pub action: DuringAction,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum DuringAction {
    Sim(SimCommand),
    /// `Command::Clamp` while moving; the evaluator checks it was refused.
    Clamp,
    /// `Command::Coast`: the bridge off for the rest of the move; the
    /// step then ends when the device is at rest (no `MoveFinished`).
    Coast,
}

/// One step of a sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Step {
    SetMode(ModeRequest),
    SelectController(ControllerConfig),
    Sim(SimCommand),
    /// `Command::SetStopRule` (after the `SelectController` it belongs to:
    /// a selection restores the firmware's compiled rule).
    SetStopRule(StopRule),
    /// Move and wait for `MoveFinished` (or the timeout). `judged = false`
    /// moves only position the sledge and are not measured.
    MoveTo {
        slot: u8,
        timeout_ms: u32,
        judged: bool,
        during: Option<During>,
    },
    /// Request the clamps and wait for the answer (and `ClampEngaged` /
    /// `ClampRefused`, up to `timeout_ms`).
    Clamp {
        expect: ClampExpectation,
        timeout_ms: u32,
    },
    Release,
    Wait {
        ms: u32,
    },
    /// `Command::CaptureBurst` from rest, then wait for its `Burst`
    /// frames (identification of L_a; a step that gets no samples within
    /// a second times out).
    CaptureBurst {
        voltage_mv: i16,
    },
    /// Wait until the sledge is at rest as the evaluator defines it (or
    /// the settle timeout).
    WaitAtRest,
    /// Show the operator `RunPlan::prompts[prompt]` and wait for them (a
    /// run without a terminal goes on, with a note).
    Pause {
        prompt: u16,
    },
}

/// One run: a sequence with one controller, one mode, one repetition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunPlan {
    /// Unique within a campaign; used for file names and JUnit test names.
    pub run_name: String,
    pub sequence: SequenceKind,
    pub mode: ModeRequest,
    /// Preset name or the campaign's name for custom gains.
    pub controller_name: String,
    pub controller: ControllerConfig,
    /// Applied before `steps` (see module doc).
    pub sim_setup: Vec<SimCommand>,
    pub steps: Vec<Step>,
    /// 1-based repetition number within the campaign.
    pub repetition: u32,
    /// Seed for the virtual plant's noise, if the device is virtual.
    pub plant_seed: Option<u64>,
    /// Plant variations this run is made on (virtual device only: the
    /// built-in device is started with them; empty = the base plant).
    #[serde(default, skip_serializing_if = "PlantOverrides::is_empty")]
    pub plant: PlantOverrides,
    /// The sequence needs `SimCommand`s mid-run; a board cannot run it.
    pub requires_virtual: bool,
    /// The limits this run is judged against (replay may override them).
    pub limits: Limits,
    /// A written sequence's `expect` steps, judged after the run.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub expects: Vec<Expect>,
    /// A written sequence's `pause` texts.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub prompts: Vec<String>,
}

impl RunPlan {
    /// Sends `rule` after every controller selection of the plan (each
    /// `SelectController` restores the firmware's compiled stop rule).
    pub fn set_stop_rule(&mut self, rule: StopRule) {
        let mut steps = Vec::with_capacity(self.steps.len() + 1);
        for s in self.steps.drain(..) {
            let select = matches!(s, Step::SelectController(_));
            steps.push(s);
            if select {
                steps.push(Step::SetStopRule(rule));
            }
        }
        self.steps = steps;
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    #[error("unknown sequence `{0}` (known: {known})", known = SEQUENCE_NAMES.join(", "))]
    UnknownSequence(String),
    #[error("unknown controller preset `{0}` (known: {known})", known = PRESET_NAMES.join(", "))]
    UnknownPreset(String),
    #[error("unknown mode `{0}` (known: slow, fast, auto)")]
    UnknownMode(String),
    #[error("slot {slot} out of range 1..={max}", max = model::SLOT_COUNT)]
    SlotOutOfRange { slot: u8 },
    #[error("slot pair {from}-{to} does not move")]
    EmptyMove { from: u8, to: u8 },
    #[error("sequence `{0}` is expanded from a campaign file, not built in")]
    NotBuiltin(String),
}

/// The built-in sequences, as the CLI takes them (`sledge-bench run NAME`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BuiltinSequence {
    /// Slot 1 → 6 and back in slow mode (glass open).
    SlowTravel,
    /// Slot 1 → 6 and back in fast mode (glass closed).
    FastTravel,
    /// Slot by slot, clamping at each; a clamp requested mid-move must be refused.
    ClampSpeedCheck,
    /// Fast 1 → 6 with the glass opened mid-move: the sledge must drop to slow.
    GlassOpenDuringFast,
}

impl BuiltinSequence {
    pub fn kind(self) -> SequenceKind {
        match self {
            BuiltinSequence::SlowTravel => SequenceKind::SlowTravel,
            BuiltinSequence::FastTravel => SequenceKind::FastTravel,
            BuiltinSequence::ClampSpeedCheck => SequenceKind::ClampSpeedCheck,
            BuiltinSequence::GlassOpenDuringFast => SequenceKind::GlassOpenDuringFast,
        }
    }

    pub fn name(self) -> &'static str {
        SEQUENCE_NAMES[self as usize]
    }

    pub const ALL: [BuiltinSequence; 4] = [
        BuiltinSequence::SlowTravel,
        BuiltinSequence::FastTravel,
        BuiltinSequence::ClampSpeedCheck,
        BuiltinSequence::GlassOpenDuringFast,
    ];

    /// One line for a user choosing a sequence (the CLI's help).
    pub fn about(self) -> &'static str {
        match self {
            BuiltinSequence::SlowTravel => "Slot 1 → 6 and back in slow mode (glass open)",
            BuiltinSequence::FastTravel => "Slot 1 → 6 and back in fast mode (glass closed)",
            BuiltinSequence::ClampSpeedCheck => {
                "Slot by slot, clamping at each; a clamp requested mid-move must be refused"
            }
            BuiltinSequence::GlassOpenDuringFast => {
                "Fast 1 → 6 with the glass opened mid-move: the sledge must drop to slow"
            }
        }
    }

    /// A name, exactly.
    pub fn from_name(name: &str) -> Option<BuiltinSequence> {
        Self::ALL.into_iter().find(|b| b.name() == name)
    }
}

/// Controller presets (`sledge_core::presets`), by the names the CLI and
/// campaign files take; the aliases are the short forms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    /// Ziegler-Nichols PID (Sec. 5.1).
    ZnPid,
    /// PI with anti-windup (Sec. 5.2).
    PiAntiWindup,
    /// Observer-based state feedback with integral action (Sec. 5.3).
    StateFeedback,
    /// Fixed armature voltage (slow-mode level), for identification.
    OpenLoop,
}

impl Preset {
    /// The canonical name (what run names and reports carry).
    pub fn name(self) -> &'static str {
        PRESET_NAMES[self as usize]
    }

    /// The core's gains, so the bench never carries its own tuning.
    pub fn config(self) -> ControllerConfig {
        match self {
            Preset::ZnPid => presets::ZIEGLER_NICHOLS_PID,
            Preset::PiAntiWindup => presets::PI_ANTI_WINDUP,
            Preset::StateFeedback => presets::STATE_FEEDBACK,
            Preset::OpenLoop => presets::OPEN_LOOP_SLOW,
        }
    }

    pub const ALL: [Preset; 4] = [
        Preset::ZnPid,
        Preset::PiAntiWindup,
        Preset::StateFeedback,
        Preset::OpenLoop,
    ];

    /// The short forms a user may type instead of [`Preset::name`].
    pub fn aliases(self) -> &'static [&'static str] {
        match self {
            Preset::ZnPid => &["pid", "ziegler-nichols-pid"],
            Preset::PiAntiWindup => &["pi"],
            Preset::StateFeedback => &["sf"],
            Preset::OpenLoop => &[],
        }
    }

    /// One line for a user choosing a controller (the CLI's help).
    pub fn about(self) -> &'static str {
        match self {
            Preset::ZnPid => "Ziegler-Nichols PID (Sec. 5.1)",
            Preset::PiAntiWindup => "PI with anti-windup (Sec. 5.2)",
            Preset::StateFeedback => {
                "Observer-based state feedback with integral action (Sec. 5.3)"
            }
            Preset::OpenLoop => "Fixed armature voltage (slow-mode level), for identification",
        }
    }

    /// A name or alias, exactly (campaign files are case-sensitive too).
    pub fn from_name(name: &str) -> Result<Preset, PlanError> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == name || p.aliases().contains(&name))
            .ok_or_else(|| PlanError::UnknownPreset(name.to_string()))
    }
}

/// Built-in sequence names, in [`BuiltinSequence`] order.
pub const SEQUENCE_NAMES: &[&str] = &[
    "slow-travel",
    "fast-travel",
    "clamp-speed-check",
    "glass-open-during-fast",
];

/// Canonical preset names, in [`Preset`] order.
pub const PRESET_NAMES: &[&str] = &["zn-pid", "pi-anti-windup", "state-feedback", "open-loop"];

/// Maps a preset name or alias to the core's gains.
pub fn controller_preset(name: &str) -> Result<ControllerConfig, PlanError> {
    Preset::from_name(name).map(Preset::config)
}

/// Whether the firmware would accept `config` (the core's own range check,
/// the one behind `Nack(GainsOutOfRange)`).
pub fn gains_in_range(config: ControllerConfig) -> bool {
    sledge_core::controller::Controller::new(config).is_ok()
}

/// Parses a mode name.
pub fn parse_mode(name: &str) -> Result<ModeRequest, PlanError> {
    match name {
        "slow" => Ok(ModeRequest::Slow),
        "fast" => Ok(ModeRequest::Fast),
        "auto" => Ok(ModeRequest::Auto),
        other => Err(PlanError::UnknownMode(other.to_string())),
    }
}

pub fn mode_name(mode: ModeRequest) -> &'static str {
    match mode {
        ModeRequest::Slow => "slow",
        ModeRequest::Fast => "fast",
        ModeRequest::Auto => "auto",
    }
}

/// Step timeout for a move: generous against the demand so a slow sledge is
/// judged (fail) rather than cut off (error).
pub fn move_timeout_ms(mode: ModeRequest) -> u32 {
    let demand_s = match mode {
        ModeRequest::Fast => demands::FAST_TRAVEL_MAX_S,
        ModeRequest::Slow | ModeRequest::Auto => demands::SLOW_TRAVEL_MAX_S,
    };
    // 3× the demand, at least 5 s (homing-free positioning moves from anywhere).
    ((demand_s * 3.0 * 1000.0) as u32).max(5_000)
}

/// Timeout for a clamp answer and its event, ms.
pub const CLAMP_TIMEOUT_MS: u32 = 1_000;

/// Delay into the fast 1 → 6 move at which the mid-move clamp request and the
/// glass opening are sent: well into cruise (the fast profile accelerates for
/// roughly a tenth of a second and arrives after at most 0.8 s).
pub const MID_MOVE_MS: u32 = 300;

/// The mode a built-in sequence runs in.
pub fn sequence_mode(sequence: &SequenceKind) -> Option<ModeRequest> {
    match sequence {
        SequenceKind::SlowTravel => Some(ModeRequest::Slow),
        SequenceKind::FastTravel | SequenceKind::ClampSpeedCheck => Some(ModeRequest::Fast),
        SequenceKind::GlassOpenDuringFast => Some(ModeRequest::Auto),
        SequenceKind::SlotPair { .. } | SequenceKind::Defined(_) => None,
    }
}

/// Parses a built-in sequence name.
pub fn parse_sequence(name: &str) -> Result<SequenceKind, PlanError> {
    match BuiltinSequence::from_name(name) {
        Some(b) => Ok(b.kind()),
        None if name == "campaign" => Err(PlanError::NotBuiltin(name.to_string())),
        None => Err(PlanError::UnknownSequence(name.to_string())),
    }
}

/// A measurement a written sequence expects within its own limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Expect {
    pub measurement: String,
    pub min: Option<f64>,
    pub max: Option<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_the_cores_and_in_range() {
        assert_eq!(controller_preset("pi").unwrap(), presets::PI_ANTI_WINDUP);
        assert_eq!(
            controller_preset("zn-pid").unwrap(),
            presets::ZIEGLER_NICHOLS_PID
        );
        for name in PRESET_NAMES {
            assert!(gains_in_range(controller_preset(name).unwrap()), "{name}");
        }
        assert!(!gains_in_range(ControllerConfig::OpenLoop {
            voltage_mv: 20_000
        }));
    }

    #[test]
    fn the_name_tables_match_the_enums() {
        assert_eq!(SEQUENCE_NAMES.len(), BuiltinSequence::ALL.len());
        for (i, b) in BuiltinSequence::ALL.into_iter().enumerate() {
            assert_eq!(b as usize, i);
            assert_eq!(parse_sequence(b.name()).unwrap(), b.kind());
            assert_eq!(b.kind().name(), b.name());
        }
        assert_eq!(PRESET_NAMES.len(), Preset::ALL.len());
        for (i, p) in Preset::ALL.into_iter().enumerate() {
            assert_eq!(p as usize, i);
            assert_eq!(Preset::from_name(p.name()).unwrap(), p);
        }
        for (alias, canonical) in [
            ("pi", Preset::PiAntiWindup),
            ("sf", Preset::StateFeedback),
            ("pid", Preset::ZnPid),
            ("ziegler-nichols-pid", Preset::ZnPid),
        ] {
            assert_eq!(Preset::from_name(alias).unwrap(), canonical);
        }
        assert!(Preset::from_name("PI").is_err());
    }
}
