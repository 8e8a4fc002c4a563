//! Shared by the integration tests: proptest strategies for every message
//! type, and a guard that stops compiling when a variant is added without a
//! strategy for it.
#![allow(dead_code)]

use proptest::prelude::*;
use sledge_protocol::*;

pub fn mode() -> impl Strategy<Value = Mode> {
    prop_oneof![Just(Mode::Slow), Just(Mode::Fast)]
}

pub fn mode_request() -> impl Strategy<Value = ModeRequest> {
    prop_oneof![
        Just(ModeRequest::Slow),
        Just(ModeRequest::Fast),
        Just(ModeRequest::Auto)
    ]
}

pub fn controller_kind() -> impl Strategy<Value = ControllerKind> {
    prop_oneof![
        Just(ControllerKind::OpenLoop),
        Just(ControllerKind::Pid),
        Just(ControllerKind::PiAntiWindup),
        Just(ControllerKind::StateFeedback)
    ]
}

pub fn controller_config() -> impl Strategy<Value = ControllerConfig> {
    prop_oneof![
        any::<i16>().prop_map(|voltage_mv| ControllerConfig::OpenLoop { voltage_mv }),
        (any::<i32>(), any::<u32>(), any::<u32>()).prop_map(|(kp_uv_per_mm_s, ti_us, td_us)| {
            ControllerConfig::Pid {
                kp_uv_per_mm_s,
                ti_us,
                td_us,
            }
        }),
        (any::<i32>(), any::<u32>(), any::<u32>()).prop_map(|(kp_uv_per_mm_s, ti_us, ka_ppm)| {
            ControllerConfig::PiAntiWindup {
                kp_uv_per_mm_s,
                ti_us,
                ka_ppm,
            }
        }),
        any::<[i32; 5]>().prop_map(|k| ControllerConfig::StateFeedback {
            k_current_mv_per_a: k[0],
            k_speed_uv_per_mm_s: k[1],
            k_integral_uv_per_mm: k[2],
            l_current_ua_per_mm_s: k[3],
            l_speed_ppm: k[4],
        }),
    ]
}

pub fn sledge_state() -> impl Strategy<Value = SledgeState> {
    use SledgeState::*;
    prop_oneof![
        Just(Homing),
        Just(Idle),
        Just(Accelerating),
        Just(Cruising),
        Just(Decelerating),
        Just(Approaching),
        Just(Arrived),
        Just(Clamped),
        Just(Fault)
    ]
}

pub fn fault_kind() -> impl Strategy<Value = FaultKind> {
    use FaultKind::*;
    prop_oneof![
        Just(Stall),
        Just(OverCurrent),
        Just(Watchdog),
        Just(EmergencyStop),
        Just(Encoder),
        Just(ClockFallback),
        Just(OutOfTrack)
    ]
}

pub fn device_kind() -> impl Strategy<Value = DeviceKind> {
    prop_oneof![
        Just(DeviceKind::Board),
        Just(DeviceKind::Virtual),
        Just(DeviceKind::EmulatedBoard)
    ]
}

pub fn hello() -> impl Strategy<Value = Hello> {
    (
        (any::<u8>(), any::<u32>(), any::<[u8; 3]>(), any::<u32>()),
        (any::<u32>(), device_kind(), any::<u32>(), any::<u16>()),
        (
            mode_request(),
            controller_config(),
            any::<u32>(),
            any::<u16>(),
        ),
    )
        .prop_map(
            |(
                (protocol_version, schema_fingerprint, v, build_id),
                (device_id, device_kind, control_period_us, telemetry_rate_hz),
                (mode_request, controller, slot_pitch_um, watchdog_ms),
            )| Hello {
                protocol_version,
                schema_fingerprint,
                firmware_version: FirmwareVersion {
                    major: v[0],
                    minor: v[1],
                    patch: v[2],
                },
                build_id,
                device_id,
                device_kind,
                control_period_us,
                telemetry_rate_hz,
                mode_request,
                controller,
                slot_pitch_um,
                watchdog_ms,
            },
        )
}

pub fn telemetry() -> impl Strategy<Value = Telemetry> {
    (
        (any::<u32>(), any::<i32>(), any::<i32>(), any::<i32>()),
        (any::<i16>(), any::<i16>(), any::<i16>()),
        (
            mode(),
            controller_kind(),
            sledge_state(),
            any::<u8>(),
            any::<u8>(),
        ),
    )
        .prop_map(
            |(
                (tick, position_um, speed_um_s, speed_setpoint_um_s),
                (current_ma, voltage_mv, duty_permille),
                (mode, controller, state, target_slot, flags),
            )| Telemetry {
                tick,
                position_um,
                speed_um_s,
                speed_setpoint_um_s,
                current_ma,
                voltage_mv,
                duty_permille,
                mode,
                controller,
                state,
                target_slot,
                flags: Flags(flags),
            },
        )
}

