//! The exact scheme ([`Integrator::Exact`]): whole segments of one matrix
//! exponential each where nothing happens inside, the fixed-step scheme
//! where something does.

use sledge_core::io::ActuatorOutputs;

use crate::disc::Disc;
use crate::encoder::Shape;
use crate::substep::Elec;
use crate::{Drive, EndStop, Integrator, Plant};

/// Longest segment of the [`Integrator::Exact`] scheme, µs: at 0.8 m/s the
/// sledge moves 0.8 mm, a fraction of the friction bumps' 1-5 mm width.
pub const EXACT_SEGMENT_US: u32 = 1_000;
/// Longest segment of the exact scheme for a sledge at rest or creeping, µs
/// (a whole control period after the compute delay).
pub const EXACT_LONG_SEGMENT_US: u32 = 4_000;
/// Farthest a segment of the exact scheme may carry the sledge, m: what
/// one `EXACT_SEGMENT_US` carries it at 0.8 m/s.
pub const EXACT_TRAVEL_M: f64 = 0.8e-3;

/// Farthest a whole-period segment of the exact scheme may carry a
/// sledge at cruise, m (1 m/s over the period after the compute delay):
/// its friction is the map's mean over the path, not a sample of it.
pub const EXACT_CRUISE_TRAVEL_M: f64 = 4e-3;
/// Largest speed change over a whole-period segment at cruise, m/s: the
/// path's mean friction is its mean over time while the speed is steady.
pub const EXACT_CRUISE_DV_M_S: f64 = 0.02;

/// Bounds of a long segment of the exact scheme.
#[derive(Debug, Clone, Copy)]
struct Long {
    /// Farthest travel, m.
    travel_m: f64,
    /// Largest speed change, m/s.
    dv_m_s: f64,
}

/// Largest speed change over a long segment of the exact scheme whose
/// encoder edges are timed on a cubic through the ends' speeds, m/s; a
/// long segment whose speed changes more (the homing creep after a new
/// voltage) has them timed on the quintic through the accelerations too.
pub const EXACT_STEADY_M_S: f64 = 2e-3;

/// How a segment of the exact scheme went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Segment {
    Done,
    /// An event inside (stop, break-away, freewheel end, end stop).
    Event,
    /// Farther than allowed: shorter segments needed.
    TooFar,
}

impl Plant {
    /// Hold `outputs` for `duration_us` and integrate.
    /// A control period: [`Plant::advance`] over `first_us` with `first`
    /// (the outputs held through the compute delay), then over `then_us`
    /// with `then`. The exact scheme takes the two as one step where
    /// both are event-free and the second is a long segment (see
    /// [`Plant::exact_pair`]); otherwise, and with the fixed step, it is
    /// the two calls.
    pub fn advance_period(
        &mut self,
        first: &ActuatorOutputs,
        first_us: u32,
        then: &ActuatorOutputs,
        then_us: u32,
    ) {
        if self.p.integrator == Integrator::Exact
            && !self.stuck
            && self.patches.is_empty()
            && first.clamps_engaged == then.clamps_engaged
            && (1..EXACT_SEGMENT_US).contains(&first_us)
            && (EXACT_SEGMENT_US + 1..=EXACT_LONG_SEGMENT_US).contains(&then_us)
        {
            self.clamps = first.clamps_engaged;
            let (supply, counts) = (self.p.supply_v, self.p.pwm_period_counts);
            let d1 = Drive::from_outputs_scaled(first, supply, counts);
            let d2 = Drive::from_outputs_scaled(then, supply, counts);
            let mut cache = std::mem::take(&mut self.exact);
            let k1 = self.exact_disc(&mut cache, first_us);
            let k2 = self.exact_disc(&mut cache, then_us);
            let done = self.exact_pair((d1, &cache[k1].1, first_us), (d2, &cache[k2].1, then_us));
            self.exact = cache;
            if done {
                return;
            }
        }
        self.advance(first, first_us);
        self.advance(then, then_us);
    }

