//! The device: state machine, safety rules, command handling, telemetry.
//!
//! One object owns everything the firmware decides. The board (or the
//! virtual device) calls [`Device::tick`] once per 4 ms period with fresh
//! sensor samples, feeds received UART bytes to [`Device::receive`] and
//! drains [`Device::poll_transmit`]. Commands are executed as soon as their
//! frame completes; motion happens in `tick`.
//!
//! Position reference: at power-up (and after `Reset`) the sledge homes by
//! driving gently towards slot 1 until the encoder stops at the end stop,
//! which defines slot 1 (`HomingMode::EndStop`, default). A board without an
//! end stop at slot 1 can use `HomingMode::AssumeSlot1`: the power-up
//! position is taken as slot 1 (documented assumption, B&O parks the sledge
//! there).
//!
//! Mode: glass open ⇒ slow, whatever the host asked (safety wins over an
//! explicit `Fast`); glass closed ⇒ the request (`Auto` ⇒ fast). A drop to
//! slow takes effect at once during a move (the reference steps down to the
//! slow cruise speed and the controller brakes at full voltage); a rise to
//! fast applies from the next move, so a move never speeds up half-way.
//!
//! Arrival: once the sledge is within its coasting distance of the slot at
//! about the approach speed, the motor is shorted (brake) and it coasts onto
//! the slot; `MoveFinished` reports the speed at that moment.
//!
//! Coast (`Command::Coast`, for the free coast-down of Sec. 4.3.1): the
//! bridge is switched off (pwm 0 without brake: every switch open) for the
//! rest of the move; once the sledge has stopped the move ends where it is,
//! without `MoveFinished`.

use heapless::Deque;
use sledge_protocol::{
    encode, encoded_len, Accumulator, Ack, Burst, Command, ControllerConfig, ControllerKind,
    DeviceKind, DeviceMessage, Event, EventKind, FaultKind, FirmwareVersion, Flags, FrameError,
    Hello, HostMessage, Mode, ModeRequest, Nack, NackReason, SimCommand, SimFault, SledgeState,
    Telemetry, BURST_CHUNK, BURST_VOLTAGE_MV, MAX_HOST_FRAME_LEN, PROTOCOL_VERSION,
    SCHEMA_FINGERPRINT,
};

use crate::burst::{BurstSource, BurstState, NoBurst, Phase as BurstPhase};
use crate::controller::{Controller, PiAntiWindup, U_MAX_MV};
use crate::estimator::SpeedEstimator;
use crate::fixed::{
    clamp_sym_i32, const_i16, const_i32, mul_i16_i16, shr15_to_i16, speed_q4_to_um_s,
};
use crate::io::{ActuatorOutputs, SensorInputs, CONTROL_PERIOD_US, PWM_PERIOD_COUNTS};
use crate::model::{self, demands};
use crate::presets;
use crate::profile::{self, Phase, Profile};

/// Who we are, reported in `Hello`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Identity {
    pub device_id: u32,
    pub device_kind: DeviceKind,
    pub build_id: u32,
    pub firmware_version: FirmwareVersion,
}

/// How the position gets its reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HomingMode {
    /// Drive towards slot 1 until the encoder stops (end stop = slot 1).
    EndStop,
    /// Take the power-up position as slot 1.
    AssumeSlot1,
}

/// Parameters that are not gains; defaults from `model`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DeviceConfig {
    pub homing: HomingMode,
    /// Distance between neighbouring slots, µm.
    pub slot_pitch_um: u32,
    pub controller: ControllerConfig,
    /// Host silence that stops a move, ms (0 = disabled). Any valid frame
    /// feeds it (send `Ping` during long moves); it runs only while moving,
    /// not during homing, and trips a `Fault(Watchdog)` (motor off, brake).
    pub watchdog_ms: u16,
    pub telemetry_rate_hz: u16,
    /// The board can sample a current burst (`Command::CaptureBurst`) and
    /// hands the samples to [`Device::poll_transmit_from`]. Off by default:
    /// the command is then refused with `NotSupported`.
    pub burst_capture: bool,
}

impl Default for DeviceConfig {
    fn default() -> Self {
        DeviceConfig {
            homing: HomingMode::EndStop,
            slot_pitch_um: SLOT_PITCH_UM,
            controller: presets::PI_ANTI_WINDUP,
            watchdog_ms: 1_000,
            telemetry_rate_hz: CONTROL_RATE_HZ,
            burst_capture: false,
        }
    }
}

/// Control rate, Hz.
pub const CONTROL_RATE_HZ: u16 = (1_000_000 / CONTROL_PERIOD_US) as u16;
/// Default slot pitch from the model, µm.
pub const SLOT_PITCH_UM: u32 = const_i32(model::SLOT_PITCH_M * 1e6) as u32;
/// Encoder resolution, nm per count (57,177).
const NM_PER_COUNT: u32 = const_i32(model::metres_per_count() * 1e9) as u32;
/// µm per count in Q9 (fits `i16`), for the telemetry position.
const UM_PER_COUNT_Q9: i16 = const_i16(model::metres_per_count() * 1e6 * 512.0);

/// Clamps refuse at or above this speed (Q4).
pub const CLAMP_SPEED_LIMIT_Q4: i16 = const_i16(demands::CLAMP_SPEED_MAX_M_S * 16_000.0);
/// Armature current that is impossible in normal operation: twice the
/// supply over R_a (full reverse voltage at standstill plus EMF margin).
pub const OVER_CURRENT_MA: i16 = const_i16(2.0 * model::SUPPLY_V / model::R_A_OHM * 1_000.0);
/// Consecutive over-current samples before the fault (filters spikes).
const OVER_CURRENT_TICKS: u8 = 3;
/// A stall: at least this voltage commanded ...
const STALL_VOLTAGE_MV: i16 = 6_000;
/// ... and not one encoder count for this long (300 ms).
const STALL_TICKS: u16 = 75;
/// Homing: creep speed towards slot 1, voltage limit (pushes ~5 N against
/// the stop), standstill time that means "at the stop".
const HOMING_SPEED_Q4: i16 = const_i16(0.08 * 16_000.0);
const HOMING_VOLTAGE_MV: i16 = 9_000;
const HOMING_STILL_TICKS: u16 = 25;
/// A sledge that has not moved this far towards slot 1 when it stands still
/// at 9 V may be held by static friction plus gravity (slot 1 up: 9 V gives
/// 5.3 N, break-away uphill needs F_s + m_sledge·g·sin Φ, 5.3 N at 16°), not
/// by the stop: it gets the full supply (8.2 N, enough at 90°) before it
/// counts as at the stop. Once moving, 9 V carries it uphill up to 50°, and
/// beyond that it never broke away at 9 V. 1 mm (the slot window).
const HOMING_MOVED_COUNTS: u16 = const_i32(1e-3 / model::metres_per_count()) as u16;
/// Within this of a slot the sledge is at it (the slot window; also
/// [`Device::slot_at_position`]'s): 1 mm.
const SLOT_WINDOW_COUNTS: i32 = const_i32(1e-3 / model::metres_per_count());
/// Slower than this (20 mm/s, about one count per 3 ticks) a coasting
/// sledge has stopped: the speed estimate decays towards 0 after the last
/// edge and would take long to reach it.
const COAST_STOPPED_Q4: i16 = const_i16(0.02 * 16_000.0);
/// Position of the slot-1 end stop before slot 1, counts.
const HOME_STOP_COUNTS: i32 = const_i32(model::END_STOP_OVERTRAVEL_M / model::metres_per_count());
/// The track may be left by this much before OutOfTrack, counts (20 mm).
const TRACK_MARGIN_COUNTS: i32 = const_i32(0.02 / model::metres_per_count());
/// PWM counts per mV, Q15 (400 counts = 14 V).
const PWM_PER_MV_Q15: i16 =
    const_i16(PWM_PERIOD_COUNTS as f64 / (model::SUPPLY_V * 1e3) * 32_768.0);

