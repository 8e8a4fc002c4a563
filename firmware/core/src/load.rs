//! What homing learns about the stand: the gravity force along the track
//! and the Coulomb friction, from the drive needed to creep each way.
//!
//! A board does not know whether the player stands horizontally or
//! vertically (the case study's Fig. 1; eq. 6's `m·g·sin Φ`), nor how its
//! friction drifted from eq. 16. Homing creeps at one speed towards slot 6
//! and back to the end stop (see `device::motion`); in steady state, with
//! L_a neglected (eq. 10) and the force balance of eq. 15 plus gravity,
//!
//! ```text
//! F_v·u₊ − d·v₊   = F_c − G     (towards slot 6)
//! F_v·|u₋| − d·|v₋| = F_c + G   (towards slot 1)
//! ```
//!
//! with `F_v = K_t/(R_a r_M)`, `d = K_t K_e/(R_a r_M²) + K_f` and `G` the
//! gravity force along +. Half the difference is `G`, half the sum `F_c`.
//! Two equations cannot split the friction itself by direction: what
//! differs by direction is the resistance `F_c − dir·G`, and that is what
//! the stop rule and the braking use ([`LoadEstimate::resistance_mn`]).
//!
//! The tick only adds ([`Creep::add`]); the divisions run when a move
//! starts (command context), never in the 250 Hz path.

use crate::fixed::{const_i16, const_i32};
use crate::model::{self, linear};

/// Force per volt at standstill, mN per mV in Q12 (`F_v`, 0.584 N/V).
const FORCE_PER_MV_Q12: i32 = const_i32(linear::force_per_volt_n() * 4_096.0);
/// Speed drag (EMF + viscous), mN per (mm/s) in Q12 (`d`, 5.04 N/(m/s)).
const DRAG_PER_MM_S_Q12: i32 = const_i32(linear::drag_n_per_m_s() * 4_096.0);
/// mV per mN in Q12 (`1/F_v`), for the voltage that cancels a force.
const MV_PER_MN_Q12: i32 = const_i32(4_096.0 / linear::force_per_volt_n());
/// Encoder resolution, nm per count.
const NM_PER_COUNT: i32 = const_i32(model::metres_per_count() * 1e9);
/// Control period, µs (nm/µs = mm/s).
const TS_US: i32 = const_i32(model::TS_S * 1e6);

/// Gravity below this (≈ 7° of tilt for the 0.25 kg sledge) is left to the
/// integral action: no holding voltage, the stop rule and braking take it
/// as resistance. Keeps a horizontal player exactly as before.
pub const GRAVITY_DEADBAND_MN: i16 = 300;
/// Fewest steady creep periods per direction for an estimate (80 ms).
pub const MIN_CREEP_TICKS: u16 = 20;
/// A resistance beyond this is no creep on this sledge (a jam, a stop hit
/// while measuring), nor is a negative friction: the compiled model is
/// kept. 14 V pushes 8.2 N.
const FORCE_PLAUSIBLE_MN: i32 = 9_000;

/// Why homing's creeps gave no estimate (the compiled model is used).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProbeError {
    /// Fewer than [`MIN_CREEP_TICKS`] steady periods one way, or no motion.
    TooShort,
    /// A resistance outside what the motor can push: not a free creep.
    Implausible,
}

/// The stand as the firmware uses it: gravity along the track and the
/// Coulomb friction, mN. A host may set it (`DeviceConfig::load`); else
/// homing measures it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LoadEstimate {
    /// Gravity force along + (towards slot 6), mN: negative when slot 6
    /// is up (eq. 6 with Φ > 0).
    pub gravity_force_mn: i16,
    /// Coulomb friction while moving, mN (eq. 16's 2.98 N nominally).
    pub coulomb_force_mn: i16,
}

impl LoadEstimate {
    /// The paper's horizontal player (Sec. 4.3.2).
    pub const NOMINAL: LoadEstimate = LoadEstimate {
        gravity_force_mn: 0,
        coulomb_force_mn: const_i16(model::F_COULOMB_N * 1e3),
    };

    /// What a move in direction `dir` (±1) works with (see [`Along`]).
    pub fn along(&self, dir: i8) -> Along {
        let g_along = dir as i32 * self.gravity_force_mn as i32;
        let f_c = self.coulomb_force_mn as i32;
        let hold_mv = self.gravity_voltage_mv();
        // Downhill beyond the deadband: gravity cancelled while coasting.
        let coast_mv = if g_along > 0 { hold_mv } else { 0 };
        Along {
            resistance_mn: f_c - g_along,
            coast_resistance_mn: if coast_mv != 0 { f_c } else { f_c - g_along },
            hold_mv,
            coast_mv,
        }
    }

