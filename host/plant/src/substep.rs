//! The fixed-step scheme and the physics it shares with the exact one: the
//! bridge's electrical regimes, friction with faults and clamps, and a
//! sub-step split at its events (stop, break-away, freewheel end, end
//! stop).

use crate::disc::Disc;
use crate::{Drive, EndStop, Plant};

#[derive(Debug, Clone, Copy)]
pub(crate) enum Elec {
    /// Bridge holds the terminal voltage.
    Driven(f64),
    /// Coasting with current flowing: terminals clamped by the diodes; the
    /// current stops at zero.
    Freewheel(f64),
    /// Coasting with no current.
    Open,
}

/// Below this the rest of a split sub-step is dropped, s.
const MIN_SEGMENT_S: f64 = 1e-12;

impl Plant {
    /// The discretisation of one `step_us` sub-step.
    pub(crate) fn step_disc(&mut self) -> Disc {
        match self.step {
            Some(d) => d,
            None => {
                let d = self.coeffs.disc(f64::from(self.p.step_us) * 1e-6);
                self.step = Some(d);
                d
            }
        }
    }

    /// [`Integrator::FixedStep`]: sub-steps of `step_us`.
    pub(crate) fn advance_fixed(&mut self, drive: Drive, duration_us: u32) {
        let step = self.p.step_us;
        let mut left = duration_us;
        let d = self.step_disc();
        let driven_v = match drive {
            Drive::Voltage(u) if u.is_finite() => Some(u.clamp(-self.p.supply_v, self.p.supply_v)),
            Drive::Brake => Some(0.0),
            _ => None,
        };
        let plain_friction = self.patches.is_empty() && !self.jam && !self.clamps;
        while left >= step {
            let fast = match driven_v {
                Some(u) if plain_friction && !self.stuck => self.fast_substep(u, &d, step),
                _ => false,
            };
            if !fast {
                self.substep(drive, &d, step);
            }
            left -= step;
        }
        if left > 0 {
            let k = left as usize;
            if self.short.len() < step as usize {
                self.short = vec![None; step as usize];
            }
            let d = match self.short[k] {
                Some(d) => d,
                None => {
                    let d = self.coeffs.disc(f64::from(left) * 1e-6);
                    self.short[k] = Some(d);
                    d
                }
            };
            self.substep(drive, &d, left);
        }
    }

    /// The common case, moving under a driven bridge with no event in the
    /// sub-step, computed exactly as `segment` would (same operations, same
    /// result bit for bit) without its case analysis. Returns false, with
    /// nothing changed, when the general path is needed.
    #[inline]
    fn fast_substep(&mut self, u: f64, d: &Disc, h_us: u32) -> bool {
        let dir = if self.v_m_s > 0.0 {
            1.0
        } else if self.v_m_s < 0.0 {
            -1.0
        } else {
            return false;
        };
        let x = self.x_m;
        let fc = self.p.f_coulomb_n + self.friction.at(x);
        let force = self.gravity_n - dir * fc;
        let (i1, v1, x1) = d.moving(&[self.i_a, self.v_m_s, x, u, force]);
        if v1 * dir <= 0.0 || x1 <= self.lower_stop_m || x1 >= self.upper_stop_m {
            return false;
        }
        self.u_v = u;
        let t0 = self.time_us as f64;
        self.edges(x, x1, t0, t0 + d.h_s * 1e6);
        self.i_a = i1;
        self.v_m_s = v1;
        self.x_m = x1;
        self.time_us += u64::from(h_us);
        true
    }

    pub(crate) fn substep(&mut self, drive: Drive, d: &Disc, h_us: u32) {
        let t0 = self.time_us as f64;
        self.segment(drive, d, t0, 0);
        self.time_us += u64::from(h_us);
    }

    /// Friction added on top of the paper's values over the path from
    /// `xa` to `xb`, N: the bumps' mean over it, the rest at its middle.
    pub(crate) fn extra_friction_over_n(&self, xa: f64, xb: f64) -> f64 {
        self.plus_fault_friction_n(self.friction.mean(xa, xb), 0.5 * (xa + xb))
    }

