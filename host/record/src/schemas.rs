//! The decoded channels' message types. Their JSON Schemas are generated from
//! these types (see [`super::json`]), so schema and data cannot drift; the raw
//! frame channels stay the source of truth.
//!
//! Adding a channel: a `#[derive(Serialize, JsonSchema)]` struct here with a
//! `timestamp: Time` (device time) first, a topic in `super::topics`, and one
//! [`super::json::JsonType`] line in the writer's channel table.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use sledge_core::model::demands;
use sledge_protocol::{
    Burst, Command, ControllerKind, Event, EventKind, Flags, Mode, PlantTruth, SimCommand,
    SledgeState, Telemetry,
};

use sledge_judge::eval::StepOutcome;
use sledge_link::{LinkCounters, LinkEvent};

pub const RAW_ENCODING: &str = "sledge-frame";

/// A point in time as Foxglove (and ROS) write it: `time {sec, nsec}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "time")]
pub struct Time {
    pub sec: u32,
    #[schemars(range(max = 999_999_999))]
    pub nsec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Time {
        Time {
            sec: (ns / 1_000_000_000).min(u64::from(u32::MAX)) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

/// `/telemetry`: the continuous signals of one device telemetry frame in SI
/// units, 250 a second (the wire's integer units are in `/raw/rx`). The
/// discrete part of the frame (state, mode, controller, destination, flags)
/// is on `/state`, written when it changes: repeating it here 250 times a
/// second doubled the channel and the cost of recording it.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct TelemetryMsg {
    /// Device time of the sample (the message's log time).
    pub timestamp: Time,
    /// Host wall clock when the frame arrived.
    pub receipt_time: Time,
    /// Control periods since the device booted.
    pub tick: u32,
    /// Position from slot 1, m.
    pub position_m: f64,
    /// Measured speed, m/s.
    pub speed_m_s: f64,
    /// The profile's speed reference, m/s.
    pub speed_setpoint_m_s: f64,
    /// Armature current, A.
    pub current_a: f64,
    /// Armature voltage applied, V.
    pub voltage_v: f64,
    /// PWM duty, signed, per mille.
    pub duty_permille: i16,
}

impl TelemetryMsg {
    pub fn new(t: &Telemetry, timestamp: Time, receipt_time: Time) -> Self {
        TelemetryMsg {
            timestamp,
            receipt_time,
            tick: t.tick,
            position_m: f64::from(t.position_um) / 1e6,
            speed_m_s: f64::from(t.speed_um_s) / 1e6,
            speed_setpoint_m_s: f64::from(t.speed_setpoint_um_s) / 1e6,
            current_a: f64::from(t.current_ma) / 1e3,
            voltage_v: f64::from(t.voltage_mv) / 1e3,
            duty_permille: t.duty_permille,
        }
    }
}

/// `/plant/truth`: what the simulated plant really did when the board
/// sampled it for one tick. Simulation only: the virtual device sends it
/// when asked (`SimCommand::SetTruth`); a real board never does.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct TruthMsg {
    pub timestamp: Time,
    /// The core tick of the telemetry sampled at the same instant.
    pub tick: u32,
    /// True sledge position from slot 1, m.
    pub position_m: f64,
    /// True sledge speed, m/s, positive towards slot 6.
    pub speed_m_s: f64,
    /// True armature current, A.
    pub current_a: f64,
    /// The sledge touches an end stop.
    pub end_stop: bool,
    /// Always `true`: this channel exists only on the virtual bench.
    pub sim_only: bool,
}

impl TruthMsg {
    pub fn new(t: &PlantTruth, timestamp: Time) -> Self {
        TruthMsg {
            timestamp,
            tick: t.tick,
            position_m: f64::from(t.position_um) / 1e6,
            speed_m_s: f64::from(t.speed_um_s) / 1e6,
            current_a: f64::from(t.current_ma) / 1e3,
            end_stop: t.end_stop,
            sim_only: true,
        }
    }
}

/// `/burst`: one sample of a current burst (`Command::CaptureBurst`): the
/// armature current at the board's ADC rate after a voltage step from rest
/// (plot `/burst.current_a` against `/burst.time_after_step_s`, or over
/// time: the samples of one burst lie within its step's control period).
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct BurstSampleMsg {
    /// Device time of the step's control period plus the sample's delay.
    pub timestamp: Time,
    /// The tick whose outputs applied the step.
    pub tick: u32,
    /// Sample index within the burst.
    pub index: u8,
    /// Time of the sample after the step reached the motor, s.
    pub time_after_step_s: f64,
    /// Armature current, A, signed by the drive direction.
    pub current_a: f64,
    /// Armature voltage of the step, V.
    pub voltage_v: f64,
}

impl BurstSampleMsg {
    /// The samples of one `Burst` frame; `step_ns` is the device time of
    /// its tick.
    pub fn all(b: &Burst, step_ns: u64) -> Vec<(u64, Self)> {
        (0u8..)
            .zip(b.current_ma.iter())
            .map(|(k, &ma)| {
                let index = b.first_index.saturating_add(k);
                let after_ns =
                    i64::from(b.first_sample_ns) + i64::from(index) * i64::from(b.interval_ns);
                let t = step_ns.saturating_add_signed(after_ns);
                let msg = BurstSampleMsg {
                    timestamp: Time::from_ns(t),
                    tick: b.tick,
                    index,
                    time_after_step_s: after_ns as f64 * 1e-9,
                    current_a: f64::from(ma) / 1e3,
                    voltage_v: f64::from(b.voltage_mv) / 1e3,
                };
                (t, msg)
            })
            .collect()
    }
}

/// `/state`: the discrete part of the telemetry (sledge state, mode,
/// controller, destination, flags), written when any of it changes; for
/// Foxglove's State Transitions panel.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, JsonSchema)]
pub struct StateMsg {
    pub timestamp: Time,
    /// Control period of the telemetry frame where it changed.
    pub tick: u32,
    pub state: SledgeState,
    pub mode: Mode,
    pub controller: ControllerKind,
    /// Destination slot (1-6; 0 = unknown).
    pub target_slot: u8,
    pub glass_open: bool,
    pub clamps_engaged: bool,
    /// The controller asked for more than the supply gives.
    pub saturated: bool,
    pub fault: bool,
    /// Position is referenced to a completed homing move.
    pub homed: bool,
    /// Mode follows the glass sensor.
    pub mode_auto: bool,
}

impl StateMsg {
    pub fn new(t: &Telemetry, timestamp: Time) -> Self {
        StateMsg {
            timestamp,
            tick: t.tick,
            state: t.state,
            mode: t.mode,
            controller: t.controller,
            target_slot: t.target_slot,
            glass_open: t.flags.contains(Flags::GLASS_OPEN),
            clamps_engaged: t.flags.contains(Flags::CLAMPS_ENGAGED),
            saturated: t.flags.contains(Flags::SATURATED),
            fault: t.flags.contains(Flags::FAULT),
            homed: t.flags.contains(Flags::HOMED),
            mode_auto: t.flags.contains(Flags::MODE_AUTO),
        }
    }

