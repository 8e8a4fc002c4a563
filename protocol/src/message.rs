//! Every message on the wire. Physical values are fixed-point integers whose
//! unit is in the field name; no `f32`, no `usize` (16 bits on the MCU).
//!
//! Changing anything here changes the wire: bump [`crate::PROTOCOL_VERSION`]
//! and regenerate the golden vectors.

use postcard::experimental::max_size::MaxSize;
use postcard_schema::Schema;
use serde::{Deserialize, Serialize};

/// The message table: below the frame, which takes its sizes and kinds.
pub(crate) mod table;

/// Effective speed mode of the sledge (B&O: slow with the glass open, fast closed).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[repr(u8)]
pub enum Mode {
    /// ~0.16 m/s cruise, glass cover open.
    Slow = 0,
    /// ~0.8 m/s cruise, glass cover closed.
    Fast = 1,
}

/// What the host asked for; `Auto` follows the glass touch sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[repr(u8)]
pub enum ModeRequest {
    Slow = 0,
    Fast = 1,
    Auto = 2,
}

/// Which control law drives the motor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[repr(u8)]
pub enum ControllerKind {
    OpenLoop = 0,
    Pid = 1,
    PiAntiWindup = 2,
    StateFeedback = 3,
}

/// A controller with its gains. Gains are integers in the unit their name
/// gives; `uv_per_mm_s` is microvolt per (mm/s) = 1e-3 V/(m/s).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub enum ControllerConfig {
    /// Fixed armature voltage, for identification runs. Range ±14,000 mV.
    OpenLoop { voltage_mv: i16 },
    /// The paper's incremental digital PID (Sec. 6.2), Ts = 4 ms.
    Pid {
        /// Proportional gain K_P, µV per mm/s of speed error.
        kp_uv_per_mm_s: i32,
        /// Integral time T_I in µs (0 = no integral action).
        ti_us: u32,
        /// Derivative time T_D in µs.
        td_us: u32,
    },
    /// PI with anti-windup (eq. 17 and its saturated branch).
    PiAntiWindup {
        /// Proportional gain K_P, µV per mm/s of speed error.
        kp_uv_per_mm_s: i32,
        /// Integral time T_I in µs.
        ti_us: u32,
        /// Anti-windup slope K_a, parts per million (dimensionless).
        ka_ppm: u32,
    },
    /// Observer-based state feedback on [i_a, speed] with integral action:
    /// u = -k_i·î_a - k_v·v̂ + k_int·∫e dt.
    StateFeedback {
        /// Feedback gain on the estimated armature current, mV per A.
        k_current_mv_per_a: i32,
        /// Feedback gain on the estimated speed, µV per mm/s.
        k_speed_uv_per_mm_s: i32,
        /// Gain on the integrated speed error, µV per mm (= per mm/s·s).
        k_integral_uv_per_mm: i32,
        /// Observer gain from the speed innovation to the current estimate, µA per mm/s.
        l_current_ua_per_mm_s: i32,
        /// Observer gain from the speed innovation to the speed estimate, ppm.
        l_speed_ppm: i32,
    },
}

impl ControllerConfig {
    pub const fn kind(&self) -> ControllerKind {
        match self {
            ControllerConfig::OpenLoop { .. } => ControllerKind::OpenLoop,
            ControllerConfig::Pid { .. } => ControllerKind::Pid,
            ControllerConfig::PiAntiWindup { .. } => ControllerKind::PiAntiWindup,
            ControllerConfig::StateFeedback { .. } => ControllerKind::StateFeedback,
        }
    }
}

/// States of the sledge state machine. The four moving phases are reported
/// separately so a plot can colour them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[repr(u8)]
pub enum SledgeState {
    /// Seeking the end stop at slot 1 after power-up.
    Homing = 0,
    Idle = 1,
    Accelerating = 2,
    Cruising = 3,
    Decelerating = 4,
    /// Creeping the last millimetres onto the slot.
    Approaching = 5,
    Arrived = 6,
    Clamped = 7,
    Fault = 8,
}

