//! What the sledge did along the track during one move, from position and
//! speed samples alone: when it reached the slot, how fast, where it came
//! to rest, whether it touched an end stop or backed off before the slot.
//!
//! The functions here see plain [`Point`]s, so the same measurement runs on
//! the device's telemetry (what a bench has on a real board) and on the
//! simulated plant's ground truth.

use serde::{Deserialize, Serialize};
use sledge_core::model;

/// One position/speed sample. `tick` is the device tick it belongs to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub tick: u32,
    pub position_m: f64,
    /// Signed, positive towards slot 6.
    pub speed_m_s: f64,
}

/// Track geometry the measurements need.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    pub slot_pitch_m: f64,
    pub slot_count: u8,
    /// End stops, m from slot 1 (`model::END_STOP_OVERTRAVEL_M` beyond the
    /// first and the last slot).
    pub stop_low_m: f64,
    pub stop_high_m: f64,
}

impl Geometry {
    /// From the device's `Hello` slot pitch (else the model's).
    pub fn with_pitch_um(slot_pitch_um: Option<u32>) -> Self {
        let pitch = slot_pitch_um
            .filter(|p| *p > 0)
            .map_or(model::SLOT_PITCH_M, |p| f64::from(p) * 1e-6);
        let last = f64::from(model::SLOT_COUNT - 1) * pitch;
        Geometry {
            slot_pitch_m: pitch,
            slot_count: model::SLOT_COUNT,
            stop_low_m: -model::END_STOP_OVERTRAVEL_M,
            stop_high_m: last + model::END_STOP_OVERTRAVEL_M,
        }
    }

    pub fn slot_m(&self, slot: u8) -> f64 {
        f64::from(slot.saturating_sub(1)) * self.slot_pitch_m
    }
}

/// How a [`measure`] call reads its points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rules {
    /// Half-width of the band around the slot that counts as "at the slot", m.
    pub slot_tolerance_m: f64,
    /// Positions within this of each other are "not moving", m (one encoder
    /// count for telemetry; less for the noise-free truth).
    pub still_m: f64,
    /// How long the position must stay within `still_m` to be at rest, ticks.
    pub still_ticks: u32,
    /// Closer than this to an end stop is contact, m.
    pub stop_margin_m: f64,
    /// Backing off more than this before reaching the slot band is a
    /// reversal, m.
    pub reversal_m: f64,
}

/// The instant the sledge first entered the slot band (interpolated).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Crossing {
    /// Device tick with fraction.
    pub tick: f64,
    /// |speed| at that instant, m/s.
    pub speed_m_s: f64,
}

/// Where the sledge came to rest.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rest {
    /// First tick of the final still stretch.
    pub tick: u32,
    pub position_m: f64,
}

/// First contact with an end stop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Contact {
    pub tick: u32,
    pub position_m: f64,
    /// Largest |speed| of the sample at contact and the one before, m/s.
    pub impact_speed_m_s: f64,
}

/// Everything [`measure`] found for one move.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrackMeasure {
    pub slot_reached: Option<Crossing>,
    pub rest: Option<Rest>,
    /// The still stretch at the end is shorter than `still_ticks`.
    pub rest_too_short: bool,
    /// Furthest past the slot centre, m (≥ 0).
    pub overshoot_m: f64,
    pub end_stop: Option<Contact>,
    /// Ticks where the sledge started backing off before reaching the slot band.
    pub reversal_ticks: Vec<u32>,
}