    /// Equal but for the time: nothing to write.
    pub fn same_as(&self, other: &StateMsg) -> bool {
        let timeless = StateMsg {
            timestamp: other.timestamp,
            tick: other.tick,
            ..self.clone()
        };
        timeless == *other
    }
}

/// `/limits/envelope`: the requirement lines to plot against the speed:
/// cruise ± the oscillation demand in the direction of travel, and the
/// clamp speed limit.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct EnvelopeMsg {
    pub timestamp: Time,
    /// Cruise speed of the mode, m/s (signed with the direction).
    pub cruise_m_s: f64,
    /// Cruise + the allowed oscillation, m/s.
    pub upper_m_s: f64,
    /// Cruise − the allowed oscillation, m/s.
    pub lower_m_s: f64,
    /// Highest speed at which the clamps may engage, m/s.
    pub clamp_max_m_s: f64,
}

impl EnvelopeMsg {
    pub fn new(t: &Telemetry, timestamp: Time) -> Self {
        let cruise = match t.mode {
            Mode::Fast => demands::FAST_SPEED_M_S,
            Mode::Slow => demands::SLOW_SPEED_M_S,
        };
        let sign = if t.speed_setpoint_um_s < 0 { -1.0 } else { 1.0 };
        EnvelopeMsg {
            timestamp,
            cruise_m_s: sign * cruise,
            upper_m_s: sign * cruise * (1.0 + demands::OSCILLATION_MAX_FRACTION),
            lower_m_s: sign * cruise * (1.0 - demands::OSCILLATION_MAX_FRACTION),
            clamp_max_m_s: sign * demands::CLAMP_SPEED_MAX_M_S,
        }
    }
}

