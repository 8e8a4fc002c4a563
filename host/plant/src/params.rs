//! Every plant parameter with its source. Physical values come from
//! `sledge_core::model` (the paper, Sec. 3-4); the bench-only values (sensor
//! noise, friction irregularities, end-stop travel, integration step) are
//! assumptions of this simulator and say so.

use sledge_core::model;

/// How the plant integrates between control updates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Integrator {
    /// Fixed sub-steps of `step_us` (50 µs), each discretised exactly with
    /// the friction of its start; encoder edges timed by linear
    /// interpolation inside the sub-step. The reference: what every
    /// recording and paper-result test was made with.
    #[default]
    FixedStep,
    /// The same exact discretisation over whole segments between events
    /// (at most [`crate::EXACT_SEGMENT_US`]; a whole period at rest,
    /// creeping, or at a steady cruise: the voltage is held over the 200 µs
    /// and 3,800 µs parts of a period), the position-dependent friction
    /// taken at the segment's predicted midpoint (for a whole-period
    /// segment, its mean over the predicted path), stick/slip and the freewheel current located
    /// inside the segment as before, and the last encoder edges timed on a
    /// Hermite curve through the segment's end states (speeds, and for a
    /// long segment whose speed changes, accelerations). ~15× fewer steps;
    /// agreement with `FixedStep` is tested in `tests/integrators.rs`.
    Exact,
}

/// Parameters of the simulated bench. All fields carry their unit.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantParams {
    /// Armature resistance R_a, Ω (eq. 1).
    pub r_a_ohm: f64,
    /// Armature inductance L_a, H (eq. 1).
    pub l_a_h: f64,
    /// Torque constant K_t, N·m/A (eq. 3).
    pub k_t_nm_per_a: f64,
    /// EMF constant K_e, V·s/rad (eq. 3).
    pub k_e_v_s_per_rad: f64,
    /// Motor shaft (capstan) radius r_M, m (eq. 8; derived in `model`).
    pub r_m_m: f64,
    /// Total equivalent moving mass M_t without added mass, kg (eq. 8, 14).
    pub m_total_kg: f64,
    /// Mass gravity acts on (sledge + pickup), kg (eq. 6; `model::M_SLEDGE_KG`).
    pub m_sledge_kg: f64,
    /// Static friction to break away from rest, N (eq. 16).
    pub f_static_n: f64,
    /// Coulomb friction while moving, N (eq. 16).
    pub f_coulomb_n: f64,
    /// Viscous friction coefficient, N/(m/s) (eq. 16).
    pub k_viscous_n_per_m_s: f64,
    /// H-bridge supply, V (Sec. 4.3.1).
    pub supply_v: f64,
    /// Forward drop of one H-bridge body diode, V. Bench assumption: only
    /// matters while coasting (all switches off), when the armature current
    /// freewheels against the supply through two diodes until it reaches 0.
    pub diode_drop_v: f64,
    /// Standard gravity, m/s².
    pub g_m_s2: f64,

    /// Encoder counts per motor revolution (quadrature edges).
    pub encoder_counts_per_rev: u32,
    /// PWM compare counts that mean full supply (`io::PWM_PERIOD_COUNTS`,
    /// the core's period register; another value is a bridge mismatch test).
    pub pwm_period_counts: u32,
    /// Distance between neighbouring slots, m.
    pub slot_pitch_m: f64,
    /// Number of slots; slot 1 sits at x = 0, slot n at (n-1)·pitch.
    pub slot_count: u8,
    /// How far the end stops sit beyond slot 1 and beyond the last slot, m
    /// (`model::END_STOP_OVERTRAVEL_M`): the core homes against the slot-1 stop.
    pub end_stop_overtravel_m: f64,
    /// Where the sledge rests at power-up, m from slot 1.
    pub initial_position_m: f64,

    /// Standard deviation of the armature-current sensor noise, mA. Bench
    /// assumption (shunt + 12-bit ADC on a PWM-driven motor).
    pub current_noise_ma: f64,
    /// What the current sensor reads when shorted high (and its clip), mA.
    /// Bench assumption: well above the 1.26 A stall current at 14 V.
    pub current_full_scale_ma: f64,

    /// Number of position-dependent friction bumps along the track. The
    /// paper blames the few speed peaks of Fig. 19 on irregular friction from
    /// wear (Sec. 6.3); the bench reproduces that with seeded bumps.
    pub irregularity_count: u32,
    /// Largest bump height, N (each bump is uniform in [0.2, 1]× this).
    pub irregularity_max_n: f64,
    /// Bump width range (Gaussian σ), m.
    pub irregularity_width_min_m: f64,
    pub irregularity_width_max_m: f64,

    /// Friction the engaged clamps add, N (holds the sledge in place).
    pub clamp_hold_n: f64,
    /// Friction the `Jam` fault adds, N (far above anything 14 V can push).
    pub jam_n: f64,

    /// Integration sub-step, µs. Small against L_a/R_a ≈ 0.87 ms; the
    /// linear part is discretised exactly (see `Plant`), so 50 µs is accurate.
    pub step_us: u32,
    /// Which integration scheme (`Exact` for sweeps; see [`Integrator`]).
    pub integrator: Integrator,

    /// Extra mass on the sledge at start, kg (`SimCommand::SetAddedMass`).
    pub added_mass_kg: f64,
    /// Layout angle Φ at start, degrees; +90 = vertical with slot 6 up (eq. 6).
    pub layout_angle_deg: f64,
    /// Glass cover open at start.
    pub glass_open: bool,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            r_a_ohm: model::R_A_OHM,
            l_a_h: model::L_A_H,
            k_t_nm_per_a: model::K_T_NM_PER_A,
            k_e_v_s_per_rad: model::K_E_V_S_PER_RAD,
            r_m_m: model::R_M_M,
            m_total_kg: model::M_TOTAL_KG,
            m_sledge_kg: model::M_SLEDGE_KG,
            f_static_n: model::F_STATIC_N,
            f_coulomb_n: model::F_COULOMB_N,
            k_viscous_n_per_m_s: model::K_VISCOUS_N_PER_M_S,
            supply_v: model::SUPPLY_V,
            diode_drop_v: 0.7,
            g_m_s2: model::G_M_S2,
            encoder_counts_per_rev: model::ENCODER_COUNTS_PER_REV,
            pwm_period_counts: sledge_core::io::PWM_PERIOD_COUNTS.unsigned_abs().into(),
            slot_pitch_m: model::SLOT_PITCH_M,
            slot_count: model::SLOT_COUNT,
            end_stop_overtravel_m: model::END_STOP_OVERTRAVEL_M,
            initial_position_m: 2.5 * model::SLOT_PITCH_M,
            current_noise_ma: 5.0,
            current_full_scale_ma: 3_000.0,
            irregularity_count: 8,
            irregularity_max_n: 0.15,
            irregularity_width_min_m: 1e-3,
            irregularity_width_max_m: 5e-3,
            clamp_hold_n: 50.0,
            jam_n: 1_000.0,
            step_us: 50,
            integrator: Integrator::FixedStep,
            added_mass_kg: 0.0,
            layout_angle_deg: 0.0,
            glass_open: false,
        }
    }
}

