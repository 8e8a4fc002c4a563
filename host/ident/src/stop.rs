//! The end of a fast move (approach speed and stop rule) from a parameter
//! file.
//!
//! At the end of a move the firmware shorts the motor and lets the sledge
//! coast onto the slot: it brakes once `v² ≥ 2·a_stop·r` (`r` the distance
//! to go, `v` at most 1.25 × the approach speed). The deceleration of the
//! shorted, coasting sledge from about the approach speed is
//! `a_stop = (F_c + drag·v_app/2)/M_t` with `drag = K_t·K_e/(R_a·r_M²) + K_f`
//! (eq. 10, 15 with u = 0; the mean of the speed term over the coast from
//! v_app to 0). The firmware compiles both from the paper's values:
//! 0.2 m/s and ~6.1 m/s². Its coast from 0.2 m/s needs ~3.3 mm, more than
//! the 2 mm approach, so the rule fires as soon as the braking sledge is
//! slow enough and the sledge coasts a little past the slot: within the
//! 3 mm the track allows on the paper's plant, not on one 25 % heavier
//! with 20 % less friction (~4.1 m/s²: ~5 mm past, into the end stop). So
//! the approach speed is chosen to coast from inside the approach:
//! `v_app = 0.9·√(2·a_stop·d_app)` (at most the compiled 0.2 m/s), and
//! sent with the file's `a_stop` (`Command::SetStopRule`).

use sledge_core::model;
use sledge_core::profile;
use sledge_protocol::StopRule;

use crate::Plant;

/// Share of the approach distance the coast from the approach speed may
/// take (the rest: the speed estimate's lag and a tick of latency).
pub const COAST_SHARE_OF_APPROACH: f64 = 0.81;

/// `a_stop` (m/s²) from `approach_m_s`, on a bench with a gravity term
/// `gravity_n` (N along the track, either sign): the sledge coasting
/// downhill is the one that stops latest, so the weaker deceleration
/// `F_c − |F_g|` counts.
pub fn stop_decel_m_s2(p: &Plant, gravity_n: f64, approach_m_s: f64) -> f64 {
    (p.f_coulomb_n - gravity_n.abs() + p.drag_n_per_m_s() * approach_m_s / 2.0) / p.m_total_kg
}

/// Why a plant has no end of move the firmware accepts.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "the coasting sledge's deceleration is {decel_mm_s2:.0} mm/s² at an approach of {approach_mm_s:.0} mm/s, \
     outside the firmware's {lo}..={hi} mm/s² and {vlo}..={vhi} mm/s (Coulomb friction {f_c:.3} N, \
     gravity {g:.3} N, M_t {m:.3} kg)",
    lo = StopRule::DECEL_MM_S2.start(),
    hi = StopRule::DECEL_MM_S2.end(),
    vlo = StopRule::APPROACH_MM_S.start(),
    vhi = StopRule::APPROACH_MM_S.end()
)]
pub struct StopRuleError {
    pub decel_mm_s2: f64,
    pub approach_mm_s: f64,
    pub f_c: f64,
    pub g: f64,
    pub m: f64,
}

/// The compiled fast approach speed, m/s.
pub fn compiled_approach_m_s() -> f64 {
    f64::from(profile::FAST.end.approach_q4) / 16_000.0
}

/// The compiled fast approach distance, m.
fn approach_m() -> f64 {
    f64::from(profile::FAST.approach_counts) * model::metres_per_count()
}

