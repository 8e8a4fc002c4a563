//! Device behaviour: protocol, commands, safety rules, state machine.

extern crate std;
use std::vec::Vec;

use super::outbox::TELEMETRY_QUEUE;
use super::*;
use crate::burst::BurstSource;
use crate::io::SensorInputs;
use sledge_protocol::{decode, encode, MAX_FRAME_LEN};
use sledge_protocol::{
    Ack, Burst, Command, DeviceMessage, Event, EventKind, HostMessage, Nack, NackReason,
    PROTOCOL_VERSION, SCHEMA_FINGERPRINT,
};
use sledge_protocol::{ControllerKind, StopRule};

const ID: Identity = Identity {
    device_id: 0x5EED,
    device_kind: DeviceKind::Board,
    build_id: 0xABCD_1234,
    firmware_version: FirmwareVersion {
        major: 0,
        minor: 1,
        patch: 0,
    },
};

/// Point-mass sledge on the linear model with Coulomb friction and
/// stiction, sampled like the board does (1 µs capture of encoder edges).
struct TestPlant {
    x_m: f64,
    v_m_s: f64,
    t_us: u64,
    last_edge_us: u64,
    edge_interval_us: u64,
    count: i32,
    jammed: bool,
    current_ma: i16,
    glass_open: bool,
}

impl TestPlant {
    fn new() -> Self {
        TestPlant {
            x_m: 0.0,
            v_m_s: 0.0,
            t_us: 0,
            last_edge_us: 0,
            edge_interval_us: u16::MAX as u64,
            count: 0,
            jammed: false,
            current_ma: 0,
            glass_open: false,
        }
    }

    fn sample(&self) -> SensorInputs {
        SensorInputs {
            encoder_count: self.count,
            edge_interval_us: self.edge_interval_us.min(u16::MAX as u64) as u16,
            since_edge_us: (self.t_us - self.last_edge_us).min(u16::MAX as u64) as u16,
            current_ma: self.current_ma,
            glass_open: self.glass_open,
        }
    }

    fn advance(&mut self, out: &ActuatorOutputs) {
        let u = out.pwm_counts as f64 / PWM_PERIOD_COUNTS as f64 * model::SUPPLY_V;
        let kf = model::linear::force_per_volt_n();
        let drag = model::linear::drag_n_per_m_s();
        let mpc = model::metres_per_count();
        for _ in 0..40 {
            self.t_us += 100;
            if self.jammed || out.clamps_engaged {
                self.v_m_s = 0.0;
                continue;
            }
            let drive = kf * u - if out.brake { drag * self.v_m_s } else { 0.0 };
            if self.v_m_s == 0.0 && drive.abs() <= model::F_STATIC_N {
                continue;
            }
            let f = drive - model::F_COULOMB_N * self.v_m_s.signum() - drag * self.v_m_s;
            let v_new = self.v_m_s + f / model::M_TOTAL_KG * 1e-4;
            self.v_m_s = if self.v_m_s != 0.0 && v_new.signum() != self.v_m_s.signum() {
                0.0
            } else if self.v_m_s == 0.0 {
                f.signum() * (f.abs() / model::M_TOTAL_KG * 1e-4)
            } else {
                v_new
            };
            self.x_m += self.v_m_s * 1e-4;
            let c = (self.x_m / mpc).floor() as i32;
            if c != self.count {
                self.count = c;
                self.edge_interval_us = self.t_us - self.last_edge_us;
                self.last_edge_us = self.t_us;
            }
        }
        self.current_ma = ((u - model::K_E_V_S_PER_RAD * self.v_m_s / model::R_M_M)
            / model::R_A_OHM
            * 1000.0) as i16;
    }
}

struct Rig {
    dev: Device,
    plant: TestPlant,
    seq: u16,
    rx: Vec<sledge_protocol::Frame<DeviceMessage>>,
}

impl Rig {
    fn new(kind: DeviceKind) -> Self {
        let cfg = DeviceConfig {
            homing: HomingMode::AssumeSlot1,
            ..DeviceConfig::default()
        };
        let mut r = Rig {
            dev: Device::with_config(
                Identity {
                    device_kind: kind,
                    ..ID
                },
                cfg,
            ),
            plant: TestPlant::new(),
            seq: 100,
            rx: Vec::new(),
        };
        r.step(1);
        r.drain();
        r
    }

    fn send_raw(&mut self, seq: u16, msg: HostMessage) {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(seq, &msg, &mut buf).expect("encode");
        self.dev.receive(&buf[..n]);
    }

    fn cmd(&mut self, c: Command) -> u16 {
        self.seq = self.seq.wrapping_add(1);
        self.send_raw(self.seq, HostMessage::Command(c));
        self.seq
    }

    fn step(&mut self, ticks: u32) {
        for _ in 0..ticks {
            let s = self.plant.sample();
            let out = self.dev.tick(&s);
            self.plant.advance(&out);
        }
    }

    fn drain(&mut self) -> Vec<DeviceMessage> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let mut got = Vec::new();
        while let Some(n) = self.dev.poll_transmit(&mut buf) {
            if buf[..n] == [0] {
                // The boot delimiter: an empty frame, no message.
                continue;
            }
            let f = decode::<DeviceMessage>(&buf[..n]).expect("device frames decode");
            got.push(f.message);
            self.rx.push(f);
        }
        got
    }

    /// Non-telemetry messages since the last drain.
    fn control(&mut self) -> Vec<DeviceMessage> {
        self.drain()
            .into_iter()
            .filter(|m| !matches!(m, DeviceMessage::Telemetry(_)))
            .collect()
    }

    fn events(&mut self) -> Vec<EventKind> {
        self.control()
            .into_iter()
            .filter_map(|m| match m {
                DeviceMessage::Event(e) => Some(e.kind),
                _ => None,
            })
            .collect()
    }
}

fn ack(seq: u16) -> DeviceMessage {
    DeviceMessage::Ack(Ack { seq })
}
fn nack(seq: u16, reason: NackReason) -> DeviceMessage {
    DeviceMessage::Nack(Nack { seq, reason })
}

#[test]
fn hello_at_boot_then_telemetry_with_increasing_seq() {
    let mut dev = Device::new(ID);
    let mut buf = [0u8; MAX_FRAME_LEN];
    assert_eq!(dev.poll_transmit(&mut buf), Some(1), "boot delimiter first");
    assert_eq!(buf[0], 0);
    let n = dev.poll_transmit(&mut buf).expect("hello queued at boot");
    let f = decode::<DeviceMessage>(&buf[..n]).unwrap();
    assert_eq!(f.header.seq, 0);
    let DeviceMessage::Hello(h) = f.message else {
        panic!("{:?}", f.message)
    };
    assert_eq!(h.device_id, 0x5EED);
    assert_eq!(h.build_id, 0xABCD_1234);
    assert_eq!(h.schema_fingerprint, SCHEMA_FINGERPRINT);
    assert_eq!(h.control_period_us, 4_000);
    assert_eq!(h.telemetry_rate_hz, 250);
    assert_eq!(h.slot_pitch_um, 100_000);
    assert_eq!(dev.poll_transmit(&mut buf), None);
    for k in 1..=3u16 {
        dev.tick(&SensorInputs::default());
        let n = dev.poll_transmit(&mut buf).unwrap();
        let f = decode::<DeviceMessage>(&buf[..n]).unwrap();
        assert_eq!(f.header.seq, k);
        assert!(matches!(f.message, DeviceMessage::Telemetry(_)));
    }
}

#[test]
fn get_info_answers_ack_then_hello() {
    let mut r = Rig::new(DeviceKind::Board);
    let s = r.cmd(Command::GetInfo);
    let got = r.control();
    assert_eq!(got[0], ack(s));
    assert!(matches!(got[1], DeviceMessage::Hello(_)));
    assert_eq!(got.len(), 2);
}

#[test]
fn assume_slot1_homing_reports_homed_and_idle() {
    let mut dev = Device::with_config(
        ID,
        DeviceConfig {
            homing: HomingMode::AssumeSlot1,
            ..Default::default()
        },
    );
    assert_eq!(dev.state(), SledgeState::Homing);
    dev.tick(&SensorInputs::default());
    assert_eq!(dev.state(), SledgeState::Idle);
    assert!(dev.is_homed());
    assert_eq!(dev.slot_held(), 1);
}

/// End-stop homing without the load probe (the host set the load): the
/// seek for the stop alone.
fn seek_only() -> Device {
    Device::with_config(
        ID,
        DeviceConfig {
            load: Some(LoadEstimate::NOMINAL),
            ..DeviceConfig::default()
        },
    )
}