/// Outgoing control messages are stored compactly (RAM is 2 KB).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outgoing {
    Hello,
    Ack(u16),
    /// Ack of `Reset`: restarts the device's frame sequence at 0.
    RestartAck(u16),
    Nack(Nack),
    Event(Event),
}

/// An event the tick raised, kept compact (6 bytes, copied inline) until
/// the main loop's next `receive` / `poll_transmit` turns it into an
/// `Event` on the control queue: building and queueing a full `Event` in
/// the tick cost ~600 cycles, mostly `memcpy` of the 14-byte queue entry.
/// Nothing else is queued between, so the wire order is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct TickEvent {
    tick: u32,
    kind: Raised,
}

/// Events the tick can raise (the others come from commands only).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Raised {
    Homed,
    GlassOpened,
    GlassClosed,
    ModeChanged(Mode),
    Fault(FaultKind),
    /// The data is in `Device::finished` (one move finishes per command).
    MoveFinished,
}

/// Ring of compact tick events; ticks and kinds in separate arrays so
/// every index is a shift (a 6-byte element needs a multiply call).
#[derive(Debug)]
struct RaisedQueue {
    ticks: [u32; RAISED_QUEUE],
    kinds: [Raised; RAISED_QUEUE],
    head: u8,
    len: u8,
}

impl RaisedQueue {
    const EMPTY: RaisedQueue = RaisedQueue {
        ticks: [0; RAISED_QUEUE],
        kinds: [Raised::Homed; RAISED_QUEUE],
        head: 0,
        len: 0,
    };

    fn is_full(&self) -> bool {
        self.len as usize == RAISED_QUEUE
    }

    /// Appends; the caller makes room first (`is_full`).
    fn push(&mut self, e: TickEvent) {
        if self.is_full() {
            return;
        }
        let mut i = self.head + self.len;
        if i as usize >= RAISED_QUEUE {
            i -= RAISED_QUEUE as u8;
        }
        if let (Some(t), Some(k)) = (
            self.ticks.get_mut(i as usize),
            self.kinds.get_mut(i as usize),
        ) {
            *t = e.tick;
            *k = e.kind;
            self.len += 1;
        }
    }

    fn pop(&mut self) -> Option<TickEvent> {
        if self.len == 0 {
            return None;
        }
        let i = self.head as usize;
        let e = TickEvent {
            tick: *self.ticks.get(i)?,
            kind: *self.kinds.get(i)?,
        };
        self.head += 1;
        if self.head as usize >= RAISED_QUEUE {
            self.head = 0;
        }
        self.len -= 1;
        Some(e)
    }
}

const CONTROL_QUEUE: usize = 16;
/// Compact tick events held for the main loop (RAM is 2 KB: 6 B each).
const RAISED_QUEUE: usize = 3;
const TELEMETRY_QUEUE: usize = 2;

/// A telemetry sample as the tick takes it: raw core quantities, written
/// field by field into its queue slot (no `memcpy` of a built frame), and
/// converted to wire units in `poll_transmit` (main loop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct TelemetrySample {
    tick: u32,
    position_counts: i32,
    speed_q4: i16,
    reference_q4: i16,
    current_ma: i16,
    voltage_mv: i16,
    pwm_counts: i16,
    mode: Mode,
    controller: ControllerKind,
    state: SledgeState,
    target_slot: u8,
    flags: u8,
}

impl TelemetrySample {
    fn telemetry(&self) -> Telemetry {
        let p = self.pwm_counts;
        Telemetry {
            tick: self.tick,
            position_um: position_um(self.position_counts),
            speed_um_s: speed_q4_to_um_s(self.speed_q4),
            speed_setpoint_um_s: speed_q4_to_um_s(self.reference_q4),
            current_ma: self.current_ma,
            voltage_mv: self.voltage_mv,
            // ‰ of the 400-count period: |pwm| ≤ 400, all in i16: (4p + p) / 2.
            duty_permille: ((p << 2) + p) >> 1,
            mode: self.mode,
            controller: self.controller,
            state: self.state,
            target_slot: self.target_slot,
            flags: Flags(self.flags),
        }
    }
}

/// The telemetry queue: two slots, the oldest dropped when full.
#[derive(Debug)]
struct TelemetryQueue {
    slots: [TelemetrySample; TELEMETRY_QUEUE],
    head: u8,
    len: u8,
}

const _: () = assert!(TELEMETRY_QUEUE == 2, "TelemetryQueue indexes with `& 1`");

impl TelemetryQueue {
    /// A constant, so the device literal copies it from flash in place.
    const EMPTY: TelemetryQueue = TelemetryQueue {
        slots: [TelemetrySample {
            tick: 0,
            position_counts: 0,
            speed_q4: 0,
            reference_q4: 0,
            current_ma: 0,
            voltage_mv: 0,
            pwm_counts: 0,
            mode: Mode::Fast,
            controller: ControllerKind::OpenLoop,
            state: SledgeState::Homing,
            target_slot: 0,
            flags: 0,
        }; TELEMETRY_QUEUE],
        head: 0,
        len: 0,
    };

    fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// The slot for a new sample; `true` if the oldest was dropped for it.
    fn slot(&mut self) -> (&mut TelemetrySample, bool) {
        let dropped = self.len as usize == TELEMETRY_QUEUE;
        if dropped {
            self.head ^= 1;
        } else {
            self.len += 1;
        }
        // Two slots: a branch, not an index multiply.
        let [a, b] = &mut self.slots;
        (
            (if (self.head + self.len - 1) & 1 == 0 {
                a
            } else {
                b
            }),
            dropped,
        )
    }
    fn pop(&mut self) -> Option<TelemetrySample> {
        if self.len == 0 {
            return None;
        }
        let t = if self.head & 1 == 0 {
            self.slots[0]
        } else {
            self.slots[1]
        };
        self.head ^= 1;
        self.len -= 1;
        Some(t)
    }
    /// Undoes the last `pop` (its slot is untouched until the next `slot`).
    fn unpop(&mut self) {
        self.head ^= 1;
        self.len += 1;
    }
}

/// Simulation commands held until the virtual plant takes them. The host's
/// virtual device takes them after every `receive` (one PTY read can carry
/// many); the MCU image after each `receive_until_select` of at most 16
/// bytes, which can end at most two frames (the shortest host frame is 10
/// bytes), and on a real board nothing is queued: two entries there, 72 B
/// of its 2 KB.
#[cfg(not(target_arch = "msp430"))]
const SIM_QUEUE: usize = 8;
#[cfg(target_arch = "msp430")]
const SIM_QUEUE: usize = 2;

/// Counters for the link, reported by the board if it wants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkStats {
    /// Telemetry frames dropped because the TX queue was full.
    pub telemetry_dropped: u32,
    /// Control messages dropped (the control queue overflowed; the host
    /// stopped reading). Never happens while the host drains the link.
    pub control_dropped: u32,
    /// Received frames rejected by the framing layer.
    pub rx_errors: u32,
    /// Of `rx_errors`, intact frames (CRC and version good) that are no
    /// host message: payload not deserializable or kind unknown. Answered
    /// with `Nack(Malformed)` / `Nack(UnknownKind)` for the header's seq.
    pub rx_nacked: u32,
    /// Duplicate commands answered from the cache.
    pub duplicates: u32,
}

/// The answer last given, for duplicate commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct LastAnswer {
    seq: u16,
    answer: Outgoing,
    with_hello: bool,
}

/// A move in progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Move {
    from_slot: u8,
    to_slot: u8,
    target_counts: i32,
    direction: i8,
    mode: Mode,
    start_tick: u32,
    stopping: bool,
    /// `Command::Coast`: the bridge is off until the sledge stops.
    coasting: bool,
}

