//! Measurements and verdicts, computed from recorded data only.
//!
//! [`evaluate`] sees nothing but the [`RunPlan`] and a [`RunData`], which the
//! runner fills live and replay rebuilds from the MCAP raw frames: live and
//! replay verdicts are the same by construction.
//!
//! # What is measured (per judged move, `a->b`)
//!
//! The sledge, from its telemetry ([`track`]: position and speed only, what
//! a bench has on a real board): `travel_time` to the slot window
//! (interpolated), `arrival_speed` there, `rest_error` and `time_to_rest`,
//! `slot_overshoot`, `end_stop_contact` (with the impact speed),
//! `reversals` before the slot, `braking_excess` over the braking
//! reference, and per cruise window `oscillation` and `overshoot` (the
//! paper's step-response criterion, Sec. 6.2). `travel_time_bound` is the
//! 14 V model's shortest time for the distance; a measured time below it is
//! a bench error. The firmware's `MoveFinished` (`claimed_travel_time`,
//! `claimed_arrival_speed`) is reported beside the measurements, never
//! judged; a disagreement beyond the stated margins is a
//! [`RunResult::findings`] entry. Definitions and the reasons for every
//! default limit: `campaigns/README.md` and [`Limits`].
//!
//! Per clamp: `clamp_engage_speed[slot n]`, m/s (< 0.3) for requests at rest;
//! `clamp_refused[a->b]` (1 = refused) for the request sent mid-move at full
//! speed. Any `Nack` counts as a refusal (the core answers `Moving` before it
//! looks at the speed) as does a `ClampRefused` event; what the device did is
//! read from its own events, since it may act on the request later than the
//! host sent it. Per glass opening: `glass_slowdown_time[a->b]`, s, from
//! `GlassOpened` to the first sample no faster than the slow speed plus the
//! oscillation band. Per run: `device_faults` (sledge faults: stall,
//! over-current, encoder, track, clock; must be 0).
//!
//! # Verdicts
//!
//! `Fail` means the sledge missed a limit; `Error` means the bench could not
//! judge (link lost, no answer, refused setup, missing events, telemetry gaps,
//! watchdog or emergency-stop faults the host caused, a mid-move command the
//! device only acted on after arriving).
//! A run is `Error` if anything errored, else `Fail` if any measurement
//! failed, else `Pass`.

mod clamps;
mod data;
pub mod id;
mod moves;
mod timeline;
pub mod track;
mod truth;

pub use crate::limits::{Limits, LimitsError};
pub use data::{DuringOutcome, Reply, RunData, StepOutcome, TruthSample};
use timeline::Timeline;

use serde::{Deserialize, Serialize};
use sledge_core::model;
use sledge_protocol::{EventKind, FaultKind, NackReason};

use crate::plan::{RunPlan, Step};

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Verdict {
    Pass,
    Fail,
    Error,
}

impl Verdict {
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Pass => "pass",
            Verdict::Fail => "fail",
            Verdict::Error => "error",
        }
    }

    /// Process exit code: pass 0, fail 1, error 2.
    pub fn exit_code(self) -> i32 {
        match self {
            Verdict::Pass => 0,
            Verdict::Fail => 1,
            Verdict::Error => 2,
        }
    }

    /// The worst of several verdicts (`Pass` for none).
    pub fn worst(verdicts: impl IntoIterator<Item = Verdict>) -> Verdict {
        verdicts.into_iter().max().unwrap_or(Verdict::Pass)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    pub name: String,
    pub value: f64,
    pub unit: String,
    pub low: Option<f64>,
    pub high: Option<f64>,
    pub verdict: Verdict,
    pub note: Option<String>,
}

impl Measurement {
    /// Judges `value` against inclusive limits; NaN or infinity fails.
    pub fn check(
        name: String,
        value: f64,
        unit: &str,
        low: Option<f64>,
        high: Option<f64>,
    ) -> Self {
        let ok = value.is_finite()
            && low.is_none_or(|l| value >= l)
            && high.is_none_or(|h| value < h || (value - h).abs() < 1e-12);
        Measurement {
            name,
            value,
            unit: unit.to_string(),
            low,
            high,
            verdict: if ok { Verdict::Pass } else { Verdict::Fail },
            note: None,
        }
    }

    /// Its name's kind and label.
    pub fn id(&self) -> id::MeasurementId<'_> {
        id::MeasurementId::parse(&self.name)
    }

    fn with_note(mut self, note: impl Into<String>) -> Self {
        self.note = Some(note.into());
        self
    }
}

