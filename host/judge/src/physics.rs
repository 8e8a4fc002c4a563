//! What the physics allows a given plant, whatever the controller.
//!
//! From the model alone (eq. 1, 3, 6, 8, 16 with L_a neglected: its 0.9 ms
//! time constant is 1 % of the mechanical one, and neglecting it only makes
//! the bounds more generous), for a move in direction `d` (+1 towards the
//! last slot) with the full supply U:
//!
//! ```text
//! M·ds/dt = ±K·U − F_c + d·F_g − B·s,    K = K_t/(R_a·r_M),  B = K_f + K_t·K_e/(R_a·r_M²)
//! F_g = −m_s·g·sin Φ  (gravity along the track, positive towards the last slot)
//! ```
//!
//! * **break-away**: the motor at standstill gives at most `K·U`; the sledge
//!   leaves rest in direction `d` only if `K·U + d·F_g > F_s`;
//! * **top speed** `s_top = (K·U − F_c + d·F_g)/B`: a cruise reference the
//!   sledge cannot reach within the oscillation band is missed by every
//!   controller;
//! * **minimum travel time** over a distance D from rest, arriving at most at
//!   the arrival-speed limit: full forward, then full reverse (bang-bang, the
//!   time-optimal control of this first-order system with a bounded input),
//!   switched where full braking just reaches the arrival speed at D.
//!
//! These are lower bounds on what any controller achieves (the firmware's
//! own reference profile and its 4 ms sampling only make things slower), so
//! a run that misses a demand beyond them is `infeasible`, not `fail`.

use sledge_plant::{OverrideError, PlantOverrides, PlantParams, DEFAULT_COMPUTE_DELAY_US};
use sledge_protocol::SimCommand;

/// The plant a plan runs on: the built-in virtual device's
/// ([`PlantParams::bench`]) with the plan's plant settings on top, as
/// `sledge_virtual::SimConfig::of_plan` builds it (a test in `sledge-bench`
/// holds the two equal).
pub fn plant_of(overrides: &PlantOverrides) -> Result<PlantParams, OverrideError> {
    let mut plant = PlantParams::bench();
    let mut compute_delay_us = DEFAULT_COMPUTE_DELAY_US;
    overrides.apply(&mut plant, &mut compute_delay_us)?;
    Ok(plant)
}

/// The plant one run is made on, as the physics sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Physics {
    /// Total moving mass, kg.
    pub mass_kg: f64,
    /// Gravity along the track, N, positive towards the last slot.
    pub gravity_n: f64,
    /// Motor force per volt at standstill, N/V.
    pub force_per_volt_n: f64,
    /// Viscous + back-EMF drag, N/(m/s).
    pub drag_n_per_m_s: f64,
    pub supply_v: f64,
    pub f_static_n: f64,
    pub f_coulomb_n: f64,
    pub slot_pitch_m: f64,
}

impl Physics {
    /// From the plant parameters and the run's setup commands (added mass,
    /// layout angle) as the device would apply them.
    pub fn of(p: &PlantParams, setup: &[SimCommand]) -> Physics {
        let (mut added, mut angle) = (p.added_mass_kg, p.layout_angle_deg);
        for c in setup {
            match *c {
                SimCommand::SetAddedMass { mass_g } => added = f64::from(mass_g) * 1e-3,
                SimCommand::SetLayoutAngle { angle_mdeg } => angle = f64::from(angle_mdeg) * 1e-3,
                _ => {}
            }
        }
        let k = p.k_t_nm_per_a / (p.r_a_ohm * p.r_m_m);
        Physics {
            mass_kg: p.m_total_kg + added,
            gravity_n: -(p.m_sledge_kg + added) * p.g_m_s2 * angle.to_radians().sin(),
            force_per_volt_n: k,
            drag_n_per_m_s: p.k_viscous_n_per_m_s
                + p.k_t_nm_per_a * p.k_e_v_s_per_rad / (p.r_a_ohm * p.r_m_m * p.r_m_m),
            supply_v: p.supply_v,
            f_static_n: p.f_static_n,
            f_coulomb_n: p.f_coulomb_n,
            slot_pitch_m: p.slot_pitch_m,
        }
    }

    pub fn along(&self, d: f64) -> f64 {
        d * self.gravity_n
    }

    /// Whether the motor can move the sledge from rest in direction `d`.
    pub fn breaks_away(&self, d: f64) -> bool {
        self.force_per_volt_n * self.supply_v + self.along(d) > self.f_static_n
    }

    /// Highest steady speed in direction `d`, m/s (0 if it cannot move).
    pub fn top_speed_m_s(&self, d: f64) -> f64 {
        let f = self.force_per_volt_n * self.supply_v - self.f_coulomb_n + self.along(d);
        (f / self.drag_n_per_m_s).max(0.0)
    }

    /// Time from rest at full supply in direction `d` until the speed
    /// reaches `speed_m_s`, s (`None`: it never does). The cruise band can
    /// be above the top speed's reach in the time a profile allows.
    pub fn time_to_speed_s(&self, speed_m_s: f64, d: f64) -> Option<f64> {
        let top = self.top_speed_m_s(d);
        if !self.breaks_away(d) || speed_m_s >= top {
            return None;
        }
        let tau = self.mass_kg / self.drag_n_per_m_s;
        Some(tau * (top / (top - speed_m_s.max(0.0))).ln())
    }