/// Everything the firmware decides.
pub struct Device {
    identity: Identity,
    config: DeviceConfig,
    /// Host frames only (half the size of the largest device frame).
    rx: Accumulator<MAX_HOST_FRAME_LEN>,
    tx: Deque<Outgoing, CONTROL_QUEUE>,
    /// The boot `Hello`, sent before everything in `tx` (and counted in
    /// its capacity) as if it were its first entry.
    hello_due: bool,
    telemetry_q: TelemetryQueue,
    tx_seq: u16,
    sim: Deque<SimCommand, SIM_QUEUE>,
    last: Option<LastAnswer>,
    stats: LinkStats,

    tick: u32,
    state: SledgeState,
    fault: Option<FaultKind>,
    estimator: SpeedEstimator,
    profile: Profile,
    /// The end of a fast move (approach speed, stop rule): the compiled
    /// `profile::FAST.end` until a `SetStopRule`; a `SelectController`
    /// restores it. Slow moves keep the compiled end (a coast from
    /// 0.05 m/s is ~0.3 mm: a wrong mass or friction moves it by a
    /// fraction of that).
    fast_end: profile::Approach,
    controller: Controller,
    /// Homing's fixed PI (the preset): the law alone, see
    /// [`PiAntiWindup::new`].
    homing_controller: PiAntiWindup,
    mv: Option<Move>,
    mode: Mode,
    mode_request: ModeRequest,
    glass_open: Option<bool>,
    slot_counts: [i32; model::SLOT_COUNT as usize],
    origin_count: i32,
    homed: bool,
    position_counts: i32,
    speed_q4: i16,
    reference_q4: i16,
    slot_held: u8,
    clamps: bool,
    telemetry_divider: u16,
    telemetry_phase: u16,
    watchdog_ticks: u16,
    silent_ticks: u16,
    stall_ticks: u16,
    still_ticks: u16,
    over_current_ticks: u8,
    /// Counts homing has moved towards slot 1 (saturating at
    /// [`HOMING_MOVED_COUNTS`]), and whether it pushes at the full supply.
    homing_moved_counts: u16,
    homing_push: bool,
    /// A command is running (`handle`): what it raises goes onto the
    /// control queue at once, behind its answer's place.
    deferring: bool,
    /// Tick events not yet on the control queue. Three cover the busiest
    /// tick (fault, glass, mode); when full, the tick moves them to the
    /// queue itself (slow but exact: drops happen where they always did).
    raised: RaisedQueue,
    /// `MoveFinished` of the last move: slot, travel time ms, speed µm/s.
    finished: (u8, u32, i32),
    last_out: ActuatorOutputs,
    last_voltage_mv: i16,
    saturated: bool,
    current_ma: i16,
    /// The first transmission after construction (boot) is a lone `0x00`:
    /// it ends whatever a reboot cut off mid-frame on the wire, so the boot
    /// `Hello` is not glued onto those bytes (receivers ignore the empty
    /// frame).
    boot_delimiter: bool,
    /// Clock fell back to the DCO (reported by the board).
    clock_fallback: bool,
    /// The current burst in progress (`Command::CaptureBurst`).
    burst: BurstState,
}

impl Device {
    /// A device with the default configuration; queues `Hello`.
    pub fn new(identity: Identity) -> Self {
        Self::with_config(identity, DeviceConfig::default())
    }

    /// A device with `config`; an invalid controller falls back to the PI
    /// preset, an invalid telemetry rate to 250 Hz.
    pub fn with_config(identity: Identity, config: DeviceConfig) -> Self {
        let controller = Controller::new(config.controller).unwrap_or_else(|_| pi_preset());
        let mut config = config;
        config.controller = controller.config();
        let telemetry_divider = telemetry_divider_ok(config.telemetry_rate_hz).unwrap_or(1);
        if telemetry_divider_ok(config.telemetry_rate_hz).is_none() {
            config.telemetry_rate_hz = CONTROL_RATE_HZ;
        }
        // Hello first (`hello_due`: a queue filled before the literal was
        // built on the stack, 230 B of the MCU's 2 KB, and copied in). The
        // literal is the tail expression, so the device is built in place.
        Device {
            identity,
            config,
            rx: Accumulator::new(),
            tx: Deque::new(),
            hello_due: true,
            telemetry_q: TelemetryQueue::EMPTY,
            tx_seq: 0,
            sim: Deque::new(),
            last: None,
            stats: LinkStats::default(),
            tick: 0,
            state: SledgeState::Homing,
            fault: None,
            estimator: SpeedEstimator::new(),
            profile: Profile::new(),
            fast_end: profile::FAST.end,
            controller,
            homing_controller: PiAntiWindup::new(presets::PI_ANTI_WINDUP)
                .unwrap_or(PiAntiWindup::OFF),
            mv: None,
            mode: Mode::Fast,
            mode_request: ModeRequest::Auto,
            glass_open: None,
            slot_counts: slot_counts(config.slot_pitch_um),
            origin_count: 0,
            homed: false,
            position_counts: 0,
            speed_q4: 0,
            reference_q4: 0,
            slot_held: 0,
            clamps: false,
            telemetry_divider,
            telemetry_phase: 0,
            watchdog_ticks: watchdog_ticks(config.watchdog_ms),
            silent_ticks: 0,
            stall_ticks: 0,
            still_ticks: 0,
            over_current_ticks: 0,
            homing_moved_counts: 0,
            homing_push: false,
            deferring: false,
            raised: RaisedQueue::EMPTY,
            finished: (0, 0, 0),
            last_out: ActuatorOutputs::default(),
            last_voltage_mv: 0,
            saturated: false,
            current_ma: 0,
            boot_delimiter: true,
            clock_fallback: false,
            burst: BurstState::OFF,
        }
    }

    // ----- observers (for the board, the virtual device and tests) -----

    pub fn state(&self) -> SledgeState {
        self.state
    }
    pub fn fault(&self) -> Option<FaultKind> {
        self.fault
    }
    pub fn mode(&self) -> Mode {
        self.mode
    }
    pub fn controller(&self) -> &Controller {
        &self.controller
    }
    pub fn is_homed(&self) -> bool {
        self.homed
    }
    /// Position from slot 1, µm (relative to boot until homed).
    pub fn position_um(&self) -> i32 {
        position_um(self.position_counts)
    }
    /// Measured speed, µm/s.
    pub fn speed_um_s(&self) -> i32 {
        speed_q4_to_um_s(self.speed_q4)
    }
    /// Speed reference, µm/s (signed).
    pub fn reference_um_s(&self) -> i32 {
        speed_q4_to_um_s(self.reference_q4)
    }
    pub fn tick_count(&self) -> u32 {
        self.tick
    }
    pub fn link_stats(&self) -> LinkStats {
        self.stats
    }
    /// Slot the sledge holds (0 = between slots / unknown).
    pub fn slot_held(&self) -> u8 {
        self.slot_held
    }

    /// The clock fell back to the DCO (reported by the board, sticky until
    /// the next boot).
    pub fn clock_fallback(&self) -> bool {
        self.clock_fallback
    }

    // ----- faults the board detects -----

    /// A fault the board detected outside the core's inputs. What it means:
    ///
    /// * `FaultKind::Encoder` (impossible quadrature transition: counts were
    ///   lost, position and speed are no longer trustworthy): the motor
    ///   stops at once, `Fault(Encoder)` (brake, move dropped). Reported
    ///   every time, but a device already in `Fault` stays in its first
    ///   fault. `Reset` clears it and re-homes, which re-references the
    ///   position.
    /// * `FaultKind::ClockFallback` (XT2 failed, MCLK/SMCLK on the DCO): the
    ///   control period and the 1 µs capture timer run off by the DCO's
    ///   error (tens of %), so speeds, the clamp-speed check and travel
    ///   times are wrong by as much. The device stops moving:
    ///   `Fault(ClockFallback)`, once, also over an earlier fault (the condition is sticky until
    ///   reboot, [`Device::clock_fallback`] stays `true`). A `Reset` clears
    ///   the fault and the device then runs on at degraded timing: the host
    ///   decided so knowingly.
    /// * any other kind: taken as a fault of that kind (motor off), unless
    ///   already in `Fault`.
    pub fn board_fault(&mut self, kind: FaultKind) {
        if kind == FaultKind::ClockFallback {
            if self.clock_fallback {
                return;
            }
            self.clock_fallback = true;
            // Reported even over an earlier fault, so the host learns it.
            self.enter_fault(kind);
        } else if self.state != SledgeState::Fault {
            self.enter_fault(kind);
        }
    }