/// The end of a fast move for this plant, in the wire's units.
pub fn stop_rule(p: &Plant, gravity_n: f64) -> Result<StopRule, StopRuleError> {
    // v_app depends on a_stop and a_stop (a little) on v_app: a few
    // rounds of the fixed point (a contraction: drag·v/2 ≪ F_c).
    let mut v = compiled_approach_m_s();
    let mut a = stop_decel_m_s2(p, gravity_n, v);
    for _ in 0..8 {
        if a.is_nan() || a <= 0.0 {
            break;
        }
        v = (COAST_SHARE_OF_APPROACH * 2.0 * a * approach_m())
            .sqrt()
            .min(compiled_approach_m_s());
        a = stop_decel_m_s2(p, gravity_n, v);
    }
    // The wire's whole mm/s, then a_stop at that speed.
    let v_mm = (v * 1e3).floor();
    let a_mm = (stop_decel_m_s2(p, gravity_n, v_mm * 1e-3) * 1e3).round();
    let fits = |x: f64, r: &std::ops::RangeInclusive<u16>| {
        x.is_finite() && x >= f64::from(*r.start()) && x <= f64::from(*r.end())
    };
    if fits(a_mm, &StopRule::DECEL_MM_S2) && fits(v_mm, &StopRule::APPROACH_MM_S) {
        Ok(StopRule {
            fast_approach_mm_s: v_mm as u16,
            fast_decel_mm_s2: a_mm as u16,
        })
    } else {
        Err(StopRuleError {
            decel_mm_s2: a * 1e3,
            approach_mm_s: v * 1e3,
            f_c: p.f_coulomb_n,
            g: gravity_n,
            m: p.m_total_kg,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// At the compiled approach speed the host's a_stop is the firmware's
    /// compiled one (the same formula, computed independently in f64).
    #[test]
    fn at_the_compiled_approach_the_nominal_plant_gives_the_compiled_rule() {
        let a = stop_decel_m_s2(&Plant::nominal(), 0.0, compiled_approach_m_s());
        let e = profile::Approach::from_rule(200, (a * 1e3).round() as u16);
        assert_eq!(
            e,
            profile::Approach {
                stop_c_q4sq_per_count: e.stop_c_q4sq_per_count,
                ..profile::FAST.end
            }
        );
        let rel = f64::from(e.stop_c_q4sq_per_count)
            / f64::from(profile::FAST.end.stop_c_q4sq_per_count)
            - 1.0;
        assert!(rel.abs() < 3e-4, "{e:?} vs {:?}", profile::FAST.end);
    }

    #[test]
    fn the_coast_from_the_chosen_approach_fits_in_the_approach() {
        for p in [
            Plant::nominal(),
            Plant {
                m_total_kg: Plant::nominal().m_total_kg * 1.25,
                f_coulomb_n: Plant::nominal().f_coulomb_n * 0.8,
                ..Plant::nominal()
            },
        ] {
            let r = stop_rule(&p, 0.0).unwrap();
            let v = f64::from(r.fast_approach_mm_s) * 1e-3;
            let a = f64::from(r.fast_decel_mm_s2) * 1e-3;
            assert!((a - stop_decel_m_s2(&p, 0.0, v)).abs() < 1e-3, "{r:?}");
            let coast = v * v / (2.0 * a);
            assert!(
                coast <= COAST_SHARE_OF_APPROACH * approach_m() + 1e-6,
                "{coast} m"
            );
            assert!(
                coast > 0.75 * approach_m(),
                "{coast} m: not needlessly slow"
            );
        }
    }

    #[test]
    fn heavier_and_less_frictional_sledges_stop_weaker_and_approach_slower() {
        let n = Plant::nominal();
        let a = stop_rule(&n, 0.0).unwrap();
        let heavy = Plant {
            m_total_kg: n.m_total_kg * 1.25,
            f_coulomb_n: n.f_coulomb_n * 0.8,
            ..n
        };
        let b = stop_rule(&heavy, 0.0).unwrap();
        assert!(
            f64::from(b.fast_decel_mm_s2) < 0.7 * f64::from(a.fast_decel_mm_s2),
            "{b:?} vs {a:?}"
        );
        assert!(
            b.fast_approach_mm_s < a.fast_approach_mm_s,
            "{b:?} vs {a:?}"
        );
        // Gravity either way weakens it alike (the downhill coast counts).
        let up = stop_rule(&n, 0.5).unwrap();
        assert_eq!(up, stop_rule(&n, -0.5).unwrap());
        assert!(up.fast_decel_mm_s2 < a.fast_decel_mm_s2);
    }

    #[test]
    fn a_plant_the_firmware_cannot_stop_by_rule_is_an_error() {
        let n = Plant::nominal();
        // Gravity beyond the friction: the coasting sledge would not stop.
        let e = stop_rule(&n, 2.0 * n.f_coulomb_n).unwrap_err();
        assert!(
            e.to_string()
                .contains("outside the firmware's 500..=30000 mm/s²"),
            "{e}"
        );
        // Far too light a sledge: beyond the 16×32-bit product's range.
        let light = Plant {
            m_total_kg: 0.05,
            ..n
        };
        assert!(stop_rule(&light, 0.0).is_err());
    }
}