/// One cruise window, for the plot's envelope.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CruiseWindow {
    pub start_tick: u32,
    /// Oscillation is judged from here (start + settle).
    pub judged_from_tick: u32,
    pub end_tick: u32,
    /// Signed reference during the window, m/s.
    pub reference_m_s: f64,
}

/// What the evaluator found for one judged move; the plot draws from it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MoveAnalysis {
    pub step: u32,
    pub from_slot: u8,
    pub to_slot: u8,
    pub started_tick: Option<u32>,
    /// The firmware's claim: its `MoveFinished` tick and arrival speed.
    pub finished_tick: Option<u32>,
    pub arrival_speed_m_s: Option<f64>,
    /// What the telemetry shows the sledge did (slot band entry, rest, end
    /// stop, reversals).
    #[serde(default)]
    pub track: Option<track::TrackMeasure>,
    /// The shortest travel time the 14 V supply allows for this move, s.
    #[serde(default)]
    pub travel_time_bound_s: Option<f64>,
    /// The same measurement on the simulated plant's ground truth.
    #[serde(default)]
    pub truth: Option<track::TrackMeasure>,
    pub cruise: Vec<CruiseWindow>,
    /// Samples outside the oscillation band (capped at [`MAX_VIOLATIONS`]).
    pub violation_ticks: Vec<u32>,
}

/// Violations kept per move for plotting; the measurement sees all.
pub const MAX_VIOLATIONS: usize = 2_000;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub plan: RunPlan,
    pub limits: Limits,
    pub measurements: Vec<Measurement>,
    pub verdict: Verdict,
    /// Why the bench could not judge (non-empty iff `verdict == Error`).
    pub errors: Vec<String>,
    pub notes: Vec<String>,
    /// The device's claims that the measurements contradict (not verdicts:
    /// the measurements are; these say the firmware's own account is off).
    #[serde(default)]
    pub findings: Vec<String>,
    pub moves: Vec<MoveAnalysis>,
    /// Seconds per device tick.
    pub tick_s: f64,
}

impl RunResult {
    pub fn failed_measurements(&self) -> impl Iterator<Item = &Measurement> {
        self.measurements
            .iter()
            .filter(|m| m.verdict != Verdict::Pass)
    }
}

const UM_PER_M: f64 = 1e6;

fn m_s(um_s: i32) -> f64 {
    f64::from(um_s) / UM_PER_M
}

struct Judge<'a> {
    plan: &'a RunPlan,
    limits: &'a Limits,
    timeline: &'a Timeline<'a>,
    tick_s: f64,
    measurements: Vec<Measurement>,
    errors: Vec<String>,
    notes: Vec<String>,
    moves: Vec<MoveAnalysis>,
    /// The device's slot pitch (`Hello`), µm.
    slot_pitch_um: Option<u32>,
    /// Disagreements between what the device claims and what was measured.
    findings: Vec<String>,
    /// Where the sledge is believed to be (for naming moves).
    slot: Option<u8>,
    faulted: bool,
    /// Steps whose sledge never arrived (a fail, which explains why the
    /// runner stopped after them).
    never_arrived: Vec<u32>,
    /// The plant the plan asks for (the paper's, but for its settings).
    plant: sledge_plant::PlantParams,
}

/// Judges one run. Never panics on any data.
pub fn evaluate(plan: &RunPlan, data: &RunData, limits: &Limits) -> RunResult {
    // Settings the virtual device cannot take are not the evaluator's to
    // report: the paper's plant then.
    let plant = crate::physics::plant_of(&plan.plant).unwrap_or_default();
    evaluate_on(plan, data, limits, plant)
}

