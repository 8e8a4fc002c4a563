//! The paper's nonlinear sledge model (Sec. 3-4, eq. 1-16) as a simulated
//! bench: DC motor with armature inductance, H-bridge on the 14 V supply,
//! viscous + Coulomb friction with stiction, gravity from the layout angle,
//! end stops, a quadrature encoder read by a 1 MHz capture timer, and a noisy
//! armature-current sensor.
//!
//! # Integration
//! The linear part (eq. 1, 3, 8 and the viscous term of eq. 16) is
//! discretised exactly per sub-step (`PlantParams::step_us`, 50 µs by
//! default) by a matrix exponential, with the Coulomb friction, gravity and
//! armature voltage held over the sub-step (see `disc`). Nonlinear events
//! are located inside the sub-step and the step is split there:
//! * the speed reaching zero: the sledge sticks (Karnopp model). A stuck
//!   sledge stays exactly at rest until the drive force (motor + gravity)
//!   exceeds the static friction (4.6 N), so nothing chatters at zero speed;
//! * the armature current reaching zero while coasting (bridge open);
//! * the end stops (inelastic: the sledge stops there and sticks).
//!
//! # H-bridge
//! Average-voltage model: `pwm_counts ≠ 0` applies
//! `supply · pwm_counts / PWM_PERIOD_COUNTS` (clamped to ±1) and can source
//! and sink current; `brake` shorts the terminals (0 V); `pwm_counts = 0`
//! without brake opens all switches (coast): the current freewheels through
//! two body diodes against the supply until it reaches zero, then the motor
//! is open-circuit. (Regeneration through the diodes when the back-EMF
//! exceeds supply + 2 diode drops is not modelled: on this track it would
//! need more than 2.4 m/s.) Engaged clamps add `clamp_hold_n` of friction.
//!
//! Deterministic: the same parameters, seed and call sequence give the same
//! samples bit for bit.
#![forbid(unsafe_code)]

mod disc;
mod encoder;
mod exact;
mod friction;
mod overrides;
mod params;
mod substep;

pub use exact::{
    EXACT_CRUISE_DV_M_S, EXACT_CRUISE_TRAVEL_M, EXACT_LONG_SEGMENT_US, EXACT_SEGMENT_US,
    EXACT_STEADY_M_S, EXACT_TRAVEL_M,
};
pub use overrides::{OverrideError, Param, PlantOverrides, Setting, DEFAULT_COMPUTE_DELAY_US};
pub use params::{Integrator, PlantParams};

use disc::{Coeffs, Disc};
use encoder::EdgeSpan;
use friction::{FrictionMap, Patch};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64;
use sledge_core::io::{ActuatorOutputs, SensorInputs, PWM_PERIOD_COUNTS};
use sledge_protocol::{SimCommand, SimFault};

/// What the H-bridge does to the motor terminals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// Bridge drives this average armature voltage, V.
    Voltage(f64),
    /// Terminals shorted.
    Brake,
    /// All switches open.
    Coast,
}

impl Drive {
    /// The board's H-bridge: what `outputs` does with a `supply_v` supply.
    pub fn from_outputs(outputs: &ActuatorOutputs, supply_v: f64) -> Self {
        Self::from_outputs_scaled(outputs, supply_v, PWM_PERIOD_COUNTS.unsigned_abs().into())
    }

    /// The same with `period_counts` compare counts meaning full supply.
    pub fn from_outputs_scaled(
        outputs: &ActuatorOutputs,
        supply_v: f64,
        period_counts: u32,
    ) -> Self {
        if outputs.brake {
            Drive::Brake
        } else if outputs.pwm_counts == 0 {
            Drive::Coast
        } else {
            let duty =
                (f64::from(outputs.pwm_counts) / f64::from(period_counts.max(1))).clamp(-1.0, 1.0);
            Drive::Voltage(duty * supply_v)
        }
    }
}

/// Which end stop the sledge rests against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndStop {
    /// Beyond slot 1 (the homing reference).
    Lower,
    /// Beyond the last slot.
    Upper,
}

