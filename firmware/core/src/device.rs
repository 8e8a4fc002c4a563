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
//! The stand: a board does not know whether the player stands level or
//! vertically. After finding the stop, end-stop homing creeps 30 mm towards
//! slot 6 and back to the stop (~0.9 s), and the drive each way gives the
//! gravity force and the friction ([`crate::load`]); `Homed` is raised back
//! at the stop. Each move then brakes and applies its stop rule for its
//! direction ([`profile::Braking`]), starts from gravity's voltage, coasts
//! onto the slot with gravity cancelled when that is downhill, and holds
//! the slot with that voltage until the clamps engage. A level player
//! (gravity below [`crate::load::GRAVITY_DEADBAND_MN`]) moves as before. A
//! host that knows the stand sets `DeviceConfig::load` (homing then skips
//! the probe).
//!
//! Mode: glass open ⇒ slow, whatever the host asked (safety wins over an
//! explicit `Fast`); glass closed ⇒ the request (`Auto` ⇒ fast). A drop to
//! slow takes effect at once during a move (the reference steps down to the
//! slow cruise speed and the controller brakes at full voltage); a rise to
//! fast applies from the next move, so a move never speeds up half-way.
//!
//! Arrival: once the sledge is within its coasting distance of the slot at
//! about the approach speed, the motor is shorted (brake; downhill on a
//! tilted player gravity's voltage instead) and it coasts onto the slot;
//! `MoveFinished` reports the speed at that moment.
//!
//! Coast (`Command::Coast`, for the free coast-down of Sec. 4.3.1): the
//! bridge is switched off (pwm 0 without brake: every switch open) for the
//! rest of the move; once the sledge has stopped the move ends where it is,
//! without `MoveFinished`.
//!
//! The `impl Device` is split by job, each module using only those below
//! it (and this one): `outbox` (queues and framing) at the bottom, then
//! `safety`, `motion` (the tick) and `commands` (the host's frames).

mod commands;
mod motion;
mod outbox;
mod safety;

pub use commands::{PendingSelect, PreparedSelect};

use heapless::Deque;
use sledge_protocol::{
    Accumulator, ControllerConfig, DeviceKind, FaultKind, FirmwareVersion, Mode, ModeRequest,
    SimCommand, SledgeState, MAX_HOST_FRAME_LEN,
};

use crate::burst::BurstState;
use crate::controller::{Controller, PiAntiWindup, U_MAX_MV};
use crate::estimator::SpeedEstimator;
use crate::fixed::{const_i16, const_i32, mul_i16_i16, speed_q4_to_um_s};
use crate::io::{ActuatorOutputs, CONTROL_PERIOD_US, PWM_PERIOD_COUNTS};
use crate::load::{LoadEstimate, LoadProbe};
use crate::model::{self, demands};
use crate::presets;
use crate::profile::{self, Braking, Profile};
use outbox::{Outgoing, RaisedQueue, TelemetryQueue, CONTROL_QUEUE};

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
    /// The stand's gravity and friction, if the host knows them: homing
    /// then skips its probe. `None` (default): homing measures them
    /// ([`crate::load`]).
    pub load: Option<LoadEstimate>,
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
            load: None,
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
/// Homing's load probe ([`crate::load`]): from the stop it creeps this far
/// towards slot 6 (30 mm) and back, at the homing speed and the full
/// supply (uphill at 90° the creep needs 10 V, the break-away 12 V) ...
const PROBE_OUT_COUNTS: i32 = const_i32(0.03 / model::metres_per_count());
/// ... measuring after this many periods of each creep (120 ms: the
/// break-away and the PI's settling) ...
const PROBE_SETTLE_TICKS: u16 = 30;
/// ... and, on the way back, until this close to the stop (3 mm).
const PROBE_STOP_MARGIN_COUNTS: i32 = const_i32(0.003 / model::metres_per_count());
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

/// Homing's phases: find the stop, then the load probe out and back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum HomingPhase {
    /// Creep towards slot 1 until the encoder stops (the end stop).
    Seek,
    /// Creep towards slot 6 for `PROBE_OUT_COUNTS`, measuring.
    Out,
    /// Creep back to the stop, measuring; at the stop homing is done.
    Back,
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
    homing_phase: HomingPhase,
    /// Periods since the probe's phase began.
    probe_ticks: u16,
    /// The creeps of the last homing.
    probe: LoadProbe,
    /// Voltage that cancels gravity ([`LoadEstimate::gravity_voltage_mv`]),
    /// formed at each move start: a move starts from it, and it holds the
    /// sledge on its slot until the clamps engage.
    hold_mv: i16,
    /// The move's voltage while it coasts onto the slot
    /// ([`crate::load::Along::coast_mv`]: `hold_mv` downhill, else 0).
    coast_mv: i16,
    /// A host's `SetStopRule` is in force: the fast stop rule is its.
    stop_rule_set: bool,
    /// Braking and stop rule of the move's direction, slow and fast (the
    /// glass may drop a move to slow), formed at its start; beside the
    /// move, not in it, so the tick's copy of the move stays small.
    braking: [Braking; 2],
    /// The end of the move in fast mode: `fast_end`, or downhill on a
    /// tilted player the slower [`profile::DOWNHILL_APPROACH_MM_S`].
    move_fast_end: profile::Approach,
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
            homing_phase: HomingPhase::Seek,
            probe_ticks: 0,
            probe: LoadProbe::EMPTY,
            hold_mv: 0,
            coast_mv: 0,
            stop_rule_set: false,
            braking: [
                Braking::compiled(&profile::SLOW, &profile::SLOW.end),
                Braking::compiled(&profile::FAST, &profile::FAST.end),
            ],
            move_fast_end: profile::FAST.end,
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
    /// The stand the next move uses: the host's, else what the last homing
    /// measured, else the paper's horizontal player.
    pub fn load(&self) -> LoadEstimate {
        match self.config.load {
            Some(l) => l,
            None => self.probe.estimate().unwrap_or(LoadEstimate::NOMINAL),
        }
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

    /// Here, not in `motion`: the safety rules, the telemetry and the
    /// commands ask it too.
    fn is_moving(&self) -> bool {
        matches!(
            self.state,
            SledgeState::Accelerating
                | SledgeState::Cruising
                | SledgeState::Decelerating
                | SledgeState::Approaching
        )
    }
}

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
mod load_tests;
#[cfg(test)]
mod tests;