/// [`evaluate`] on a plant the caller already built from the plan (a
/// sweep's device): the same verdict, without building it again.
pub fn evaluate_on(
    plan: &RunPlan,
    data: &RunData,
    limits: &Limits,
    plant: sledge_plant::PlantParams,
) -> RunResult {
    let tick_s = data
        .hello
        .map(|h| f64::from(h.control_period_us) / 1e6)
        .filter(|s| *s > 0.0)
        .unwrap_or(model::TS_S);
    let timeline = Timeline::new(data);
    let mut judge = Judge {
        plan,
        limits,
        timeline: &timeline,
        tick_s,
        measurements: Vec::new(),
        errors: Vec::new(),
        notes: Vec::new(),
        moves: Vec::new(),
        slot_pitch_um: data.hello.map(|h| h.slot_pitch_um),
        findings: Vec::new(),
        slot: None,
        faulted: false,
        never_arrived: Vec::new(),
        plant,
    };
    if let Some(err) = &data.bench_error {
        judge.errors.push(format!("bench: {err}"));
    }
    judge.steps(data);
    // A fault raised before the first step (left by the previous run, e.g.
    // its emergency stop, and cleared by the runner's Reset) is not this
    // run's: the device tick does not restart on Reset, so ticks order it.
    let first_step_tick = data.step_outcomes.iter().find_map(|o| o.start_tick);
    judge.faults(first_step_tick.unwrap_or(0));
    judge.clamp_engagements();
    judge.homing_truth();
    judge.expects();

    let mut verdict = Verdict::worst(judge.measurements.iter().map(|m| m.verdict));
    if !judge.errors.is_empty() {
        verdict = Verdict::Error;
    } else if verdict == Verdict::Error {
        judge
            .errors
            .push("a measurement could not be taken".to_string());
    }
    RunResult {
        plan: plan.clone(),
        limits: *limits,
        measurements: judge.measurements,
        verdict,
        errors: judge.errors,
        notes: judge.notes,
        findings: judge.findings,
        moves: judge.moves,
        tick_s,
    }
}

impl<'a> Judge<'a> {
    /// A written sequence's `expect` steps: each named measurement against
    /// its own limits, as `expect[NAME]` (one the run lacks fails).
    fn expects(&mut self) {
        for e in &self.plan.expects {
            let name = format!("expect[{}]", e.measurement);
            let found = self.measurements.iter().find(|m| m.name == e.measurement);
            let m = match found {
                Some(m) => Measurement::check(name, m.value, &m.unit, e.min, e.max)
                    .with_note("the sequence's own limits"),
                None => Measurement::check(name, f64::NAN, "", e.min, e.max).with_note(format!(
                    "the run has no measurement `{}` (names as in the report, e.g. travel_time[1->6])",
                    e.measurement
                )),
            };
            self.measurements.push(m);
        }
    }

    fn steps(&mut self, data: &RunData) {
        let plan = self.plan;
        let mut outcomes: Vec<Option<&StepOutcome>> = vec![None; plan.steps.len()];
        for outcome in &data.step_outcomes {
            match outcomes.get_mut(outcome.step as usize) {
                Some(slot @ None) => *slot = Some(outcome),
                Some(Some(_)) => self
                    .errors
                    .push(format!("step {}: recorded twice", outcome.step)),
                None => self.errors.push(format!(
                    "step {}: recorded but the plan has {} steps",
                    outcome.step,
                    plan.steps.len()
                )),
            }
        }
        for (index, step) in plan.steps.iter().enumerate() {
            let Some(outcome) = outcomes[index] else {
                if data.bench_error.is_none() {
                    self.errors.push(format!(
                        "step {index} ({}): no outcome recorded",
                        step_name(step)
                    ));
                }
                // The first missing step explains the rest.
                break;
            };
            if outcome.reply == Reply::NotSent {
                // The runner stopped here; say so once, unless an earlier
                // error, a fault or the bench error already explains it.
                let previous = index
                    .checked_sub(1)
                    .and_then(|i| outcomes[i].map(|o| (i, o.timed_out)));
                if matches!(previous, Some((i, true)) if self.never_arrived.contains(&(i as u32))) {
                    // The sledge's own fail explains it.
                    self.notes.push(format!(
                        "step {index} ({}) and later: not run (the sledge never arrived in step {} and the runner stopped)",
                        step_name(step),
                        index - 1
                    ));
                } else if data.bench_error.is_none() && self.errors.is_empty() && !self.faulted {
                    let why = match previous {
                        Some((i, true)) => format!(
                            " (step {i} ({}) timed out and the runner stopped)",
                            step_name(&plan.steps[i])
                        ),
                        _ => String::new(),
                    };
                    self.errors.push(format!(
                        "step {index} ({}) and later: not run{why}",
                        step_name(step)
                    ));
                }
                break;
            }
            self.step(index as u32, step, outcome);
        }
    }