#[test]
fn end_stop_homing_drives_towards_slot1_and_references_at_the_stop() {
    let mut dev = seek_only();
    // The sledge starts 30 mm from the stop at slot 1 (count 1000 here).
    let mut count = 1_500i32;
    let stop = 1_000;
    let mut since = 0u16;
    let mut saw_negative_drive = false;
    for _ in 0..2_000 {
        let out = dev.tick(&SensorInputs {
            encoder_count: count,
            edge_interval_us: 500,
            since_edge_us: since,
            ..Default::default()
        });
        if dev.state() != SledgeState::Homing {
            break;
        }
        assert!(out.pwm_counts <= 0, "homing drives towards slot 1");
        assert!(out.pwm_counts.unsigned_abs() as i32 <= 400 * 9 / 14 + 1);
        if out.pwm_counts < 0 && count > stop {
            saw_negative_drive = true;
            count -= 5; // moves ~70 mm/s
            since = 100;
        } else {
            since = since.saturating_add(4_000);
        }
    }
    assert!(saw_negative_drive);
    assert_eq!(dev.state(), SledgeState::Idle);
    assert!(dev.is_homed());
    // The stop is END_STOP_OVERTRAVEL_M before slot 1.
    dev.tick(&SensorInputs {
        encoder_count: stop,
        since_edge_us: u16::MAX,
        ..Default::default()
    });
    let expect_um = -(model::END_STOP_OVERTRAVEL_M * 1e6) as i32;
    assert!(
        (dev.position_um() - expect_um).abs() < 60,
        "{}",
        dev.position_um()
    );
}

/// Homes a sledge that starts 30 mm from the stop and moves only when the
/// drive exceeds `break_away_counts` of PWM (static friction plus gravity
/// with slot 1 up); returns where it homed, the ticks it took and the
/// strongest drive.
fn home_against_stiction(break_away_counts: u16) -> (i32, u32, u16) {
    let mut dev = seek_only();
    let (mut count, stop) = (1_500i32, 1_000);
    let (mut since, mut ticks, mut strongest, mut moving) = (0u16, 0u32, 0u16, false);
    while dev.state() == SledgeState::Homing && ticks < 5_000 {
        let out = dev.tick(&SensorInputs {
            encoder_count: count,
            edge_interval_us: 500,
            since_edge_us: since,
            ..Default::default()
        });
        ticks += 1;
        assert!(out.pwm_counts <= 0, "homing drives towards slot 1");
        strongest = strongest.max(out.pwm_counts.unsigned_abs());
        moving |= out.pwm_counts.unsigned_abs() > break_away_counts;
        if moving && out.pwm_counts < 0 && count > stop {
            count -= 5;
            since = 100;
        } else {
            since = since.saturating_add(4_000);
        }
    }
    assert!(dev.is_homed(), "{:?}", dev.state());
    dev.tick(&SensorInputs {
        encoder_count: count,
        since_edge_us: u16::MAX,
        ..Default::default()
    });
    (count, ticks, strongest)
}

#[test]
fn homing_held_by_stiction_pushes_harder_before_it_calls_the_spot_the_stop() {
    let pwm_9v = 400 * 9 / 14 + 1;
    // Breaks away at 9 V: the stop is found without ever exceeding 9 V.
    let (at, easy_ticks, strongest) = home_against_stiction(pwm_9v - 20);
    assert_eq!(at, 1_000);
    assert!(strongest <= pwm_9v, "{strongest}");
    // Held at 9 V (slot 1 up): not the stop; the full supply moves it.
    let (at, ticks, strongest) = home_against_stiction(pwm_9v + 20);
    assert_eq!(at, 1_000, "homed where stiction held it, not at the stop");
    assert!(strongest > pwm_9v + 20, "{strongest}");
    // The stop confirmed once: the escalation costs one standstill window.
    assert!(
        ticks <= easy_ticks + u32::from(HOMING_STILL_TICKS) + 2,
        "{ticks} vs {easy_ticks}"
    );
    // Held even at the full supply: the sledge is at the stop already.
    let (at, ticks, strongest) = home_against_stiction(u16::MAX);
    assert_eq!(at, 1_500);
    assert_eq!(ticks, 2 * u32::from(HOMING_STILL_TICKS));
    assert!(strongest > pwm_9v, "{strongest}");
}

#[test]
fn move_to_invalid_slot_or_before_homing_is_refused_with_state_unchanged() {
    let mut dev = Device::new(ID); // end-stop homing, still Homing
    let mut buf = [0u8; MAX_FRAME_LEN];
    while dev.poll_transmit(&mut buf).is_some() {}
    let n = encode(
        7,
        &HostMessage::Command(Command::MoveTo { slot: 3 }),
        &mut buf,
    )
    .unwrap();
    dev.receive(&buf[..n]);
    let n = dev.poll_transmit(&mut buf).unwrap();
    assert_eq!(
        decode::<DeviceMessage>(&buf[..n]).unwrap().message,
        nack(7, NackReason::NotHomed)
    );
    let mut r = Rig::new(DeviceKind::Board);
    for slot in [0u8, 7, 255] {
        let s = r.cmd(Command::MoveTo { slot });
        assert_eq!(r.control(), [nack(s, NackReason::SlotOutOfRange { slot })]);
        assert_eq!(r.dev.state(), SledgeState::Idle);
    }
}

#[test]
fn duplicate_command_is_answered_again_but_not_executed_again() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.control();
    let s = r.cmd(Command::MoveTo { slot: 2 });
    let first = r.control();
    assert_eq!(first[0], ack(s));
    assert!(matches!(
        first[1],
        DeviceMessage::Event(Event {
            kind: EventKind::MoveStarted { .. },
            ..
        })
    ));
    r.step(3);
    r.send_raw(s, HostMessage::Command(Command::MoveTo { slot: 2 }));
    // Same answer, no second MoveStarted (a fresh MoveTo now would be Nack Moving).
    assert_eq!(r.control(), [ack(s)]);
    assert_eq!(r.dev.link_stats().duplicates, 1);
    let s2 = r.cmd(Command::MoveTo { slot: 3 });
    assert_eq!(r.control(), [nack(s2, NackReason::Moving)]);
}

#[test]
fn full_move_reports_started_and_finished_with_travel_time() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 6 });
    r.control();
    let mut finished = None;
    for _ in 0..500 {
        r.step(1);
        for e in r.events() {
            if let EventKind::MoveFinished { .. } = e {
                finished = Some(e);
            }
        }
        if finished.is_some() {
            break;
        }
    }
    let Some(EventKind::MoveFinished {
        slot,
        travel_time_ms,
        arrival_speed_um_s,
    }) = finished
    else {
        panic!("no MoveFinished; state {:?}", r.dev.state());
    };
    assert_eq!(slot, 6);
    assert!(travel_time_ms < 800, "{travel_time_ms} ms");
    assert!(arrival_speed_um_s.abs() < 300_000, "{arrival_speed_um_s}");
    assert_eq!(r.dev.state(), SledgeState::Arrived);
    assert_eq!(r.dev.slot_held(), 6);
    // and back, in slow mode
    r.cmd(Command::SetMode(ModeRequest::Slow));
    let s = r.cmd(Command::MoveTo { slot: 1 });
    let c = r.control();
    assert!(c.contains(&ack(s)));
    r.step(1_100);
    assert_eq!(r.dev.state(), SledgeState::Arrived);
    assert_eq!(r.dev.slot_held(), 1);
    assert!(r.dev.position_um().abs() < 3_000, "{}", r.dev.position_um());
}

/// Steps until `MoveFinished`; returns the position (µm) and state then.
fn run_to_finish(r: &mut Rig, max_ticks: u32) -> Option<i32> {
    for _ in 0..max_ticks {
        r.step(1);
        if r.events()
            .iter()
            .any(|e| matches!(e, EventKind::MoveFinished { .. }))
        {
            return Some(r.dev.position_um());
        }
    }
    None
}

#[test]
fn move_finishes_only_once_the_sledge_is_in_the_slot_window() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 2 });
    r.control();
    let slot_um = SLOT_PITCH_UM as i32;
    let mut coasting_seen = false;
    let mut at = None;
    for _ in 0..500 {
        r.step(1);
        // Braked to coast (reference 0) but not yet at the slot: still moving.
        if r.dev.state() == SledgeState::Approaching && r.dev.reference_um_s() == 0 {
            coasting_seen = true;
            assert!(
                r.dev.position_um() < slot_um - 1_000 + 60,
                "{}",
                r.dev.position_um()
            );
        }
        if r.events()
            .iter()
            .any(|e| matches!(e, EventKind::MoveFinished { .. }))
        {
            at = Some(r.dev.position_um());
            break;
        }
    }
    let at = at.expect("no MoveFinished");
    assert!(coasting_seen, "the profile coasts onto the slot");
    assert!(at >= slot_um - 1_000, "finished {} µm short", slot_um - at);
    assert_eq!(r.dev.state(), SledgeState::Arrived);
}