    /// The exact scheme's two segments of a period at once: one friction
    /// (the map's mean over the period's predicted path), one set of
    /// checks, the edges of each part on its own curve. False, with
    /// nothing changed, unless the bridge drives both parts, neither holds
    /// an event, and the second stays within a long segment's bounds (as
    /// in `advance_exact_with`).
    fn exact_pair(&mut self, first: (Drive, &Disc, u32), then: (Drive, &Disc, u32)) -> bool {
        let ((d1, a, a_us), (d2, b, b_us)) = (first, then);
        let (Elec::Driven(u1), Elec::Driven(u2)) = (self.elec(d1), self.elec(d2)) else {
            return false;
        };
        let dir = if self.v_m_s > 0.0 {
            1.0
        } else if self.v_m_s < 0.0 {
            -1.0
        } else {
            return false;
        };
        let c = &self.coeffs;
        let accel =
            |i: f64, v: f64, force: f64| c.kt_over_rm * i - c.kf_over_m * v + force * c.inv_m;
        let (lo, hi) = (self.lower_stop_m, self.upper_stop_m);
        let (x0, v0) = (self.x_m, self.v_m_s);
        // Each part's friction the map's mean over its own predicted path
        // (predicted from the start; three look-ups of the cumulative
        // table for the two).
        let (ha, h) = (a.h_s, a.h_s + b.h_s);
        let a0 = accel(self.i_a, v0, self.gravity_n - dir * self.p.f_coulomb_n);
        let xa = (x0 + v0 * ha + 0.5 * a0 * ha * ha).clamp(lo, hi);
        let xe = (x0 + v0 * h + 0.5 * a0 * h * h).clamp(lo, hi);
        let (ma, me) = self.friction.means(x0, xa, xe);
        let fc_a = self.p.f_coulomb_n + self.plus_fault_friction_n(ma, 0.5 * (x0 + xa));
        let fc = self.p.f_coulomb_n + self.plus_fault_friction_n(me, 0.5 * (xa + xe));
        let (force_a, force) = (self.gravity_n - dir * fc_a, self.gravity_n - dir * fc);
        let (i1, v1, x1) = a.moving(&[self.i_a, v0, x0, u1, force_a]);
        if v1 * dir <= 0.0 || x1 <= lo || x1 >= hi {
            return false;
        }
        let (i2, v2, x2) = b.moving(&[i1, v1, x1, u2, force]);
        if v2 * dir <= 0.0 || x2 <= lo || x2 >= hi {
            return false;
        }
        let travel = (x2 - x1).abs();
        let long_ok = if v1.abs() * b.h_s <= EXACT_TRAVEL_M {
            travel <= EXACT_TRAVEL_M
        } else {
            travel <= EXACT_CRUISE_TRAVEL_M && (v2 - v1).abs() <= EXACT_CRUISE_DV_M_S
        };
        if !long_ok {
            return false;
        }
        let shape = if (v2 - v1).abs() > EXACT_STEADY_M_S {
            Shape::Quintic(v1, v2, accel(i1, v1, force), accel(i2, v2, force))
        } else {
            Shape::Cubic(v1, v2)
        };
        let t0 = self.time_us;
        let t1 = t0 + u64::from(a_us);
        let t2 = t1 + u64::from(b_us);
        self.edges_at(x0, x1, t0 as f64, t1 as f64, Shape::Cubic(v0, v1));
        self.edges_at(x1, x2, t1 as f64, t2 as f64, shape);
        self.u_v = u2;
        self.i_a = i2;
        self.v_m_s = v2;
        self.x_m = x2;
        self.time_us = t2;
        true
    }