/// A host → device message, structured.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, JsonSchema)]
pub enum HostMessageJson {
    Command(Command),
    Sim(SimCommand),
}

impl From<sledge_protocol::HostMessage> for HostMessageJson {
    fn from(m: sledge_protocol::HostMessage) -> Self {
        match m {
            sledge_protocol::HostMessage::Command(c) => HostMessageJson::Command(c),
            sledge_protocol::HostMessage::Sim(s) => HostMessageJson::Sim(s),
        }
    }
}

/// `/commands`: every host → device frame, decoded.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct CommandMsg {
    /// Device time of the last frame received before it was sent.
    pub timestamp: Time,
    /// Host wall clock when it was written to the port.
    pub sent_time: Time,
    /// Host → device sequence number (retransmissions repeat it).
    pub seq: u16,
    pub message: HostMessageJson,
}

/// `/link`: a link event with the counters at that moment.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct LinkMsg {
    /// Device time of the last frame received.
    pub timestamp: Time,
    /// Host wall clock of the event.
    pub host_time: Time,
    pub event: LinkEvent,
    pub counters: LinkCounters,
}

/// `/steps`: the runner's outcome of one plan step.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct StepMsg {
    /// Device time of the last frame received when the step ended.
    pub timestamp: Time,
    /// Host wall clock when the step ended.
    pub host_time: Time,
    #[serde(flatten)]
    pub outcome: StepOutcome,
}

/// What `/verdicts` says about one measurement (or, `kind` = `run`, the
/// run): plain fields only (no nulls), so Foxglove's Table and Raw Messages
/// panels and its message paths take every one.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Verdict {
    /// `measurement`, or `run` for the run's verdict (the last message).
    pub kind: String,
    pub name: String,
    /// The measured value (0 when it is not a finite number; see `value_text`).
    pub value: f64,
    /// The value as text (`NaN`, `inf` too).
    pub value_text: String,
    pub unit: String,
    /// Lowest passing value (inclusive), when `has_low`.
    pub low: f64,
    pub has_low: bool,
    /// Highest passing value (inclusive), when `has_high`.
    pub high: f64,
    pub has_high: bool,
    /// `pass`, `fail` or `error`.
    pub verdict: String,
    pub note: String,
}

/// `/verdicts`: a [`Verdict`], stamped with the device time at which the
/// run was judged (after its last frame).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct VerdictMsg {
    /// Device time of the last frame received when it was decided.
    pub timestamp: Time,
    /// Host wall clock when it was decided.
    pub host_time: Time,
    #[serde(flatten)]
    pub verdict: Verdict,
}

/// `/events`: `foxglove.Log`, with the fields of Foxglove's own schema.
#[derive(Debug, Clone, Serialize, JsonSchema)]
#[schemars(description = "A log message")]
pub struct LogMsg {
    /// Timestamp of log message (device time).
    pub timestamp: Time,
    /// Log level: 0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal.
    #[schemars(range(max = 5))]
    pub level: u8,
    /// Log message.
    pub message: String,
    /// Process or node name: `device`, `link`, `runner`.
    pub name: String,
    /// Filename (empty: not from a source file).
    pub file: String,
    /// Line number in the file.
    pub line: u32,
}