#[test]
fn a_coast_that_stops_short_of_the_slot_approaches_again() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 2 });
    r.control();
    // Wait for the coast.
    for _ in 0..500 {
        r.step(1);
        if r.dev.state() == SledgeState::Approaching && r.dev.reference_um_s() == 0 {
            break;
        }
    }
    assert_eq!(r.dev.reference_um_s(), 0, "never coasted");
    // As if friction had stopped it 3 mm short.
    r.plant.x_m -= 3e-3;
    r.plant.v_m_s = 0.0;
    r.plant.count = (r.plant.x_m / model::metres_per_count()).floor() as i32;
    r.plant.jammed = true;
    r.step(20);
    r.plant.jammed = false;
    let short_um = SLOT_PITCH_UM as i32 - r.dev.position_um();
    assert!(short_um > 1_000, "stopped {short_um} µm short");
    assert!(
        matches!(
            r.dev.state(),
            SledgeState::Accelerating | SledgeState::Decelerating | SledgeState::Approaching
        ),
        "still on the move: {:?}",
        r.dev.state()
    );
    let at = run_to_finish(&mut r, 500).expect("never arrived after stopping short");
    assert!(at >= SLOT_PITCH_UM as i32 - 1_000, "finished at {at}");
    assert_eq!(r.dev.slot_held(), 2);
}

#[test]
fn clamp_refused_at_speed_and_while_moving() {
    let mut r = Rig::new(DeviceKind::Board);
    // Idle, but the sledge is pushed along at ~0.5 m/s.
    let mut count = 0;
    for _ in 0..5 {
        count += 35;
        r.dev.tick(&SensorInputs {
            encoder_count: count,
            since_edge_us: 10,
            ..Default::default()
        });
    }
    r.drain();
    let s = r.cmd(Command::Clamp);
    let got = r.control();
    let NackReason::SpeedTooHigh { speed_um_s } = (match got[0] {
        DeviceMessage::Nack(n) if n.seq == s => n.reason,
        ref m => panic!("{m:?}"),
    }) else {
        panic!("{got:?}")
    };
    assert!(speed_um_s >= 300_000, "{speed_um_s}");
    assert!(matches!(
        got[1],
        DeviceMessage::Event(Event {
            kind: EventKind::ClampRefused { .. },
            ..
        })
    ));
    assert!(
        !r.dev
            .tick(&SensorInputs {
                encoder_count: count + 35,
                since_edge_us: 10,
                ..Default::default()
            })
            .clamps_engaged
    );

    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 4 });
    r.step(5);
    r.control();
    let s = r.cmd(Command::Clamp);
    assert_eq!(r.control(), [nack(s, NackReason::Moving)]);
}

#[test]
fn clamp_at_rest_engages_and_blocks_moves_until_released() {
    let mut r = Rig::new(DeviceKind::Board);
    r.step(3);
    let s = r.cmd(Command::Clamp);
    let got = r.control();
    assert_eq!(got[0], ack(s));
    assert!(matches!(
        got[1],
        DeviceMessage::Event(Event {
            kind: EventKind::ClampEngaged { .. },
            ..
        })
    ));
    assert_eq!(r.dev.state(), SledgeState::Clamped);
    assert!(r.dev.tick(&r.plant.sample()).clamps_engaged);
    let s = r.cmd(Command::MoveTo { slot: 2 });
    assert_eq!(r.control(), [nack(s, NackReason::Clamped)]);
    let s = r.cmd(Command::Release);
    assert_eq!(r.control()[0], ack(s));
    assert!(!r.dev.tick(&r.plant.sample()).clamps_engaged);
    let s = r.cmd(Command::MoveTo { slot: 2 });
    assert_eq!(r.control()[0], ack(s));
}

#[test]
fn glass_opening_during_fast_move_drops_to_slow_at_once() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 6 });
    r.step(75); // 0.3 s: cruising at 0.8 m/s
    assert_eq!(r.dev.state(), SledgeState::Cruising);
    assert!(r.dev.reference_um_s() >= 790_000);
    r.control();
    r.plant.glass_open = true;
    r.step(1);
    let ev = r.events();
    assert!(ev.contains(&EventKind::GlassOpened), "{ev:?}");
    assert!(ev.contains(&EventKind::ModeChanged { mode: Mode::Slow }));
    assert_eq!(r.dev.mode(), Mode::Slow);
    // The reference falls at 8 m/s²: slow cruise within 80 ms (20 ticks).
    r.step(20);
    assert!(
        r.dev.reference_um_s() <= 160_000,
        "{}",
        r.dev.reference_um_s()
    );
    // Explicit Fast with the glass open stays slow.
    r.cmd(Command::SetMode(ModeRequest::Fast));
    r.step(1);
    assert_eq!(r.dev.mode(), Mode::Slow);
    assert!(r.dev.reference_um_s() <= 160_000);
}

#[test]
fn explicit_fast_request_with_glass_open_is_slow() {
    let mut r = Rig::new(DeviceKind::Board);
    r.plant.glass_open = true;
    r.step(1);
    r.cmd(Command::SetMode(ModeRequest::Fast));
    r.step(1);
    assert_eq!(r.dev.mode(), Mode::Slow);
    r.plant.glass_open = false;
    r.step(1);
    assert_eq!(r.dev.mode(), Mode::Fast);
    r.cmd(Command::SetMode(ModeRequest::Slow));
    assert_eq!(r.dev.mode(), Mode::Slow);
}

#[test]
fn stall_stops_the_motor_with_a_fault() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.plant.jammed = true;
    r.cmd(Command::MoveTo { slot: 3 });
    r.control();
    let mut ticks = 0;
    while r.dev.state() != SledgeState::Fault && ticks < 200 {
        r.step(1);
        ticks += 1;
    }
    assert_eq!(r.dev.fault(), Some(FaultKind::Stall));
    // 300 ms of stall plus the time to build up 6 V.
    assert!((75..=90).contains(&ticks), "{ticks}");
    assert!(r.events().contains(&EventKind::Fault {
        kind: FaultKind::Stall
    }));
    let out = r.dev.tick(&r.plant.sample());
    assert_eq!(out.pwm_counts, 0);
    let s = r.cmd(Command::MoveTo { slot: 2 });
    assert_eq!(
        r.control(),
        [nack(
            s,
            NackReason::Faulted {
                kind: FaultKind::Stall
            }
        )]
    );
}

#[test]
fn over_current_faults_after_three_samples_and_reset_clears_it() {
    let mut r = Rig::new(DeviceKind::Board);
    let mut s = r.plant.sample();
    s.current_ma = OVER_CURRENT_MA + 1;
    r.dev.tick(&s);
    r.dev.tick(&s);
    assert_ne!(r.dev.state(), SledgeState::Fault);
    r.dev.tick(&s);
    assert_eq!(r.dev.fault(), Some(FaultKind::OverCurrent));
    assert!(r.events().contains(&EventKind::Fault {
        kind: FaultKind::OverCurrent
    }));
    r.step(3); // telemetry queued before the Reset
    let seq = r.cmd(Command::Reset);
    // The Reset's answer is frame 0 of the restarted sequence.
    r.drain();
    let f = r.rx.iter().find(|f| f.message == ack(seq)).unwrap();
    assert_eq!(f.header.seq, 0);
    assert!(r.rx.iter().any(|f| f.message
        == DeviceMessage::Event(Event {
            tick: r.dev.tick_count(),
            kind: EventKind::FaultCleared
        })));
    assert_eq!(r.dev.fault(), None);
    assert_eq!(r.dev.state(), SledgeState::Homing);
    r.step(1);
    assert_eq!(r.dev.state(), SledgeState::Idle);
}

#[test]
fn watchdog_stops_a_move_without_host_frames_and_pings_keep_it_alive() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 100 });
    r.cmd(Command::SetMode(ModeRequest::Slow));
    r.cmd(Command::MoveTo { slot: 6 });
    for _ in 0..30 {
        r.step(20); // 80 ms
        r.cmd(Command::Ping { nonce: 1 });
    }
    assert!(r.dev.is_moving());
    r.control();
    r.step(25);
    assert_ne!(r.dev.state(), SledgeState::Fault);
    r.step(2);
    assert_eq!(r.dev.fault(), Some(FaultKind::Watchdog));
    assert_eq!(r.dev.tick(&r.plant.sample()).pwm_counts, 0);
}