/// Ground truth of the simulated bench (not visible to the firmware).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    /// Simulated time since construction, µs.
    pub time_us: u64,
    /// Sledge position from slot 1, m.
    pub position_m: f64,
    /// Sledge speed, m/s, positive towards the last slot.
    pub speed_m_s: f64,
    /// Armature current, A.
    pub current_a: f64,
    /// Voltage across the armature terminals in the last sub-step, V.
    pub armature_voltage_v: f64,
    /// Motor force on the wire K_t·i/r_M, N.
    pub motor_force_n: f64,
    /// Held by static friction (or an end stop).
    pub stuck: bool,
    pub end_stop: Option<EndStop>,
    /// Encoder count the board reads.
    pub encoder_count: i32,
    pub glass_open: bool,
    pub clamps_engaged: bool,
    /// Total moving mass including added mass, kg.
    pub moving_mass_kg: f64,
    pub layout_angle_deg: f64,
}

/// The simulated sledge bench.
#[derive(Debug, Clone)]
pub struct Plant {
    p: PlantParams,
    coeffs: Coeffs,
    /// The sub-step's discretisation, made when first needed (the exact
    /// scheme mostly never does).
    step: Option<Disc>,
    /// Discretisations for sub-steps shorter than `step_us`, by length in µs.
    short: Vec<Option<Disc>>,
    /// Discretisations of the exact scheme's segments, by length in µs.
    exact: Vec<(u32, Disc)>,
    friction: FrictionMap,
    patches: Vec<Patch>,
    jam: bool,
    encoder_dead: bool,
    current_high: bool,
    glass_open: bool,
    clamps: bool,
    added_mass_kg: f64,
    layout_angle_deg: f64,
    gravity_n: f64,

    time_us: u64,
    i_a: f64,
    v_m_s: f64,
    x_m: f64,
    stuck: bool,
    u_v: f64,

    enc_offset_m: f64,
    inv_mpc: f64,
    mpc_m: f64,
    lower_stop_m: f64,
    upper_stop_m: f64,
    cell: i64,
    cell_lo_m: f64,
    cell_hi_m: f64,
    count: i64,
    /// Capture times of the last two edges, µs, up to `edge_span`.
    last_edge_us: Option<u64>,
    prev_edge_us: Option<u64>,
    /// The newest integration segment that crossed edges, not yet timed.
    edge_span: Option<EdgeSpan>,
    /// The span before it, when the newest crossed one edge only (its last
    /// edge is then the one before the last), not yet timed.
    older_span: Option<EdgeSpan>,

    noise: Option<Normal<f64>>,
    rng: Pcg64,
}

/// `x.round()` (half away from zero) for |x| < 2^52 without the libm call
/// (the x86-64 baseline has no `roundsd`): the integer part is exact, so is
/// the fraction left. NaN gives 0.0, as `round() as i16` then does.
fn round_small(x: f64) -> f64 {
    let i = x as i64;
    let frac = x - i as f64;
    if frac >= 0.5 {
        (i + 1) as f64
    } else if frac <= -0.5 {
        (i - 1) as f64
    } else {
        i as f64
    }
}

impl Plant {
    /// A bench at rest at `params.initial_position_m`, current zero, encoder
    /// count zero, with friction irregularities and noise drawn from `seed`.
    pub fn new(params: PlantParams, seed: u64) -> Self {
        let mut map_rng = Pcg64::seed_from_u64(seed ^ 0x5eed_f41c_7109_0001);
        let friction = FrictionMap::new(&params, &mut map_rng);
        // Separate streams: the friction map and encoder phase do not shift
        // the noise sequence (and vice versa).
        let rng = Pcg64::seed_from_u64(seed);
        let mpc = params.metres_per_count();
        let phase = {
            use rand::Rng;
            map_rng.gen_range(0.1..0.9)
        };
        let x0 = params
            .initial_position_m
            .clamp(params.lower_stop_m(), params.upper_stop_m());
        let enc_offset_m = x0 - phase * mpc;
        let noise = Normal::new(0.0, params.current_noise_ma)
            .ok()
            .filter(|_| params.current_noise_ma > 0.0);
        let mut plant = Self {
            coeffs: Coeffs::new(&params, params.m_total_kg),
            step: None,
            short: Vec::new(),
            exact: Vec::new(),
            friction,
            patches: Vec::new(),
            jam: false,
            encoder_dead: false,
            current_high: false,
            glass_open: params.glass_open,
            clamps: false,
            added_mass_kg: params.added_mass_kg.max(0.0),
            layout_angle_deg: params.layout_angle_deg,
            gravity_n: 0.0,
            time_us: 0,
            i_a: 0.0,
            v_m_s: 0.0,
            x_m: x0,
            stuck: true,
            u_v: 0.0,
            enc_offset_m,
            inv_mpc: 1.0 / mpc,
            mpc_m: mpc,
            lower_stop_m: params.lower_stop_m(),
            upper_stop_m: params.upper_stop_m(),
            cell: 0,
            cell_lo_m: 0.0,
            cell_hi_m: 0.0,
            count: 0,
            last_edge_us: None,
            prev_edge_us: None,
            edge_span: None,
            older_span: None,
            noise,
            rng,
            p: params,
        };
        plant.p.step_us = plant.p.step_us.max(1);
        plant.set_cell(plant.cell_of(x0));
        plant.rebuild();
        plant
    }

