//! The paper's results (Sec. 6.3) reproduced in closed loop: the control
//! core against the simulated plant, in process, on a simulated clock
//! (`sledge_virtual::Simulation`, 300 µs compute delay, no UART limit).
//!
//! Oscillation is defined over the *cruise window*: the periods in which the
//! core reports `Cruising` (the speed reference equals the cruise speed;
//! acceleration, braking and approach excluded). Figures:
//! * `dev` = max |v − v_cruise| / v_cruise (the paper's "oscillation", the
//!   one asserted below 10 %),
//! * `p2p` = (max v − min v) / v_cruise,
//!
//! with v the plant's true sledge speed. Travel time and arrival speed come
//! from the core's `MoveFinished` event. Run with `--nocapture` to see the
//! table: `cargo test -p sledge-virtual --test paper_results -- --nocapture
//! --test-threads 1` (and `-- --ignored seeds_sweep` for 20 more seeds).
//!
//! Where the bench differs from the paper: the Ziegler-Nichols PID
//! oscillates ~73 % in slow mode (paper ~25 %) but only ~4.5 % in fast mode
//! (paper ~25 %), where it meets every demand. Its linear loop is unstable
//! and the limit cycle is set by the rails; in fast mode holding 0.8 m/s
//! takes 12 V of the 14 V, so the upward half of the cycle is clipped. The
//! readings of the printed gains that were checked, and why none matches
//! better in both modes, are in `presets::ZIEGLER_NICHOLS_PID`;
//! `ziegler_nichols_fast_mode_is_clipped_by_the_supply` pins the cause.

use sledge_core::io::PWM_PERIOD_COUNTS;
use sledge_core::model::demands;
use sledge_core::presets;
use sledge_core::DeviceConfig;
use sledge_plant::PlantParams;
use sledge_protocol::{
    Command, ControllerConfig, DeviceMessage, EventKind, HostMessage, ModeRequest, SimCommand,
    SimFault, SledgeState,
};
use sledge_virtual::{SimConfig, Simulation};

#[derive(Debug, Clone, Copy)]
struct MoveResult {
    travel_s: f64,
    arrival_m_s: f64,
    dev: f64,
    p2p: f64,
    cruise_periods: usize,
    peak_m_s: f64,
    /// Fraction of the cruise periods with the output on the rail in the
    /// direction of travel (+14 V for the 1 → 6 moves).
    rail_fraction: f64,
    final_state: SledgeState,
}

fn sim(controller: ControllerConfig, angle_deg: f64, seed: u64) -> Simulation {
    let plant = PlantParams {
        layout_angle_deg: angle_deg,
        ..PlantParams::default()
    };
    sim_on(plant, controller, seed)
}

fn sim_on(plant: PlantParams, controller: ControllerConfig, seed: u64) -> Simulation {
    let cfg = SimConfig {
        plant,
        seed,
        device: DeviceConfig {
            controller,
            // The watchdog is tested in the core; these runs do not ping.
            watchdog_ms: 0,
            ..DeviceConfig::default()
        },
        baud: None,
        ..SimConfig::default()
    };
    let mut s = Simulation::new(cfg);
    let homed = s.run_until(5_000, |s| s.device().state() == SledgeState::Idle);
    assert!(homed, "homing did not finish: {:?}", s.device().state());
    s.take_messages();
    s
}

fn command(s: &mut Simulation, c: Command) {
    s.send(&HostMessage::Command(c)).expect("encode");
}