/// Measures a move towards `target_m` over `points` (tick order, from the
/// move's start to when the next one starts or the data ends).
pub fn measure(
    points: &[Point],
    target_m: f64,
    geometry: &Geometry,
    rules: &Rules,
) -> TrackMeasure {
    let mut out = TrackMeasure::default();
    let Some(first) = points.first() else {
        return out;
    };
    let dir = if target_m >= first.position_m {
        1.0
    } else {
        -1.0
    };
    // Signed progress: 0 at the slot centre, negative before it.
    let error = |p: &Point| (p.position_m - target_m) * dir;
    let band = -rules.slot_tolerance_m;

    // Slot band entry, and reversals before it.
    let mut best = error(first);
    let mut backing = false;
    for (i, p) in points.iter().enumerate() {
        let e = error(p);
        if e >= band {
            out.slot_reached = Some(if i == 0 {
                Crossing {
                    tick: f64::from(p.tick),
                    speed_m_s: p.speed_m_s.abs(),
                }
            } else {
                let q = &points[i - 1];
                let eq = error(q);
                let f = if e > eq { (band - eq) / (e - eq) } else { 1.0 };
                let f = f.clamp(0.0, 1.0);
                Crossing {
                    tick: f64::from(q.tick) + f * f64::from(p.tick.wrapping_sub(q.tick)),
                    speed_m_s: (q.speed_m_s + f * (p.speed_m_s - q.speed_m_s)).abs(),
                }
            });
            break;
        }
        if e > best {
            best = e;
            backing = false;
        } else if !backing && best - e > rules.reversal_m {
            backing = true;
            out.reversal_ticks.push(p.tick);
        }
    }

    // Overshoot past the slot centre.
    out.overshoot_m = points.iter().map(error).fold(0.0, f64::max);

    // End stops: an arrival at a stop. A move that starts against one (the
    // last move ended there, and reported it) has a contact only once it
    // has left it and comes back, so a later impact is never hidden behind
    // the resting start.
    let against = |p: &Point| {
        p.position_m <= geometry.stop_low_m + rules.stop_margin_m
            || p.position_m >= geometry.stop_high_m - rules.stop_margin_m
    };
    let mut resting_on_stop = points.first().is_some_and(against);
    for (i, p) in points.iter().enumerate() {
        if resting_on_stop {
            resting_on_stop = against(p);
            continue;
        }
        if against(p) {
            let before = if i > 0 {
                points[i - 1].speed_m_s.abs()
            } else {
                0.0
            };
            out.end_stop = Some(Contact {
                tick: p.tick,
                position_m: p.position_m,
                impact_speed_m_s: before.max(p.speed_m_s.abs()),
            });
            break;
        }
    }

    // Rest: the final stretch in which the position stays within `still_m`
    // of where it ends.
    if let Some(last) = points.last() {
        let mut k = points.len() - 1;
        while k > 0 && (points[k - 1].position_m - last.position_m).abs() <= rules.still_m {
            k -= 1;
        }
        let rest = Rest {
            tick: points[k].tick,
            position_m: last.position_m,
        };
        out.rest_too_short = last.tick.wrapping_sub(rest.tick) < rules.still_ticks;
        out.rest = Some(rest);
    }
    out
}