    // ----- the control period -----

    /// One 4 ms control period (the Timer_A ISR on the MCU).
    pub fn tick(&mut self, inputs: &SensorInputs) -> ActuatorOutputs {
        self.tick = self.tick.wrapping_add(1);
        self.silent_ticks = self.silent_ticks.saturating_add(1);
        let (speed, delta) = self.estimator.update(inputs);
        self.speed_q4 = speed;
        self.current_ma = inputs.current_ma;
        self.position_counts = inputs.encoder_count.wrapping_sub(self.origin_count);

        self.track_glass(inputs.glass_open);
        self.check_safety(inputs);

        let (voltage_mv, brake) = match self.state {
            SledgeState::Homing => self.step_homing(delta),
            SledgeState::Accelerating
            | SledgeState::Cruising
            | SledgeState::Decelerating
            | SledgeState::Approaching => self.step_move(),
            SledgeState::Idle | SledgeState::Arrived | SledgeState::Clamped => {
                self.reference_q4 = 0;
                self.step_burst()
            }
            SledgeState::Fault => {
                self.reference_q4 = 0;
                (0, true)
            }
        };
        // Stall: voltage but no count, while the motor is meant to move.
        if self.is_moving() && voltage_mv.unsigned_abs() >= STALL_VOLTAGE_MV as u16 && delta == 0 {
            self.stall_ticks = self.stall_ticks.saturating_add(1);
        } else {
            self.stall_ticks = 0;
        }
        let voltage_mv = if self.state == SledgeState::Fault {
            0
        } else {
            voltage_mv
        };
        self.last_voltage_mv = voltage_mv;
        // |x| < 2^25: `shr15_to_i16` is exact (no 15-step shift chain).
        let pwm = shr15_to_i16(mul_i16_i16(voltage_mv, PWM_PER_MV_Q15) + (1 << 14));
        let out = ActuatorOutputs {
            pwm_counts: pwm.clamp(-PWM_PERIOD_COUNTS, PWM_PERIOD_COUNTS),
            brake: brake && pwm == 0,
            clamps_engaged: self.clamps,
        };
        self.last_out = out;
        self.emit_telemetry();
        out
    }

    /// At rest: braked, or the one period of a burst's voltage step.
    fn step_burst(&mut self) -> (i16, bool) {
        match self.burst.phase {
            BurstPhase::Requested => {
                self.burst.phase = BurstPhase::Stepping;
                self.burst.tick = self.tick;
                (self.burst.voltage_mv, false)
            }
            BurstPhase::Stepping => {
                self.burst.phase = BurstPhase::Sending(0);
                (0, true)
            }
            _ => (0, true),
        }
    }

    /// The outputs the last tick returned are a burst's voltage step: the
    /// board samples the current from their start (the tick ISR asks
    /// right after applying them).
    pub fn burst_stepping(&self) -> bool {
        self.burst.phase == BurstPhase::Stepping
    }

    /// A burst is requested, stepping or not yet sent: the board keeps its
    /// samples until this is false.
    pub fn burst_pending(&self) -> bool {
        self.burst.phase != BurstPhase::Off
    }

    fn is_moving(&self) -> bool {
        matches!(
            self.state,
            SledgeState::Accelerating
                | SledgeState::Cruising
                | SledgeState::Decelerating
                | SledgeState::Approaching
        )
    }

    fn track_glass(&mut self, open: bool) {
        match self.glass_open {
            Some(prev) if prev == open => {}
            Some(_) => {
                self.glass_open = Some(open);
                self.raise(if open {
                    Raised::GlassOpened
                } else {
                    Raised::GlassClosed
                });
                self.update_mode();
            }
            None => {
                self.glass_open = Some(open);
                self.update_mode();
            }
        }
        // Glass unchanged: the mode is too (requests update it themselves).
    }

    /// Effective mode from request and glass; emits `ModeChanged`.
    fn update_mode(&mut self) {
        let glass_open = self.glass_open.unwrap_or(false);
        let mode = if glass_open {
            Mode::Slow
        } else {
            match self.mode_request {
                ModeRequest::Slow => Mode::Slow,
                ModeRequest::Fast | ModeRequest::Auto => Mode::Fast,
            }
        };
        if mode != self.mode {
            self.mode = mode;
            self.raise(Raised::ModeChanged(mode));
            if mode == Mode::Slow {
                if let Some(m) = self.mv.as_mut() {
                    m.mode = Mode::Slow;
                }
            }
        }
    }

    fn check_safety(&mut self, inputs: &SensorInputs) {
        if self.state == SledgeState::Fault {
            return;
        }
        if inputs.current_ma.unsigned_abs() > OVER_CURRENT_MA as u16 {
            self.over_current_ticks = self.over_current_ticks.saturating_add(1);
            if self.over_current_ticks >= OVER_CURRENT_TICKS {
                self.enter_fault(FaultKind::OverCurrent);
                return;
            }
        } else {
            self.over_current_ticks = 0;
        }
        if self.stall_ticks >= STALL_TICKS {
            self.enter_fault(FaultKind::Stall);
            return;
        }
        if self.is_moving() && self.watchdog_ticks != 0 && self.silent_ticks > self.watchdog_ticks {
            self.enter_fault(FaultKind::Watchdog);
            return;
        }
        if self.homed {
            let last = self.slot_counts[self.slot_counts.len() - 1];
            let p = self.position_counts;
            if p < -TRACK_MARGIN_COUNTS || p > last + TRACK_MARGIN_COUNTS {
                self.enter_fault(FaultKind::OutOfTrack);
            }
        }
    }

    fn enter_fault(&mut self, kind: FaultKind) {
        self.state = SledgeState::Fault;
        self.fault = Some(kind);
        self.mv = None;
        self.burst = BurstState::OFF;
        self.reference_q4 = 0;
        self.stall_ticks = 0;
        if kind == FaultKind::EmergencyStop {
            self.clamps = false;
        }
        self.raise(Raised::Fault(kind));
    }

    fn step_homing(&mut self, delta: i32) -> (i16, bool) {
        if self.config.homing == HomingMode::AssumeSlot1 {
            self.finish_homing();
            return (0, true);
        }
        if delta == 0 {
            self.still_ticks = self.still_ticks.saturating_add(1);
        } else {
            self.still_ticks = 0;
            if delta < 0 {
                self.homing_moved_counts = self
                    .homing_moved_counts
                    .saturating_add(delta.unsigned_abs().min(u16::MAX as u32) as u16)
                    .min(HOMING_MOVED_COUNTS);
            }
        }
        if self.still_ticks >= HOMING_STILL_TICKS {
            if !self.homing_push && self.homing_moved_counts < HOMING_MOVED_COUNTS {
                self.homing_push = true;
                self.still_ticks = 0;
            } else {
                self.finish_homing();
                return (0, true);
            }
        }
        // Travelled more than the track without meeting the stop.
        let track = self.slot_counts[self.slot_counts.len() - 1] + 2 * TRACK_MARGIN_COUNTS;
        if self.position_counts < -track {
            self.enter_fault(FaultKind::OutOfTrack);
            return (0, true);
        }
        self.reference_q4 = -HOMING_SPEED_Q4;
        let out = self.homing_controller.step(-HOMING_SPEED_Q4, self.speed_q4);
        let limit_mv = if self.homing_push {
            U_MAX_MV
        } else {
            HOMING_VOLTAGE_MV
        };
        let v = clamp_sym_i32(out.voltage_mv as i32, limit_mv as i32) as i16;
        self.saturated = out.saturated || v != out.voltage_mv;
        (v, false)
    }