/// Moves to `to` and measures; `cruise_m_s` is the mode's cruise speed.
fn measure_move(s: &mut Simulation, to: u8, cruise_m_s: f64) -> MoveResult {
    command(s, Command::MoveTo { slot: to });
    let mut speeds = Vec::new();
    let mut on_rail = 0usize;
    let mut peak: f64 = 0.0;
    let mut finished = None;
    for _ in 0..2_500 {
        s.step_period();
        let v = s.plant().state().speed_m_s.abs();
        peak = peak.max(v);
        if s.device().state() == SledgeState::Cruising {
            speeds.push(v);
            let pwm = i32::from(s.outputs().pwm_counts);
            let travel_sign = s.device().reference_um_s().signum();
            if pwm * travel_sign >= i32::from(PWM_PERIOD_COUNTS) - 1 {
                on_rail += 1;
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
    let (t_ms, arr_um_s) = finished.unwrap_or((u32::MAX, i32::MAX));
    let (lo, hi) = speeds.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &v| {
        (lo.min(v), hi.max(v))
    });
    let dev = speeds
        .iter()
        .map(|v| (v - cruise_m_s).abs() / cruise_m_s)
        .fold(0.0, f64::max);
    MoveResult {
        travel_s: t_ms as f64 / 1e3,
        arrival_m_s: arr_um_s as f64 / 1e6,
        dev,
        p2p: if speeds.is_empty() {
            f64::NAN
        } else {
            (hi - lo) / cruise_m_s
        },
        cruise_periods: speeds.len(),
        peak_m_s: peak,
        rail_fraction: on_rail as f64 / speeds.len().max(1) as f64,
        final_state: s.device().state(),
    }
}

fn mode_setup(s: &mut Simulation, fast: bool) -> f64 {
    command(
        s,
        Command::SetMode(if fast {
            ModeRequest::Fast
        } else {
            ModeRequest::Slow
        }),
    );
    if fast {
        demands::FAST_SPEED_M_S
    } else {
        demands::SLOW_SPEED_M_S
    }
}

/// Brings the sledge to `slot` and lets it come to rest.
fn park(s: &mut Simulation, slot: u8) {
    command(s, Command::MoveTo { slot });
    let arrived = s.run_until(2_500, |s| s.device().state() == SledgeState::Arrived);
    assert!(arrived, "parking at {slot}: {:?}", s.device().state());
    s.run_until(500, |s| s.plant().state().stuck);
    s.run_periods(10);
    s.take_messages();
}

fn one_to_six(controller: ControllerConfig, fast: bool, angle: f64, seed: u64) -> MoveResult {
    let plant = PlantParams {
        layout_angle_deg: angle,
        ..PlantParams::default()
    };
    one_to_six_on(plant, controller, fast, seed)
}

fn one_to_six_on(
    plant: PlantParams,
    controller: ControllerConfig,
    fast: bool,
    seed: u64,
) -> MoveResult {
    let mut s = sim_on(plant, controller, seed);
    let cruise = mode_setup(&mut s, fast);
    park(&mut s, 1);
    measure_move(&mut s, 6, cruise)
}

fn print(name: &str, fast: bool, r: &MoveResult) {
    println!(
        "{name:<16} {:<4} travel {:6.3} s  arrival {:5.3} m/s  dev {:5.1} %  p2p {:5.1} %  peak {:5.3} m/s  cruise {:4} periods  rail {:3.0} %  {:?}",
        if fast { "fast" } else { "slow" },
        r.travel_s,
        r.arrival_m_s,
        r.dev * 100.0,
        r.p2p * 100.0,
        r.peak_m_s,
        r.cruise_periods,
        r.rail_fraction * 100.0,
        r.final_state
    );
}

const SEEDS: [u64; 3] = [1, 2, 3];

fn assert_meets_demands(name: &str, c: ControllerConfig) {
    for fast in [false, true] {
        for seed in SEEDS {
            let r = one_to_six(c, fast, 0.0, seed);
            print(name, fast, &r);
            let limit = if fast {
                demands::FAST_TRAVEL_MAX_S
            } else {
                demands::SLOW_TRAVEL_MAX_S
            };
            assert_eq!(r.final_state, SledgeState::Arrived, "{name}");
            assert!(r.travel_s < limit, "{name} travel {} s", r.travel_s);
            assert!(
                r.dev < demands::OSCILLATION_MAX_FRACTION,
                "{name} oscillation {} %",
                r.dev * 100.0
            );
            assert!(
                r.arrival_m_s.abs() < demands::CLAMP_SPEED_MAX_M_S,
                "{name} arrival {} m/s",
                r.arrival_m_s
            );
            // The cruise window must be a real part of the move.
            assert!(r.cruise_periods > 100, "{name}: {}", r.cruise_periods);
        }
    }
}

#[test]
fn pi_anti_windup_meets_the_bo_demands_in_both_modes() {
    assert_meets_demands("PI anti-windup", presets::PI_ANTI_WINDUP);
}

#[test]
fn state_feedback_meets_the_bo_demands_in_both_modes() {
    assert_meets_demands("state feedback", presets::STATE_FEEDBACK);
}

#[test]
fn ziegler_nichols_pid_oscillates_well_past_ten_percent() {
    for seed in SEEDS {
        let slow = one_to_six(presets::ZIEGLER_NICHOLS_PID, false, 0.0, seed);
        print("ZN PID", false, &slow);
        assert!(
            slow.dev > 2.0 * demands::OSCILLATION_MAX_FRACTION,
            "{}",
            slow.dev
        );
        assert!(
            slow.p2p > 2.0 * demands::OSCILLATION_MAX_FRACTION,
            "{}",
            slow.p2p
        );
        // Paper: "took a little bit over 4 sec" in slow mode.
        assert!(
            slow.travel_s > demands::SLOW_TRAVEL_MAX_S,
            "{}",
            slow.travel_s
        );
        // Fast mode on this plant: a real but small oscillation, and every
        // demand met (unlike the paper, see the module docs).
        let fast = one_to_six(presets::ZIEGLER_NICHOLS_PID, true, 0.0, seed);
        print("ZN PID", true, &fast);
        assert_eq!(fast.final_state, SledgeState::Arrived);
        assert!(fast.p2p > 0.02, "{}", fast.p2p);
        assert!(fast.dev < demands::OSCILLATION_MAX_FRACTION, "{}", fast.dev);
        assert!(
            fast.travel_s < demands::FAST_TRAVEL_MAX_S,
            "{}",
            fast.travel_s
        );
    }
}

/// Why the ZN PID's fast-mode oscillation is small on this plant: its limit
/// cycle spends most of the cruise on the +14 V rail, 2 V above the 12 V
/// that holds 0.8 m/s, where the sledge gains only ~1 % of its speed per
/// period. Counter-check, a diagnostic and not a bench configuration: with
/// Coulomb and viscous friction removed from the plant (0.8 m/s then needs
/// only the 5.2 V of EMF, 8.8 V of headroom) the same gains oscillate
/// about three times as much in fast mode.
#[test]
fn ziegler_nichols_fast_mode_is_clipped_by_the_supply() {
    use sledge_core::model::{self, linear};
    let hold_v = linear::steady_voltage_v(demands::FAST_SPEED_M_S);
    let gain_per_period = (linear::force_per_volt_n() * model::SUPPLY_V
        - linear::drag_n_per_m_s() * demands::FAST_SPEED_M_S
        - model::F_COULOMB_N)
        / model::M_TOTAL_KG
        * model::TS_S
        / demands::FAST_SPEED_M_S;
    println!(
        "fast mode: {hold_v:.2} V holds 0.8 m/s; at 14 V +{:.1} % of 0.8 m/s per period",
        gain_per_period * 100.0
    );
    assert!(model::SUPPLY_V - hold_v < 2.5, "{hold_v}");
    assert!(gain_per_period < 0.02, "{gain_per_period}");
    let frictionless = PlantParams {
        f_coulomb_n: 0.0,
        k_viscous_n_per_m_s: 0.0,
        irregularity_count: 0,
        ..PlantParams::default()
    };
    for seed in SEEDS {
        let real = one_to_six(presets::ZIEGLER_NICHOLS_PID, true, 0.0, seed);
        print("ZN PID", true, &real);
        let free = one_to_six_on(
            frictionless.clone(),
            presets::ZIEGLER_NICHOLS_PID,
            true,
            seed,
        );
        print("ZN no friction", true, &free);
        assert!(real.rail_fraction > 0.5, "{}", real.rail_fraction);
        assert!(free.dev > 2.0 * real.dev, "{} vs {}", free.dev, real.dev);
        assert!(free.dev > demands::OSCILLATION_MAX_FRACTION, "{}", free.dev);
    }
}

/// Lowest true speed while crossing a friction patch in slow mode, as a
/// fraction of the cruise speed.
fn patch_dip(c: ControllerConfig) -> f64 {
    let mut s = sim(presets::PI_ANTI_WINDUP, 0.0, 1);
    let cruise = mode_setup(&mut s, false);
    park(&mut s, 1);
    command(&mut s, Command::SelectController(c));
    // +0.5 N (a sixth of the Coulomb friction) over 60 mm mid-track.
    s.send(&HostMessage::Sim(SimCommand::InjectFault(
        SimFault::FrictionPatch {
            from_um: 200_000,
            to_um: 260_000,
            extra_mn: 500,
        },
    )))
    .expect("encode");
    command(&mut s, Command::MoveTo { slot: 6 });
    let mut min = f64::INFINITY;
    for _ in 0..2_000 {
        s.step_period();
        let st = s.plant().state();
        if (0.195..0.27).contains(&st.position_m) {
            min = min.min(st.speed_m_s);
        }
        if st.position_m > 0.3 || s.device().state() == SledgeState::Fault {
            break;
        }
    }
    min / cruise
}

#[test]
fn feedback_overcomes_a_friction_patch() {
    // Paper Fig. 17: the PI "is able to overcome the irregularities caused
    // by irregular friction".
    let pi = patch_dip(presets::PI_ANTI_WINDUP);
    let sf = patch_dip(presets::STATE_FEEDBACK);
    println!(
        "slowest speed on a +0.5 N patch (slow mode, % of cruise): PI {:.1}, state feedback {:.1}",
        pi * 100.0,
        sf * 100.0
    );
    assert!(pi > 1.0 - demands::OSCILLATION_MAX_FRACTION, "{pi}");
    assert!(sf > 1.0 - demands::OSCILLATION_MAX_FRACTION, "{sf}");
}

#[test]
fn open_loop_at_the_papers_6_5_v_cannot_break_away_from_rest() {
    // 6.5 V holds 0.16 m/s once moving (model::R_M_M), but breaking the
    // 4.6 N stiction needs 4.6 N / (K_t/(R_a r_M)) ≈ 7.9 V: the core sees
    // voltage without counts and stops the motor with a Stall fault.
    use sledge_core::model::{self, linear};
    let breakaway_v = model::F_STATIC_N / linear::force_per_volt_n();
    assert!(breakaway_v > 6.5, "{breakaway_v}");
    let mut s = sim(presets::PI_ANTI_WINDUP, 0.0, 1);
    mode_setup(&mut s, false);
    park(&mut s, 1);
    command(&mut s, Command::SelectController(presets::OPEN_LOOP_SLOW));
    command(&mut s, Command::MoveTo { slot: 6 });
    let faulted = s.run_until(200, |s| s.device().state() == SledgeState::Fault);
    assert!(faulted);
    assert_eq!(s.device().fault(), Some(sledge_protocol::FaultKind::Stall));
    assert!(s.plant().state().position_m.abs() < 1e-3);
}

/// Slot sequence in both directions, both modes: every move arrives at the
/// slot it was sent to, within 2 mm, below the clamp speed.
#[test]
fn any_slot_to_any_slot_both_directions() {
    for c in [presets::PI_ANTI_WINDUP, presets::STATE_FEEDBACK] {
        for fast in [false, true] {
            let mut s = sim(c, 0.0, 7);
            let cruise = mode_setup(&mut s, fast);
            for to in [4u8, 2, 6, 5, 1, 3] {
                let r = measure_move(&mut s, to, cruise);
                assert_eq!(r.final_state, SledgeState::Arrived, "to {to}");
                assert!(r.arrival_m_s.abs() < demands::CLAMP_SPEED_MAX_M_S);
                s.run_until(500, |s| s.plant().state().stuck);
                let x = s.plant().state().position_m;
                let want = f64::from(to - 1) * sledge_core::model::SLOT_PITCH_M;
                assert!((x - want).abs() < 2e-3, "slot {to}: at {x} m");
                assert_eq!(s.device().slot_held(), to);
                // The clamps engage at rest.
                command(&mut s, Command::Clamp);
                s.run_periods(2);
                assert_eq!(s.device().state(), SledgeState::Clamped);
                command(&mut s, Command::Release);
                s.run_periods(2);
                s.take_messages();
            }
        }
    }
}

#[test]
fn glass_opening_mid_move_drops_to_slow_speed() {
    let mut s = sim(presets::PI_ANTI_WINDUP, 0.0, 4);
    park(&mut s, 1);
    command(&mut s, Command::SetMode(ModeRequest::Auto));
    command(&mut s, Command::MoveTo { slot: 6 });
    s.run_periods(75);
    assert!(s.plant().state().speed_m_s > 0.7);
    s.send(&HostMessage::Sim(SimCommand::SetGlass { open: true }))
        .expect("encode");
    // The reference falls at once (8 m/s², 80 ms to slow cruise). The
    // sledge never stops or reverses, is below 1.25 × slow speed from
    // 100 ms on and within the 10 % band from 200 ms on.
    let mut min = f64::INFINITY;
    let mut max_after_100 = 0.0f64;
    let mut worst_after_200 = 0.0f64;
    for k in 0..100 {
        s.step_period();
        let v = s.plant().state().speed_m_s;
        min = min.min(v);
        if k >= 25 {
            max_after_100 = max_after_100.max(v);
        }
        if k >= 50 {
            worst_after_200 =
                worst_after_200.max((v - demands::SLOW_SPEED_M_S).abs() / demands::SLOW_SPEED_M_S);
        }
    }
    println!(
        "glass opened at 0.8 m/s: lowest {min:.3} m/s, highest after 100 ms {max_after_100:.3} m/s, \
         deviation after 200 ms {:.1} %",
        worst_after_200 * 100.0
    );
    assert!(min > 0.0, "{min}");
    assert!(
        max_after_100 < 1.25 * demands::SLOW_SPEED_M_S,
        "{max_after_100}"
    );
    assert!(
        worst_after_200 < demands::OSCILLATION_MAX_FRACTION,
        "{worst_after_200}"
    );
    let arrived = s.run_until(2_000, |s| s.device().state() == SledgeState::Arrived);
    assert!(arrived);
}

fn vertical(c: ControllerConfig, fast: bool, up: bool) -> MoveResult {
    let mut s = sim(c, 90.0, 5);
    let cruise = mode_setup(&mut s, fast);
    park(&mut s, if up { 1 } else { 6 });
    measure_move(&mut s, if up { 6 } else { 1 }, cruise)
}

#[test]
fn vertical_layout_slow_mode_passes_both_directions() {
    for (name, c) in [
        ("PI vertical", presets::PI_ANTI_WINDUP),
        ("SF vertical", presets::STATE_FEEDBACK),
    ] {
        for up in [true, false] {
            let r = vertical(c, false, up);
            print(if up { name } else { "  (down)" }, false, &r);
            assert_eq!(r.final_state, SledgeState::Arrived);
            assert!(r.travel_s < demands::SLOW_TRAVEL_MAX_S, "{}", r.travel_s);
            assert!(r.dev < demands::OSCILLATION_MAX_FRACTION, "{}", r.dev);
            assert!(r.arrival_m_s.abs() < demands::CLAMP_SPEED_MAX_M_S);
        }
    }
}

#[test]
fn vertical_layout_fast_mode_upwards_cannot_reach_cruise_speed() {
    use sledge_core::model::{self, linear};
    // Steady speed at the full 14 V against gravity on M_sledge, eq. (6):
    let uphill_max = (linear::force_per_volt_n() * model::SUPPLY_V
        - model::F_COULOMB_N
        - model::M_SLEDGE_KG * model::G_M_S2)
        / linear::drag_n_per_m_s();
    assert!(uphill_max < demands::FAST_SPEED_M_S, "{uphill_max}");
    let r = vertical(presets::PI_ANTI_WINDUP, true, true);
    print("PI vertical up", true, &r);
    println!("model bound uphill at 14 V: {uphill_max:.3} m/s");
    assert!(r.peak_m_s < demands::FAST_SPEED_M_S * 0.9, "{}", r.peak_m_s);
    assert!(
        r.peak_m_s > uphill_max * 0.9,
        "{} vs {uphill_max}",
        r.peak_m_s
    );
    // Too slow for the 0.8 s demand, but it still arrives slowly.
    assert!(r.travel_s > demands::FAST_TRAVEL_MAX_S);
    assert_eq!(r.final_state, SledgeState::Arrived);
    assert!(r.arrival_m_s.abs() < demands::CLAMP_SPEED_MAX_M_S);
}

/// Margin over many seeds (friction maps, noise): every run of 20 more
/// seeds meets the demands, and the worst case per controller and mode is
/// printed.
#[test]
fn demands_hold_over_twenty_more_seeds() {
    for (name, c) in [
        ("PI anti-windup", presets::PI_ANTI_WINDUP),
        ("state feedback", presets::STATE_FEEDBACK),
    ] {
        for fast in [false, true] {
            let runs: Vec<MoveResult> = (10..30)
                .map(|seed| one_to_six(c, fast, 0.0, seed))
                .collect();
            for (seed, r) in (10..30).zip(&runs) {
                let limit = if fast {
                    demands::FAST_TRAVEL_MAX_S
                } else {
                    demands::SLOW_TRAVEL_MAX_S
                };
                assert_eq!(r.final_state, SledgeState::Arrived, "{name} seed {seed}");
                assert!(r.travel_s <= limit, "{name} seed {seed}: {} s", r.travel_s);
                assert!(
                    r.dev <= demands::OSCILLATION_MAX_FRACTION,
                    "{name} seed {seed}: {}",
                    r.dev
                );
                assert!(
                    r.arrival_m_s.abs() < demands::CLAMP_SPEED_MAX_M_S,
                    "{name} seed {seed}"
                );
            }
            let worst = runs
                .into_iter()
                .reduce(|w, r| if w.dev >= r.dev { w } else { r })
                .expect("runs");
            print(name, fast, &worst);
        }
    }
}
