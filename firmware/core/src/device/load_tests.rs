//! The stand the device learns by itself: homing's probe against a plant
//! with gravity and end stops, and the downhill stop on a vertical player.

extern crate std;

use super::*;
use crate::io::SensorInputs;
use crate::model::linear;
use sledge_protocol::{encode, Command, HostMessage, MAX_FRAME_LEN};

/// Point mass on the linear model (L_a neglected) with Coulomb friction,
/// stiction, gravity on the sledge (eq. 6) and inelastic end stops 3 mm
/// beyond slots 1 and 6; a shorted motor brakes by its EMF, an open one
/// not at all. Encoder edges timed at 1 µs like the board's capture.
struct StandPlant {
    x_m: f64,
    v_m_s: f64,
    gravity_n: f64,
    f_c_n: f64,
    t_us: u64,
    last_edge_us: u64,
    edge_interval_us: u64,
    count: i32,
    /// Fastest impact on an end stop, m/s (0 = none).
    impact_m_s: f64,
    /// A stretch `(from_m, to_m)` of the track with this much stiction, N
    /// (a tight spot of the guide).
    tight: Option<(f64, f64, f64)>,
}

const STOP_LO_M: f64 = -model::END_STOP_OVERTRAVEL_M;
const STOP_HI_M: f64 = 5.0 * model::SLOT_PITCH_M + model::END_STOP_OVERTRAVEL_M;

impl StandPlant {
    fn new(angle_deg: f64, f_c_n: f64, x_m: f64) -> Self {
        StandPlant {
            x_m,
            v_m_s: 0.0,
            gravity_n: -model::M_SLEDGE_KG * model::G_M_S2 * angle_deg.to_radians().sin(),
            f_c_n,
            t_us: 0,
            last_edge_us: 0,
            edge_interval_us: u16::MAX as u64,
            count: (x_m / model::metres_per_count()).floor() as i32,
            impact_m_s: 0.0,
            tight: None,
        }
    }

    fn sample(&self) -> SensorInputs {
        SensorInputs {
            encoder_count: self.count,
            edge_interval_us: self.edge_interval_us.min(u16::MAX as u64) as u16,
            since_edge_us: (self.t_us - self.last_edge_us).min(u16::MAX as u64) as u16,
            current_ma: 0,
            glass_open: false,
        }
    }

    fn advance(&mut self, out: &ActuatorOutputs) {
        let u = out.pwm_counts as f64 / PWM_PERIOD_COUNTS as f64 * model::SUPPLY_V;
        let f_v = linear::force_per_volt_n();
        let emf = linear::drag_n_per_m_s() - model::K_VISCOUS_N_PER_M_S;
        let h = 1e-5;
        for _ in 0..400 {
            self.t_us = self.t_us.wrapping_add(10);
            if out.clamps_engaged {
                self.v_m_s = 0.0;
                continue;
            }
            let driven = out.pwm_counts != 0 || out.brake;
            let motor = if driven {
                f_v * u - emf * self.v_m_s
            } else {
                0.0
            };
            let push = motor + self.gravity_n;
            let f_static = match self.tight {
                Some((lo, hi, f)) if (lo..hi).contains(&self.x_m) => f,
                _ => model::F_STATIC_N,
            };
            if self.v_m_s == 0.0 {
                if push.abs() <= f_static {
                    continue;
                }
                self.v_m_s = push.signum() * 1e-9;
            }
            let f =
                push - self.f_c_n * self.v_m_s.signum() - model::K_VISCOUS_N_PER_M_S * self.v_m_s;
            let v_new = self.v_m_s + f / model::M_TOTAL_KG * h;
            self.v_m_s = if v_new.signum() != self.v_m_s.signum() {
                0.0
            } else {
                v_new
            };
            self.x_m += self.v_m_s * h;
            if self.x_m <= STOP_LO_M || self.x_m >= STOP_HI_M {
                self.impact_m_s = self.impact_m_s.max(self.v_m_s.abs());
                self.x_m = self.x_m.clamp(STOP_LO_M, STOP_HI_M);
                self.v_m_s = 0.0;
            }
            let c = (self.x_m / model::metres_per_count()).floor() as i32;
            if c != self.count {
                self.count = c;
                self.edge_interval_us = self.t_us - self.last_edge_us;
                self.last_edge_us = self.t_us;
            }
        }
    }
}