    fn finish_homing(&mut self) {
        // The end stop sits `END_STOP_OVERTRAVEL_M` before slot 1.
        let at = if self.config.homing == HomingMode::EndStop {
            -HOME_STOP_COUNTS
        } else {
            0
        };
        self.origin_count = self
            .origin_count
            .wrapping_add(self.position_counts)
            .wrapping_sub(at);
        self.position_counts = at;
        self.homed = true;
        self.slot_held = if at == 0 { 1 } else { 0 };
        self.still_ticks = 0;
        self.homing_moved_counts = 0;
        self.homing_push = false;
        self.state = SledgeState::Idle;
        self.reference_q4 = 0;
        self.raise(Raised::Homed);
    }

    fn step_move(&mut self) -> (i16, bool) {
        let Some(m) = self.mv else {
            self.state = SledgeState::Idle;
            return (0, true);
        };
        if m.coasting {
            return self.step_coast(m.stopping);
        }
        let params = profile::for_mode(m.mode);
        let remaining = if m.direction > 0 {
            m.target_counts - self.position_counts
        } else {
            self.position_counts - m.target_counts
        };
        let magnitude = if m.stopping {
            self.state = SledgeState::Decelerating;
            self.profile.brake(params)
        } else {
            let along = if m.direction > 0 {
                self.speed_q4
            } else {
                self.speed_q4.saturating_neg()
            };
            let end = match m.mode {
                Mode::Slow => &profile::SLOW.end,
                Mode::Fast => &self.fast_end,
            };
            self.profile.step(params, end, remaining, along)
        };
        if m.stopping && magnitude == 0 {
            self.mv = None;
            self.state = SledgeState::Idle;
            self.slot_held = self.slot_at_position();
            self.reference_q4 = 0;
            return (0, true);
        }
        if !m.stopping && self.profile.phase() == Phase::Arrived {
            // The profile has braked (motor shorted) for the sledge to coast
            // onto the slot. It has arrived once it is within the slot
            // window (or past the slot): not before, so `MoveFinished` and
            // the clamps' permission say where it is. Stopped short of the
            // window, it approaches again (a sledge that cannot is a stall).
            if remaining > SLOT_WINDOW_COUNTS {
                if self.speed_q4.unsigned_abs() <= COAST_STOPPED_Q4 as u16 {
                    self.profile.resume_approach();
                    self.controller.reset();
                }
                self.state = SledgeState::Approaching;
                self.reference_q4 = 0;
                return (0, true);
            }
            self.mv = None;
            self.state = SledgeState::Arrived;
            self.slot_held = m.to_slot;
            self.reference_q4 = 0;
            let ticks = self.tick.wrapping_sub(m.start_tick);
            self.finished = (
                m.to_slot,
                ticks.saturating_mul(CONTROL_PERIOD_US / 1_000),
                speed_q4_to_um_s(self.speed_q4),
            );
            self.raise(Raised::MoveFinished);
            return (0, true);
        }
        if !m.stopping {
            self.state = match self.profile.phase() {
                Phase::Accelerating => SledgeState::Accelerating,
                Phase::Cruising => SledgeState::Cruising,
                Phase::Decelerating => SledgeState::Decelerating,
                Phase::Approaching | Phase::Arrived => SledgeState::Approaching,
            };
        }
        let reference = if m.direction > 0 {
            magnitude
        } else {
            -magnitude
        };
        self.reference_q4 = reference;
        let out = self.controller.step(reference, self.speed_q4, m.direction);
        self.saturated = out.saturated;
        (out.voltage_mv, false)
    }

    /// A move after `Command::Coast`: bridge off (pwm 0, not braked) until
    /// the sledge has stopped (the firmware's 20 mm/s), then at rest where
    /// it is; after a `Stop` the motor is shorted the rest of the way.
    #[inline(never)]
    fn step_coast(&mut self, stopping: bool) -> (i16, bool) {
        self.reference_q4 = 0;
        self.saturated = false;
        if self.speed_q4.unsigned_abs() <= COAST_STOPPED_Q4 as u16 {
            self.mv = None;
            self.state = SledgeState::Idle;
            self.slot_held = self.slot_at_position();
            return (0, true);
        }
        self.state = SledgeState::Decelerating;
        (0, stopping)
    }

    /// Nearest slot if within the slot window, else 0.
    fn slot_at_position(&self) -> u8 {
        let tol = SLOT_WINDOW_COUNTS;
        for (i, &c) in self.slot_counts.iter().enumerate() {
            if (self.position_counts - c).abs() <= tol {
                return i as u8 + 1;
            }
        }
        0
    }

    fn emit_telemetry(&mut self) {
        if self.telemetry_divider == 0 {
            return;
        }
        self.telemetry_phase += 1;
        if self.telemetry_phase < self.telemetry_divider {
            return;
        }
        self.telemetry_phase = 0;
        // The flags as plain bit arithmetic (no branch per flag).
        let flags = ((self.glass_open == Some(true)) as u8 * Flags::GLASS_OPEN)
            | (self.clamps as u8 * Flags::CLAMPS_ENGAGED)
            | ((self.saturated && self.is_moving()) as u8 * Flags::SATURATED)
            | (self.fault.is_some() as u8 * Flags::FAULT)
            | (self.homed as u8 * Flags::HOMED)
            | ((self.mode_request == ModeRequest::Auto) as u8 * Flags::MODE_AUTO);
        let target_slot = self.mv.as_ref().map_or(self.slot_held, |m| m.to_slot);
        let controller = self.controller.kind();
        let (tick, position_counts, speed_q4, reference_q4) = (
            self.tick,
            self.position_counts,
            self.speed_q4,
            self.reference_q4,
        );
        let (current_ma, voltage_mv, pwm_counts) = (
            self.current_ma,
            self.last_voltage_mv,
            self.last_out.pwm_counts,
        );
        let (mode, state) = (self.mode, self.state);
        let (t, dropped) = self.telemetry_q.slot();
        t.tick = tick;
        t.position_counts = position_counts;
        t.speed_q4 = speed_q4;
        t.reference_q4 = reference_q4;
        t.current_ma = current_ma;
        t.voltage_mv = voltage_mv;
        t.pwm_counts = pwm_counts;
        t.mode = mode;
        t.controller = controller;
        t.state = state;
        t.target_slot = target_slot;
        t.flags = flags;
        if dropped {
            self.stats.telemetry_dropped = self.stats.telemetry_dropped.wrapping_add(1);
        }
    }

    // ----- the link -----

    /// UART RX bytes; every frame they complete is handled at once. The
    /// same path as the board's split [`Device::receive_until_select`], with
    /// the controller built in place.
    pub fn receive(&mut self, mut bytes: &[u8]) {
        loop {
            let (used, pending) = self.receive_until_select(bytes);
            let Some(select) = pending else { return };
            self.complete_select(select.prepare());
            bytes = &bytes[used..];
        }
    }

    /// [`Device::receive`] in two steps, so that the costly part of a
    /// `SelectController` (building the controller: 64-bit divides, ~23,000
    /// cycles) runs without holding the device, i.e. with the tick
    /// interrupt enabled. Handles the frames `bytes` completes until one is
    /// a `SelectController`, and returns how many bytes it used and that
    /// command. The caller then runs [`PendingSelect::prepare`] unlocked,
    /// hands the result to [`Device::complete_select`] and feeds the rest
    /// of `bytes` here again. Same answers, events and state as `receive`
    /// (the state checks run in `complete_select`, on the state then).
    #[inline(never)]
    pub fn receive_until_select(&mut self, bytes: &[u8]) -> (usize, Option<PendingSelect>) {
        self.flush_raised();
        for (i, &b) in bytes.iter().enumerate() {
            match self.rx.push::<HostMessage>(b) {
                None => {}
                Some(Err(e)) => {
                    self.stats.rx_errors = self.stats.rx_errors.wrapping_add(1);
                    self.reject(e);
                }
                Some(Ok(frame)) => {
                    self.silent_ticks = 0;
                    if let HostMessage::Command(Command::SelectController(cfg)) = frame.message {
                        let seq = frame.header.seq;
                        return (i + 1, Some(PendingSelect { seq, cfg }));
                    }
                    self.handle(frame.header.seq, frame.message, None);
                }
            }
        }
        (bytes.len(), None)
    }