    /// [`Integrator::Exact`]: whole segments of up to `EXACT_SEGMENT_US`
    /// (up to `EXACT_LONG_SEGMENT_US` at rest or creeping, as far as
    /// `EXACT_TRAVEL_M`), each one step of the exact discretisation when
    /// nothing happens in it; a segment with an event (the sledge stopping or breaking away,
    /// the freewheel current ending, an end stop) is integrated by the
    /// fixed-step scheme instead, which locates the event within 50 µs.
    pub(crate) fn advance_exact(&mut self, drive: Drive, duration_us: u32) {
        // The discretisations are borrowed from the cache, not copied
        // (152 B each, several per period); nothing below touches it.
        let cache = std::mem::take(&mut self.exact);
        let cache = self.advance_exact_with(drive, duration_us, cache);
        self.exact = cache;
    }

    fn advance_exact_with(
        &mut self,
        drive: Drive,
        duration_us: u32,
        mut cache: Vec<(u32, Disc)>,
    ) -> Vec<(u32, Disc)> {
        let mut left = duration_us;
        while left > 0 {
            // A sledge at rest or creeping (homing at 0.08 m/s) goes in one
            // segment as long as it travels no further than a 1 ms segment
            // at 0.8 m/s would: the friction map is sampled as finely.
            // At cruise it goes in one segment too, as far as
            // `EXACT_CRUISE_TRAVEL_M` at a steady speed, its friction the
            // map's mean over the path (`FrictionMap::mean`).
            let long = left.min(EXACT_LONG_SEGMENT_US);
            let creeping = self.v_m_s.abs() * f64::from(long) * 1e-6 <= EXACT_TRAVEL_M;
            let bounds = if self.stuck || creeping {
                Some(Long {
                    travel_m: EXACT_TRAVEL_M,
                    dv_m_s: f64::INFINITY,
                })
            } else if self.patches.is_empty() {
                Some(Long {
                    travel_m: EXACT_CRUISE_TRAVEL_M,
                    dv_m_s: EXACT_CRUISE_DV_M_S,
                })
            } else {
                None
            };
            if let (true, Some(bounds)) = (long > EXACT_SEGMENT_US, bounds) {
                let k = self.exact_disc(&mut cache, long);
                match self.exact_segment(drive, &cache[k].1, long, Some(bounds)) {
                    Segment::Done => {
                        left -= long;
                        continue;
                    }
                    // Too fast by its end, or an event: the short segments
                    // below take it.
                    Segment::TooFar | Segment::Event => {}
                }
            }
            let h = left.min(EXACT_SEGMENT_US);
            let k = self.exact_disc(&mut cache, h);
            if self.exact_segment(drive, &cache[k].1, h, None) != Segment::Done {
                self.advance_fixed(drive, h);
            }
            left -= h;
        }
        cache
    }

    /// Index in `cache` of the exact discretisation for `h_us` (a handful
    /// of lengths per run).
    fn exact_disc(&self, cache: &mut Vec<(u32, Disc)>, h_us: u32) -> usize {
        if let Some(k) = cache.iter().position(|(len, _)| *len == h_us) {
            return k;
        }
        cache.push((h_us, self.coeffs.disc(f64::from(h_us) * 1e-6)));
        cache.len() - 1
    }

