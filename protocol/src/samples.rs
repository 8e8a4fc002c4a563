//! One typical and one worst-case (longest encoding) value of every message
//! variant: the golden vectors, the `sizes` example and size budgets use
//! them, and host tests may too.

use crate::message::*;

const FW: FirmwareVersion = FirmwareVersion {
    major: 0,
    minor: 1,
    patch: 0,
};

/// StateFeedback has the most fields; `i32::MIN` zigzags to 5 varint bytes.
const WORST_CONTROLLER: ControllerConfig = ControllerConfig::StateFeedback {
    k_current_mv_per_a: i32::MIN,
    k_speed_uv_per_mm_s: i32::MIN,
    k_integral_uv_per_mm: i32::MIN,
    l_current_ua_per_mm_s: i32::MIN,
    l_speed_ppm: i32::MIN,
};

pub const TYPICAL_HELLO: Hello = Hello {
    protocol_version: crate::PROTOCOL_VERSION,
    schema_fingerprint: 0x5EED_F00D,
    firmware_version: FW,
    build_id: 0x2e78_a9e0,
    device_id: 0x0000_0149,
    device_kind: DeviceKind::Board,
    control_period_us: 4_000,
    telemetry_rate_hz: 250,
    mode_request: ModeRequest::Auto,
    controller: ControllerConfig::PiAntiWindup {
        kp_uv_per_mm_s: 20_000,
        ti_us: 40_000,
        ka_ppm: 500_000,
    },
    slot_pitch_um: 38_000,
    watchdog_ms: 500,
};

pub const WORST_HELLO: Hello = Hello {
    protocol_version: u8::MAX,
    schema_fingerprint: u32::MAX,
    firmware_version: FirmwareVersion {
        major: u8::MAX,
        minor: u8::MAX,
        patch: u8::MAX,
    },
    build_id: u32::MAX,
    device_id: u32::MAX,
    device_kind: DeviceKind::Virtual,
    control_period_us: u32::MAX,
    telemetry_rate_hz: u16::MAX,
    mode_request: ModeRequest::Auto,
    controller: WORST_CONTROLLER,
    slot_pitch_um: u32::MAX,
    watchdog_ms: u16::MAX,
};

/// Cruising fast between slots a few minutes after boot.
pub const TYPICAL_TELEMETRY: Telemetry = Telemetry {
    tick: 45_000,
    position_um: 95_000,
    speed_um_s: 798_500,
    speed_setpoint_um_s: 800_000,
    current_ma: 310,
    voltage_mv: 9_800,
    duty_permille: 700,
    mode: Mode::Fast,
    controller: ControllerKind::PiAntiWindup,
    state: SledgeState::Cruising,
    target_slot: 4,
    flags: Flags(Flags::HOMED | Flags::MODE_AUTO),
};

/// Every field at the value with the longest postcard encoding.
pub const WORST_TELEMETRY: Telemetry = Telemetry {
    tick: u32::MAX,
    position_um: i32::MIN,
    speed_um_s: i32::MIN,
    speed_setpoint_um_s: i32::MIN,
    current_ma: i16::MIN,
    voltage_mv: i16::MIN,
    duty_permille: i16::MIN,
    mode: Mode::Fast,
    controller: ControllerKind::StateFeedback,
    state: SledgeState::Fault,
    target_slot: u8::MAX,
    flags: Flags(u8::MAX),
};