    /// Second step of a `SelectController` from
    /// [`Device::receive_until_select`]: answers and applies it.
    #[inline(never)]
    pub fn complete_select(&mut self, p: PreparedSelect) {
        self.flush_raised();
        let (cfg, prepared) = match p.controller {
            Ok(c) => (c.config(), Ok(c)),
            Err(cfg) => (cfg, Err(NackReason::GainsOutOfRange)),
        };
        self.handle(
            p.seq,
            HostMessage::Command(Command::SelectController(cfg)),
            Some(Prepared(prepared)),
        );
    }

    /// Answers an intact frame that is no host message with a `Nack` for its
    /// seq (the CRC passed, so the header is the sender's), so the host sees
    /// a refusal instead of a timeout. Nothing is executed, the duplicate
    /// cache is neither consulted nor updated (the frame is not the command
    /// that seq may have carried before; a later good frame with that seq is
    /// handled normally) and the watchdog is not fed. Damaged frames (COBS,
    /// CRC, length) have no trustworthy seq and stay unanswered, as do
    /// version mismatches, whose sender would not read our Nack either.
    fn reject(&mut self, e: FrameError) {
        let (seq, reason) = match e {
            FrameError::Deserialize { seq, .. } => (seq, NackReason::Malformed),
            FrameError::UnknownKind { seq, .. } => (seq, NackReason::UnknownKind),
            _ => return,
        };
        self.stats.rx_nacked = self.stats.rx_nacked.wrapping_add(1);
        self.push(Outgoing::Nack(Nack { seq, reason }));
    }

    /// Next whole wire frame (trailing 0x00 included) into `out`; `None` if
    /// nothing is pending or `out` is smaller than the frame (use
    /// `sledge_protocol::MAX_FRAME_LEN`). Control messages go before
    /// telemetry.
    ///
    /// The first call after construction returns `Some(1)` with a single
    /// `0x00` (if anything is queued): a frame delimiter that closes any
    /// partial frame a reboot left on the line, so the boot `Hello` arrives
    /// whole. Every receiver ignores the empty frame.
    pub fn poll_transmit(&mut self, out: &mut [u8]) -> Option<usize> {
        self.poll_into(&mut Wire(out), &NoBurst)
    }

    /// [`Device::poll_transmit`] on a board that captures bursts
    /// (`DeviceConfig::burst_capture`): a burst's `Burst` frames are
    /// encoded from `burst`'s samples, after the control queue and before
    /// telemetry. Without samples (`NoBurst`) a burst is dropped.
    pub fn poll_transmit_from(
        &mut self,
        out: &mut [u8],
        burst: &impl BurstSource,
    ) -> Option<usize> {
        self.poll_into(&mut Wire(out), burst)
    }

    /// [`Device::poll_transmit`] for an in-process host (the sweeps' lock
    /// step): the same frame, sequence number and order, handed over as
    /// the message and its wire length (`sledge_protocol::encoded_len`)
    /// instead of bytes the host would only decode again. The boot
    /// delimiter is `(1, None)`.
    pub fn poll_transmit_value(&mut self) -> Option<(usize, Option<DeviceMessage>)> {
        self.poll_transmit_value_from(&NoBurst)
    }

    /// [`Device::poll_transmit_value`] with a burst's samples (see
    /// [`Device::poll_transmit_from`]).
    pub fn poll_transmit_value_from(
        &mut self,
        burst: &impl BurstSource,
    ) -> Option<(usize, Option<DeviceMessage>)> {
        let mut sink = Measure(None);
        let n = self.poll_into(&mut sink, burst)?;
        Some((n, sink.0))
    }

    /// The one queue-draining path behind both: what goes next, and its
    /// sequence number, do not depend on the sink.
    #[inline(always)]
    fn poll_into(&mut self, sink: &mut impl Sink, burst: &impl BurstSource) -> Option<usize> {
        self.flush_raised();
        let queued = self.hello_due || !self.tx.is_empty();
        if self.boot_delimiter && (queued || !self.telemetry_q.is_empty()) {
            let n = sink.delimiter()?;
            self.boot_delimiter = false;
            return Some(n);
        }
        let was_due = self.hello_due;
        self.hello_due = false;
        let next = if was_due {
            Some(Outgoing::Hello)
        } else {
            self.tx.pop_front()
        };
        if let Some(o) = next {
            if let Outgoing::RestartAck(_) = o {
                self.tx_seq = 0;
            }
            let msg = self.materialise(o);
            match sink.frame(self.tx_seq, &msg) {
                Ok(n) => {
                    self.tx_seq = self.tx_seq.wrapping_add(1);
                    return Some(n);
                }
                Err(_) => {
                    // Put back where it came from.
                    if was_due {
                        self.hello_due = true;
                    } else {
                        let _ = self.tx.push_front(o);
                    }
                    return None;
                }
            }
        }
        if let BurstPhase::Sending(first) = self.burst.phase {
            // A board with no samples ends the burst; telemetry goes on.
            if let Some((first_sample_ns, interval_ns)) = burst.timing() {
                return self.transmit_burst(sink, burst, first, first_sample_ns, interval_ns);
            }
            self.burst = BurstState::OFF;
        }
        if let Some(t) = self.telemetry_q.pop() {
            let msg = DeviceMessage::Telemetry(t.telemetry());
            match sink.frame(self.tx_seq, &msg) {
                Ok(n) => {
                    self.tx_seq = self.tx_seq.wrapping_add(1);
                    return Some(n);
                }
                Err(_) => {
                    self.telemetry_q.unpop();
                    return None;
                }
            }
        }
        None
    }

    /// The burst chunk starting at sample `first`. Out of line: its
    /// message stays off the stack of the other frames' path.
    #[inline(never)]
    fn transmit_burst(
        &mut self,
        sink: &mut impl Sink,
        burst: &impl BurstSource,
        first: u8,
        first_sample_ns: i32,
        interval_ns: u32,
    ) -> Option<usize> {
        let mut current_ma = [0i16; BURST_CHUNK as usize];
        for (k, c) in (0u8..).zip(current_ma.iter_mut()) {
            *c = burst.current_ma(first + k);
        }
        let msg = DeviceMessage::Burst(Burst {
            tick: self.burst.tick,
            voltage_mv: self.burst.voltage_mv,
            first_sample_ns,
            interval_ns,
            first_index: first,
            current_ma,
        });
        match sink.frame(self.tx_seq, &msg) {
            Ok(n) => {
                self.tx_seq = self.tx_seq.wrapping_add(1);
                self.burst.phase = BurstState::after(first);
                Some(n)
            }
            Err(_) => None,
        }
    }

    /// Simulation commands accepted for the virtual plant (the board never
    /// calls this; on a `Board` device nothing is ever queued).
    pub fn take_sim_command(&mut self) -> Option<SimCommand> {
        self.sim.pop_front()
    }

    fn materialise(&self, o: Outgoing) -> DeviceMessage {
        match o {
            Outgoing::Hello => DeviceMessage::Hello(self.hello()),
            Outgoing::Ack(seq) | Outgoing::RestartAck(seq) => DeviceMessage::Ack(Ack { seq }),
            Outgoing::Nack(n) => DeviceMessage::Nack(n),
            Outgoing::Event(e) => DeviceMessage::Event(e),
        }
    }

    /// The `Hello` this device sends.
    pub fn hello(&self) -> Hello {
        Hello {
            protocol_version: PROTOCOL_VERSION,
            schema_fingerprint: SCHEMA_FINGERPRINT,
            firmware_version: self.identity.firmware_version,
            build_id: self.identity.build_id,
            device_id: self.identity.device_id,
            device_kind: self.identity.device_kind,
            control_period_us: CONTROL_PERIOD_US,
            telemetry_rate_hz: self.config.telemetry_rate_hz,
            mode_request: self.mode_request,
            controller: self.controller.config(),
            slot_pitch_um: self.config.slot_pitch_um,
            watchdog_ms: self.config.watchdog_ms,
        }
    }