#[test]
fn emergency_stop_releases_clamps_and_faults() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::Clamp);
    let s = r.cmd(Command::EmergencyStop);
    let got = r.control();
    let pos = got.iter().position(|m| *m == ack(s)).unwrap();
    assert_eq!(
        got[pos + 1],
        DeviceMessage::Event(Event {
            tick: r.dev.tick_count(),
            kind: EventKind::Fault {
                kind: FaultKind::EmergencyStop
            }
        })
    );
    let out = r.dev.tick(&r.plant.sample());
    assert!(!out.clamps_engaged);
    assert_eq!(out.pwm_counts, 0);
}

#[test]
fn sim_commands_board_refuses_virtual_queues() {
    let mut r = Rig::new(DeviceKind::Board);
    r.seq += 1;
    let s = r.seq;
    r.send_raw(s, HostMessage::Sim(SimCommand::SetGlass { open: true }));
    assert_eq!(r.control(), [nack(s, NackReason::NotSupported)]);
    assert_eq!(r.dev.take_sim_command(), None);

    let mut r = Rig::new(DeviceKind::Virtual);
    r.send_raw(
        1,
        HostMessage::Sim(SimCommand::SetLayoutAngle { angle_mdeg: 90_000 }),
    );
    r.send_raw(
        2,
        HostMessage::Sim(SimCommand::SetLayoutAngle { angle_mdeg: 90_001 }),
    );
    assert_eq!(r.control(), [ack(1), nack(2, NackReason::GainsOutOfRange)]);
    assert_eq!(
        r.dev.take_sim_command(),
        Some(SimCommand::SetLayoutAngle { angle_mdeg: 90_000 })
    );
    assert_eq!(r.dev.take_sim_command(), None);
}

#[test]
fn telemetry_rate_must_divide_250() {
    let mut r = Rig::new(DeviceKind::Board);
    let s = r.cmd(Command::SetTelemetryRate { rate_hz: 7 });
    assert_eq!(
        r.control(),
        [nack(s, NackReason::InvalidRate { rate_hz: 7 })]
    );
    let s = r.cmd(Command::SetTelemetryRate { rate_hz: 300 });
    assert_eq!(
        r.control(),
        [nack(s, NackReason::InvalidRate { rate_hz: 300 })]
    );
    let s = r.cmd(Command::SetTelemetryRate { rate_hz: 50 });
    assert_eq!(r.control(), [ack(s)]);
    let mut telemetry = 0;
    for _ in 0..50 {
        r.step(1);
        telemetry += r
            .drain()
            .iter()
            .filter(|m| matches!(m, DeviceMessage::Telemetry(_)))
            .count();
    }
    assert_eq!(telemetry, 10);
    r.cmd(Command::SetTelemetryRate { rate_hz: 0 });
    r.step(10);
    assert!(r
        .drain()
        .iter()
        .all(|m| !matches!(m, DeviceMessage::Telemetry(_))));
}

#[test]
fn full_queue_drops_telemetry_never_answers_or_events() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    let s = r.cmd(Command::MoveTo { slot: 2 });
    r.step(100); // host not reading for 100 periods
    let got = r.drain();
    assert_eq!(got[1], ack(s));
    assert!(got.iter().any(|m| matches!(
        m,
        DeviceMessage::Event(Event {
            kind: EventKind::MoveStarted { .. },
            ..
        })
    )));
    let telemetry = got
        .iter()
        .filter(|m| matches!(m, DeviceMessage::Telemetry(_)))
        .count();
    assert_eq!(telemetry, TELEMETRY_QUEUE);
    assert_eq!(
        r.dev.link_stats().telemetry_dropped,
        100 - TELEMETRY_QUEUE as u32
    );
    assert_eq!(r.dev.link_stats().control_dropped, 0);
    // Frame sequence numbers still increase by one per frame sent.
    let seqs: Vec<u16> = r.rx.iter().map(|f| f.header.seq).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0].wrapping_add(1)),
        "{seqs:?}"
    );
}

/// The boot `Hello` is the control queue's first entry: before the host
/// reads anything, it and `CONTROL_QUEUE - 1` answers fit, the next answer
/// is dropped (and counted), and the Hello still goes out first.
#[test]
fn boot_hello_takes_the_first_control_queue_slot() {
    let mut dev = Device::new(ID);
    let mut buf = [0u8; MAX_FRAME_LEN];
    for seq in 0..CONTROL_QUEUE as u16 {
        let n = encode(
            seq,
            &HostMessage::Command(Command::Ping { nonce: 0 }),
            &mut buf,
        )
        .unwrap();
        dev.receive(&buf[..n]);
    }
    assert_eq!(dev.link_stats().control_dropped, 1);
    assert_eq!(dev.poll_transmit(&mut buf), Some(1), "boot delimiter first");
    let mut got = Vec::new();
    while let Some(n) = dev.poll_transmit(&mut buf) {
        got.push(decode::<DeviceMessage>(&buf[..n]).unwrap().message);
    }
    assert!(matches!(got[0], DeviceMessage::Hello(_)), "{:?}", got[0]);
    let acks: Vec<_> = (0..CONTROL_QUEUE as u16 - 1).map(ack).collect();
    assert_eq!(got[1..], acks[..]);
}

#[test]
fn select_controller_validates_gains_and_refuses_while_moving() {
    let mut r = Rig::new(DeviceKind::Board);
    let bad = ControllerConfig::PiAntiWindup {
        kp_uv_per_mm_s: -1,
        ti_us: 34_000,
        ka_ppm: 0,
    };
    let s = r.cmd(Command::SelectController(bad));
    assert_eq!(r.control(), [nack(s, NackReason::GainsOutOfRange)]);
    assert_eq!(r.dev.controller().config(), presets::PI_ANTI_WINDUP);
    let s = r.cmd(Command::SelectController(ControllerConfig::OpenLoop {
        voltage_mv: 15_000,
    }));
    assert_eq!(r.control(), [nack(s, NackReason::GainsOutOfRange)]);
    let s = r.cmd(Command::SelectController(presets::ZIEGLER_NICHOLS_PID));
    assert_eq!(r.control(), [ack(s)]);
    assert_eq!(r.dev.controller().kind(), ControllerKind::Pid);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 3 });
    r.step(2);
    r.control();
    let s = r.cmd(Command::SelectController(presets::STATE_FEEDBACK));
    assert_eq!(r.control(), [nack(s, NackReason::Moving)]);
    assert_eq!(r.dev.controller().kind(), ControllerKind::Pid);
}

#[test]
fn garbage_bytes_are_counted_and_do_not_disturb_the_next_frame() {
    let mut r = Rig::new(DeviceKind::Board);
    r.dev.receive(&[1, 2, 3, 0, 0xFF, 0x13, 0]);
    assert!(r.dev.link_stats().rx_errors >= 1);
    let s = r.cmd(Command::Ping { nonce: 9 });
    assert_eq!(r.control(), [ack(s)]);
}

/// Frames the device cannot act on, though intact: answered for their seq.
fn send_framed(r: &mut Rig, kind: u8, seq: u16, payload: &[u8]) {
    let header = sledge_protocol::Header {
        version: PROTOCOL_VERSION,
        kind,
        seq,
    };
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = sledge_protocol::encode_raw(&header, payload, &mut buf).expect("encode");
    r.dev.receive(&buf[..n]);
}

#[test]
fn well_framed_garbage_is_nacked_malformed_with_its_seq_and_changes_nothing() {
    use sledge_protocol::kind;
    let mut r = Rig::new(DeviceKind::Board);
    let before = (
        r.dev.state(),
        r.dev.mode(),
        r.dev.controller().config(),
        r.dev.slot_held(),
        r.dev.hello(),
    );
    // Command variant 200 does not exist; `Stop` (4) with a trailing byte.
    send_framed(&mut r, kind::COMMAND, 0x4242, &[200]);
    send_framed(&mut r, kind::COMMAND, 0x4243, &[4, 0]);
    assert_eq!(
        r.control(),
        [
            nack(0x4242, NackReason::Malformed),
            nack(0x4243, NackReason::Malformed)
        ]
    );
    let stats = r.dev.link_stats();
    assert_eq!((stats.rx_errors, stats.rx_nacked), (2, 2));
    r.step(5);
    r.control();
    let after = (
        r.dev.state(),
        r.dev.mode(),
        r.dev.controller().config(),
        r.dev.slot_held(),
        r.dev.hello(),
    );
    assert_eq!(after, before);
    // The link carries on.
    let s = r.cmd(Command::Ping { nonce: 1 });
    assert_eq!(r.control(), [ack(s)]);
}

