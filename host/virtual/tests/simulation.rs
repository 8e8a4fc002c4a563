//! The in-process simulation: timing rule, determinism, UART pacing, hooks.

use sledge_core::io::CONTROL_PERIOD_US;
use sledge_plant::{EndStop, Plant};
use sledge_protocol::{Command, DeviceMessage, HostMessage, SimCommand};
use sledge_virtual::{SimConfig, Simulation};

fn messages(sim: &mut Simulation) -> Vec<DeviceMessage> {
    sim.take_messages()
        .into_iter()
        .map(|r| {
            r.unwrap_or_else(|e| panic!("bad frame from the device: {e:?}"))
                .message
        })
        .collect()
}

#[test]
fn boots_with_hello_and_homes_against_the_slot_1_end_stop() {
    let mut sim = Simulation::new(SimConfig::default());
    sim.step_period();
    let first = messages(&mut sim);
    assert!(
        matches!(first.first(), Some(DeviceMessage::Hello(_))),
        "{first:?}"
    );
    // Homing creeps to the end stop: well within 20 s from 0.275 m.
    let homed = sim.run_until(5_000, |s| s.device().is_homed());
    assert!(homed, "not homed: {:?}", sim.plant().state());
    assert_eq!(sim.plant().state().end_stop, Some(EndStop::Lower));
}

#[test]
fn the_outputs_apply_after_the_compute_delay() {
    // Replaying the recorded sensor/actuator sequence into a bare plant with
    // `advance(old, delay) + advance(new, rest)` must give the same bench.
    let config = SimConfig {
        baud: None,
        ..SimConfig::default()
    };
    let mut sim = Simulation::new(config.clone());
    let mut replay = Plant::new(config.plant.clone(), config.seed);
    let mut old = sim.outputs();
    for _ in 0..600 {
        sim.step_period();
        let new = sim.outputs();
        assert_eq!(replay.sample(), sim.inputs());
        replay.advance(&old, config.compute_delay_us);
        replay.advance(&new, CONTROL_PERIOD_US - config.compute_delay_us);
        old = new;
    }
    assert_eq!(replay.state(), sim.plant().state());
    // And the delay matters: applying the new outputs at once diverges.
    let mut sim = Simulation::new(config.clone());
    let mut wrong = Plant::new(config.plant.clone(), config.seed);
    for _ in 0..600 {
        sim.step_period();
        let _ = wrong.sample();
        wrong.advance(&sim.outputs(), CONTROL_PERIOD_US);
    }
    assert_ne!(wrong.state().position_m, sim.plant().state().position_m);
}

fn scripted_run(seed: u64) -> (Vec<u8>, sledge_plant::PlantState) {
    let mut sim = Simulation::new(SimConfig {
        seed,
        ..SimConfig::default()
    });
    let mut bytes = Vec::new();
    for k in 0..3_000u32 {
        if k == 10 {
            sim.send(&HostMessage::Command(Command::GetInfo))
                .unwrap_or_else(|e| panic!("{e:?}"));
        }
        if k == 2_000 {
            sim.send(&HostMessage::Command(Command::MoveTo { slot: 4 }))
                .unwrap_or_else(|e| panic!("{e:?}"));
        }
        sim.step_period();
        bytes.extend(sim.take_output());
    }
    (bytes, sim.plant().state())
}

#[test]
fn a_seed_fixes_the_whole_run() {
    let (a, sa) = scripted_run(42);
    let (b, sb) = scripted_run(42);
    assert!(a.len() > 10_000);
    assert_eq!(a, b);
    assert_eq!(sa, sb);
    let (c, _) = scripted_run(43);
    assert_ne!(a, c, "the seed must reach the current noise");
}

#[test]
fn output_is_paced_to_the_baud_rate_in_simulated_time() {
    // 250 Hz telemetry needs more than 9,600 baud carries: the link is full.
    let mut sim = Simulation::new(SimConfig {
        baud: Some(9_600),
        ..SimConfig::default()
    });
    let periods = 2_500u64; // 10 s
    let mut total = 0usize;
    for _ in 0..periods {
        sim.step_period();
        let n = sim.take_output().len();
        // Never more than the line carries in one period (+1 for rounding).
        assert!(n <= 9_600 / 10 * 4 / 1000 + 1, "{n}");
        total += n;
    }
    let expect = 960.0 * periods as f64 * 0.004;
    assert!(
        (total as f64 - expect).abs() < 0.01 * expect,
        "{total} vs {expect}"
    );

    // At 115,200 baud every telemetry frame (one per period) gets through,
    // and the byte rate stays below the line rate.
    let mut sim = Simulation::new(SimConfig::default());
    let mut telemetry = 0u64;
    let mut total = 0usize;
    for _ in 0..periods {
        sim.step_period();
        total += sim.output_len();
        telemetry += messages(&mut sim)
            .iter()
            .filter(|m| matches!(m, DeviceMessage::Telemetry(_)))
            .count() as u64;
    }
    assert!(telemetry >= periods - 2, "{telemetry} of {periods}");
    assert!((total as f64) < 11_520.0 * periods as f64 * 0.004);
}