fn step(dev: &mut Device, plant: &mut StandPlant, ticks: u32) {
    for _ in 0..ticks {
        let out = dev.tick(&plant.sample());
        plant.advance(&out);
    }
}

fn command(dev: &mut Device, seq: u16, c: Command) {
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(seq, &HostMessage::Command(c), &mut buf).unwrap();
    dev.receive(&buf[..n]);
    while dev.poll_transmit(&mut buf).is_some() {}
}

/// Homes on a stand; the device and plant after `Homed`.
fn homed(angle_deg: f64, f_c_n: f64, controller: ControllerConfig) -> (Device, StandPlant) {
    let mut dev = Device::with_config(
        ID,
        DeviceConfig {
            controller,
            watchdog_ms: 0,
            burst_capture: true,
            ..DeviceConfig::default()
        },
    );
    // Starts 40 mm from the stop, between slots 1 and 2.
    let mut plant = StandPlant::new(angle_deg, f_c_n, 0.04);
    let mut ticks = 0;
    while !dev.is_homed() && ticks < 5_000 {
        step(&mut dev, &mut plant, 1);
        ticks += 1;
    }
    assert!(dev.is_homed(), "{angle_deg}°: not homed");
    // Homing meets the stop by design (at the creep speed).
    assert!(plant.impact_m_s < 0.1, "{}", plant.impact_m_s);
    plant.impact_m_s = 0.0;
    (dev, plant)
}

const ID: Identity = Identity {
    device_id: 0x5EED,
    device_kind: DeviceKind::Board,
    build_id: 1,
    firmware_version: FirmwareVersion {
        major: 0,
        minor: 1,
        patch: 0,
    },
};

#[test]
fn homing_learns_gravity_and_friction_and_ends_at_the_stop() {
    for deg in [-90.0, -45.0, -10.0, 0.0, 10.0, 45.0, 90.0] {
        for f_c in [2.09, model::F_COULOMB_N, 3.87] {
            let (dev, plant) = homed(deg, f_c, presets::PI_ANTI_WINDUP);
            let want_g = plant.gravity_n;
            let l = dev.load();
            let g = l.gravity_force_mn as f64 * 1e-3;
            let c = l.coulomb_force_mn as f64 * 1e-3;
            assert!(
                (g - want_g).abs() < 0.1,
                "{deg}° F_c {f_c}: G {g} vs {want_g}"
            );
            assert!((c - f_c).abs() < 0.1, "{deg}° F_c {f_c}: F_c {c}");
            // `Homed` at the end stop, referenced there.
            assert!(
                plant.x_m - STOP_LO_M < 1e-4,
                "{deg}°: homed at {}",
                plant.x_m
            );
            let expect_um = -(model::END_STOP_OVERTRAVEL_M * 1e6) as i32;
            assert!(
                (dev.position_um() - expect_um).abs() < 120,
                "{}",
                dev.position_um()
            );
        }
    }
}

/// Slot 1 up, with a tight spot where the probe turns back: 14 V cannot
/// lift the sledge out of it uphill (8.2 N of motor against 2.5 N of
/// gravity and 7 N of stiction). The creep back stalls 30 mm short of the
/// stop; homing ends there, on the reference taken at the stop, never
/// moving it to where the sledge stalled (a 31 mm error sent the first
/// fast move into the far stop at 0.8 m/s: `sweep-product-robust` p00).
#[test]
fn a_probe_that_stalls_short_of_the_stop_keeps_the_stops_reference() {
    let mut dev = Device::with_config(
        ID,
        DeviceConfig {
            controller: presets::PI_ANTI_WINDUP,
            watchdog_ms: 0,
            ..DeviceConfig::default()
        },
    );
    // From 80 mm: the seek passes the tight spot moving (no stiction).
    let mut plant = StandPlant::new(-90.0, model::F_COULOMB_N, 0.08);
    plant.tight = Some((0.015, 0.045, 7.0));
    let mut ticks = 0;
    while !dev.is_homed() && ticks < 5_000 {
        step(&mut dev, &mut plant, 1);
        ticks += 1;
    }
    assert!(dev.is_homed(), "not homed");
    assert!(
        plant.x_m > 0.02,
        "the creep back reached the stop: {}",
        plant.x_m
    );
    let true_um = (plant.x_m * 1e6) as i32;
    assert!(
        (dev.position_um() - true_um).abs() < 120,
        "homed at {} µm, the sledge is at {true_um} µm",
        dev.position_um()
    );
}