#[test]
fn frames_of_unknown_kind_are_nacked_with_their_seq() {
    use sledge_protocol::kind;
    let mut r = Rig::new(DeviceKind::Board);
    // A device→host kind sent to the device, and a kind nobody defines.
    send_framed(&mut r, kind::HELLO, 7, &[]);
    send_framed(&mut r, 0x7F, 8, &[1, 2, 3]);
    assert_eq!(
        r.control(),
        [
            nack(7, NackReason::UnknownKind),
            nack(8, NackReason::UnknownKind)
        ]
    );
    assert_eq!(r.dev.link_stats().rx_nacked, 2);
    // A bad CRC has no trustworthy seq: counted, not answered.
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(9, &HostMessage::Command(Command::Stop), &mut buf).expect("encode");
    // Flip the top bit of the version byte (never makes a 0x00): the CRC
    // check fails first.
    buf[1] ^= 0x80;
    assert_ne!(buf[1], 0);
    r.dev.receive(&buf[..n]);
    assert_eq!(r.control(), []);
    assert_eq!(r.dev.link_stats().rx_errors, 3);
    assert_eq!(r.dev.link_stats().rx_nacked, 2);
}

#[test]
fn malformed_frame_reusing_the_last_seq_is_nacked_not_answered_from_the_cache() {
    use sledge_protocol::kind;
    let mut r = Rig::new(DeviceKind::Board);
    let s = r.cmd(Command::SetMode(ModeRequest::Fast));
    assert_eq!(r.control(), [ack(s)]);
    send_framed(&mut r, kind::COMMAND, s, &[200]);
    assert_eq!(r.control(), [nack(s, NackReason::Malformed)]);
    assert_eq!(r.dev.link_stats().duplicates, 0);
    // The good command's retry is still recognised as a duplicate.
    r.send_raw(s, HostMessage::Command(Command::SetMode(ModeRequest::Fast)));
    assert_eq!(r.control(), [ack(s)]);
    assert_eq!(r.dev.link_stats().duplicates, 1);
}

#[test]
fn duplicate_reset_is_not_executed_twice() {
    let mut r = Rig::new(DeviceKind::Board);
    r.seq += 1;
    let s = r.seq;
    r.send_raw(s, HostMessage::Command(Command::Reset));
    r.step(1); // AssumeSlot1: homed again
    r.control();
    assert_eq!(r.dev.state(), SledgeState::Idle);
    r.send_raw(s, HostMessage::Command(Command::Reset));
    assert_eq!(r.control(), [ack(s)]);
    assert_eq!(r.dev.state(), SledgeState::Idle);
}

#[test]
fn stop_brakes_along_the_profile_and_holds() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 6 });
    r.step(50);
    assert_eq!(r.dev.state(), SledgeState::Cruising);
    r.control();
    let s = r.cmd(Command::Stop);
    assert_eq!(r.control()[0], ack(s));
    let mut last_ref = r.dev.reference_um_s();
    let mut ticks = 0;
    while r.dev.state() != SledgeState::Idle && ticks < 100 {
        r.step(1);
        ticks += 1;
        assert!(r.dev.reference_um_s() <= last_ref);
        last_ref = r.dev.reference_um_s();
    }
    assert_eq!(r.dev.state(), SledgeState::Idle);
    // 0.8 m/s at 18 m/s² is 45 ms: about 12 periods.
    assert!((10..=14).contains(&ticks), "{ticks}");
    let out = r.dev.tick(&r.plant.sample());
    assert!(out.brake && out.pwm_counts == 0);
    assert!(!r
        .events()
        .iter()
        .any(|e| matches!(e, EventKind::MoveFinished { .. })));
}

#[test]
fn leaving_the_track_is_a_fault() {
    let mut r = Rig::new(DeviceKind::Board);
    let mut s = r.plant.sample();
    // 20 mm beyond slot 6 plus one count.
    s.encoder_count = r.dev.slot_counts[5] + TRACK_MARGIN_COUNTS + 1;
    r.dev.tick(&s);
    assert_eq!(r.dev.fault(), Some(FaultKind::OutOfTrack));
    assert!(r.events().contains(&EventKind::Fault {
        kind: FaultKind::OutOfTrack
    }));
}

#[test]
fn telemetry_position_and_slot_targets_agree_with_the_model() {
    let mpc_um = model::metres_per_count() * 1e6;
    for counts in [0i32, 1, -1, 1_924, 9_619, -52, 32_767, 100_000] {
        let want = counts.clamp(-32_768, 32_767) as f64 * mpc_um;
        let got = position_um(counts) as f64;
        assert!(
            (got - want).abs() <= 0.0005 * want.abs() + 1.0,
            "{counts}: {got} vs {want}"
        );
    }
    let slots = slot_counts(SLOT_PITCH_UM);
    for (n, &c) in slots.iter().enumerate() {
        let want_um = n as f64 * model::SLOT_PITCH_M * 1e6;
        assert!(
            (c as f64 * mpc_um - want_um).abs() <= mpc_um / 2.0 + 1e-6,
            "slot {}",
            n + 1
        );
    }
}

#[test]
fn boot_hello_survives_a_frame_cut_by_the_reboot() {
    use sledge_protocol::Accumulator;
    // The half of a telemetry frame a reboot cut off, then the new boot.
    let mut old = Device::new(ID);
    let mut buf = [0u8; MAX_FRAME_LEN];
    while old.poll_transmit(&mut buf).is_some() {}
    old.tick(&SensorInputs::default());
    let n = old.poll_transmit(&mut buf).unwrap();
    let mut wire: Vec<u8> = buf[..n / 2].to_vec();
    let mut dev = Device::new(ID);
    while let Some(n) = dev.poll_transmit(&mut buf) {
        wire.extend_from_slice(&buf[..n]);
    }
    let mut acc: Accumulator = Accumulator::new();
    let got: Vec<_> = wire
        .iter()
        .filter_map(|&b| acc.push::<DeviceMessage>(b))
        .collect();
    assert_eq!(got.len(), 2, "{got:?}");
    assert!(got[0].is_err(), "the cut frame is lost: {:?}", got[0]);
    let hello = got[1].as_ref().expect("hello intact");
    assert_eq!(hello.header.seq, 0);
    assert!(matches!(hello.message, DeviceMessage::Hello(_)));
    // Only once: later transmissions are plain frames.
    dev.tick(&SensorInputs::default());
    let n = dev.poll_transmit(&mut buf).unwrap();
    assert!(n > 1 && buf[0] != 0);
}

#[test]
fn encoder_fault_from_the_board_stops_a_move() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::MoveTo { slot: 3 });
    r.step(40);
    assert!(r.dev.is_moving());
    r.drain();
    r.dev.board_fault(FaultKind::Encoder);
    assert_eq!(r.dev.state(), SledgeState::Fault);
    assert_eq!(r.dev.fault(), Some(FaultKind::Encoder));
    let out = r.dev.tick(&r.plant.sample());
    assert_eq!(out.pwm_counts, 0);
    assert!(out.brake);
    assert_eq!(
        r.events(),
        [EventKind::Fault {
            kind: FaultKind::Encoder
        }]
    );
    // Repeated reports while faulted: no event flood.
    r.dev.board_fault(FaultKind::Encoder);
    assert!(r.events().is_empty());
    let s = r.cmd(Command::MoveTo { slot: 1 });
    assert!(r.control().contains(&nack(
        s,
        NackReason::Faulted {
            kind: FaultKind::Encoder
        }
    )));
    // Reset clears it and re-homes.
    r.cmd(Command::Reset);
    r.step(2);
    assert_eq!(r.dev.fault(), None);
    assert!(r.dev.is_homed());
}

