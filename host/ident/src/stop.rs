//! The profile's stop rule from a parameter file.
//!
//! At the end of a move the firmware shorts the motor and lets the sledge
//! coast onto the slot: it brakes once `v² ≥ 2·a_stop·r` (`r` the distance
//! to go). The deceleration of the shorted, coasting sledge at about the
//! approach speed is `a_stop = (F_c + drag·v_app/2)/M_t` with
//! `drag = K_t·K_e/(R_a·r_M²) + K_f` (eq. 10, 15 with u = 0; the mean of
//! the speed term over the coast from v_app to 0). The firmware compiles it
//! from the paper's values; a sledge 25 % heavier with 20 % less friction
//! coasts ~1.5× further and runs into the end stop. `design` sends this
//! one with the gains (`Command::SetStopRule`).

use sledge_core::profile;
use sledge_protocol::StopRule;

use crate::Plant;

/// `a_stop` (m/s²) of a mode whose approach speed is `approach_m_s`, on a
/// bench with a gravity term `gravity_n` (N along the track, either sign):
/// the sledge coasting downhill is the one that stops latest, so the
/// weaker deceleration `F_c − |F_g|` counts.
pub fn stop_decel_m_s2(p: &Plant, gravity_n: f64, approach_m_s: f64) -> f64 {
    (p.f_coulomb_n - gravity_n.abs() + p.drag_n_per_m_s() * approach_m_s / 2.0) / p.m_total_kg
}

/// Why a plant has no stop rule the firmware accepts.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "the stop deceleration of the {mode} mode is {decel_mm_s2:.0} mm/s², outside the firmware's \
     {lo}..={hi} mm/s² (Coulomb friction {f_c:.3} N, gravity {g:.3} N, M_t {m:.3} kg)",
    lo = StopRule::DECEL_MM_S2.start(),
    hi = StopRule::DECEL_MM_S2.end()
)]
pub struct StopRuleError {
    pub mode: &'static str,
    pub decel_mm_s2: f64,
    pub f_c: f64,
    pub g: f64,
    pub m: f64,
}

/// Approach speed of a mode, m/s (the firmware's profile constant).
fn approach_m_s(p: &profile::ProfileParams) -> f64 {
    f64::from(p.approach_q4) / 16_000.0
}

/// The stop rule of both modes for this plant, in the wire's units.
pub fn stop_rule(p: &Plant, gravity_n: f64) -> Result<StopRule, StopRuleError> {
    let one = |mode: &'static str, params: &profile::ProfileParams| {
        let a = stop_decel_m_s2(p, gravity_n, approach_m_s(params)) * 1e3;
        let r = a.round();
        if r.is_finite() && r >= 0.0 && StopRule::DECEL_MM_S2.contains(&(r.min(65_535.0) as u16)) {
            Ok(r as u16)
        } else {
            Err(StopRuleError {
                mode,
                decel_mm_s2: a,
                f_c: p.f_coulomb_n,
                g: gravity_n,
                m: p.m_total_kg,
            })
        }
    };
    Ok(StopRule {
        slow_decel_mm_s2: one("slow", &profile::SLOW)?,
        fast_decel_mm_s2: one("fast", &profile::FAST)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On the paper's plant the rule is the firmware's compiled one (the
    /// same formula, computed independently on the host in f64).
    #[test]
    fn the_nominal_plant_gives_the_compiled_rule() {
        let r = stop_rule(&Plant::nominal(), 0.0).unwrap();
        for (mm_s2, compiled) in [
            (r.slow_decel_mm_s2, profile::SLOW.stop_c_q4sq_per_count),
            (r.fast_decel_mm_s2, profile::FAST.stop_c_q4sq_per_count),
        ] {
            let c = f64::from(profile::stop_c_of(mm_s2));
            let rel = c / f64::from(compiled) - 1.0;
            // 1 mm/s² of rounding in ~5,000: 2e-4.
            assert!(rel.abs() < 3e-4, "{mm_s2} mm/s²: {c} vs {compiled}");
        }
        assert!(r.fast_decel_mm_s2 > r.slow_decel_mm_s2);
    }

    #[test]
    fn heavier_and_less_frictional_sledges_stop_weaker_and_gravity_weakens_it() {
        let n = Plant::nominal();
        let a = stop_rule(&n, 0.0).unwrap().fast_decel_mm_s2;
        let heavy = Plant {
            m_total_kg: n.m_total_kg * 1.25,
            f_coulomb_n: n.f_coulomb_n * 0.8,
            ..n
        };
        let b = stop_rule(&heavy, 0.0).unwrap().fast_decel_mm_s2;
        assert!(f64::from(b) < 0.7 * f64::from(a), "{b} vs {a}");
        let tilted = stop_rule(&n, 0.5).unwrap().fast_decel_mm_s2;
        let tilted_other = stop_rule(&n, -0.5).unwrap().fast_decel_mm_s2;
        assert_eq!(tilted, tilted_other);
        let expect = f64::from(a) - 0.5 / n.m_total_kg * 1e3;
        assert!((f64::from(tilted) - expect).abs() <= 1.0, "{tilted} vs {expect}");
    }

    #[test]
    fn a_plant_the_firmware_cannot_stop_by_rule_is_an_error_naming_the_mode() {
        let n = Plant::nominal();
        // Gravity beyond the friction: the coasting sledge would not stop.
        let e = stop_rule(&n, 2.0 * n.f_coulomb_n).unwrap_err();
        assert_eq!(e.mode, "slow");
        assert!(e.to_string().contains("outside the firmware's 500..=30000"), "{e}");
        // Far too light a sledge: beyond the 16×32-bit product's range.
        let light = Plant {
            m_total_kg: 0.05,
            ..n
        };
        assert!(stop_rule(&light, 0.0).is_err());
    }
}
