//! The designed gains in the closed loop: control core + nonlinear plant
//! (`sledge_virtual::Simulation`, 200 µs compute delay), slot 1 → 6 in both
//! modes, judged against B&O's demands from the plant's true speed.

use sledge_core::model::demands;
use sledge_core::DeviceConfig;
use sledge_ident::design::{design, Targets};
use sledge_ident::{Estimate, ParamFile};
use sledge_plant::PlantParams;
use sledge_protocol::{
    Command, ControllerConfig, DeviceMessage, EventKind, HostMessage, ModeRequest, SledgeState,
};
use sledge_virtual::{SimConfig, Simulation};

#[derive(Debug)]
struct Move {
    travel_s: f64,
    arrival_m_s: f64,
    dev: f64,
}

fn command(s: &mut Simulation, c: Command) {
    s.send(&HostMessage::Command(c)).expect("encode");
}

fn one_to_six(plant: PlantParams, controller: ControllerConfig, fast: bool) -> Move {
    let mut s = Simulation::new(SimConfig {
        plant,
        seed: 3,
        device: DeviceConfig {
            controller,
            watchdog_ms: 0,
            ..DeviceConfig::default()
        },
        baud: None,
        ..SimConfig::default()
    });
    assert!(s.run_until(5_000, |s| s.device().state() == SledgeState::Idle));
    command(
        &mut s,
        Command::SetMode(if fast {
            ModeRequest::Fast
        } else {
            ModeRequest::Slow
        }),
    );
    let cruise = if fast {
        demands::FAST_SPEED_M_S
    } else {
        demands::SLOW_SPEED_M_S
    };
    command(&mut s, Command::MoveTo { slot: 1 });
    assert!(s.run_until(2_500, |s| s.device().state() == SledgeState::Arrived));
    s.run_until(500, |s| s.plant().state().stuck);
    s.run_periods(10);
    s.take_messages();
    command(&mut s, Command::MoveTo { slot: 6 });
    let mut dev: f64 = 0.0;
    let mut cruising = 0;
    let mut finished = None;
    for _ in 0..2_500 {
        s.step_period();
        if s.device().state() == SledgeState::Cruising {
            cruising += 1;
            // Skip the first 0.1 s of the cruise window, as the evaluator does.
            if cruising > 25 {
                let v = s.plant().state().speed_m_s.abs();
                dev = dev.max((v - cruise).abs() / cruise);
            }
        }
        for m in s.take_messages().into_iter().flatten() {
            if let DeviceMessage::Event(e) = m.message {
                if let EventKind::MoveFinished {
                    travel_time_ms,
                    arrival_speed_um_s,
                    ..
                } = e.kind
                {
                    finished = Some((travel_time_ms, arrival_speed_um_s));
                }
            }
        }
        if finished.is_some() || s.device().state() == SledgeState::Fault {
            break;
        }
    }
    let (t, a) = finished.unwrap_or((u32::MAX, i32::MAX));
    Move {
        travel_s: f64::from(t) * 1e-3,
        arrival_m_s: f64::from(a) * 1e-6,
        dev,
    }
}

/// The parameter file of a simulated plant (what a perfect identification
/// would write).
fn file_of(p: &PlantParams) -> ParamFile {
    let mut f = ParamFile::nominal();
    let set = |e: &mut Estimate, v: f64| {
        e.value = v;
        e.uncertainty = 0.0;
    };
    set(&mut f.r_a, p.r_a_ohm);
    set(&mut f.l_a, p.l_a_h);
    set(&mut f.k_t, p.k_t_nm_per_a);
    set(&mut f.k_e, p.k_e_v_s_per_rad);
    set(&mut f.m_total, p.m_total_kg);
    set(&mut f.f_static, p.f_static_n);
    set(&mut f.f_coulomb, p.f_coulomb_n);
    set(&mut f.k_viscous, p.k_viscous_n_per_m_s);
    f
}

fn check(name: &str, plant: PlantParams) {
    let d = design(&file_of(&plant).plant(), &Targets::default()).expect("design");
    for (law, cfg) in [("PI", d.pi.config), ("SF", d.state_feedback.config)] {
        for fast in [true, false] {
            let m = one_to_six(plant.clone(), cfg, fast);
            println!("{name} {law} {} {m:?}", if fast { "fast" } else { "slow" });
            let limit = if fast {
                demands::FAST_TRAVEL_MAX_S
            } else {
                demands::SLOW_TRAVEL_MAX_S
            };
            assert!(m.travel_s <= limit, "{name} {law} fast={fast}: {m:?}");
            assert!(
                m.arrival_m_s <= demands::CLAMP_SPEED_MAX_M_S,
                "{name} {law} fast={fast}: {m:?}"
            );
            assert!(
                m.dev <= demands::OSCILLATION_MAX_FRACTION,
                "{name} {law} fast={fast}: {m:?}"
            );
        }
    }
}

#[test]
fn designed_gains_pass_fast_and_slow_travel_on_the_paper_plant() {
    check("nominal", PlantParams::default());
}

#[test]
fn designed_gains_pass_on_a_perturbed_plant() {
    let n = PlantParams::default();
    check(
        "perturbed",
        PlantParams {
            m_total_kg: n.m_total_kg * 1.25,
            f_coulomb_n: n.f_coulomb_n * 0.8,
            f_static_n: n.f_static_n * 0.85,
            k_viscous_n_per_m_s: n.k_viscous_n_per_m_s * 1.3,
            r_a_ohm: n.r_a_ohm * 1.15,
            k_t_nm_per_a: n.k_t_nm_per_a * 1.1,
            k_e_v_s_per_rad: n.k_e_v_s_per_rad * 1.1,
            ..n
        },
    );
}