    fn reply_error(&mut self, index: u32, step: &Step, reply: Reply) -> bool {
        match reply {
            Reply::Ack => false,
            Reply::Nack(NackReason::Faulted { kind }) if self.faulted => {
                self.notes.push(format!(
                    "step {index} ({}) refused: device in fault {kind:?}",
                    step_name(step)
                ));
                true
            }
            Reply::Nack(reason) => {
                self.errors.push(format!(
                    "step {index} ({}) refused: {reason:?}",
                    step_name(step)
                ));
                true
            }
            Reply::NoReply => {
                self.errors
                    .push(format!("step {index} ({}): no answer", step_name(step)));
                true
            }
            Reply::NotSent => {
                self.errors
                    .push(format!("step {index} ({}): not sent", step_name(step)));
                true
            }
        }
    }

    fn window(outcome: &StepOutcome) -> (u32, u32) {
        (
            outcome.start_tick.unwrap_or(0),
            outcome.end_tick.unwrap_or(u32::MAX),
        )
    }

    fn step(&mut self, index: u32, step: &Step, outcome: &StepOutcome) {
        let (from, to) = Self::window(outcome);
        if self
            .timeline
            .events_in(from, to)
            .iter()
            .any(|e| matches!(e.kind, EventKind::Fault { .. }))
        {
            self.faulted = true;
        }
        match *step {
            Step::SetMode(_)
            | Step::SelectController(_)
            | Step::Sim(_)
            | Step::SetStopRule(_)
            | Step::CaptureBurst { .. } => {
                self.reply_error(index, step, outcome.reply);
            }
            Step::Release => {
                // Releasing open clamps may be refused; harmless.
                if let Reply::Nack(reason) = outcome.reply {
                    self.notes
                        .push(format!("step {index} (release) refused: {reason:?}"));
                } else {
                    self.reply_error(index, step, outcome.reply);
                }
            }
            Step::Wait { .. } | Step::WaitAtRest | Step::Pause { .. } => {}
            Step::MoveTo { slot, judged, .. } => {
                let from_slot = self.slot;
                if self.reply_error(index, step, outcome.reply) {
                    self.slot = None;
                    return;
                }
                if judged {
                    self.judge_move(index, from_slot, slot, outcome);
                }
                self.slot = Some(slot);
            }
            Step::Clamp { expect, .. } => self.judge_clamp(index, expect, outcome),
        }
    }

    /// Faults of the sledge (stall, over-current, encoder, track, clock) fail
    /// the run; faults the bench caused (watchdog: the host went quiet;
    /// emergency stop: the host sent it) make it an error.
    fn faults(&mut self, from_tick: u32) {
        let mut sledge = Vec::new();
        for e in self.timeline.events.iter().filter(|e| e.tick >= from_tick) {
            if let EventKind::Fault { kind } = e.kind {
                let what = format!("{kind:?} at tick {}", e.tick);
                if bench_caused(kind) {
                    let msg = format!("device fault caused by the bench: {what}");
                    if !self.errors.contains(&msg) {
                        self.errors.push(msg);
                    }
                } else {
                    sledge.push(what);
                }
            }
        }
        let m = Measurement::check(
            "device_faults".to_string(),
            sledge.len() as f64,
            "count",
            None,
            Some(0.0),
        );
        self.measurements.push(if sledge.is_empty() {
            m
        } else {
            m.with_note(sledge.join(", "))
        });
    }
}

/// Faults that say the bench, not the sledge, went wrong.
fn bench_caused(kind: FaultKind) -> bool {
    matches!(kind, FaultKind::Watchdog | FaultKind::EmergencyStop)
}

fn step_name(step: &Step) -> String {
    match step {
        Step::SetMode(m) => format!("set mode {m:?}"),
        Step::SelectController(c) => format!("select controller {:?}", c.kind()),
        Step::Sim(s) => format!("sim {s:?}"),
        Step::SetStopRule(r) => format!(
            "set stop rule (fast approach {} mm/s, {} mm/s²)",
            r.fast_approach_mm_s, r.fast_decel_mm_s2
        ),
        Step::MoveTo { slot, .. } => format!("move to slot {slot}"),
        Step::Clamp { .. } => "clamp".to_string(),
        Step::Release => "release".to_string(),
        Step::Wait { ms } => format!("wait {ms} ms"),
        Step::CaptureBurst { voltage_mv } => format!("current burst at {voltage_mv} mV"),
        Step::WaitAtRest => "wait until at rest".to_string(),
        Step::Pause { .. } => "pause for the operator".to_string(),
    }
}

pub mod synth;

#[cfg(test)]
mod tests;