pub fn event_kind() -> impl Strategy<Value = EventKind> {
    use EventKind::*;
    prop_oneof![
        Just(Homed),
        (any::<u8>(), any::<u8>(), mode()).prop_map(|(from_slot, to_slot, mode)| MoveStarted {
            from_slot,
            to_slot,
            mode
        }),
        (any::<u8>(), any::<u32>(), any::<i32>()).prop_map(
            |(slot, travel_time_ms, arrival_speed_um_s)| MoveFinished {
                slot,
                travel_time_ms,
                arrival_speed_um_s
            }
        ),
        any::<i32>().prop_map(|speed_um_s| ClampEngaged { speed_um_s }),
        any::<i32>().prop_map(|speed_um_s| ClampRefused { speed_um_s }),
        Just(ClampReleased),
        Just(GlassOpened),
        Just(GlassClosed),
        mode().prop_map(|mode| ModeChanged { mode }),
        fault_kind().prop_map(|kind| Fault { kind }),
        Just(FaultCleared),
    ]
}

pub fn event() -> impl Strategy<Value = Event> {
    (any::<u32>(), event_kind()).prop_map(|(tick, kind)| Event { tick, kind })
}

pub fn nack_reason() -> impl Strategy<Value = NackReason> {
    use NackReason::*;
    prop_oneof![
        Just(Malformed),
        Just(UnknownKind),
        any::<u8>().prop_map(|slot| SlotOutOfRange { slot }),
        Just(GainsOutOfRange),
        Just(Clamped),
        Just(Moving),
        fault_kind().prop_map(|kind| Faulted { kind }),
        any::<i32>().prop_map(|speed_um_s| SpeedTooHigh { speed_um_s }),
        any::<u16>().prop_map(|rate_hz| InvalidRate { rate_hz }),
        Just(NotSupported),
        Just(NotHomed),
    ]
}

pub fn command() -> impl Strategy<Value = Command> {
    use Command::*;
    prop_oneof![
        any::<u32>().prop_map(|nonce| Ping { nonce }),
        Just(GetInfo),
        mode_request().prop_map(SetMode),
        any::<u8>().prop_map(|slot| MoveTo { slot }),
        Just(Stop),
        Just(EmergencyStop),
        controller_config().prop_map(SelectController),
        any::<u16>().prop_map(|rate_hz| SetTelemetryRate { rate_hz }),
        any::<u16>().prop_map(|timeout_ms| SetWatchdog { timeout_ms }),
        Just(Clamp),
        Just(Release),
        Just(Reset),
        (any::<u16>(), any::<u16>()).prop_map(|(fast_approach_mm_s, fast_decel_mm_s2)| {
            SetStopRule(StopRule {
                fast_approach_mm_s,
                fast_decel_mm_s2,
            })
        }),
        any::<i16>().prop_map(|voltage_mv| CaptureBurst { voltage_mv }),
        Just(Coast),
    ]
}

pub fn sim_fault() -> impl Strategy<Value = SimFault> {
    prop_oneof![
        Just(SimFault::Jam),
        Just(SimFault::CurrentSensorHigh),
        Just(SimFault::EncoderDead),
        (any::<i32>(), any::<i32>(), any::<u16>()).prop_map(|(from_um, to_um, extra_mn)| {
            SimFault::FrictionPatch {
                from_um,
                to_um,
                extra_mn,
            }
        }),
    ]
}

pub fn sim_command() -> impl Strategy<Value = SimCommand> {
    use SimCommand::*;
    prop_oneof![
        any::<bool>().prop_map(|open| SetGlass { open }),
        any::<u16>().prop_map(|mass_g| SetAddedMass { mass_g }),
        any::<i32>().prop_map(|angle_mdeg| SetLayoutAngle { angle_mdeg }),
        sim_fault().prop_map(InjectFault),
        Just(ClearSimFaults),
        any::<bool>().prop_map(|on| SetTruth { on }),
    ]
}

pub fn plant_truth() -> impl Strategy<Value = PlantTruth> {
    (
        any::<u32>(),
        any::<i32>(),
        any::<i32>(),
        any::<i16>(),
        any::<bool>(),
    )
        .prop_map(
            |(tick, position_um, speed_um_s, current_ma, end_stop)| PlantTruth {
                tick,
                position_um,
                speed_um_s,
                current_ma,
                end_stop,
            },
        )
}

pub fn burst() -> impl Strategy<Value = Burst> {
    (
        any::<u32>(),
        any::<i16>(),
        any::<i32>(),
        any::<u32>(),
        any::<u8>(),
        any::<[i16; BURST_CHUNK as usize]>(),
    )
        .prop_map(
            |(tick, voltage_mv, first_sample_ns, interval_ns, first_index, current_ma)| Burst {
                tick,
                voltage_mv,
                first_sample_ns,
                interval_ns,
                first_index,
                current_ma,
            },
        )
}

pub fn device_message() -> impl Strategy<Value = DeviceMessage> {
    prop_oneof![
        hello().prop_map(DeviceMessage::Hello),
        telemetry().prop_map(DeviceMessage::Telemetry),
        event().prop_map(DeviceMessage::Event),
        any::<u16>().prop_map(|seq| DeviceMessage::Ack(Ack { seq })),
        (any::<u16>(), nack_reason())
            .prop_map(|(seq, reason)| DeviceMessage::Nack(Nack { seq, reason })),
        plant_truth().prop_map(DeviceMessage::Truth),
        burst().prop_map(DeviceMessage::Burst),
    ]
}