#[test]
fn sim_commands_reach_the_plant_after_the_ack() {
    let mut sim = Simulation::new(SimConfig::default());
    sim.step_period();
    let _ = sim.take_messages();
    let seq = sim
        .send(&HostMessage::Sim(SimCommand::SetLayoutAngle {
            angle_mdeg: 90_000,
        }))
        .unwrap_or_else(|e| panic!("{e:?}"));
    assert_eq!(sim.plant().state().layout_angle_deg, 90.0);
    sim.send(&HostMessage::Sim(SimCommand::SetAddedMass { mass_g: 200 }))
        .unwrap_or_else(|e| panic!("{e:?}"));
    sim.send(&HostMessage::Sim(SimCommand::SetGlass { open: true }))
        .unwrap_or_else(|e| panic!("{e:?}"));
    sim.run_periods(5);
    let s = sim.plant().state();
    assert!((s.moving_mass_kg - (sledge_core::model::M_TOTAL_KG + 0.2)).abs() < 1e-12);
    assert!(s.glass_open && sim.inputs().glass_open);
    let acks: Vec<u16> = messages(&mut sim)
        .into_iter()
        .filter_map(|m| match m {
            DeviceMessage::Ack(a) => Some(a.seq),
            _ => None,
        })
        .collect();
    assert_eq!(acks.first(), Some(&seq), "{acks:?}");
}

#[test]
fn garbage_corrupts_the_stream_but_frames_resume() {
    let mut sim = Simulation::new(SimConfig::default());
    sim.run_periods(10);
    let _ = sim.take_messages();
    sim.inject_garbage(64);
    sim.run_periods(50);
    let results = sim.take_messages();
    assert!(
        results.iter().any(|r| r.is_err()),
        "64 random bytes went unnoticed"
    );
    let tail_ok = results.iter().rev().take(10).all(|r| r.is_ok());
    assert!(tail_ok, "frames did not resume after the garbage");
}

#[test]
fn reset_reboots_the_core_but_not_the_mechanics() {
    let mut sim = Simulation::new(SimConfig::default());
    assert!(sim.run_until(5_000, |s| s.device().is_homed()));
    sim.run_periods(10);
    let _ = sim.take_output();
    let before = sim.plant().state();
    sim.reset_device();
    assert_eq!(sim.plant().state().position_m, before.position_m);
    assert_eq!(sim.device().tick_count(), 0);
    assert!(!sim.device().is_homed());
    sim.step_period();
    let msgs = messages(&mut sim);
    assert!(
        matches!(msgs.first(), Some(DeviceMessage::Hello(_))),
        "{msgs:?}"
    );
    assert_eq!(
        sim.inputs().encoder_count,
        0,
        "the MCU's encoder count restarts"
    );
}

/// Homes, then moves to slot 6 in fast mode with the watchdog fed; returns
/// where the plant ends up, m.
fn move_to_slot_6(config: SimConfig) -> f64 {
    let mut sim = Simulation::new(config);
    assert!(sim.run_until(5_000, |s| s.device().is_homed()));
    for msg in [
        HostMessage::Command(Command::SetMode(sledge_protocol::ModeRequest::Fast)),
        HostMessage::Command(Command::MoveTo { slot: 6 }),
    ] {
        sim.send(&msg).unwrap_or_else(|e| panic!("{e:?}"));
    }
    for k in 0..1_000 {
        if k % 25 == 0 {
            sim.send(&HostMessage::Command(Command::Ping { nonce: k }))
                .unwrap_or_else(|e| panic!("{e:?}"));
        }
        sim.step_period();
        let _ = sim.take_output();
    }
    sim.plant().state().position_m
}