/// Why the motor was stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[repr(u8)]
pub enum FaultKind {
    /// Commanded voltage but no encoder movement for the stall time.
    Stall = 0,
    /// Armature current above the limit.
    OverCurrent = 1,
    /// No frame from the host for the watchdog time during a move.
    Watchdog = 2,
    /// Host sent EmergencyStop.
    EmergencyStop = 3,
    /// Encoder reported an impossible sequence (both channels changed).
    Encoder = 4,
    /// XT2 crystal failed; running from the DCO (timing degraded).
    ClockFallback = 5,
    /// Position left the track (beyond the end stops).
    OutOfTrack = 6,
}

/// Status bits carried in every telemetry frame.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize, MaxSize, Schema,
)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct Flags(pub u8);

impl Flags {
    pub const GLASS_OPEN: u8 = 1 << 0;
    pub const CLAMPS_ENGAGED: u8 = 1 << 1;
    /// The controller asked for more than the supply gives.
    pub const SATURATED: u8 = 1 << 2;
    pub const FAULT: u8 = 1 << 3;
    /// Position is referenced to a completed homing move.
    pub const HOMED: u8 = 1 << 4;
    /// Mode follows the glass sensor.
    pub const MODE_AUTO: u8 = 1 << 5;

    pub const fn contains(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
    pub fn set(&mut self, bit: u8, on: bool) {
        if on {
            self.0 |= bit
        } else {
            self.0 &= !bit
        }
    }
}

/// Firmware semantic version.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct FirmwareVersion {
    pub major: u8,
    pub minor: u8,
    pub patch: u8,
}

/// What answers on the other end of the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
#[repr(u8)]
pub enum DeviceKind {
    /// MSP430F149 board.
    Board = 0,
    /// Simulated plant behind the same control core (honours `SimCommand`s).
    Virtual = 1,
    /// The MSP430F149 image running in the emulator (`msp430-emu`) with
    /// the simulated plant wired to its pins (honours `SimCommand`s).
    /// Added last: recordings made before it still decode.
    EmulatedBoard = 2,
}

impl DeviceKind {
    /// Whether simulation commands (glass, faults, mass, angle) act on a
    /// plant: the virtual device and the emulated board.
    pub fn is_simulated(self) -> bool {
        matches!(self, DeviceKind::Virtual | DeviceKind::EmulatedBoard)
    }
}

/// Sent at boot and on `GetInfo`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct Hello {
    pub protocol_version: u8,
    /// Hash of the message schema; host and device must agree.
    pub schema_fingerprint: u32,
    pub firmware_version: FirmwareVersion,
    /// First 32 bits of the firmware's git revision (0 if unknown).
    pub build_id: u32,
    pub device_id: u32,
    pub device_kind: DeviceKind,
    /// Control period in µs (4,000 = 250 Hz).
    pub control_period_us: u32,
    /// Telemetry frames per second (divides 250; 0 = off).
    pub telemetry_rate_hz: u16,
    pub mode_request: ModeRequest,
    pub controller: ControllerConfig,
    /// Slot pitch in µm, so the host can convert slots to positions.
    pub slot_pitch_um: u32,
    /// Watchdog timeout in ms (0 = disabled).
    pub watchdog_ms: u16,
}

/// One control period's snapshot, streamed at up to 250 Hz.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct Telemetry {
    /// Control periods since boot (4 ms each); wraps after ~198 days.
    pub tick: u32,
    /// Sledge position from slot 1, µm (slot n sits at (n-1)·pitch).
    pub position_um: i32,
    /// Measured sledge speed, µm/s, positive towards slot 6.
    pub speed_um_s: i32,
    /// Speed reference from the profile, µm/s.
    pub speed_setpoint_um_s: i32,
    /// Armature current, mA.
    pub current_ma: i16,
    /// Armature voltage applied (after saturation), mV, range ±14,000.
    pub voltage_mv: i16,
    /// PWM duty, per mille of the period, signed by direction (±1000).
    pub duty_permille: i16,
    pub mode: Mode,
    pub controller: ControllerKind,
    pub state: SledgeState,
    /// Destination slot 1..6 (or the slot held when not moving; 0 = unknown).
    pub target_slot: u8,
    pub flags: Flags,
}