    fn push(&mut self, o: Outgoing) {
        let full = self.hello_due && self.tx.len() + 1 >= CONTROL_QUEUE;
        if full || self.tx.push_back(o).is_err() {
            self.stats.control_dropped = self.stats.control_dropped.wrapping_add(1);
        }
    }

    /// An event from code the tick shares with commands: compact in the
    /// tick (and from the board), a full `Event` while a command runs.
    #[inline(always)]
    fn raise(&mut self, r: Raised) {
        if self.deferring || self.raised.is_full() {
            self.raise_slow(r);
        } else {
            self.raised.push(TickEvent {
                tick: self.tick,
                kind: r,
            });
        }
    }

    #[inline(never)]
    fn raise_slow(&mut self, r: Raised) {
        if self.deferring {
            let kind = self.expand(r);
            self.event(kind);
        } else {
            self.flush_raised();
            self.raised.push(TickEvent {
                tick: self.tick,
                kind: r,
            });
        }
    }

    fn expand(&self, r: Raised) -> EventKind {
        match r {
            Raised::Homed => EventKind::Homed,
            Raised::GlassOpened => EventKind::GlassOpened,
            Raised::GlassClosed => EventKind::GlassClosed,
            Raised::ModeChanged(mode) => EventKind::ModeChanged { mode },
            Raised::Fault(kind) => EventKind::Fault { kind },
            Raised::MoveFinished => EventKind::MoveFinished {
                slot: self.finished.0,
                travel_time_ms: self.finished.1,
                arrival_speed_um_s: self.finished.2,
            },
        }
    }

    /// Tick events onto the control queue, in order (main loop side). Out
    /// of line: its frame stays off the `receive` → `Controller::new` path.
    #[inline(never)]
    fn flush_raised(&mut self) {
        while let Some(e) = self.raised.pop() {
            let kind = self.expand(e.kind);
            self.push(Outgoing::Event(Event { tick: e.tick, kind }));
        }
    }

    fn event(&mut self, kind: EventKind) {
        let e = Event {
            tick: self.tick,
            kind,
        };
        // While a command runs, behind its answer's place (see `handle`).
        self.push(Outgoing::Event(e));
    }

    fn handle(&mut self, seq: u16, msg: HostMessage, prepared: Option<Prepared>) {
        if let Some(last) = self.last {
            if last.seq == seq {
                self.stats.duplicates = self.stats.duplicates.wrapping_add(1);
                self.push(last.answer);
                if last.with_hello {
                    self.push(Outgoing::Hello);
                }
                return;
            }
        }
        // The answer's place is taken first, right after what was queued
        // before this frame: the events the command causes follow it on
        // the wire (they are queued behind it as they happen), and it is
        // filled in once the command has run.
        let with_hello = matches!(msg, HostMessage::Command(Command::GetInfo));
        let before = self.tx.len();
        self.push(Outgoing::Ack(seq));
        let answer_at = (self.tx.len() > before).then_some(before);
        if with_hello {
            self.push(Outgoing::Hello);
        }
        self.deferring = true;
        let result = match msg {
            HostMessage::Command(c) => self.command(c, prepared),
            HostMessage::Sim(s) => self.sim_command(s),
        };
        self.deferring = false;
        let answer = match result {
            Ok(()) => Outgoing::Ack(seq),
            Err(reason) => Outgoing::Nack(Nack { seq, reason }),
        };
        let is_reset = matches!(msg, HostMessage::Command(Command::Reset));
        if let Some(slot) = answer_at.and_then(|i| self.tx.iter_mut().nth(i)) {
            // "restart the sequence counters": the Reset's Ack is device
            // frame 0, whatever was queued before it.
            *slot = if is_reset {
                Outgoing::RestartAck(seq)
            } else {
                answer
            };
        }
        self.last = Some(LastAnswer {
            seq,
            answer,
            with_hello,
        });
    }

    fn command(&mut self, c: Command, prepared: Option<Prepared>) -> Result<(), NackReason> {
        match c {
            Command::Ping { .. } => Ok(()),
            Command::GetInfo => Ok(()),
            Command::SetMode(req) => {
                self.mode_request = req;
                self.update_mode();
                Ok(())
            }
            Command::MoveTo { slot } => self.start_move(slot),
            Command::Stop => {
                if let Some(m) = self.mv.as_mut() {
                    m.stopping = true;
                }
                Ok(())
            }
            Command::EmergencyStop => {
                self.enter_fault(FaultKind::EmergencyStop);
                Ok(())
            }
            Command::SelectController(cfg) => {
                if self.is_moving() || self.state == SledgeState::Homing {
                    return Err(NackReason::Moving);
                }
                // Built outside the device lock by `PendingSelect::prepare`
                // on the MCU, here otherwise.
                let c = match prepared {
                    Some(Prepared(p)) => p,
                    None => Controller::new(cfg).map_err(|_| NackReason::GainsOutOfRange),
                }?;
                self.controller = c;
                self.config.controller = cfg;
                self.fast_end = profile::FAST.end;
                Ok(())
            }
            Command::SetStopRule(rule) => {
                if self.is_moving() || self.state == SledgeState::Homing {
                    return Err(NackReason::Moving);
                }
                if !rule.in_range() {
                    return Err(NackReason::GainsOutOfRange);
                }
                self.fast_end =
                    profile::Approach::from_rule(rule.fast_approach_mm_s, rule.fast_decel_mm_s2);
                Ok(())
            }
            Command::SetTelemetryRate { rate_hz } => {
                let div =
                    telemetry_divider_ok(rate_hz).ok_or(NackReason::InvalidRate { rate_hz })?;
                self.telemetry_divider = div;
                self.telemetry_phase = 0;
                self.config.telemetry_rate_hz = rate_hz;
                Ok(())
            }
            Command::SetWatchdog { timeout_ms } => {
                self.config.watchdog_ms = timeout_ms;
                self.watchdog_ticks = watchdog_ticks(timeout_ms);
                Ok(())
            }
            Command::Clamp => self.clamp(),
            Command::Release => {
                if self.clamps {
                    self.clamps = false;
                    if self.state == SledgeState::Clamped {
                        self.state = if self.slot_held != 0 {
                            SledgeState::Arrived
                        } else {
                            SledgeState::Idle
                        };
                    }
                    self.event(EventKind::ClampReleased);
                }
                Ok(())
            }
            Command::Reset => {
                self.reset();
                Ok(())
            }
            Command::CaptureBurst { voltage_mv } => self.capture_burst(voltage_mv),
            Command::Coast => {
                if let Some(kind) = self.fault {
                    return Err(NackReason::Faulted { kind });
                }
                if self.state == SledgeState::Homing {
                    return Err(NackReason::NotHomed);
                }
                if let Some(m) = self.mv.as_mut() {
                    m.coasting = true;
                }
                Ok(())
            }
        }
    }

    fn capture_burst(&mut self, voltage_mv: i16) -> Result<(), NackReason> {
        if !self.config.burst_capture {
            return Err(NackReason::NotSupported);
        }
        if let Some(kind) = self.fault {
            return Err(NackReason::Faulted { kind });
        }
        match self.state {
            SledgeState::Homing => return Err(NackReason::NotHomed),
            SledgeState::Clamped => return Err(NackReason::Clamped),
            SledgeState::Idle | SledgeState::Arrived if !self.burst_pending() => {}
            // Moving, or an earlier burst not yet sent.
            _ => return Err(NackReason::Moving),
        }
        // From rest: a sledge still coasting after a move would add its
        // EMF to the rise (the firmware's own "stopped": 20 mm/s).
        if self.speed_q4.unsigned_abs() > COAST_STOPPED_Q4 as u16 {
            return Err(NackReason::Moving);
        }
        if !BURST_VOLTAGE_MV.contains(&voltage_mv.unsigned_abs()) {
            return Err(NackReason::GainsOutOfRange);
        }
        self.burst = BurstState {
            phase: BurstPhase::Requested,
            voltage_mv,
            tick: 0,
        };
        Ok(())
    }