    pub fn params(&self) -> &PlantParams {
        &self.p
    }

    /// Recompute everything that depends on mass and angle.
    fn rebuild(&mut self) {
        let m = self.p.m_total_kg + self.added_mass_kg;
        self.coeffs = Coeffs::new(&self.p, m);
        self.step = None;
        self.short.clear();
        self.exact.clear();
        // eq. (6): positive Φ lifts the last slot, so gravity pulls towards slot 1.
        self.gravity_n = -(self.p.m_sledge_kg + self.added_mass_kg)
            * self.p.g_m_s2
            * self.layout_angle_deg.to_radians().sin();
    }

    pub fn advance(&mut self, outputs: &ActuatorOutputs, duration_us: u32) {
        self.clamps = outputs.clamps_engaged;
        let drive = Drive::from_outputs_scaled(outputs, self.p.supply_v, self.p.pwm_period_counts);
        self.advance_drive(drive, duration_us);
    }

    /// Hold an explicit bridge state for `duration_us` (identification runs
    /// and tests that need voltages finer than one PWM count).
    pub fn advance_drive(&mut self, drive: Drive, duration_us: u32) {
        if self.p.integrator == Integrator::Exact {
            self.advance_exact(drive, duration_us);
        } else {
            self.advance_fixed(drive, duration_us);
        }
    }

    fn end_stop(&self) -> Option<EndStop> {
        if self.x_m <= self.lower_stop_m {
            Some(EndStop::Lower)
        } else if self.x_m >= self.upper_stop_m {
            Some(EndStop::Upper)
        } else {
            None
        }
    }

    /// What the board's sensors read now (advances the noise generator).
    pub fn sample(&mut self) -> SensorInputs {
        self.resolve_edges();
        let sat = |d: u64| u16::try_from(d).unwrap_or(u16::MAX);
        let edge_interval_us = match (self.prev_edge_us, self.last_edge_us) {
            (Some(p), Some(l)) => sat(l.saturating_sub(p)),
            _ => u16::MAX,
        };
        let since_edge_us = self
            .last_edge_us
            .map_or(u16::MAX, |l| sat(self.time_us.saturating_sub(l)));
        SensorInputs {
            encoder_count: self.count as i32,
            edge_interval_us,
            since_edge_us,
            current_ma: self.current_reading_ma(),
            glass_open: self.glass_open,
        }
    }

    /// What the current sensor reads now, mA (noise, full scale, the
    /// sensor fault); a burst capture reads it between control periods.
    pub fn current_reading_ma(&mut self) -> i16 {
        let fs = self.p.current_full_scale_ma.clamp(0.0, f64::from(i16::MAX));
        let mut ma = self.i_a * 1e3;
        if let Some(n) = &self.noise {
            ma += n.sample(&mut self.rng);
        }
        if self.current_high {
            ma = fs;
        }
        round_small(ma.clamp(-fs, fs)) as i16
    }

    /// Simulated time since construction, µs (`state().time_us`).
    pub fn time_us(&self) -> u64 {
        self.time_us
    }

    /// Ground truth now.
    pub fn state(&self) -> PlantState {
        PlantState {
            time_us: self.time_us,
            position_m: self.x_m,
            speed_m_s: self.v_m_s,
            current_a: self.i_a,
            armature_voltage_v: self.u_v,
            motor_force_n: self.p.k_t_nm_per_a / self.p.r_m_m * self.i_a,
            stuck: self.stuck,
            end_stop: self.end_stop(),
            encoder_count: self.count as i32,
            glass_open: self.glass_open,
            clamps_engaged: self.clamps,
            moving_mass_kg: self.p.m_total_kg + self.added_mass_kg,
            layout_angle_deg: self.layout_angle_deg,
        }
    }

    /// Friction irregularity at `x_m` (excluding faults and clamps), N.
    pub fn irregularity_n(&self, x_m: f64) -> f64 {
        self.friction.at(x_m)
    }

    pub fn set_glass_open(&mut self, open: bool) {
        self.glass_open = open;
    }

