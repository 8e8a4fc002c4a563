//! Which failed demands the physics of a run's plant rules out (see
//! [`crate::physics`]): those make the run `infeasible`, not `fail`.

use sledge_core::model::demands;
use sledge_protocol::ModeRequest;

use crate::eval::RunResult;
use crate::physics::{stuck_why, Physics};
use crate::plan::RunPlan;

/// One physical bound that makes a measured demand impossible.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Bound {
    /// The measurement it explains.
    pub measurement: String,
    /// Human-readable: the bound and the limit.
    pub why: String,
}

/// Why a move's travel time, and why its cruise speed, are beyond the
/// physics (`None`: they are not).
type MoveBounds = (Option<String>, Option<String>);

/// Why a move `a->b` is beyond the physics, if it is: the minimum travel
/// time against the travel limit, the top speed against the cruise band.
fn impossible_move(plan: &RunPlan, r: &RunResult, phys: &Physics, (a, b): (u8, u8)) -> MoveBounds {
    let d = if b > a { 1.0 } else { -1.0 };
    let arrival = r.limits.arrival_speed_max_m_s;
    let label = format!("{a}->{b}");
    let measured = |kind: &str| {
        let name = format!("{kind}[{label}]");
        r.measurements.iter().find(|m| m.name == name)
    };
    let fast = plan.mode == ModeRequest::Fast;
    let travel_limit = measured("travel_time")
        .and_then(|m| m.high)
        .unwrap_or(if fast {
            r.limits.fast_travel_max_s
        } else {
            r.limits.slow_travel_max_s
        });
    let dist = f64::from(a.abs_diff(b)) * phys.slot_pitch_m;
    let band = measured("oscillation")
        .and_then(|m| m.high)
        .unwrap_or(r.limits.oscillation_max_percent);
    // Slow mode may not cruise above its band: its bound is the profile's.
    let slow_cap = (!fast).then(|| demands::SLOW_SPEED_M_S * (1.0 + band / 100.0));
    let min_travel = match slow_cap {
        Some(cap) => phys.min_travel_capped_s(dist, d, arrival, cap),
        None => phys.min_travel_s(dist, d, arrival),
    };
    let how = match slow_cap {
        Some(cap) => format!("full supply both ways, at most {cap:.3} m/s between"),
        None => "full supply both ways".into(),
    };
    let travel = match min_travel {
        None => Some(format!(
            "{label} is impossible: the motor cannot drive the sledge that way, or not arrive below {arrival} m/s"
        )),
        Some(t) if t > travel_limit => Some(format!(
            "{label}: minimum travel time {t:.3} s ({how}) > limit {travel_limit} s"
        )),
        _ => None,
    };
    let reference = r
        .moves
        .iter()
        .filter(|x| x.from_slot == a && x.to_slot == b)
        .flat_map(|x| x.cruise.iter().map(|c| c.reference_m_s.abs()))
        .fold(0.0, f64::max);
    let reference = if reference > 0.0 {
        reference
    } else if fast {
        demands::FAST_SPEED_M_S
    } else {
        demands::SLOW_SPEED_M_S
    };
    let top = phys.top_speed_m_s(d);
    let floor = reference * (1.0 - band / 100.0);
    // The band is judged from the first cruise window's settle on: full
    // supply from rest must reach its floor by then.
    let judged_after_s = r
        .moves
        .iter()
        .filter(|x| x.from_slot == a && x.to_slot == b)
        .filter_map(|x| {
            let start = x.started_tick?;
            let w = x.cruise.iter().map(|c| c.judged_from_tick).min()?;
            Some(f64::from(w.saturating_sub(start)) * sledge_core::model::TS_S)
        })
        .fold(f64::INFINITY, f64::min);
    let speed = if top < floor {
        Some(format!(
            "{label}: top speed {top:.3} m/s at {} V < {floor:.3} m/s (cruise {reference} m/s − {band} %)",
            phys.supply_v
        ))
    } else {
        match phys.time_to_speed_s(floor, d) {
            Some(t) if judged_after_s.is_finite() && t > judged_after_s => Some(format!(
                "{label}: full supply from rest needs {t:.3} s to reach {floor:.3} m/s (cruise {reference} m/s − {band} %), the band is judged from {judged_after_s:.3} s (top speed {top:.3} m/s)"
            )),
            _ => None,
        }
    };
    (travel, speed)
}