pub fn host_message() -> impl Strategy<Value = HostMessage> {
    prop_oneof![
        command().prop_map(HostMessage::Command),
        sim_command().prop_map(HostMessage::Sim),
    ]
}

/// Never called: its exhaustive matches fail to compile when a variant is
/// added, pointing here to extend the strategies above.
pub fn strategies_cover_every_variant(
    d: DeviceMessage,
    h: HostMessage,
    e: EventKind,
    n: NackReason,
    c: ControllerConfig,
    f: SimFault,
) -> usize {
    let a = match d {
        DeviceMessage::Hello(_)
        | DeviceMessage::Telemetry(_)
        | DeviceMessage::Event(_)
        | DeviceMessage::Ack(_)
        | DeviceMessage::Nack(_)
        | DeviceMessage::Truth(_)
        | DeviceMessage::Burst(_) => 0,
    };
    let b = match h {
        HostMessage::Command(cmd) => match cmd {
            Command::Ping { .. }
            | Command::GetInfo
            | Command::SetMode(_)
            | Command::MoveTo { .. }
            | Command::Stop
            | Command::EmergencyStop
            | Command::SelectController(_)
            | Command::SetTelemetryRate { .. }
            | Command::SetWatchdog { .. }
            | Command::Clamp
            | Command::Release
            | Command::Reset
            | Command::SetStopRule(_)
            | Command::CaptureBurst { .. }
            | Command::Coast => 1,
        },
        HostMessage::Sim(sim) => match sim {
            SimCommand::SetGlass { .. }
            | SimCommand::SetAddedMass { .. }
            | SimCommand::SetLayoutAngle { .. }
            | SimCommand::InjectFault(_)
            | SimCommand::ClearSimFaults
            | SimCommand::SetTruth { .. } => 2,
        },
    };
    let e = match e {
        EventKind::Homed
        | EventKind::MoveStarted { .. }
        | EventKind::MoveFinished { .. }
        | EventKind::ClampEngaged { .. }
        | EventKind::ClampRefused { .. }
        | EventKind::ClampReleased
        | EventKind::GlassOpened
        | EventKind::GlassClosed
        | EventKind::ModeChanged { .. }
        | EventKind::Fault { .. }
        | EventKind::FaultCleared => 3,
    };
    let n = match n {
        NackReason::Malformed
        | NackReason::UnknownKind
        | NackReason::SlotOutOfRange { .. }
        | NackReason::GainsOutOfRange
        | NackReason::Clamped
        | NackReason::Moving
        | NackReason::Faulted { .. }
        | NackReason::SpeedTooHigh { .. }
        | NackReason::InvalidRate { .. }
        | NackReason::NotSupported
        | NackReason::NotHomed => 4,
    };
    let c = match c {
        ControllerConfig::OpenLoop { .. }
        | ControllerConfig::Pid { .. }
        | ControllerConfig::PiAntiWindup { .. }
        | ControllerConfig::StateFeedback { .. } => 5,
    };
    let f = match f {
        SimFault::Jam
        | SimFault::CurrentSensorHigh
        | SimFault::EncoderDead
        | SimFault::FrictionPatch { .. } => 6,
    };
    a + b + e + n + c + f
}

/// Whole wire frame of `msg` as a Vec.
pub fn wire<M: Message>(seq: u16, msg: &M) -> Vec<u8> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(seq, msg, &mut buf).expect("every message fits MAX_FRAME_LEN");
    buf[..n].to_vec()
}

/// As above, for the field-less enums.
pub fn unit_strategies_cover_every_variant(
    m: Mode,
    r: ModeRequest,
    k: ControllerKind,
    s: SledgeState,
    f: FaultKind,
    d: DeviceKind,
) -> usize {
    let m = match m {
        Mode::Slow | Mode::Fast => 0,
    };
    let r = match r {
        ModeRequest::Slow | ModeRequest::Fast | ModeRequest::Auto => 1,
    };
    let k = match k {
        ControllerKind::OpenLoop
        | ControllerKind::Pid
        | ControllerKind::PiAntiWindup
        | ControllerKind::StateFeedback => 2,
    };
    let s = match s {
        SledgeState::Homing
        | SledgeState::Idle
        | SledgeState::Accelerating
        | SledgeState::Cruising
        | SledgeState::Decelerating
        | SledgeState::Approaching
        | SledgeState::Arrived
        | SledgeState::Clamped
        | SledgeState::Fault => 3,
    };
    let f = match f {
        FaultKind::Stall
        | FaultKind::OverCurrent
        | FaultKind::Watchdog
        | FaultKind::EmergencyStop
        | FaultKind::Encoder
        | FaultKind::ClockFallback
        | FaultKind::OutOfTrack => 4,
    };
    let d = match d {
        DeviceKind::Board | DeviceKind::Virtual | DeviceKind::EmulatedBoard => 5,
    };
    m + r + k + s + f + d
}