impl Telemetry {
    /// Length of its postcard payload, from the fields (what
    /// `postcard::experimental::serialized_size` says, without serde):
    /// varints for the integers (zigzag for the signed ones), one byte
    /// for each unit enum (variant index < 128) and each `u8`.
    #[inline]
    pub(crate) fn payload_len(&self) -> usize {
        use crate::wire::{varint_len_i16, varint_len_i32, varint_len_u32};
        varint_len_u32(self.tick)
            + varint_len_i32(self.position_um)
            + varint_len_i32(self.speed_um_s)
            + varint_len_i32(self.speed_setpoint_um_s)
            + varint_len_i16(self.current_ma)
            + varint_len_i16(self.voltage_mv)
            + varint_len_i16(self.duty_permille)
            // mode, controller, state, target_slot, flags
            + 5
    }
}

/// Something that happened, stamped with the device tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct Event {
    pub tick: u32,
    pub kind: EventKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub enum EventKind {
    /// Homing against the end stop completed; position is now referenced.
    Homed,
    MoveStarted {
        from_slot: u8,
        to_slot: u8,
        mode: Mode,
    },
    MoveFinished {
        slot: u8,
        /// From `MoveStarted` to arrival, ms.
        travel_time_ms: u32,
        /// Speed when the slot was reached, µm/s.
        arrival_speed_um_s: i32,
    },
    ClampEngaged {
        speed_um_s: i32,
    },
    /// Clamp request refused: speed at or above 0.3 m/s.
    ClampRefused {
        speed_um_s: i32,
    },
    ClampReleased,
    GlassOpened,
    GlassClosed,
    /// Effective mode changed (request or glass sensor).
    ModeChanged {
        mode: Mode,
    },
    Fault {
        kind: FaultKind,
    },
    /// Fault cleared by `Reset`.
    FaultCleared,
}

/// Positive answer to the command with header sequence `seq`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct Ack {
    pub seq: u16,
}

/// What the simulated plant really did when the board sampled it for one
/// tick: sim-only ground truth. Only the virtual device sends it, when
/// asked (`SimCommand::SetTruth`); a board never does. Its header `seq` is
/// 0: it is not part of the device's numbered stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct PlantTruth {
    /// The core tick of the telemetry sampled at the same instant.
    pub tick: u32,
    /// True position from slot 1, µm.
    pub position_um: i32,
    /// True speed, µm/s, positive towards slot 6.
    pub speed_um_s: i32,
    /// True armature current, mA.
    pub current_ma: i16,
    /// The sledge touches an end stop.
    pub end_stop: bool,
}

/// Refusal of the command with header sequence `seq`; state is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct Nack {
    pub seq: u16,
    pub reason: NackReason,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub enum NackReason {
    /// Frame decoded but the payload did not deserialize.
    Malformed,
    /// Message kind not known to this firmware.
    UnknownKind,
    /// Slot outside 1..6.
    SlotOutOfRange { slot: u8 },
    /// A gain or limit outside what the firmware accepts.
    GainsOutOfRange,
    /// Move requested while the clamps hold the sledge.
    Clamped,
    /// Command not allowed while moving (e.g. clamp, select controller).
    Moving,
    /// Device is in fault; `Reset` first.
    Faulted { kind: FaultKind },
    /// Clamp refused: speed at or above 0.3 m/s.
    SpeedTooHigh { speed_um_s: i32 },
    /// Telemetry rate does not divide 250 Hz.
    InvalidRate { rate_hz: u16 },
    /// Simulation control sent to real hardware.
    NotSupported,
    /// Position not referenced yet (homing not finished).
    NotHomed,
}