impl LogMsg {
    pub fn new(timestamp: Time, level: u8, name: &str, message: String) -> Self {
        LogMsg {
            timestamp,
            level,
            message,
            name: name.into(),
            file: String::new(),
            line: 0,
        }
    }
}

pub const LOG_INFO: u8 = 2;
pub const LOG_WARNING: u8 = 3;
pub const LOG_ERROR: u8 = 4;

/// Level of a device event in the log: faults are errors, refusals warnings.
pub fn event_level(e: &Event) -> u8 {
    match e.kind {
        EventKind::Fault { .. } => LOG_ERROR,
        EventKind::ClampRefused { .. } => LOG_WARNING,
        _ => LOG_INFO,
    }
}

/// A `/steps` message back as the runner's [`StepOutcome`] (replay).
pub fn parse_step(data: &[u8]) -> Result<StepOutcome, serde_json::Error> {
    static TYPE: std::sync::LazyLock<super::json::JsonType<StepMsg>> =
        std::sync::LazyLock::new(|| super::json::JsonType::new("sledge.StepOutcome"));
    let v: serde_json::Value = serde_json::from_slice(data)?;
    serde_json::from_value(TYPE.unshape(v))
}

/// Compact structured text of a value for a log line (serde's JSON, not `Debug`).
pub fn json_text<T: Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

/// A value as a person reads it in a log line: an enum's variant by name,
/// its fields as `key=value` (`MoveStarted from_slot=1 to_slot=6
/// mode=Fast`), strings unquoted; never `Debug`, never quoted JSON.
pub fn plain_text<T: Serialize>(v: &T) -> String {
    serde_json::to_value(v).map_or_else(|_| String::new(), |v| plain(&v))
}

fn plain(v: &serde_json::Value) -> String {
    use serde_json::Value;
    let fields = |m: &serde_json::Map<String, Value>| {
        m.iter()
            .map(|(k, v)| match v {
                Value::Object(_) => format!("{k}=({})", plain(v)),
                _ => format!("{k}={}", plain(v)),
            })
            .collect::<Vec<_>>()
            .join(" ")
    };
    match v {
        Value::Null => "-".into(),
        Value::Bool(b) => b.to_string(),
        Value::Number(n) => n.to_string(),
        Value::String(s) => s.clone(),
        Value::Array(a) => format!("[{}]", a.iter().map(plain).collect::<Vec<_>>().join(", ")),
        Value::Object(m) => match m.iter().next() {
            // An externally tagged enum variant: its name, then its fields.
            Some((k, inner)) if m.len() == 1 && k.starts_with(char::is_uppercase) => match inner {
                Value::Object(f) if f.is_empty() => k.clone(),
                Value::Object(f) => format!("{k} {}", fields(f)),
                other => format!("{k} {}", plain(other)),
            },
            _ => fields(m),
        },
    }
}

#[cfg(test)]
mod plain_text_tests {
    use super::plain_text;
    use sledge_protocol::{EventKind, FaultKind, Mode};

    #[test]
    fn events_read_as_plain_text() {
        assert_eq!(plain_text(&EventKind::Homed), "Homed");
        let started = EventKind::MoveStarted {
            from_slot: 1,
            to_slot: 6,
            mode: Mode::Fast,
        };
        let text = plain_text(&started);
        assert!(text.starts_with("MoveStarted "), "{text}");
        assert!(
            text.contains("from_slot=1") && text.contains("to_slot=6"),
            "{text}"
        );
        assert!(!text.contains('"') && !text.contains('{'), "{text}");
        let fault = plain_text(&EventKind::Fault {
            kind: FaultKind::Stall,
        });
        assert!(
            fault.starts_with("Fault kind=") && !fault.contains('"'),
            "{fault}"
        );
    }
}