/// The shortest time the plant allows for `distance_m` from rest, s: full
/// supply all the way against its Coulomb and viscous friction (eq. 16;
/// the simulated track only ever adds to them), with the armature
/// inductance neglected (it only delays the current) and no braking, so
/// nothing the model allows is faster. `force_n`: the motor's force at
/// standstill at full supply, less the Coulomb friction, plus any constant
/// force along the move (gravity on a tilted layout; negative uphill);
/// `drag_n_per_m_s`: viscous friction and back-EMF; `mass_kg`: all that moves.
pub fn travel_time_bound_s(
    distance_m: f64,
    force_n: f64,
    drag_n_per_m_s: f64,
    mass_kg: f64,
) -> f64 {
    let distance = distance_m.abs();
    if !(distance.is_finite() && distance > 0.0) {
        return 0.0;
    }
    let (force, drag, mass) = (force_n, drag_n_per_m_s, mass_kg);
    if !(force > 0.0 && drag > 0.0 && mass > 0.0) {
        return f64::INFINITY;
    }
    let tau = mass / drag;
    let v_inf = force / drag;
    let x = |t: f64| v_inf * (t - tau * (1.0 - (-t / tau).exp()));
    // x is increasing; bisect on [0, hi].
    let mut hi = tau;
    while x(hi) < distance {
        hi *= 2.0;
    }
    let mut lo = 0.0;
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if x(mid) < distance {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    hi
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rules() -> Rules {
        Rules {
            slot_tolerance_m: 0.5e-3,
            still_m: 60e-6,
            still_ticks: 25,
            stop_margin_m: 0.15e-3,
            reversal_m: 0.12e-3,
        }
    }

    fn geometry() -> Geometry {
        Geometry::with_pitch_um(Some(100_000))
    }

    /// A sledge that moves at `v` from `from` until `stop_at`, then stays.
    fn straight(from: f64, stop_at: f64, v: f64, rest_ticks: u32) -> Vec<Point> {
        let dir = (stop_at - from).signum();
        let mut pts = Vec::new();
        let mut x = from;
        let mut tick = 100;
        loop {
            pts.push(Point {
                tick,
                position_m: x,
                speed_m_s: dir * v,
            });
            tick += 1;
            x += dir * v * 0.004;
            if (x - stop_at) * dir >= 0.0 {
                break;
            }
        }
        for _ in 0..rest_ticks {
            pts.push(Point {
                tick,
                position_m: stop_at,
                speed_m_s: 0.0,
            });
            tick += 1;
        }
        pts
    }

    #[test]
    fn band_entry_is_interpolated_between_samples() {
        // 0.1 m/s: 0.4 mm per tick; the band edge 0.5 mm before 0.1 m is
        // crossed between two samples.
        let pts = straight(0.0, 0.1, 0.1, 30);
        let m = measure(&pts, 0.1, &geometry(), &rules());
        let c = m.slot_reached.unwrap();
        let expected = 100.0 + (0.1 - 0.5e-3) / (0.1 * 0.004);
        assert!((c.tick - expected).abs() < 1e-6, "{} vs {expected}", c.tick);
        assert!((c.speed_m_s - 0.1).abs() < 1e-12);
        let rest = m.rest.unwrap();
        assert!((rest.position_m - 0.1).abs() < 1e-12);
        assert!(!m.rest_too_short);
        assert!(m.end_stop.is_none());
        assert!(m.reversal_ticks.is_empty());
    }

    #[test]
    fn stopping_short_never_reaches_the_slot() {
        let pts = straight(0.0, 0.1 - 0.8e-3, 0.1, 30);
        let m = measure(&pts, 0.1, &geometry(), &rules());
        assert!(m.slot_reached.is_none());
        assert!((m.rest.unwrap().position_m - (0.1 - 0.8e-3)).abs() < 1e-12);
    }

    #[test]
    fn a_short_still_stretch_is_not_rest() {
        let pts = straight(0.0, 0.1, 0.1, 10);
        let m = measure(&pts, 0.1, &geometry(), &rules());
        assert!(m.rest_too_short);
    }

    #[test]
    fn hitting_the_far_stop_is_contact_with_its_speed() {
        // Slot 6 at 0.5 m, stop at 0.503 m; the sledge runs into it.
        let pts = straight(0.4, 0.503, 0.15, 30);
        let m = measure(&pts, 0.5, &geometry(), &rules());
        let c = m.end_stop.unwrap();
        assert!((c.impact_speed_m_s - 0.15).abs() < 1e-12);
        assert!(m.overshoot_m > 2.9e-3);
        let low = straight(0.1, -0.003, 0.2, 30);
        assert!(measure(&low, 0.0, &geometry(), &rules()).end_stop.is_some());
    }

    #[test]
    fn a_move_that_starts_on_a_stop_reports_its_own_later_impact() {
        // The last move ended against the low stop (-3 mm); this one leaves
        // it towards slot 2, slides back and hits it again at 0.055 m/s.
        let mut pts = vec![
            Point {
                tick: 0,
                position_m: -0.003,
                speed_m_s: 0.0,
            },
            Point {
                tick: 1,
                position_m: -0.003,
                speed_m_s: 0.0,
            },
        ];
        let away = straight(-0.003, 0.01, 0.05, 0);
        let back = straight(0.01, -0.003, 0.055, 1);
        for p in away.iter().chain(&back) {
            let tick = pts.last().unwrap().tick + 1;
            pts.push(Point { tick, ..*p });
        }
        let m = measure(&pts, 0.1, &geometry(), &rules());
        let c = m.end_stop.expect("the impact after leaving the stop");
        assert!(c.tick > 1 + away.len() as u32, "{c:?}");
        assert!((c.impact_speed_m_s - 0.055).abs() < 1e-12, "{c:?}");
        // Resting on the stop throughout is no new contact.
        assert!(measure(&pts[..2], 0.1, &geometry(), &rules())
            .end_stop
            .is_none());
    }

    #[test]
    fn backing_off_before_the_slot_is_a_reversal() {
        let mut pts = straight(0.0, 0.096, 0.1, 0);
        let t = pts.last().unwrap().tick;
        // 0.3 mm back, then on to the slot.
        for (i, x) in [0.0958, 0.0955, 0.0957, 0.097, 0.099, 0.1]
            .iter()
            .enumerate()
        {
            pts.push(Point {
                tick: t + 1 + i as u32,
                position_m: *x,
                speed_m_s: 0.05,
            });
        }
        let m = measure(&pts, 0.1, &geometry(), &rules());
        assert_eq!(m.reversal_ticks.len(), 1, "{m:?}");
        assert!(m.slot_reached.is_some());
    }

    #[test]
    fn bound_is_below_any_real_move_and_grows_with_distance() {
        use sledge_core::model::linear;
        let force = linear::force_per_volt_n() * model::SUPPLY_V - model::F_COULOMB_N;
        let (drag, mass) = (linear::drag_n_per_m_s(), model::M_TOTAL_KG);
        let b = travel_time_bound_s(0.5, force, drag, mass);
        // Full 14 V tops out near 1 m/s (τ ≈ 113 ms): 0.5 m takes about
        // 0.5/1.03 + 0.11 s.
        assert!((0.55..0.65).contains(&b), "{b}");
        assert!(travel_time_bound_s(0.1, force, drag, mass) < b);
        assert!(
            travel_time_bound_s(0.5, force + 2.5, drag, mass) < b,
            "downhill helps"
        );
        assert!(
            travel_time_bound_s(0.5, force, drag, mass + 0.2) > b,
            "mass hinders"
        );
        assert!(
            travel_time_bound_s(0.5, force, drag, mass - 0.2) < b,
            "a lighter sledge is quicker"
        );
        assert_eq!(travel_time_bound_s(0.0, force, drag, mass), 0.0);
        assert!(travel_time_bound_s(0.5, force - 1e3, drag, mass).is_infinite());
    }
}