/// Commands from the host. Every one is answered by `Ack` or `Nack`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub enum Command {
    /// Heartbeat; also feeds the move watchdog.
    Ping {
        nonce: u32,
    },
    /// Answered by `Ack` then `Hello`.
    GetInfo,
    SetMode(ModeRequest),
    MoveTo {
        slot: u8,
    },
    /// Decelerate along the profile and hold.
    Stop,
    /// PWM off at once, clamps released, state Fault(EmergencyStop).
    EmergencyStop,
    SelectController(ControllerConfig),
    SetTelemetryRate {
        rate_hz: u16,
    },
    /// Watchdog timeout during moves, ms (0 disables).
    SetWatchdog {
        timeout_ms: u16,
    },
    Clamp,
    Release,
    /// Clear faults, re-home, restart the sequence counters.
    Reset,
    /// When a move stops driving and coasts onto the slot (see
    /// [`StopRule`]). Refused while moving (`Moving`) and out of range
    /// (`GainsOutOfRange`); a `SelectController` restores the firmware's
    /// compiled rule, so a rule set for one controller never outlives it.
    /// Appended last: frames and recordings made before still decode.
    SetStopRule(StopRule),
    /// From rest, step the armature to `voltage_mv` for one control period
    /// and sample the armature current at the ADC/PWM rate (one sample per
    /// 50 µs PWM period on the board) from just before the step: the
    /// current's rise gives the electrical time constant L_a/R_a (0.87 ms
    /// on the paper's motor, far below the 4 ms telemetry). Answered by
    /// `Ack`, then [`BURST_SAMPLES`] samples in [`Burst`] frames of
    /// [`BURST_CHUNK`] the next period; the motor is braked again after the
    /// step (the sledge moves well under a millimetre). Refused while
    /// moving or faster than 20 mm/s, or while an earlier burst is unsent
    /// (`Moving`), before homing (`NotHomed`), clamped (`Clamped`), in
    /// fault (`Faulted`), with |voltage| below 1 V or above 14 V
    /// (`GainsOutOfRange`), and by a board whose firmware cannot capture
    /// (`NotSupported`). While a burst is pending, `MoveTo` and `Clamp`
    /// are refused (`Moving`).
    /// Appended last: frames and recordings made before still decode.
    CaptureBurst {
        voltage_mv: i16,
    },
    /// Switch the H-bridge off (every switch open: the motor neither
    /// driven nor shorted) for the rest of the move and let the sledge
    /// coast until it stops (the free coast-down of Sec. 4.3.1: its
    /// deceleration against speed gives the viscous and Coulomb friction
    /// with no motor share). The move then ends without `MoveFinished`
    /// (state `Idle`, the slot it stopped at, if any); a `Stop` while
    /// coasting shorts the motor instead. At rest there is nothing to
    /// coast: `Ack`, the motor stays braked. Refused before homing
    /// (`NotHomed`) and in fault (`Faulted`).
    /// Appended last: frames and recordings made before still decode.
    Coast,
}

/// Samples in one burst capture ([`Command::CaptureBurst`]). The board
/// keeps them in the ADC12's 16 conversion memories (no RAM buffer).
pub const BURST_SAMPLES: u8 = 16;
/// Samples per [`Burst`] frame: two frames per burst, each shorter than a
/// `Hello`, so the largest frame (and every buffer sized by it) is unchanged.
pub const BURST_CHUNK: u8 = 8;

/// Accepted |voltage| of a burst step, mV.
pub const BURST_VOLTAGE_MV: core::ops::RangeInclusive<u16> = 1_000..=14_000;