#[test]
fn clock_fallback_stops_once_and_reset_runs_on_degraded() {
    let mut r = Rig::new(DeviceKind::Board);
    assert!(!r.dev.clock_fallback());
    r.cmd(Command::MoveTo { slot: 2 });
    r.step(20);
    r.drain();
    r.dev.board_fault(FaultKind::ClockFallback);
    assert!(r.dev.clock_fallback());
    assert_eq!(r.dev.fault(), Some(FaultKind::ClockFallback));
    assert_eq!(r.dev.tick(&r.plant.sample()).pwm_counts, 0);
    assert_eq!(
        r.events(),
        [EventKind::Fault {
            kind: FaultKind::ClockFallback
        }]
    );
    // Sticky: reported once only.
    r.dev.board_fault(FaultKind::ClockFallback);
    assert!(r.events().is_empty());
    r.cmd(Command::Reset);
    r.step(2);
    r.drain();
    assert_eq!(r.dev.fault(), None);
    assert!(r.dev.clock_fallback());
    r.dev.board_fault(FaultKind::ClockFallback);
    assert_eq!(r.dev.fault(), None, "no second fault after the reset");
    let s = r.cmd(Command::MoveTo { slot: 2 });
    assert!(r.control().contains(&ack(s)));
}

#[test]
fn clock_fallback_is_reported_over_an_earlier_fault() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::EmergencyStop);
    r.drain();
    r.dev.board_fault(FaultKind::ClockFallback);
    assert_eq!(r.dev.fault(), Some(FaultKind::ClockFallback));
    assert_eq!(
        r.events(),
        [EventKind::Fault {
            kind: FaultKind::ClockFallback
        }]
    );
}

#[test]
fn overflow_prone_gains_are_nacked_and_leave_the_controller_unchanged() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.control();
    let s = r.cmd(Command::SelectController(presets::STATE_FEEDBACK));
    assert_eq!(r.control(), [ack(s)]);
    let before = *r.dev.controller();
    // Accepted before, overflowing i32 in the step at extreme inputs:
    // K_P = 2 kV/(m/s) with T_D = Ts (K_P·Δe + K_P·T_D/Ts·Δ²e), and an
    // observer current gain whose row sum passes i32::MAX.
    let ControllerConfig::StateFeedback {
        k_current_mv_per_a,
        k_speed_uv_per_mm_s,
        k_integral_uv_per_mm,
        l_speed_ppm,
        ..
    } = presets::STATE_FEEDBACK
    else {
        unreachable!()
    };
    for bad in [
        ControllerConfig::Pid {
            kp_uv_per_mm_s: 2_000_000,
            ti_us: 0,
            td_us: 4_000,
        },
        ControllerConfig::StateFeedback {
            k_current_mv_per_a,
            k_speed_uv_per_mm_s,
            k_integral_uv_per_mm,
            l_current_ua_per_mm_s: 14_976,
            l_speed_ppm,
        },
    ] {
        let s = r.cmd(Command::SelectController(bad));
        assert_eq!(r.control(), [nack(s, NackReason::GainsOutOfRange)]);
        assert_eq!(*r.dev.controller(), before, "{bad:?}");
    }
    // The active controller still drives the move.
    r.cmd(Command::MoveTo { slot: 2 });
    r.step(300);
    assert_eq!(r.dev.state(), SledgeState::Arrived);
    assert_eq!(r.dev.slot_held(), 2);
}

#[test]
fn huge_accepted_gains_drive_within_the_supply_without_panicking() {
    // The review's case, K_P = 1 kV/(m/s) with T_I = 1 ms (its integral
    // increment is 2^37 in Q12 at the largest error), and T_I, K_a at the
    // top of their ranges (an i64 overflow in the conversion before):
    // accepted, the outputs stay within the supply, nothing panics (tests
    // run with overflow checks).
    for cfg in [
        ControllerConfig::Pid {
            kp_uv_per_mm_s: 1_000_000,
            ti_us: 1_000,
            td_us: 250,
        },
        ControllerConfig::PiAntiWindup {
            kp_uv_per_mm_s: 2_000_000,
            ti_us: u32::MAX,
            ka_ppm: u32::MAX,
        },
    ] {
        let mut r = Rig::new(DeviceKind::Board);
        r.cmd(Command::SetWatchdog { timeout_ms: 0 });
        r.control();
        let s = r.cmd(Command::SelectController(cfg));
        assert_eq!(r.control(), [ack(s)]);
        r.cmd(Command::MoveTo { slot: 6 });
        let mut max_pwm = 0;
        for _ in 0..1_000 {
            let out = r.dev.tick(&r.plant.sample());
            max_pwm = max_pwm.max(out.pwm_counts.unsigned_abs());
            r.plant.advance(&out);
            r.drain();
        }
        // Driven hard, but never beyond full duty (the ±14 V supply).
        assert_eq!(max_pwm, PWM_PERIOD_COUNTS as u16, "{cfg:?}");
    }
}

#[test]
fn tick_events_keep_their_order_and_ticks_beyond_the_compact_queue() {
    let mut r = Rig::new(DeviceKind::Board);
    r.drain();
    let t0 = r.dev.tick_count();
    // Glass toggling every tick, never drained: 2 events a tick, far more
    // than the compact queue holds.
    for k in 0..6u32 {
        let mut s = r.plant.sample();
        s.glass_open = k % 2 == 0;
        r.dev.tick(&s);
    }
    let got: Vec<Event> = r
        .drain()
        .into_iter()
        .filter_map(|m| match m {
            DeviceMessage::Event(e) => Some(e),
            _ => None,
        })
        .collect();
    let mut want = Vec::new();
    for k in 0..6u32 {
        let open = k % 2 == 0;
        let tick = t0 + k + 1;
        want.push(Event {
            tick,
            kind: if open {
                EventKind::GlassOpened
            } else {
                EventKind::GlassClosed
            },
        });
        want.push(Event {
            tick,
            kind: EventKind::ModeChanged {
                mode: if open { Mode::Slow } else { Mode::Fast },
            },
        });
    }
    assert_eq!(got, want);
}

/// Feeds `bytes` the way the MCU main loop does: decode under the lock,
/// build a selected controller outside it, complete under the lock.
fn receive_split(dev: &mut Device, mut bytes: &[u8]) {
    while !bytes.is_empty() {
        let (used, pending) = dev.receive_until_select(bytes);
        bytes = &bytes[used..];
        if let Some(p) = pending {
            let prepared = p.prepare();
            dev.complete_select(prepared);
        }
    }
}

#[test]
fn split_receive_answers_exactly_like_receive() {
    let bad = ControllerConfig::PiAntiWindup {
        kp_uv_per_mm_s: -1,
        ti_us: 34_000,
        ka_ppm: 0,
    };
    let script: [(u16, Command); 8] = [
        (1, Command::SelectController(bad)),
        (2, Command::SelectController(presets::ZIEGLER_NICHOLS_PID)),
        (2, Command::SelectController(presets::ZIEGLER_NICHOLS_PID)),
        (3, Command::GetInfo),
        (4, Command::SetWatchdog { timeout_ms: 0 }),
        (5, Command::MoveTo { slot: 3 }),
        (6, Command::SelectController(presets::STATE_FEEDBACK)),
        (7, Command::Stop),
    ];
    let cfg = DeviceConfig {
        homing: HomingMode::AssumeSlot1,
        ..DeviceConfig::default()
    };
    let mut a = Device::with_config(ID, cfg);
    let mut b = Device::with_config(ID, cfg);
    let (mut wa, mut wb) = (Vec::new(), Vec::new());
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut chunk = Vec::new();
    for (k, (seq, c)) in script.into_iter().enumerate() {
        let n = encode(seq, &HostMessage::Command(c), &mut buf).unwrap();
        chunk.extend_from_slice(&buf[..n]);
        // Several frames per chunk sometimes, as UART reads deliver them.
        if k % 3 == 2 || k == 7 {
            a.receive(&chunk);
            receive_split(&mut b, &chunk);
            chunk.clear();
        }
        for _ in 0..3 {
            let s = SensorInputs::default();
            assert_eq!(a.tick(&s), b.tick(&s));
        }
        while let Some(n) = a.poll_transmit(&mut buf) {
            wa.extend_from_slice(&buf[..n]);
        }
        while let Some(n) = b.poll_transmit(&mut buf) {
            wb.extend_from_slice(&buf[..n]);
        }
    }
    assert_eq!(wa, wb);
    assert_eq!(a.controller().config(), b.controller().config());
    assert_eq!(b.controller().kind(), ControllerKind::Pid);
    assert_eq!(a.link_stats(), b.link_stats());
}

/// Distance (µm) still to go to slot 2 when the move stops driving (the
/// stop rule fires: reference 0 while approaching), on the test plant; 0 if
/// it reached the slot under power.
fn coast_start_short_of_slot_2_um(r: &mut Rig) -> i32 {
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 2 });
    r.control();
    let slot_um = SLOT_PITCH_UM as i32;
    let mut start = None;
    for _ in 0..500 {
        r.step(1);
        if start.is_none()
            && r.dev.state() == SledgeState::Approaching
            && r.dev.reference_um_s() == 0
        {
            start = Some(slot_um - r.dev.position_um());
        }
        if r.dev.state() == SledgeState::Arrived {
            break;
        }
    }
    assert_eq!(r.dev.state(), SledgeState::Arrived);
    start.unwrap_or(0)
}