    /// Voltage that cancels gravity, mV (0 inside the deadband): the
    /// feed-forward a move starts from and what holds a sledge on a slot
    /// until the clamps engage (a shorted motor lets it creep downhill).
    pub fn gravity_voltage_mv(&self) -> i16 {
        if self.gravity_force_mn.unsigned_abs() < GRAVITY_DEADBAND_MN as u16 {
            return 0;
        }
        // |G| ≤ 9 N: ±15.4 V before the clamp, product < 2^26.
        let mv = -(self.gravity_force_mn as i32 * MV_PER_MN_Q12) >> 12;
        mv.clamp(
            -(model::SUPPLY_V as i32 * 1_000),
            model::SUPPLY_V as i32 * 1_000,
        ) as i16
    }
}

/// The stand as one direction of travel sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Along {
    /// Force resisting the motion while the motor drives: the friction
    /// minus gravity's pull along it, mN (what braking has on its side).
    pub resistance_mn: i32,
    /// The same while the sledge coasts onto a slot with `coast_mv`
    /// applied: downhill only the friction (gravity cancelled), uphill
    /// gravity helps stop.
    pub coast_resistance_mn: i32,
    /// [`LoadEstimate::gravity_voltage_mv`]: the feed-forward a move starts
    /// from, and what holds the sledge on its slot.
    pub hold_mv: i16,
    /// While coasting onto the slot: downhill (beyond the deadband) the
    /// gravity voltage, since a shorted motor lets gravity run the sledge
    /// past the slot; uphill 0 V (the motor shorted), gravity brakes too.
    pub coast_mv: i16,
}

/// One creep of homing: the sums of the steady periods.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Creep {
    /// Sum of the commanded voltages, mV.
    sum_mv: i32,
    /// Encoder counts travelled (signed; a creep is a few hundred).
    counts: i16,
    ticks: u16,
}

impl Creep {
    pub const EMPTY: Creep = Creep {
        sum_mv: 0,
        counts: 0,
        ticks: 0,
    };

    /// One steady period: its voltage and its encoder counts. Additions
    /// only (this runs in the tick); saturates after 2 minutes.
    pub fn add(&mut self, voltage_mv: i16, delta_counts: i32) {
        if self.ticks < u16::MAX {
            self.sum_mv = self.sum_mv.saturating_add(voltage_mv as i32);
            let d = delta_counts.clamp(i16::MIN as i32, i16::MAX as i32) as i16;
            self.counts = self.counts.saturating_add(d);
            self.ticks += 1;
        }
    }

    pub fn ticks(&self) -> u16 {
        self.ticks
    }

    /// The force that resisted this creep, mN: `F_v·u − d·v` along the
    /// motion, from the mean voltage and speed. `None` if too short or
    /// not moving.
    fn resistance_mn(&self) -> Option<i32> {
        if self.ticks < MIN_CREEP_TICKS || self.counts == 0 {
            return None;
        }
        let n = self.ticks as i32;
        let mean_mv = self.sum_mv / n;
        // Q4 mm/s: counts · nm / (ticks · µs) · 16; |counts| < 2^15
        // keeps the product in i32.
        let counts = self.counts.max(-i16::MAX) as i32;
        let v_q4 = counts * NM_PER_COUNT / (n * TS_US / 16);
        // Along the motion: a downhill creep whose gravity beats the
        // friction brakes (u against v), its resistance is negative.
        let drive = (mean_mv * FORCE_PER_MV_Q12) >> 12;
        let drive = if counts < 0 { -drive } else { drive };
        let drag = (v_q4.abs() * DRAG_PER_MM_S_Q12) >> 16;
        Some(drive - drag)
    }
}

/// Homing's two creeps, towards slot 6 and back towards slot 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoadProbe {
    pub out: Creep,
    pub back: Creep,
}

impl LoadProbe {
    pub const EMPTY: LoadProbe = LoadProbe {
        out: Creep::EMPTY,
        back: Creep::EMPTY,
    };