/// For every failed measurement of `r` that the physics of `phys` rules
/// out, the bound; plus whether the sledge can leave rest at all (if not,
/// nothing can be judged and everything is explained).
///
/// A move whose travel time is beyond the physics explains its travel time,
/// its not completing (`move_completed`, e.g. the core's stall rule tripping
/// on a supply that cannot move it fast enough) and a device fault during
/// it; a top speed below the cruise band explains its oscillation. Other
/// failures (overshoot, arrival speed, clamping) stay the controller's.
pub fn explain(plan: &RunPlan, r: &RunResult, phys: &Physics) -> (Vec<Bound>, bool) {
    let stuck = !phys.breaks_away(1.0) || !phys.breaks_away(-1.0);
    let mut bounds = Vec::new();
    let mut faulted_impossible_move = None;
    // A move's bounds, worked out once for all its failed measurements.
    let mut moves: Vec<((u8, u8), MoveBounds)> = Vec::new();
    for m in r.failed_measurements() {
        let id = m.id();
        let kind = id.kind;
        let why = match id.slots() {
            _ if stuck => Some(stuck_why(phys)),
            Some(mv) => {
                let k = match moves.iter().position(|(x, _)| *x == mv) {
                    Some(k) => k,
                    None => {
                        moves.push((mv, impossible_move(plan, r, phys, mv)));
                        moves.len() - 1
                    }
                };
                let (travel, speed) = moves[k].1.clone();
                match kind {
                    "travel_time" => travel,
                    "move_completed" => {
                        if travel.is_some() {
                            faulted_impossible_move = travel.clone();
                        }
                        travel
                    }
                    "oscillation" => speed,
                    _ => None,
                }
            }
            None => None,
        };
        if let Some(why) = why {
            bounds.push(Bound {
                measurement: m.name.clone(),
                why,
            });
        }
    }
    if let Some(why) = faulted_impossible_move {
        for m in r
            .failed_measurements()
            .filter(|m| m.name == "device_faults")
        {
            bounds.push(Bound {
                measurement: m.name.clone(),
                why: format!("a fault during an impossible move ({why})"),
            });
        }
    }
    (bounds, stuck)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sledge_plant::PlantParams;
    use sledge_protocol::SimCommand;

    #[test]
    fn the_nominal_plant_can_meet_fast_travel_a_weak_supply_cannot() {
        let p = PlantParams::default();
        let phys = Physics::of(&p, &[]);
        assert!(phys.breaks_away(1.0) && phys.breaks_away(-1.0));
        // 12 V ≈ 0.8 m/s (the model's r_M derivation): 14 V reaches more.
        let top = phys.top_speed_m_s(1.0);
        assert!((0.95..1.1).contains(&top), "{top}");
        let t = phys.min_travel_s(0.5, 1.0, 0.3).unwrap();
        assert!(t < demands::FAST_TRAVEL_MAX_S, "{t}");
        // PI measures ~0.71-0.75 s: the bound is below what a controller gets.
        assert!(t > 0.4, "{t}");
        let weak = Physics::of(
            &PlantParams {
                supply_v: 9.0,
                ..PlantParams::default()
            },
            &[],
        );
        assert!(weak.top_speed_m_s(1.0) < 0.72);
        assert!(weak.min_travel_s(0.5, 1.0, 0.3).unwrap() > demands::FAST_TRAVEL_MAX_S);
    }

    #[test]
    fn slow_mode_bound_holds_the_speed_to_its_band() {
        let phys = Physics::of(&PlantParams::default(), &[]);
        let free = phys.min_travel_s(0.5, 1.0, 0.3).unwrap();
        let cap = demands::SLOW_SPEED_M_S * 1.1;
        let slow = phys.min_travel_capped_s(0.5, 1.0, 0.3, cap).unwrap();
        // Most of the way at the cap: about 0.5 m / 0.176 m/s.
        assert!(slow > 2.5 * free, "{slow} vs {free}");
        assert!((0.5 / cap..0.5 / cap + 0.2).contains(&slow), "{slow}");
        // A cap above the top speed is no cap.
        assert_eq!(phys.min_travel_capped_s(0.5, 1.0, 0.3, 5.0), Some(free));
        // A short move never reaches even the slow cap when the cap is high.
        let short = phys.min_travel_capped_s(0.002, 1.0, 0.3, 0.9).unwrap();
        assert_eq!(short, phys.min_travel_s(0.002, 1.0, 0.3).unwrap());
    }

    #[test]
    fn reaching_the_band_takes_longer_uphill() {
        let level = Physics::of(&PlantParams::default(), &[]);
        let tilted = Physics::of(
            &PlantParams::default(),
            &[SimCommand::SetLayoutAngle { angle_mdeg: 30_000 }],
        );
        let floor = demands::FAST_SPEED_M_S * 0.9;
        let flat = level.time_to_speed_s(floor, 1.0).unwrap();
        let up = tilted.time_to_speed_s(floor, 1.0).unwrap();
        assert!(up > 2.0 * flat, "{up} vs {flat}");
        // Downhill is quicker; beyond the top speed, never.
        assert!(tilted.time_to_speed_s(floor, -1.0).unwrap() < flat);
        assert_eq!(level.time_to_speed_s(5.0, 1.0), None);
    }

    #[test]
    fn vertical_fast_travel_upwards_cannot_reach_cruise() {
        let up = Physics::of(
            &PlantParams::default(),
            &[SimCommand::SetLayoutAngle { angle_mdeg: 90_000 }],
        );
        // The model's stated fact (model::M_SLEDGE_KG): no 0.8 m/s upwards.
        assert!(up.top_speed_m_s(1.0) < 0.8 * 0.9);
        assert!(up.top_speed_m_s(-1.0) > 0.8);
    }

    #[test]
    fn a_sledge_the_motor_cannot_move() {
        let p = PlantParams {
            f_static_n: 20.0,
            ..PlantParams::default()
        };
        let phys = Physics::of(&p, &[]);
        assert!(!phys.breaks_away(1.0));
        assert_eq!(phys.min_travel_s(0.5, 1.0, 0.3), None);
    }

    #[test]
    fn the_bound_is_the_exact_time_of_bang_bang() {
        // Constant force, no drag limit reached: compare with a fine Euler run.
        let phys = Physics::of(&PlantParams::default(), &[]);
        let t = phys.min_travel_s(0.1, 1.0, 0.0).unwrap();
        let (m, b, ku, fc) = (
            phys.mass_kg,
            phys.drag_n_per_m_s,
            phys.force_per_volt_n * phys.supply_v,
            phys.f_coulomb_n,
        );
        let (mut best, dt) = (f64::INFINITY, 1e-6);
        // Search the switch time: accelerate to it, brake until stopped.
        for k in 1..400 {
            let ts = k as f64 * 1e-3;
            let (mut x, mut s, mut tt) = (0.0, 0.0, 0.0);
            while tt < ts {
                s += (ku - fc - b * s) / m * dt;
                x += s * dt;
                tt += dt;
            }
            while s > 0.0 {
                s += (-ku - fc - b * s) / m * dt;
                x += s.max(0.0) * dt;
                tt += dt;
            }
            if x >= 0.1 {
                best = tt;
                break;
            }
        }
        assert!((best - t).abs() < 2e-3, "bang-bang {best} vs bound {t}");
    }

    /// The braking-distance shortcut and the jump ahead change nothing but
    /// rounding: the same bound as evaluating the exact braking distance
    /// at every step (the loop as it was), over masses, supplies, angles,
    /// arrival speeds (within a step where rounding moves the switch).
    #[test]
    fn the_shortcut_gives_the_same_bound() {
        fn reference(ph: &Physics, distance_m: f64, d: f64, arrival_m_s: f64) -> Option<f64> {
            let (m, b) = (ph.mass_kg, ph.drag_n_per_m_s);
            let ku = ph.force_per_volt_n * ph.supply_v;
            let push = ku - ph.f_coulomb_n + ph.along(d);
            let a_brake = ku + ph.f_coulomb_n - ph.along(d);
            let brake = |s: f64| -> (f64, f64) {
                if s <= arrival_m_s {
                    return (0.0, 0.0);
                }
                let r = ((a_brake + b * s) / (a_brake + b * arrival_m_s)).ln();
                (m / b * r, m / b * ((s - arrival_m_s) - a_brake / b * r))
            };
            let (s_inf, tau, dt) = (push / b, m / b, 1e-4);
            let e = (-dt / tau).exp();
            let (mut t, mut x, mut s) = (0.0f64, 0.0f64, 0.0f64);
            while t < 1_000.0 {
                let (tb, xb) = brake(s);
                if x + xb >= distance_m {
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
        let (mut checked, mut close) = (0, 0);
        for mass in [0.5, 0.7, 1.0, 1.3, 2.0] {
            for supply_v in [9.0, 12.0, 14.0, 16.0] {
                for angle_mdeg in [0, 30_000, 90_000] {
                    let p = PlantParams {
                        m_total_kg: PlantParams::default().m_total_kg * mass,
                        supply_v,
                        ..PlantParams::default()
                    };
                    let ph = Physics::of(&p, &[SimCommand::SetLayoutAngle { angle_mdeg }]);
                    for (dist, d, arr) in [
                        (0.5, 1.0, 0.3),
                        (0.5, -1.0, 0.3),
                        (0.1, 1.0, 0.0),
                        (0.02, -1.0, 0.1),
                    ] {
                        if !ph.breaks_away(d) || ph.top_speed_m_s(d) <= 0.0 {
                            continue;
                        }
                        let (a, b) = (ph.min_travel_s(dist, d, arr), reference(&ph, dist, d, arr));
                        assert_eq!(a.is_some(), b.is_some(), "{mass} {supply_v} {angle_mdeg}");
                        if let (Some(a), Some(b)) = (a, b) {
                            let err = (a - b).abs();
                            assert!(
                                err < 1e-4 + 1e-9,
                                "{mass} {supply_v} {angle_mdeg} {dist} {d}: {a} vs {b}"
                            );
                            close += usize::from(err < 1e-9);
                        }
                        checked += 1;
                    }
                }
            }
        }
        assert!(checked > 150, "{checked}");
        assert!(
            close * 20 >= checked * 19,
            "{close} of {checked} within 1 ns"
        );
    }
}