#[test]
fn set_stop_rule_is_range_checked_and_refused_while_moving() {
    let mut r = Rig::new(DeviceKind::Board);
    let rule = |v, a| {
        Command::SetStopRule(StopRule {
            fast_approach_mm_s: v,
            fast_decel_mm_s2: a,
        })
    };
    for (v, a) in [(19, 5_000), (301, 5_000), (130, 499), (130, 30_001), (0, 0)] {
        let s = r.cmd(rule(v, a));
        assert_eq!(
            r.control(),
            [nack(s, NackReason::GainsOutOfRange)],
            "{v} {a}"
        );
    }
    assert_eq!(
        r.dev.fast_end,
        profile::FAST.end,
        "a refused rule changes nothing"
    );
    let s = r.cmd(rule(300, 30_000));
    assert_eq!(r.control(), [ack(s)]);
    assert_eq!(r.dev.fast_end, profile::Approach::from_rule(300, 30_000));
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 3 });
    r.step(2);
    r.control();
    let s = r.cmd(rule(130, 4_000));
    assert_eq!(r.control(), [nack(s, NackReason::Moving)]);
    assert_eq!(r.dev.fast_end, profile::Approach::from_rule(300, 30_000));
}

/// Arrival speed (µm/s, from `MoveFinished`) of a fast move to slot 2.
fn arrival_at_slot_2_um_s(r: &mut Rig) -> i32 {
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 2 });
    r.control();
    for _ in 0..500 {
        r.step(1);
        for e in r.events() {
            if let EventKind::MoveFinished {
                arrival_speed_um_s, ..
            } = e
            {
                return arrival_speed_um_s;
            }
        }
    }
    panic!("no MoveFinished; state {:?}", r.dev.state());
}

#[test]
fn a_set_stop_rule_ends_the_move_its_way_and_select_controller_restores_it() {
    let nominal = coast_start_short_of_slot_2_um(&mut Rig::new(DeviceKind::Board));
    assert!(
        nominal > 500,
        "the compiled rule coasts onto the slot: {nominal} µm"
    );
    let v_nominal = arrival_at_slot_2_um_s(&mut Rig::new(DeviceKind::Board));
    // The compiled fast rule in mm/s², then four times it: the sledge
    // (at the same speed, ~0.18 m/s after braking) must coast from about
    // a quarter of the distance (v² = 2·a·r); the test plant moves ~0.7 mm
    // a tick there, so only "clearly closer" is asserted.
    let per_mm_s2 =
        profile::Approach::from_rule(200, 10_000).stop_c_q4sq_per_count as f64 / 10_000.0;
    let a_mm_s2 = (profile::FAST.end.stop_c_q4sq_per_count as f64 / per_mm_s2).round() as u16;
    let mut r = Rig::new(DeviceKind::Board);
    let s = r.cmd(Command::SetStopRule(StopRule {
        fast_approach_mm_s: 200,
        fast_decel_mm_s2: 4 * a_mm_s2,
    }));
    assert_eq!(r.control(), [ack(s)]);
    let strong = coast_start_short_of_slot_2_um(&mut r);
    assert!(
        (strong as f64) < 0.7 * nominal as f64,
        "4 × a_stop: coast from {strong} µm, compiled {nominal} µm"
    );
    // A slower approach arrives slower: at about its 0.1 m/s (within the
    // rule's coast limit, 1.25 × the approach), where the compiled rule
    // coasts down from 0.2 m/s. (Compared with the approach speeds: since
    // the PI recovers from braking at full gain, issue 22, it holds the
    // 0.1 m/s to the slot, and the compiled move's coast arrives slower.)
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetStopRule(StopRule {
        fast_approach_mm_s: 100,
        fast_decel_mm_s2: a_mm_s2,
    }));
    let v_slow = arrival_at_slot_2_um_s(&mut r);
    assert!(
        v_slow <= 125_000 && v_nominal < 200_000,
        "approach 0.1 m/s: arrival {v_slow} µm/s, compiled {v_nominal} µm/s"
    );
    // A controller selection brings the compiled end back.
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetStopRule(StopRule {
        fast_approach_mm_s: 100,
        fast_decel_mm_s2: 4 * a_mm_s2,
    }));
    let s = r.cmd(Command::SelectController(presets::PI_ANTI_WINDUP));
    assert_eq!(r.control()[1..], [ack(s)]);
    assert_eq!(r.dev.fast_end, profile::FAST.end);
    let again = coast_start_short_of_slot_2_um(&mut r);
    assert!(
        (again - nominal).abs() <= 120,
        "{again} µm vs compiled {nominal} µm"
    );
}

// ----- current burst (`Command::CaptureBurst`) -----

/// A board's samples: sample k is `1000 + k` mA, taken at 25 + 50k µs.
struct Samples;

impl BurstSource for Samples {
    fn timing(&self) -> Option<(i32, u32)> {
        Some((25_000, 50_000))
    }
    fn current_ma(&self, index: u8) -> i16 {
        1_000 + i16::from(index)
    }
}

fn burst_rig() -> Rig {
    let mut r = Rig::new(DeviceKind::Board);
    r.dev.config.burst_capture = true;
    r
}

/// Control messages and bursts since the last call, drained with `src`.
fn drain_from(r: &mut Rig, src: &impl BurstSource) -> Vec<DeviceMessage> {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut got = Vec::new();
    while let Some(n) = r.dev.poll_transmit_from(&mut buf, src) {
        let m = decode::<DeviceMessage>(&buf[..n]).expect("decodes").message;
        if !matches!(m, DeviceMessage::Telemetry(_)) {
            got.push(m);
        }
    }
    got
}

#[test]
fn burst_steps_one_period_then_sends_the_samples_in_two_chunks() {
    let mut r = burst_rig();
    r.step(5);
    r.control();
    let s = r.cmd(Command::CaptureBurst {
        voltage_mv: -14_000,
    });
    assert_eq!(drain_from(&mut r, &Samples), [ack(s)]);
    assert!(r.dev.burst_pending() && !r.dev.burst_stepping());
    let step = r.dev.tick(&SensorInputs::default());
    assert_eq!((step.pwm_counts, step.brake), (-PWM_PERIOD_COUNTS, false));
    assert!(r.dev.burst_stepping());
    let step_tick = r.dev.tick_count();
    // Nothing to send while the board samples.
    assert_eq!(drain_from(&mut r, &Samples), []);
    let after = r.dev.tick(&SensorInputs::default());
    assert_eq!((after.pwm_counts, after.brake), (0, true), "braked again");
    assert!(!r.dev.burst_stepping() && r.dev.burst_pending());
    // A move waits for the samples to be out.
    let m = r.cmd(Command::MoveTo { slot: 2 });
    let got = drain_from(&mut r, &Samples);
    assert_eq!(got[0], nack(m, NackReason::Moving));
    let bursts: Vec<Burst> = got
        .iter()
        .filter_map(|m| match m {
            DeviceMessage::Burst(b) => Some(*b),
            _ => None,
        })
        .collect();
    assert_eq!(bursts.len(), 2);
    for (c, b) in bursts.iter().enumerate() {
        let first = (c * 8) as u8;
        assert_eq!(b.first_index, first);
        assert_eq!(b.tick, step_tick);
        assert_eq!(b.voltage_mv, -14_000);
        assert_eq!((b.first_sample_ns, b.interval_ns), (25_000, 50_000));
        let want: Vec<i16> = (0..8).map(|k| 1_000 + i16::from(first) + k).collect();
        assert_eq!(b.current_ma.to_vec(), want);
    }
    assert!(!r.dev.burst_pending());
    let m = r.cmd(Command::MoveTo { slot: 2 });
    assert_eq!(drain_from(&mut r, &Samples)[0], ack(m));
}