/// Part of a current burst ([`Command::CaptureBurst`]): samples
/// `first_index .. first_index + BURST_CHUNK` of [`BURST_SAMPLES`]. Sample
/// `k` was taken `first_sample_ns + k·interval_ns` after the voltage step
/// reached the motor terminals (a negative time is before the step).
/// Appended last in the device messages (kind 0x07).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct Burst {
    /// The tick whose outputs applied the step.
    pub tick: u32,
    /// The armature voltage of the step, mV (before it: 0, braked).
    pub voltage_mv: i16,
    /// Time of sample 0 after the step, ns.
    pub first_sample_ns: i32,
    /// Time between samples, ns (50,000 on the board: one per PWM period).
    pub interval_ns: u32,
    /// Index of `current_ma[0]` in the burst.
    pub first_index: u8,
    /// Armature current, mA, signed by the drive direction.
    pub current_ma: [i16; BURST_CHUNK as usize],
}

/// The end of a fast move: the speed of the last 2 mm and the stop rule.
/// The move brakes (motor shorted) and coasts onto the slot once
/// `v² ≥ 2·a_stop·r` (`r` the distance to go, `v` at most 1.25 × the
/// approach speed), with `a_stop = (F_c + drag·v_app/2)/M_t` the
/// deceleration of the coasting sledge. The firmware's compiled values
/// (0.2 m/s, ~6.1 m/s²) come from the paper's model; a sledge that coasts
/// further (heavier, less friction) needs a weaker rule and a slower
/// approach, or it runs past the slot (`sledge-bench design` computes both
/// from an identified parameter file). Slow moves keep the compiled end.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub struct StopRule {
    /// Approach speed, mm/s ([`StopRule::APPROACH_MM_S`]).
    pub fast_approach_mm_s: u16,
    /// a_stop, mm/s² ([`StopRule::DECEL_MM_S2`]).
    pub fast_decel_mm_s2: u16,
}

impl StopRule {
    /// Accepted approach speeds, mm/s: at most the clamp speed limit.
    pub const APPROACH_MM_S: core::ops::RangeInclusive<u16> = 20..=300;
    /// Accepted decelerations, mm/s²: 0.5..30 m/s² (the paper's sledge:
    /// ~6 m/s²; above ~35 m/s² the firmware's 16×32-bit stop product
    /// would overflow).
    pub const DECEL_MM_S2: core::ops::RangeInclusive<u16> = 500..=30_000;

    /// Both values inside their ranges.
    pub fn in_range(&self) -> bool {
        Self::APPROACH_MM_S.contains(&self.fast_approach_mm_s)
            && Self::DECEL_MM_S2.contains(&self.fast_decel_mm_s2)
    }
}

/// Controls of the simulated bench; real firmware answers `Nack(NotSupported)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub enum SimCommand {
    SetGlass {
        open: bool,
    },
    /// Extra mass on the sledge, grams.
    SetAddedMass {
        mass_g: u16,
    },
    /// Layout angle Φ (eq. 6), millidegrees; +90,000 = vertical, slot 6 up.
    SetLayoutAngle {
        angle_mdeg: i32,
    },
    InjectFault(SimFault),
    ClearSimFaults,
    /// Send (or stop sending) the plant's ground truth, one
    /// [`PlantTruth`] frame per control period, beside the device's own
    /// frames (not through its UART budget).
    SetTruth {
        on: bool,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, Schema)]
#[cfg_attr(feature = "schemars", derive(schemars::JsonSchema))]
pub enum SimFault {
    /// Jam the sledge (huge friction): the firmware must detect a stall.
    Jam,
    /// Short the armature current sensor high: over-current.
    CurrentSensorHigh,
    /// Stop the encoder edges.
    EncoderDead,
    /// Add `extra_mn` of friction between two positions (µm).
    FrictionPatch {
        from_um: i32,
        to_um: i32,
        extra_mn: u16,
    },
}

// `DeviceMessage` and `HostMessage` are declared once, with their header
// kinds, in the message table (`message/table.rs`).
pub use table::{DeviceMessage, HostMessage};