    /// Friction added on top of the paper's values at `x`, N.
    pub(crate) fn extra_friction_n(&self, x: f64) -> f64 {
        self.plus_fault_friction_n(self.friction.at(x), x)
    }

    /// `f` plus the friction of the injected faults and the clamps at `x`, N.
    pub(crate) fn plus_fault_friction_n(&self, mut f: f64, x: f64) -> f64 {
        for p in &self.patches {
            if x >= p.from_m && x <= p.to_m {
                f += p.extra_n;
            }
        }
        if self.jam {
            f += self.p.jam_n;
        }
        if self.clamps {
            f += self.p.clamp_hold_n;
        }
        f
    }

    pub(crate) fn elec(&self, drive: Drive) -> Elec {
        match drive {
            Drive::Voltage(u) => Elec::Driven(if u.is_finite() {
                u.clamp(-self.p.supply_v, self.p.supply_v)
            } else {
                0.0
            }),
            Drive::Brake => Elec::Driven(0.0),
            Drive::Coast => {
                if self.i_a == 0.0 {
                    Elec::Open
                } else {
                    Elec::Freewheel(
                        -self.i_a.signum() * (self.p.supply_v + 2.0 * self.p.diode_drop_v),
                    )
                }
            }
        }
    }

    /// Integrate over `d.h_s` starting at time `t0_us`, splitting at events.
    fn segment(&mut self, drive: Drive, d: &Disc, t0_us: f64, depth: u8) {
        let h = d.h_s;
        let elec = self.elec(drive);
        let x = self.x_m;
        let extra = self.extra_friction_n(x);
        let fc = self.p.f_coulomb_n + extra;
        let fs = self.p.f_static_n + extra;
        self.u_v = match elec {
            Elec::Driven(u) | Elec::Freewheel(u) => u,
            Elec::Open => self.p.k_e_v_s_per_rad * self.v_m_s / self.p.r_m_m,
        };

        let dir = if self.stuck {
            let f_net = self.p.k_t_nm_per_a / self.p.r_m_m * self.i_a + self.gravity_n;
            let breakaway = match self.end_stop() {
                Some(EndStop::Lower) => f_net > fs,
                Some(EndStop::Upper) => f_net < -fs,
                None => f_net.abs() > fs,
            };
            if !breakaway {
                self.stuck_electrical(elec, d.e_el);
                return;
            }
            self.stuck = false;
            f_net.signum()
        } else {
            self.v_m_s.signum()
        };
        let force = self.gravity_n - dir * fc;

        let (i1, v1, x1, e_m_used) = match elec {
            Elec::Open => {
                let (v1, x1) = self.open_mechanical(force, h, d.e_m);
                (0.0, v1, x1, true)
            }
            Elec::Driven(u) | Elec::Freewheel(u) => {
                let (i1, v1, x1) = d.moving(&[self.i_a, self.v_m_s, x, u, force]);
                (i1, v1, x1, false)
            }
        };

        // Earliest event inside the segment, as a fraction of it.
        let mut alpha = f64::INFINITY;
        let mut v_event = false;
        if v1 * dir <= 0.0 {
            alpha = if e_m_used {
                self.open_stop_fraction(force, h)
            } else {
                let dv = self.v_m_s - v1;
                if dv != 0.0 {
                    (self.v_m_s / dv).clamp(0.0, 1.0)
                } else {
                    0.0
                }
            };
            v_event = true;
        }
        let mut i_event = false;
        if let Elec::Freewheel(_) = elec {
            if i1 * self.i_a.signum() <= 0.0 {
                let di = self.i_a - i1;
                let a = if di != 0.0 {
                    (self.i_a / di).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                if a < alpha {
                    alpha = a;
                    v_event = false;
                    i_event = true;
                }
            }
        }

        if !(v_event || i_event) {
            self.commit(i1, v1, x1, t0_us, t0_us + h * 1e6);
            return;
        }

        // Move to the event, then continue with the new regime.
        let alpha = if alpha.is_nan() { 1.0 } else { alpha };
        let (ia, va, xa) = if e_m_used {
            let t = alpha * h;
            let (v, xx) = self.open_mechanical(force, t, (-self.coeffs.kf_over_m * t).exp());
            (0.0, if v_event { 0.0 } else { v }, xx)
        } else {
            let va = if v_event {
                0.0
            } else {
                self.v_m_s + alpha * (v1 - self.v_m_s)
            };
            let xa = x + alpha * h * 0.5 * (self.v_m_s + va);
            (self.i_a + alpha * (i1 - self.i_a), va, xa)
        };
        let ta = t0_us + alpha * h * 1e6;
        self.commit(if i_event { 0.0 } else { ia }, va, xa, t0_us, ta);
        if v_event {
            self.v_m_s = 0.0;
            self.stuck = true;
        }
        let rest = h * (1.0 - alpha);
        if rest > MIN_SEGMENT_S && depth < 4 {
            let dr = self.coeffs.disc(rest);
            self.segment(drive, &dr, ta, depth + 1);
        }
    }

    /// Stuck sledge: only the armature circuit moves (no EMF).
    fn stuck_electrical(&mut self, elec: Elec, e_el: f64) {
        match elec {
            Elec::Driven(u) => {
                self.i_a = e_el * self.i_a + (1.0 - e_el) * u * self.coeffs.inv_r;
            }
            Elec::Freewheel(u) => {
                let i1 = e_el * self.i_a + (1.0 - e_el) * u * self.coeffs.inv_r;
                self.i_a = if i1 * self.i_a <= 0.0 { 0.0 } else { i1 };
            }
            Elec::Open => {}
        }
    }

    /// Open circuit (i = 0): dv/dt = (F - K_f·v)/M, solved exactly over `t`.
    pub(crate) fn open_mechanical(&self, force: f64, t: f64, e_m: f64) -> (f64, f64) {
        let c = &self.coeffs;
        if c.kf_over_m * t < 1e-12 {
            let a = force * c.inv_m;
            return (
                self.v_m_s + a * t,
                self.x_m + self.v_m_s * t + 0.5 * a * t * t,
            );
        }
        let v_inf = force / self.p.k_viscous_n_per_m_s;
        let tau = 1.0 / c.kf_over_m;
        let v = v_inf + (self.v_m_s - v_inf) * e_m;
        let x = self.x_m + v_inf * t + (self.v_m_s - v_inf) * tau * (1.0 - e_m);
        (v, x)
    }

    /// Fraction of `h` after which the open-circuit sledge stops.
    fn open_stop_fraction(&self, force: f64, h: f64) -> f64 {
        let c = &self.coeffs;
        let t = if c.kf_over_m * h < 1e-12 {
            // No viscous term: constant deceleration.
            -self.v_m_s / (force * c.inv_m)
        } else {
            let v_inf = force / self.p.k_viscous_n_per_m_s;
            let r = (self.v_m_s - v_inf) / (-v_inf);
            if r > 0.0 {
                r.ln() / c.kf_over_m
            } else {
                0.0
            }
        };
        if t.is_finite() {
            (t / h).clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    /// Accept a new state reached at `t1_us`, applying the end stops and
    /// recording the encoder edges on the way.
    fn commit(&mut self, i1: f64, v1: f64, x1: f64, t0_us: f64, t1_us: f64) {
        let (lo, hi) = (self.lower_stop_m, self.upper_stop_m);
        let (mut x1, mut v1) = (x1, v1);
        if x1 <= lo {
            x1 = lo;
            v1 = 0.0;
            self.stuck = true;
        } else if x1 >= hi {
            x1 = hi;
            v1 = 0.0;
            self.stuck = true;
        }
        self.edges(self.x_m, x1, t0_us, t1_us);
        self.i_a = i1;
        self.v_m_s = v1;
        self.x_m = x1;
    }
}