#[test]
fn burst_is_refused_with_a_reason() {
    // A board whose firmware does not capture.
    let mut r = Rig::new(DeviceKind::Board);
    let s = r.cmd(Command::CaptureBurst { voltage_mv: 14_000 });
    assert_eq!(r.control(), [nack(s, NackReason::NotSupported)]);

    let mut r = burst_rig();
    for v in [0, 999, -999, 14_001, i16::MIN, i16::MAX] {
        let s = r.cmd(Command::CaptureBurst { voltage_mv: v });
        assert_eq!(
            r.control(),
            [nack(s, NackReason::GainsOutOfRange)],
            "{v} mV"
        );
    }
    // An earlier burst not yet sent.
    let s1 = r.cmd(Command::CaptureBurst { voltage_mv: 1_000 });
    let s2 = r.cmd(Command::CaptureBurst { voltage_mv: 1_000 });
    let c = r.cmd(Command::Clamp);
    assert_eq!(
        drain_from(&mut r, &Samples),
        [
            ack(s1),
            nack(s2, NackReason::Moving),
            nack(c, NackReason::Moving)
        ]
    );
    r.step(2);
    assert!(drain_from(&mut r, &Samples)
        .iter()
        .all(|m| matches!(m, DeviceMessage::Burst(_))));
    // Moving.
    r.cmd(Command::MoveTo { slot: 6 });
    r.step(20);
    r.control();
    let s = r.cmd(Command::CaptureBurst { voltage_mv: 14_000 });
    assert_eq!(r.control(), [nack(s, NackReason::Moving)]);
    // Clamped and faulted.
    let mut r = burst_rig();
    r.cmd(Command::Clamp);
    let s = r.cmd(Command::CaptureBurst { voltage_mv: 14_000 });
    assert_eq!(r.control().last(), Some(&nack(s, NackReason::Clamped)));
    r.cmd(Command::EmergencyStop);
    let s = r.cmd(Command::CaptureBurst { voltage_mv: 14_000 });
    let kind = FaultKind::EmergencyStop;
    assert_eq!(
        r.control().last(),
        Some(&nack(s, NackReason::Faulted { kind }))
    );
}

#[test]
fn a_fault_or_a_board_without_samples_drops_the_burst() {
    let mut r = burst_rig();
    r.cmd(Command::CaptureBurst { voltage_mv: 14_000 });
    r.step(1);
    assert!(r.dev.burst_stepping());
    r.cmd(Command::EmergencyStop);
    assert!(!r.dev.burst_pending());
    assert_eq!(r.dev.tick(&SensorInputs::default()).pwm_counts, 0);
    assert!(drain_from(&mut r, &Samples)
        .iter()
        .all(|m| !matches!(m, DeviceMessage::Burst(_))));

    // `poll_transmit` has no samples to give: no frame, the burst ends.
    let mut r = burst_rig();
    r.cmd(Command::CaptureBurst { voltage_mv: 14_000 });
    r.step(2);
    assert!(r.dev.burst_pending());
    assert!(r
        .control()
        .iter()
        .all(|m| !matches!(m, DeviceMessage::Burst(_))));
    assert!(!r.dev.burst_pending());
}

/// The lock step's frames as values: the same messages in the same order,
/// with the wire length of the bytes `poll_transmit` writes (boot
/// delimiter, Hello, answers, events, telemetry, and a Reset's Ack that
/// resets the sequence number).
#[test]
fn frames_as_values_are_the_frames_on_the_wire() {
    let cfg = DeviceConfig {
        homing: HomingMode::AssumeSlot1,
        ..DeviceConfig::default()
    };
    let mut a = Device::with_config(ID, cfg);
    let mut b = Device::with_config(ID, cfg);
    let script: [(u16, Command); 6] = [
        (1, Command::GetInfo),
        (2, Command::SetWatchdog { timeout_ms: 0 }),
        (3, Command::MoveTo { slot: 3 }),
        (4, Command::Stop),
        (5, Command::Reset),
        (9, Command::GetInfo),
    ];
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut frames = 0;
    for (seq, c) in script {
        let n = encode(seq, &HostMessage::Command(c), &mut buf).unwrap();
        let wire = buf[..n].to_vec();
        a.receive(&wire);
        b.receive(&wire);
        for _ in 0..3 {
            let s = SensorInputs::default();
            assert_eq!(a.tick(&s), b.tick(&s));
        }
        loop {
            let bytes = a.poll_transmit(&mut buf);
            let value = b.poll_transmit_value();
            let (Some(n), Some((len, msg))) = (bytes, value) else {
                assert_eq!(bytes.is_some(), value.is_some(), "both drained together");
                break;
            };
            assert_eq!(n, len, "wire length");
            let decoded = (n > 1).then(|| decode::<DeviceMessage>(&buf[..n]).unwrap().message);
            assert_eq!(decoded, msg);
            frames += 1;
        }
    }
    assert!(frames > 10, "{frames} frames");
}

// ----- free coast-down (`Command::Coast`) -----

#[test]
fn coast_opens_the_bridge_until_the_sledge_stops_then_rests_where_it_is() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.control();
    let s = r.cmd(Command::SelectController(ControllerConfig::OpenLoop {
        voltage_mv: 14_000,
    }));
    assert_eq!(r.control(), [ack(s)]);
    r.cmd(Command::MoveTo { slot: 6 });
    r.step(60);
    assert!(r.dev.is_moving(), "{:?}", r.dev.state());
    let v0 = r.plant.v_m_s;
    assert!(v0 > 0.5, "{v0}");
    r.control();
    let s = r.cmd(Command::Coast);
    assert_eq!(r.control(), [ack(s)]);
    let mut ticks = 0;
    loop {
        let out = r.dev.tick(&r.plant.sample());
        r.plant.advance(&out);
        ticks += 1;
        if r.dev.state() != SledgeState::Decelerating {
            // Stopped: at rest where it is, braked.
            assert!(out.brake && out.pwm_counts == 0, "{out:?}");
            break;
        }
        // Every switch open: no drive, no short.
        assert_eq!((out.pwm_counts, out.brake), (0, false), "tick {ticks}");
        assert_eq!(r.dev.reference_um_s(), 0);
        assert!(ticks < 200, "still coasting after {ticks} ticks");
    }
    assert_eq!(r.dev.state(), SledgeState::Idle);
    assert!(r.plant.v_m_s.abs() < 0.03, "{}", r.plant.v_m_s);
    // It stopped between the slots (well short of slot 6): no slot held,
    // and the move ended without `MoveFinished`.
    assert!(r.dev.position_um() < 450_000, "{}", r.dev.position_um());
    assert_eq!(r.dev.slot_held(), r.dev.slot_at_position());
    assert!(!r
        .events()
        .iter()
        .any(|e| matches!(e, EventKind::MoveFinished { .. })));
    // A new move starts from there.
    let s = r.cmd(Command::MoveTo { slot: 1 });
    assert_eq!(r.control()[0], ack(s));
    assert!(r.dev.is_moving());
}

#[test]
fn stop_while_coasting_shorts_the_motor() {
    let mut r = Rig::new(DeviceKind::Board);
    r.cmd(Command::SetWatchdog { timeout_ms: 0 });
    r.cmd(Command::MoveTo { slot: 6 });
    r.step(50);
    r.cmd(Command::Coast);
    r.step(2);
    assert_eq!(r.dev.state(), SledgeState::Decelerating);
    r.cmd(Command::Stop);
    let out = r.dev.tick(&r.plant.sample());
    assert!(out.brake && out.pwm_counts == 0, "{out:?}");
}

#[test]
fn coast_at_rest_changes_nothing_and_is_refused_in_fault_and_before_homing() {
    let mut r = Rig::new(DeviceKind::Board);
    let s = r.cmd(Command::Coast);
    assert_eq!(r.control(), [ack(s)]);
    let out = r.dev.tick(&r.plant.sample());
    assert!(out.brake && out.pwm_counts == 0);
    assert_eq!(r.dev.state(), SledgeState::Idle);
    r.cmd(Command::EmergencyStop);
    r.control();
    let s = r.cmd(Command::Coast);
    assert_eq!(
        r.control(),
        [nack(
            s,
            NackReason::Faulted {
                kind: FaultKind::EmergencyStop
            }
        )]
    );
    // Before homing (end-stop homing still seeking the stop).
    let mut dev = Device::new(ID);
    dev.tick(&SensorInputs::default());
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(7, &HostMessage::Command(Command::Coast), &mut buf).unwrap();
    dev.receive(&buf[..n]);
    let mut answers = Vec::new();
    while let Some(n) = dev.poll_transmit(&mut buf) {
        if let Ok(f) = decode::<DeviceMessage>(&buf[..n]) {
            if let DeviceMessage::Nack(k) = f.message {
                answers.push(k);
            }
        }
    }
    assert_eq!(
        answers,
        [Nack {
            seq: 7,
            reason: NackReason::NotHomed
        }]
    );
    assert_eq!(dev.state(), SledgeState::Homing);
}