impl PlantParams {
    /// The paper's ideal model: no sensor noise, no friction irregularities.
    /// Validation against the paper's equations uses this.
    pub fn ideal() -> Self {
        Self {
            current_noise_ma: 0.0,
            irregularity_count: 0,
            ..Self::default()
        }
    }

    /// The built-in virtual device's plant before a run's settings: what
    /// `sledge-bench virtual` with no options builds from its defaults
    /// (millimetre arguments, hence the `* 1e3 * 1e-3`, kept so the figures
    /// are bit for bit those of the CLI's construction). The judge's plant
    /// and the sweeps' devices both start here.
    pub fn bench() -> Self {
        Self {
            encoder_counts_per_rev: model::ENCODER_COUNTS_PER_REV,
            initial_position_m: 2.5 * model::SLOT_PITCH_M * 1e3 * 1e-3,
            added_mass_kg: 0.0,
            layout_angle_deg: 0.0,
            glass_open: false,
            slot_pitch_m: model::SLOT_PITCH_M * 1e3 * 1e-3,
            ..Self::default()
        }
    }

    /// Sledge travel per encoder count, m.
    pub fn metres_per_count(&self) -> f64 {
        2.0 * std::f64::consts::PI * self.r_m_m / f64::from(self.encoder_counts_per_rev.max(1))
    }

    /// Position of the slot-1 end stop, m.
    pub fn lower_stop_m(&self) -> f64 {
        -self.end_stop_overtravel_m
    }

    /// Position of the end stop beyond the last slot, m.
    pub fn upper_stop_m(&self) -> f64 {
        f64::from(self.slot_count.saturating_sub(1)) * self.slot_pitch_m
            + self.end_stop_overtravel_m
    }

    /// Position of slot `n` (1-based), m.
    pub fn slot_position_m(&self, n: u8) -> f64 {
        f64::from(n.saturating_sub(1)) * self.slot_pitch_m
    }
}
