//! What a run recorded: the runner fills it live, replay rebuilds it.

use serde::{Deserialize, Serialize};
use sledge_protocol::{Event, Hello, NackReason, Telemetry};

/// How the device answered one command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub enum Reply {
    Ack,
    Nack(NackReason),
    /// No answer before the step's timeout.
    NoReply,
    /// The runner never sent it (aborted earlier).
    NotSent,
}

/// What the runner saw for the command sent during a move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DuringOutcome {
    pub reply: Reply,
    /// Last device tick seen when the command was sent.
    pub tick: Option<u32>,
}

/// The runner's record of one step, index for index with `RunPlan::steps`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct StepOutcome {
    /// Index into `RunPlan::steps`.
    pub step: u32,
    pub reply: Reply,
    /// Last device tick seen before the command was sent: every event the
    /// step causes is stamped at or after it. `None` = no telemetry yet.
    pub start_tick: Option<u32>,
    /// Last device tick seen when the step ended (after `MoveFinished`, the
    /// clamp event, or the timeout).
    pub end_tick: Option<u32>,
    /// A move or clamp step's completion did not arrive within its timeout.
    pub timed_out: bool,
    pub during: Option<DuringOutcome>,
}

impl StepOutcome {
    /// A step the bench never sent (the run stopped, or never started).
    pub fn not_sent(step: u32) -> StepOutcome {
        StepOutcome {
            step,
            reply: Reply::NotSent,
            start_tick: None,
            end_tick: None,
            timed_out: false,
            during: None,
        }
    }
}

/// Everything recorded during a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunData {
    /// In arrival order (ticks ascending; unsorted input is tolerated).
    pub telemetry: Vec<Telemetry>,
    pub events: Vec<Event>,
    pub step_outcomes: Vec<StepOutcome>,
    /// The bench failed (link lost, handshake, …): the run is an error.
    pub bench_error: Option<String>,
    /// Handshake; gives the control period (default `model::TS_S`).
    pub hello: Option<Hello>,
    /// The simulated plant's ground truth, one sample per control period
    /// (virtual device only: a real board has none). Empty = not known.
    #[serde(default)]
    pub truth: Vec<TruthSample>,
    /// Current bursts (`Command::CaptureBurst`), one entry per `Burst` frame.
    pub bursts: Vec<sledge_protocol::Burst>,
}

/// What the simulated plant really did in one control period, sampled when
/// the board samples its sensors (the same instant as that tick's
/// telemetry). Sim-only: a real board never sends it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthSample {
    /// The core's tick of the telemetry sampled at the same instant.
    pub tick: u32,
    pub position_m: f64,
    pub speed_m_s: f64,
    pub current_a: f64,
    /// Against an end stop.
    pub end_stop: bool,
}