    /// [`Self::min_travel_s`] with the speed held at most `cap_m_s`
    /// (slow mode's band top: a move may not cruise faster), s.
    pub fn min_travel_capped_s(
        &self,
        distance_m: f64,
        d: f64,
        arrival_m_s: f64,
        cap_m_s: f64,
    ) -> Option<f64> {
        let free = self.min_travel_s(distance_m, d, arrival_m_s)?;
        let Some(t_up) = self.time_to_speed_s(cap_m_s, d) else {
            return Some(free);
        };
        let (m, b) = (self.mass_kg, self.drag_n_per_m_s);
        let tau = m / b;
        let s_inf = self.top_speed_m_s(d);
        let x_up = s_inf * (t_up - tau * (1.0 - (-t_up / tau).exp()));
        let a_brake = self.force_per_volt_n * self.supply_v + self.f_coulomb_n - self.along(d);
        let (t_down, x_down) = if cap_m_s <= arrival_m_s {
            (0.0, 0.0)
        } else {
            let r = ((a_brake + b * cap_m_s) / (a_brake + b * arrival_m_s)).ln();
            (
                m / b * r,
                m / b * ((cap_m_s - arrival_m_s) - a_brake / b * r),
            )
        };
        if x_up + x_down >= distance_m {
            // The cap is never reached: as without it.
            return Some(free);
        }
        Some((t_up + t_down + (distance_m - x_up - x_down) / cap_m_s).max(free))
    }

    /// Shortest time to travel `distance_m` in direction `d` from rest,
    /// arriving no faster than `arrival_m_s`; `None` if impossible.
    pub fn min_travel_s(&self, distance_m: f64, d: f64, arrival_m_s: f64) -> Option<f64> {
        if distance_m <= 0.0 {
            return Some(0.0);
        }
        if !self.breaks_away(d) || self.top_speed_m_s(d) <= 0.0 {
            return None;
        }
        let (m, b) = (self.mass_kg, self.drag_n_per_m_s);
        let ku = self.force_per_volt_n * self.supply_v;
        let push = ku - self.f_coulomb_n + self.along(d);
        // Full reverse: M·ds/dt = −A − B·s.
        let a_brake = ku + self.f_coulomb_n - self.along(d);
        if a_brake + b * arrival_m_s <= 0.0 {
            // Gravity downhill beats full braking: it cannot arrive slowly.
            return None;
        }
        // Braking from s to the arrival speed: time and distance (exact).
        let brake = |s: f64| -> (f64, f64) {
            if s <= arrival_m_s {
                return (0.0, 0.0);
            }
            let r = ((a_brake + b * s) / (a_brake + b * arrival_m_s)).ln();
            let t = m / b * r;
            let x = m / b * ((s - arrival_m_s) - a_brake / b * r);
            (t, x)
        };
        // Accelerating (exact exponential steps of the linear ODE).
        let s_inf = push / b;
        let tau = m / b;
        let dt = 1e-4;
        let e = (-dt / tau).exp();
        let (mut t, mut x, mut s) = (0.0f64, 0.0f64, 0.0f64);
        // Braking decelerates by at least A/M at every speed, so it needs at
        // most M·(s² − s_a²)/(2A): where even that falls short (by more than
        // rounding), the exact distance does too, and its logarithm is
        // skipped (the same steps, the same result, a fraction of the cost).
        let brake_at_most =
            |s: f64| (m * (s * s - arrival_m_s * arrival_m_s) / (2.0 * a_brake)).max(0.0);
        let far = |x: f64, s: f64| x + brake_at_most(s) * (1.0 + 1e-9) + 1e-12 < distance_m;
        if a_brake > 0.0 {
            // The steps are exact, so step n is the closed form at n·dt (up
            // to rounding): jump, by bisection, to two steps before the
            // last one the shortcut below would take, instead of stepping
            // there (thousands of steps per move).
            let at = |n: f64| {
                let t = n * dt;
                let decay = (-t / tau).exp();
                (s_inf * (t - tau * (1.0 - decay)), s_inf * (1.0 - decay))
            };
            let (mut lo, mut hi) = (0.0f64, 1e7);
            while hi - lo > 1.0 {
                let mid = ((lo + hi) * 0.5).floor();
                let (xm, sm) = at(mid);
                if far(xm, sm) {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let n = (lo - 2.0).max(0.0);
            (x, s) = at(n);
            t = n * dt;
        }
        while t < 1_000.0 {
            if a_brake > 0.0 && far(x, s) {
                let s1 = s_inf + (s - s_inf) * e;
                x += s_inf * dt + (s - s_inf) * tau * (1.0 - e);
                s = s1;
                t += dt;
                continue;
            }
            let (tb, xb) = brake(s);
            if x + xb >= distance_m {
                // Overshot the switch by < one step: a bound within 0.1 ms.
                return Some(t + tb);
            }
            if s <= arrival_m_s && x >= distance_m {
                return Some(t);
            }
            let s1 = s_inf + (s - s_inf) * e;
            x += s_inf * dt + (s - s_inf) * tau * (1.0 - e);
            s = s1;
            t += dt;
        }
        None
    }
}

/// Why a sledge that cannot leave rest is stuck.
pub fn stuck_why(phys: &Physics) -> String {
    format!(
        "the motor cannot break the sledge away: stall force {:.2} N at {} V vs static friction {} N, gravity {:.2} N",
        phys.force_per_volt_n * phys.supply_v,
        phys.supply_v,
        phys.f_static_n,
        phys.gravity_n
    )
}