    /// One event-free segment of the exact scheme; nothing changed unless
    /// `Done` (an event inside, or a long segment beyond its bounds).
    fn exact_segment(&mut self, drive: Drive, d: &Disc, h_us: u32, long: Option<Long>) -> Segment {
        let elec = self.elec(drive);
        let h = d.h_s;
        let x = self.x_m;
        if self.stuck {
            // The current moves monotonically towards u/R_a, so the drive
            // force is extreme at the ends: no break-away at either end
            // means none inside.
            let i_end = match elec {
                Elec::Driven(u) => d.e_el * self.i_a + (1.0 - d.e_el) * u * self.coeffs.inv_r,
                Elec::Freewheel(_) => return Segment::Event,
                Elec::Open => self.i_a,
            };
            let fs = self.p.f_static_n + self.extra_friction_n(x);
            let end_stop = self.end_stop();
            let breaks = |i: f64| {
                let f_net = self.p.k_t_nm_per_a / self.p.r_m_m * i + self.gravity_n;
                match end_stop {
                    Some(EndStop::Lower) => f_net > fs,
                    Some(EndStop::Upper) => f_net < -fs,
                    None => f_net.abs() > fs,
                }
            };
            if breaks(self.i_a) || breaks(i_end) {
                return Segment::Event;
            }
            // What `segment` does for a sledge that stays stuck (the same
            // numbers), without its second friction look-up and checks.
            self.u_v = match elec {
                Elec::Driven(u) | Elec::Freewheel(u) => u,
                Elec::Open => self.p.k_e_v_s_per_rad * self.v_m_s / self.p.r_m_m,
            };
            self.i_a = i_end;
            self.time_us += u64::from(h_us);
            return Segment::Done;
        }
        let dir = if self.v_m_s > 0.0 {
            1.0
        } else if self.v_m_s < 0.0 {
            -1.0
        } else {
            return Segment::Event;
        };
        // Position-dependent friction where the segment is predicted to be
        // halfway in time (second order in the travel); a long segment,
        // whose speed may change (see `Curve`) and which may cross a
        // bump, the mean over the path predicted with the acceleration
        // now (the bumps' share of it left out).
        let c = &self.coeffs;
        let accel =
            |i: f64, v: f64, force: f64| c.kt_over_rm * i - c.kf_over_m * v + force * c.inv_m;
        let (lo, hi) = (self.lower_stop_m, self.upper_stop_m);
        let fc = if long.is_some() {
            let a0 = accel(
                self.i_a,
                self.v_m_s,
                self.gravity_n - dir * self.p.f_coulomb_n,
            );
            let xe = (x + self.v_m_s * h + 0.5 * a0 * h * h).clamp(lo, hi);
            self.p.f_coulomb_n + self.extra_friction_over_n(x, xe)
        } else {
            let xm = (x + 0.5 * self.v_m_s * h).clamp(lo, hi);
            self.p.f_coulomb_n + self.extra_friction_n(xm)
        };
        let force = self.gravity_n - dir * fc;
        let (i1, v1, x1, u) = match elec {
            Elec::Open => {
                let (v1, x1) = self.open_mechanical(force, h, d.e_m);
                (
                    0.0,
                    v1,
                    x1,
                    self.p.k_e_v_s_per_rad * self.v_m_s / self.p.r_m_m,
                )
            }
            Elec::Driven(u) | Elec::Freewheel(u) => {
                let (i1, v1, x1) = d.moving(&[self.i_a, self.v_m_s, x, u, force]);
                (i1, v1, x1, u)
            }
        };
        if v1 * dir <= 0.0 || x1 <= self.lower_stop_m || x1 >= self.upper_stop_m {
            return Segment::Event;
        }
        if matches!(elec, Elec::Freewheel(_)) && i1 * self.i_a.signum() <= 0.0 {
            return Segment::Event;
        }
        if long.is_some_and(|b| (x1 - x).abs() > b.travel_m || (v1 - self.v_m_s).abs() > b.dv_m_s) {
            return Segment::TooFar;
        }
        // The edges on a cubic through the speeds, or where a long
        // segment's speed changes, on the quintic (see `Curve`).
        let shape = if long.is_some() && (v1 - self.v_m_s).abs() > EXACT_STEADY_M_S {
            Shape::Quintic(
                self.v_m_s,
                v1,
                accel(self.i_a, self.v_m_s, force),
                accel(i1, v1, force),
            )
        } else {
            Shape::Cubic(self.v_m_s, v1)
        };
        self.u_v = u;
        let t0 = self.time_us as f64;
        self.edges_at(x, x1, t0, t0 + h * 1e6, shape);
        self.i_a = i1;
        self.v_m_s = v1;
        self.x_m = x1;
        self.time_us += u64::from(h_us);
        Segment::Done
    }
}