/// Typical device→host messages, one per variant and per event kind.
pub fn device_typical() -> [(&'static str, DeviceMessage); 16] {
    use DeviceMessage as D;
    let ev = |tick, kind| D::Event(Event { tick, kind });
    [
        ("hello", D::Hello(TYPICAL_HELLO)),
        ("telemetry", D::Telemetry(TYPICAL_TELEMETRY)),
        ("event-homed", ev(300, EventKind::Homed)),
        (
            "event-move-started",
            ev(
                1_000,
                EventKind::MoveStarted {
                    from_slot: 1,
                    to_slot: 6,
                    mode: Mode::Fast,
                },
            ),
        ),
        (
            "event-move-finished",
            ev(
                1_250,
                EventKind::MoveFinished {
                    slot: 6,
                    travel_time_ms: 1_000,
                    arrival_speed_um_s: 4_000,
                },
            ),
        ),
        (
            "event-clamp-engaged",
            ev(1_300, EventKind::ClampEngaged { speed_um_s: 0 }),
        ),
        (
            "event-clamp-refused",
            ev(
                1_310,
                EventKind::ClampRefused {
                    speed_um_s: 350_000,
                },
            ),
        ),
        ("event-clamp-released", ev(1_400, EventKind::ClampReleased)),
        ("event-glass-opened", ev(1_500, EventKind::GlassOpened)),
        ("event-glass-closed", ev(1_600, EventKind::GlassClosed)),
        (
            "event-mode-changed",
            ev(1_501, EventKind::ModeChanged { mode: Mode::Slow }),
        ),
        (
            "event-fault",
            ev(
                2_000,
                EventKind::Fault {
                    kind: FaultKind::Stall,
                },
            ),
        ),
        ("event-fault-cleared", ev(2_100, EventKind::FaultCleared)),
        ("ack", D::Ack(Ack { seq: 17 })),
        (
            "nack",
            D::Nack(Nack {
                seq: 18,
                reason: NackReason::SlotOutOfRange { slot: 7 },
            }),
        ),
        (
            "burst",
            D::Burst(Burst {
                tick: 2_500,
                voltage_mv: 14_000,
                first_sample_ns: -25_000,
                interval_ns: 50_000,
                first_index: 8,
                current_ma: [0, 73, 144, 211, 275, 336, 394, 449],
            }),
        ),
    ]
}

/// Longest encoding of each device→host variant.
pub fn device_worst() -> [(&'static str, DeviceMessage); 6] {
    use DeviceMessage as D;
    [
        ("hello", D::Hello(WORST_HELLO)),
        ("telemetry", D::Telemetry(WORST_TELEMETRY)),
        (
            "event",
            D::Event(Event {
                tick: u32::MAX,
                kind: EventKind::MoveFinished {
                    slot: u8::MAX,
                    travel_time_ms: u32::MAX,
                    arrival_speed_um_s: i32::MIN,
                },
            }),
        ),
        ("ack", D::Ack(Ack { seq: u16::MAX })),
        (
            "nack",
            D::Nack(Nack {
                seq: u16::MAX,
                reason: NackReason::SpeedTooHigh {
                    speed_um_s: i32::MIN,
                },
            }),
        ),
        (
            "burst",
            D::Burst(Burst {
                tick: u32::MAX,
                voltage_mv: i16::MIN,
                first_sample_ns: i32::MIN,
                interval_ns: u32::MAX,
                first_index: u8::MAX,
                current_ma: [i16::MIN; BURST_CHUNK as usize],
            }),
        ),
    ]
}

/// Typical host→device messages, one per command and simulation variant.
pub fn host_typical() -> [(&'static str, HostMessage); 20] {
    use HostMessage as H;
    [
        ("ping", H::Command(Command::Ping { nonce: 0xC0FFEE })),
        ("get-info", H::Command(Command::GetInfo)),
        ("set-mode", H::Command(Command::SetMode(ModeRequest::Fast))),
        ("move-to", H::Command(Command::MoveTo { slot: 3 })),
        ("stop", H::Command(Command::Stop)),
        ("emergency-stop", H::Command(Command::EmergencyStop)),
        (
            "select-controller",
            H::Command(Command::SelectController(ControllerConfig::Pid {
                kp_uv_per_mm_s: 15_000,
                ti_us: 60_000,
                td_us: 2_000,
            })),
        ),
        (
            "set-telemetry-rate",
            H::Command(Command::SetTelemetryRate { rate_hz: 50 }),
        ),
        (
            "set-watchdog",
            H::Command(Command::SetWatchdog { timeout_ms: 500 }),
        ),
        ("clamp", H::Command(Command::Clamp)),
        ("release", H::Command(Command::Release)),
        ("reset", H::Command(Command::Reset)),
        ("sim-set-glass", H::Sim(SimCommand::SetGlass { open: true })),
        (
            "sim-added-mass",
            H::Sim(SimCommand::SetAddedMass { mass_g: 50 }),
        ),
        (
            "sim-layout-angle",
            H::Sim(SimCommand::SetLayoutAngle { angle_mdeg: 90_000 }),
        ),
        (
            "sim-inject-fault",
            H::Sim(SimCommand::InjectFault(SimFault::FrictionPatch {
                from_um: 50_000,
                to_um: 60_000,
                extra_mn: 200,
            })),
        ),
        ("sim-clear-faults", H::Sim(SimCommand::ClearSimFaults)),
        (
            "set-stop-rule",
            H::Command(Command::SetStopRule(StopRule {
                fast_approach_mm_s: 130,
                fast_decel_mm_s2: 4_100,
            })),
        ),
        (
            "capture-burst",
            H::Command(Command::CaptureBurst { voltage_mv: 14_000 }),
        ),
        ("coast", H::Command(Command::Coast)),
    ]
}

/// Longest encoding of each host→device variant.
pub fn host_worst() -> [(&'static str, HostMessage); 2] {
    [
        (
            "command",
            HostMessage::Command(Command::SelectController(WORST_CONTROLLER)),
        ),
        (
            "sim",
            HostMessage::Sim(SimCommand::InjectFault(SimFault::FrictionPatch {
                from_um: i32::MIN,
                to_um: i32::MIN,
                extra_mn: u16::MAX,
            })),
        ),
    ]
}