    /// Gravity and friction from the two creeps.
    pub fn estimate(&self) -> Result<LoadEstimate, ProbeError> {
        let up = self.out.resistance_mn().ok_or(ProbeError::TooShort)?;
        let down = self.back.resistance_mn().ok_or(ProbeError::TooShort)?;
        let plausible = -FORCE_PLAUSIBLE_MN..=FORCE_PLAUSIBLE_MN;
        if !plausible.contains(&up) || !plausible.contains(&down) || up + down < 0 {
            return Err(ProbeError::Implausible);
        }
        // up = F_c − G, down = F_c + G.
        Ok(LoadEstimate {
            gravity_force_mn: ((down - up) >> 1) as i16,
            coulomb_force_mn: ((down + up) >> 1) as i16,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A creep at `v` m/s held by `u` V for `n` periods.
    fn creep(u_v: f64, v_m_s: f64, n: u16) -> Creep {
        let mut c = Creep::EMPTY;
        let per_tick = v_m_s * model::TS_S / model::metres_per_count();
        let mut travelled = 0.0;
        let mut counted = 0i32;
        for _ in 0..n {
            travelled += per_tick;
            let now = travelled.round() as i32;
            c.add((u_v * 1e3) as i16, now - counted);
            counted = now;
        }
        c
    }

    /// The steady voltage of a creep at `v` (signed) against `f_c` and a
    /// gravity force `g` along +.
    fn steady_u(v: f64, f_c: f64, g: f64) -> f64 {
        (linear::drag_n_per_m_s() * v + f_c * v.signum() - g) / linear::force_per_volt_n()
    }

    #[test]
    fn two_creeps_give_gravity_and_friction() {
        let m_g = model::M_SLEDGE_KG * model::G_M_S2;
        for deg in [-90.0f64, -45.0, -10.0, 0.0, 30.0, 90.0] {
            let g = -m_g * deg.to_radians().sin();
            // 2 N at ±90°: gravity (2.45 N) beats the friction downhill.
            for f_c in [2.0, 2.98, 3.9] {
                let p = LoadProbe {
                    out: creep(steady_u(0.08, f_c, g), 0.08, 60),
                    back: creep(steady_u(-0.08, f_c, g), -0.08, 60),
                };
                let e = p.estimate().unwrap();
                let eg = e.gravity_force_mn as f64 * 1e-3;
                let ec = e.coulomb_force_mn as f64 * 1e-3;
                assert!((eg - g).abs() < 0.05, "{deg}°: G {eg} vs {g}");
                assert!((ec - f_c).abs() < 0.05, "{deg}°: F_c {ec} vs {f_c}");
            }
        }
    }

    #[test]
    fn short_or_blocked_creeps_give_no_estimate() {
        let p = LoadProbe {
            out: creep(5.0, 0.08, 5),
            back: creep(-5.0, -0.08, 60),
        };
        assert_eq!(p.estimate(), Err(ProbeError::TooShort));
        let p = LoadProbe {
            out: creep(14.0, 0.0, 60),
            back: creep(-5.0, -0.08, 60),
        };
        assert_eq!(p.estimate(), Err(ProbeError::TooShort));
        // Pushed along by 14 V and still that slow back: a negative
        // friction, no free creep.
        let p = LoadProbe {
            out: creep(5.0, 0.08, 60),
            back: creep(14.0, -0.08, 60),
        };
        assert_eq!(p.estimate(), Err(ProbeError::Implausible));
    }

    #[test]
    fn the_gravity_voltage_cancels_gravity_beyond_the_deadband() {
        let flat = LoadEstimate {
            gravity_force_mn: 200,
            ..LoadEstimate::NOMINAL
        };
        assert_eq!(flat.gravity_voltage_mv(), 0);
        assert_eq!(flat.along(1).coast_resistance_mn, 2_980 - 200);
        assert_eq!(flat.along(-1).coast_resistance_mn, 2_980 + 200);
        assert_eq!(flat.along(-1).coast_mv, 0);
        let vertical = LoadEstimate {
            gravity_force_mn: -2_452,
            ..LoadEstimate::NOMINAL
        };
        let u = vertical.gravity_voltage_mv() as f64 * 1e-3;
        assert!((u * linear::force_per_volt_n() - 2.452).abs() < 0.01, "{u}");
        // Slot 6 up: towards slot 1 is downhill, gravity cancelled.
        let (up, down) = (vertical.along(1), vertical.along(-1));
        assert_eq!(up.coast_mv, 0);
        assert_eq!(down.coast_mv, vertical.gravity_voltage_mv());
        assert_eq!(up.hold_mv, down.coast_mv);
        assert_eq!(up.coast_resistance_mn, 2_980 + 2_452);
        assert_eq!(down.coast_resistance_mn, 2_980);
        assert_eq!(up.resistance_mn, 2_980 + 2_452);
        assert_eq!(down.resistance_mn, 2_980 - 2_452);
    }
}