#[test]
fn encoder_resolution_study_moves_core_and_plant_together_mismatch_does_not() {
    let slot6 = 0.5;
    let base = move_to_slot_6(SimConfig::default());
    assert!((base - slot6).abs() < 2e-3, "{base}");
    // Study: a 250-count encoder presented to the core in its units.
    let study = SimConfig::default()
        .with_overrides(&"encoder_counts_per_rev=250".parse().unwrap())
        .unwrap();
    assert!(study.encoder_study);
    let x = move_to_slot_6(study);
    // Quantisation is 4 core counts (0.23 mm); the core still finds the
    // slot (3.5 mm short with this coarse an encoder).
    assert!(
        (x - base).abs() < 5e-3,
        "study ended at {x}, base at {base}"
    );
    // Mismatch: the same plant encoder read as if it had 1,000 counts; the
    // core believes it travelled a quarter of the way: it runs into the
    // end stop beyond slot 6 (0.503 m).
    let mismatch = SimConfig::default()
        .with_overrides(&"plant_encoder_counts_per_rev=250".parse().unwrap())
        .unwrap();
    assert!(!mismatch.encoder_study);
    let x = move_to_slot_6(mismatch);
    assert!(x >= slot6 + 3e-3 - 1e-9, "mismatch ended at {x}");
}

/// Frames handed over as values (`set_frame_values`, the sweeps' lock
/// step) arrive in the same period and order as the byte stream decodes
/// to, whatever happens on the line: a slow line that queues, injected
/// garbage with and without 0x00 bytes (which garbles the next frame),
/// truth frames between the device's frames, a reboot, and the
/// handshake's `transmit_now`.
#[test]
fn frames_as_values_arrive_as_the_byte_stream_decodes() {
    for baud in [Some(115_200), Some(9_600), None] {
        let config = SimConfig {
            baud,
            ..SimConfig::default()
        };
        let mut bytes = Simulation::new(config.clone());
        let mut values = Simulation::new(config);
        values.set_frame_values(true);
        let (mut delivered, mut broken, mut truth) = (0, 0, 0);
        for k in 0..2_500u32 {
            for sim in [&mut bytes, &mut values] {
                match k {
                    _ if k % 25 == 0 => {
                        sim.send(&HostMessage::Command(Command::Ping { nonce: k }))
                            .unwrap_or_else(|e| panic!("{e:?}"));
                    }
                    101 | 103 | 240 | 241 | 400 | 777 | 1_200 | 1_201 | 1_202 => {
                        sim.inject_garbage(1 + (k as usize * 7) % 90)
                    }
                    301 => {
                        sim.send(&HostMessage::Sim(SimCommand::SetTruth { on: true }))
                            .unwrap_or_else(|e| panic!("{e:?}"));
                    }
                    652 => sim.reset_device(),
                    653 => sim.transmit_now(),
                    1_501 => {
                        sim.send(&HostMessage::Sim(SimCommand::SetTruth { on: false }))
                            .unwrap_or_else(|e| panic!("{e:?}"));
                    }
                    _ => {}
                }
            }
            bytes.step_period();
            values.step_period();
            let mut from_bytes = Vec::new();
            for r in bytes.take_messages() {
                match r {
                    Ok(f) => from_bytes.push(f.message),
                    Err(_) => broken += 1,
                }
            }
            let mut as_values = Vec::new();
            values.take_values_into(&mut as_values);
            assert_eq!(as_values, from_bytes, "baud {baud:?}, period {k}");
            assert_eq!(values.output_len(), 0, "no bytes in values mode");
            delivered += from_bytes.len();
            truth += from_bytes
                .iter()
                .filter(|m| matches!(m, DeviceMessage::Truth(_)))
                .count();
        }
        assert!(broken > 0, "baud {baud:?}: the garbage broke no frame");
        assert!(delivered > 400, "baud {baud:?}: {delivered}");
        // A saturated 9,600 baud line never has a frame boundary to spare.
        if baud != Some(9_600) {
            assert!(truth > 100, "baud {baud:?}: {truth} truth frames");
        }
        assert_eq!(values.plant().state(), bytes.plant().state());
    }
}