#[test]
fn a_host_load_skips_the_probe() {
    let load = LoadEstimate {
        gravity_force_mn: -1_000,
        coulomb_force_mn: 2_500,
    };
    let mut dev = Device::with_config(
        ID,
        DeviceConfig {
            load: Some(load),
            ..DeviceConfig::default()
        },
    );
    let mut plant = StandPlant::new(0.0, model::F_COULOMB_N, 0.04);
    let mut towards_slot6 = false;
    while !dev.is_homed() {
        let out = dev.tick(&plant.sample());
        towards_slot6 |= out.pwm_counts > 0;
        plant.advance(&out);
    }
    assert!(!towards_slot6, "no probe");
    assert_eq!(dev.load(), load);
}

#[test]
fn the_vertical_player_stops_downhill_on_the_slot_and_holds_it() {
    for controller in [presets::PI_ANTI_WINDUP, presets::STATE_FEEDBACK] {
        // +90°: slot 6 up; −90°: slot 1 up. Friction −30 %: gravity
        // (2.45 N) beats it, a shorted motor would let the sledge run.
        for (deg, f_c) in [
            (90.0, model::F_COULOMB_N),
            (-90.0, model::F_COULOMB_N),
            (90.0, 2.09),
            (-90.0, 2.09),
        ] {
            let (mut dev, mut plant) = homed(deg, f_c, controller);
            let mut seq = 1;
            for slot in [6u8, 1, 6, 2, 1] {
                seq += 1;
                command(&mut dev, seq, Command::MoveTo { slot });
                let mut t = 0;
                while dev.state() != SledgeState::Arrived && t < 2_000 {
                    step(&mut dev, &mut plant, 1);
                    t += 1;
                }
                let what = std::format!("{deg}° F_c {f_c} {controller:?} → {slot}");
                assert_eq!(dev.state(), SledgeState::Arrived, "{what}");
                // Coasts onto the slot, then is held there for a second
                // without clamps.
                step(&mut dev, &mut plant, 50);
                assert_eq!(plant.v_m_s, 0.0, "{what}: still moving");
                assert_eq!(plant.impact_m_s, 0.0, "{what}: end stop hit");
                let at = plant.x_m;
                step(&mut dev, &mut plant, 250);
                let slot_m = (slot - 1) as f64 * model::SLOT_PITCH_M;
                assert!(
                    (plant.x_m - at).abs() < 2e-4,
                    "{what}: crept {}",
                    plant.x_m - at
                );
                // This plant coasts ~1.8 mm past the slot on a level player
                // too, the bench allows 3 mm).
                assert!(
                    (plant.x_m - slot_m).abs() < 3e-3,
                    "{what}: at {}",
                    plant.x_m
                );
            }
        }
    }
}

#[test]
fn a_burst_on_a_held_slot_steps_from_a_braked_period() {
    let (mut dev, mut plant) = homed(90.0, model::F_COULOMB_N, presets::PI_ANTI_WINDUP);
    command(&mut dev, 2, Command::MoveTo { slot: 3 });
    step(&mut dev, &mut plant, 400);
    assert_eq!(dev.state(), SledgeState::Arrived);
    let hold = dev.tick(&plant.sample());
    assert!(
        hold.pwm_counts > 0 && !hold.brake,
        "{hold:?}: holds against gravity"
    );
    command(&mut dev, 3, Command::CaptureBurst { voltage_mv: 6_000 });
    let first = dev.tick(&plant.sample());
    assert!(first.brake && first.pwm_counts == 0, "{first:?}");
    assert!(!dev.burst_stepping());
    let step_out = dev.tick(&plant.sample());
    assert!(dev.burst_stepping());
    assert!(step_out.pwm_counts > 0, "{step_out:?}");
}