    /// Extra mass on the sledge (moves with it and is pulled by gravity), kg.
    pub fn set_added_mass_kg(&mut self, kg: f64) {
        self.added_mass_kg = if kg.is_finite() { kg.max(0.0) } else { 0.0 };
        self.rebuild();
    }

    /// Layout angle Φ, degrees; +90 = vertical with the last slot up.
    pub fn set_layout_angle_deg(&mut self, deg: f64) {
        self.layout_angle_deg = if deg.is_finite() { deg } else { 0.0 };
        self.rebuild();
    }

    pub fn inject_fault(&mut self, fault: SimFault) {
        match fault {
            SimFault::Jam => self.jam = true,
            SimFault::CurrentSensorHigh => self.current_high = true,
            SimFault::EncoderDead => self.encoder_dead = true,
            SimFault::FrictionPatch {
                from_um,
                to_um,
                extra_mn,
            } => {
                let (a, b) = (f64::from(from_um) * 1e-6, f64::from(to_um) * 1e-6);
                self.patches.push(Patch {
                    from_m: a.min(b),
                    to_m: a.max(b),
                    extra_n: f64::from(extra_mn) * 1e-3,
                });
            }
        }
    }

    pub fn clear_faults(&mut self) {
        self.jam = false;
        self.current_high = false;
        self.encoder_dead = false;
        self.patches.clear();
    }

    /// Apply a simulation control the device acknowledged.
    pub fn apply(&mut self, cmd: &SimCommand) {
        match *cmd {
            SimCommand::SetGlass { open } => self.set_glass_open(open),
            SimCommand::SetAddedMass { mass_g } => self.set_added_mass_kg(f64::from(mass_g) * 1e-3),
            SimCommand::SetLayoutAngle { angle_mdeg } => {
                self.set_layout_angle_deg(f64::from(angle_mdeg) * 1e-3)
            }
            SimCommand::InjectFault(f) => self.inject_fault(f),
            SimCommand::ClearSimFaults => self.clear_faults(),
            // The simulation's, not the plant's (it sends the truth frames).
            SimCommand::SetTruth { .. } => {}
        }
    }

    /// The MCU rebooted: the encoder count and the capture registers live in
    /// the MCU and start from zero; the mechanics are untouched.
    pub fn reboot_board(&mut self) {
        self.count = 0;
        self.last_edge_us = None;
        self.prev_edge_us = None;
        self.edge_span = None;
        self.older_span = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `round_small` is `f64::round` wherever the current sensor reads.
    #[test]
    fn round_small_is_round() {
        let mut rng = Pcg64::seed_from_u64(5);
        use rand::Rng;
        let mut xs: Vec<f64> = (0..100_000).map(|_| rng.gen_range(-3.5e3..3.5e3)).collect();
        for k in -40_000i32..40_000 {
            let h = f64::from(k) * 0.5;
            xs.extend([h, h.next_up(), h.next_down()]);
        }
        xs.extend([
            0.0,
            -0.0,
            0.49999999999999994,
            -0.49999999999999994,
            32_767.0,
            -32_768.0,
        ]);
        for x in xs {
            assert_eq!(round_small(x) as i16, x.round() as i16, "{x}");
            assert_eq!(round_small(x), x.round() + 0.0, "{x}");
        }
        assert_eq!(round_small(f64::NAN) as i16, f64::NAN.round() as i16);
    }

    /// The fast path must be an optimisation only: the general path on the
    /// same run gives the same state, bit for bit.
    #[test]
    fn fast_path_equals_the_general_path() {
        let params = PlantParams {
            initial_position_m: 0.01,
            ..PlantParams::default()
        };
        let mut fast = Plant::new(params.clone(), 9);
        let mut general = Plant::new(params, 9);
        let drives = [
            Drive::Voltage(14.0),
            Drive::Voltage(6.5),
            Drive::Brake,
            Drive::Voltage(-9.0),
            Drive::Coast,
            Drive::Voltage(12.0),
        ];
        let mut moved_fast = 0;
        for (k, &drive) in drives.iter().cycle().take(60).enumerate() {
            let us = 20_000 + 1_000 * k as u32;
            fast.advance_drive(drive, us);
            let d = general.step_disc();
            for _ in 0..us / general.p.step_us {
                general.substep(drive, &d, general.p.step_us);
            }
            assert_eq!(fast.state(), general.state(), "after drive {k}");
            assert_eq!(fast.sample(), general.sample());
            moved_fast += usize::from(!fast.state().stuck);
        }
        assert!(moved_fast > 20);
    }
}