/// A burst samples the plant's current at its instants: on the ideal
/// plant (no sensor noise) the samples are the RL rise
/// `U/R_a·(1 − e^{−t·R_a/L_a})` (the sledge does not break away before
/// the last sample: stiction needs ~0.7 A), and the motor is braked again
/// the period after the step.
#[test]
fn a_burst_samples_the_current_rise_at_its_instants() {
    use sledge_core::model;
    let mut sim = Simulation::new(SimConfig {
        plant: sledge_plant::PlantParams::ideal(),
        baud: None,
        ..SimConfig::default()
    });
    assert!(sim.run_until(5_000, |s| s.device().is_homed()));
    sim.run_periods(100);
    messages(&mut sim);
    let x0 = sim.plant().state().position_m;
    sim.send(&HostMessage::Command(Command::CaptureBurst {
        voltage_mv: 14_000,
    }))
    .unwrap();
    sim.run_periods(3);
    let bursts: Vec<_> = messages(&mut sim)
        .into_iter()
        .filter_map(|m| match m {
            DeviceMessage::Burst(b) => Some(b),
            _ => None,
        })
        .collect();
    assert_eq!(bursts.len(), 2, "two chunks");
    let tau = model::L_A_H / model::R_A_OHM;
    let i_inf = 14.0 / model::R_A_OHM;
    for b in &bursts {
        assert_eq!((b.first_sample_ns, b.interval_ns), (25_000, 50_000));
        for (k, &ma) in b.current_ma.iter().enumerate() {
            let t = 25e-6 + 50e-6 * (usize::from(b.first_index) + k) as f64;
            let want = i_inf * (1.0 - (-t / tau).exp()) * 1e3;
            assert!(
                (f64::from(ma) - want).abs() <= 1.0,
                "sample {k} of chunk {}: {ma} mA, RL rise {want:.1} mA",
                b.first_index
            );
        }
    }
    // Braked again: the sledge moved well inside the 1 mm slot window
    // (0.15 mm on this plant).
    sim.run_periods(50);
    let moved = (sim.plant().state().position_m - x0).abs();
    assert!(moved < 0.5e-3, "moved {moved} m");
    assert!(sim.outputs().brake);
}

/// `Command::Coast` during an open-loop move: the bridge is off (no
/// current after the freewheel), the ideal plant decelerates by friction
/// alone, `M_t·a = −K_f·v − F_c` (not by the much stronger shorted-motor
/// braking), and the move ends at rest where the sledge stopped.
#[test]
fn a_coast_lets_the_sledge_decelerate_by_friction_alone() {
    use sledge_core::model;
    use sledge_protocol::{ControllerConfig, SledgeState};
    let mut sim = Simulation::new(SimConfig {
        plant: sledge_plant::PlantParams::ideal(),
        baud: None,
        ..SimConfig::default()
    });
    assert!(sim.run_until(5_000, |s| s.device().is_homed()));
    sim.run_periods(50);
    for m in [
        Command::SetWatchdog { timeout_ms: 0 },
        Command::SelectController(ControllerConfig::OpenLoop { voltage_mv: 14_000 }),
        Command::MoveTo { slot: 6 },
    ] {
        sim.send(&HostMessage::Command(m)).unwrap();
        sim.run_periods(1);
    }
    sim.run_periods(100);
    messages(&mut sim);
    let v0 = sim.plant().state().speed_m_s;
    assert!(v0 > 0.9, "{v0}");
    let seq = sim.send(&HostMessage::Command(Command::Coast)).unwrap();
    sim.run_periods(2);
    assert!(messages(&mut sim).contains(&DeviceMessage::Ack(sledge_protocol::Ack { seq })));
    let out = sim.outputs();
    assert_eq!((out.pwm_counts, out.brake), (0, false), "bridge off");
    // Deceleration over 40 ms against the model's friction alone.
    let (a, b) = (sim.plant().state(), {
        sim.run_periods(10);
        sim.plant().state()
    });
    assert!(b.current_a.abs() < 1e-3, "{} A", b.current_a);
    let dv = b.speed_m_s - a.speed_m_s;
    let dt = (b.time_us - a.time_us) as f64 * 1e-6;
    let v_mid = 0.5 * (a.speed_m_s + b.speed_m_s);
    let want = -(model::K_VISCOUS_N_PER_M_S * v_mid + model::F_COULOMB_N) / model::M_TOTAL_KG;
    assert!(
        (dv / dt - want).abs() < 0.02 * want.abs(),
        "{} m/s² vs friction alone {want} m/s²",
        dv / dt
    );
    assert!(sim.run_until(2_000, |s| s.device().state() == SledgeState::Idle));
    let rest = sim.plant().state();
    assert!(
        rest.speed_m_s.abs() < 0.03 && rest.end_stop.is_none(),
        "{rest:?}"
    );
    assert!(rest.position_m < 0.45, "{}", rest.position_m);
    sim.run_periods(5);
    assert!(sim.outputs().brake, "braked at rest");
}