    fn start_move(&mut self, slot: u8) -> Result<(), NackReason> {
        if slot == 0 || slot > model::SLOT_COUNT {
            return Err(NackReason::SlotOutOfRange { slot });
        }
        if let Some(kind) = self.fault {
            return Err(NackReason::Faulted { kind });
        }
        match self.state {
            SledgeState::Homing => return Err(NackReason::NotHomed),
            SledgeState::Clamped => return Err(NackReason::Clamped),
            SledgeState::Accelerating
            | SledgeState::Cruising
            | SledgeState::Decelerating
            | SledgeState::Approaching => return Err(NackReason::Moving),
            _ if self.burst_pending() => return Err(NackReason::Moving),
            _ => {}
        }
        let target = self.slot_counts[slot as usize - 1];
        let direction = if target >= self.position_counts {
            1
        } else {
            -1
        };
        let m = Move {
            from_slot: self.slot_held,
            to_slot: slot,
            target_counts: target,
            direction,
            mode: self.mode,
            start_tick: self.tick,
            stopping: false,
            coasting: false,
        };
        self.mv = Some(m);
        self.profile = Profile::new();
        self.controller.reset();
        self.stall_ticks = 0;
        self.state = SledgeState::Accelerating;
        self.slot_held = 0;
        self.event(EventKind::MoveStarted {
            from_slot: m.from_slot,
            to_slot: m.to_slot,
            mode: m.mode,
        });
        Ok(())
    }

    fn clamp(&mut self) -> Result<(), NackReason> {
        if let Some(kind) = self.fault {
            return Err(NackReason::Faulted { kind });
        }
        if self.is_moving() || self.state == SledgeState::Homing || self.burst_pending() {
            return Err(NackReason::Moving);
        }
        if self.clamps {
            return Ok(());
        }
        let speed = self.speed_q4;
        if speed.unsigned_abs() >= CLAMP_SPEED_LIMIT_Q4 as u16 {
            let speed_um_s = speed_q4_to_um_s(speed);
            self.event(EventKind::ClampRefused { speed_um_s });
            return Err(NackReason::SpeedTooHigh { speed_um_s });
        }
        self.clamps = true;
        self.state = SledgeState::Clamped;
        let speed_um_s = speed_q4_to_um_s(speed);
        self.event(EventKind::ClampEngaged { speed_um_s });
        Ok(())
    }

    fn reset(&mut self) {
        if self.fault.take().is_some() {
            self.event(EventKind::FaultCleared);
        }
        self.mv = None;
        self.burst = BurstState::OFF;
        self.clamps = false;
        self.homed = false;
        self.slot_held = 0;
        self.state = SledgeState::Homing;
        self.stall_ticks = 0;
        self.still_ticks = 0;
        self.over_current_ticks = 0;
        self.homing_moved_counts = 0;
        self.homing_push = false;
        self.homing_controller.reset();
        self.controller.reset();
    }

    fn sim_command(&mut self, s: SimCommand) -> Result<(), NackReason> {
        if self.identity.device_kind == DeviceKind::Board {
            return Err(NackReason::NotSupported);
        }
        let valid = match s {
            SimCommand::SetLayoutAngle { angle_mdeg } => angle_mdeg.unsigned_abs() <= 90_000,
            SimCommand::InjectFault(SimFault::FrictionPatch { from_um, to_um, .. }) => {
                from_um < to_um
            }
            _ => true,
        };
        if !valid {
            return Err(NackReason::GainsOutOfRange);
        }
        self.sim.push_back(s).map_err(|_| NackReason::NotSupported)
    }
}

/// A received `SelectController` whose controller is still to be built
/// (see [`Device::receive_until_select`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PendingSelect {
    seq: u16,
    cfg: ControllerConfig,
}

/// A `SelectController` with its controller built, or its configuration
/// back when the gains were refused (the controller holds it otherwise: one
/// copy, not two, on the MCU's deepest stack path).
#[derive(Debug, Clone)]
pub struct PreparedSelect {
    seq: u16,
    controller: Result<Controller, ControllerConfig>,
}

impl PendingSelect {
    /// Builds the controller: the expensive part, no device needed. Inlined
    /// into its caller (the firmware's out-of-line `select`), so the
    /// controller is built straight into the result (a call of its own kept
    /// a second copy on the MCU's stack, on its deepest path).
    #[inline]
    pub fn prepare(self) -> PreparedSelect {
        PreparedSelect {
            seq: self.seq,
            controller: Controller::new(self.cfg).map_err(|_| self.cfg),
        }
    }
}

/// The controller built outside, passed down to the command.
struct Prepared(Result<Controller, NackReason>);

fn pi_preset() -> Controller {
    // The preset is checked by a unit test; never panic if an edit broke it.
    Controller::new(presets::PI_ANTI_WINDUP).unwrap_or(Controller::OFF)
}

/// Control periods per telemetry frame, `None` if the rate does not divide
/// 250 Hz; 0 = off.
fn telemetry_divider_ok(rate_hz: u16) -> Option<u16> {
    if rate_hz == 0 {
        return Some(0);
    }
    if rate_hz > CONTROL_RATE_HZ || !CONTROL_RATE_HZ.is_multiple_of(rate_hz) {
        return None;
    }
    Some(CONTROL_RATE_HZ / rate_hz)
}

fn watchdog_ticks(ms: u16) -> u16 {
    let per = (CONTROL_PERIOD_US / 1_000) as u16;
    ms.div_ceil(per)
}

fn slot_counts(pitch_um: u32) -> [i32; model::SLOT_COUNT as usize] {
    let mut out = [0i32; model::SLOT_COUNT as usize];
    for (i, c) in out.iter_mut().enumerate() {
        let um = i as u64 * pitch_um as u64;
        *c = ((um * 1_000 + NM_PER_COUNT as u64 / 2) / NM_PER_COUNT as u64) as i32;
    }
    out
}

fn position_um(counts: i32) -> i32 {
    // ±32,767 counts is ±1.87 m, far beyond the track.
    let c = counts.clamp(i16::MIN as i32, i16::MAX as i32) as i16;
    (mul_i16_i16(c, UM_PER_COUNT_Q9) + (1 << 8)) >> 9
}

const _: () = assert!(U_MAX_MV > STALL_VOLTAGE_MV);
const _: () = assert!(
    PWM_PER_MV_Q15 > 0 && PWM_PER_MV_Q15 < 1_024,
    "pwm `<< 1` headroom"
);
const _: () = assert!(PWM_PERIOD_COUNTS == 400, "duty_permille assumes 400 counts");

#[cfg(test)]
mod tests;

/// Where [`Device::poll_into`] puts the next frame.
trait Sink {
    /// The boot delimiter (`0x00` alone); `None` if it does not fit.
    fn delimiter(&mut self) -> Option<usize>;
    /// One frame; its wire length.
    fn frame(&mut self, seq: u16, msg: &DeviceMessage) -> Result<usize, FrameError>;
}

/// The bytes on the wire (the firmware, the PTY device).
struct Wire<'a>(&'a mut [u8]);

impl Sink for Wire<'_> {
    #[inline(always)]
    fn delimiter(&mut self) -> Option<usize> {
        *self.0.first_mut()? = 0;
        Some(1)
    }

    #[inline(always)]
    fn frame(&mut self, seq: u16, msg: &DeviceMessage) -> Result<usize, FrameError> {
        encode(seq, msg, self.0)
    }
}

/// The message as a value and the length it would have on the wire.
struct Measure(Option<DeviceMessage>);

impl Sink for Measure {
    fn delimiter(&mut self) -> Option<usize> {
        Some(1)
    }

    fn frame(&mut self, seq: u16, msg: &DeviceMessage) -> Result<usize, FrameError> {
        self.0 = Some(*msg);
        Ok(encoded_len(seq, msg))
    }
}
