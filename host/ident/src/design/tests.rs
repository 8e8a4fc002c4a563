use super::*;
use crate::params::ParamFile;
use sledge_core::presets;

fn c(re: f64, im: f64) -> Complex<f64> {
    Complex::new(re, im)
}

/// First-order plant `v(k+1) = a v + b u`, measured at the sample, no
/// delay: the closed loop with the incremental PI is
/// `z² + (b(K_P + K_I) − 1 − a) z + (a − b K_P)`, so for the pair p the
/// gains are `K_P = (a − |p|²)/b`, `K_I = (1 + a − 2 Re p)/b − K_P`.
#[test]
fn pi_placement_matches_the_hand_derived_first_order_gains() {
    let (a, b) = (0.965, 0.0042);
    let s = SampledPlant {
        a: DMatrix::from_element(1, 1, a),
        b: DVector::from_element(1, b),
        c: DVector::from_element(1, 1.0),
        ts_s: 0.004,
    };
    for p in [c(0.8, 0.1), c(0.9, 0.05), c(0.5, 0.4)] {
        let g = place(2, &[p], |g| pi_loop(&s, g[0], g[1]).closed(), "PI").unwrap();
        let kp = (a - p.norm_sqr()) / b;
        let ki = (1.0 + a - 2.0 * p.re) / b - kp;
        assert!((g[0] - kp).abs() < 1e-9 * kp.abs(), "{g:?} {kp}");
        assert!((g[1] - ki).abs() < 1e-9 * ki.abs(), "{g:?} {ki}");
        let poles = eigenvalues(&pi_loop(&s, g[0], g[1]).closed());
        assert!(poles.iter().any(|z| (z - p).norm() < 1e-9), "{poles:?}");
    }
}

/// Without the delays, with the observer's model equal to the plant, the
/// state-feedback placement reduces to the textbook one: the shipped
/// preset, which `sledge_core::design` computes by Ackermann's formula on
/// the augmented [i, v, ∫e] system (a different algorithm).
#[test]
fn undelayed_state_feedback_design_is_the_ackermann_preset() {
    let t = Targets {
        compute_delay_s: 0.0,
        measurement: Measurement::Instant,
        sf_omega_n_rad_s: 150.0,
        sf_third_pole: ThirdPole::Electrical,
        ..Targets::default()
    };
    let d = design(&Plant::nominal(), &t).unwrap();
    let ControllerConfig::StateFeedback {
        k_current_mv_per_a: a0,
        k_speed_uv_per_mm_s: a1,
        k_integral_uv_per_mm: a2,
        l_current_ua_per_mm_s: a3,
        l_speed_ppm: a4,
    } = d.state_feedback.config
    else {
        panic!()
    };
    let ControllerConfig::StateFeedback {
        k_current_mv_per_a: b0,
        k_speed_uv_per_mm_s: b1,
        k_integral_uv_per_mm: b2,
        l_current_ua_per_mm_s: b3,
        l_speed_ppm: b4,
    } = presets::STATE_FEEDBACK
    else {
        panic!()
    };
    // Equal up to one unit of the last wire digit (rounding of f64 sums
    // done in another order).
    for (x, y) in [(a0, b0), (a1, b1), (a2, b2), (a3, b3), (a4, b4)] {
        assert!(
            (x - y).abs() <= 1,
            "{:?} vs {:?}",
            d.state_feedback.config,
            presets::STATE_FEEDBACK
        );
    }
}

#[test]
fn placed_poles_are_poles_of_the_full_delayed_loop() {
    let d = design(&Plant::nominal(), &Targets::default()).unwrap();
    for des in [&d.pi, &d.state_feedback] {
        for p in &des.placed {
            // Rounding to wire units moves them a little.
            let near = des
                .poles
                .iter()
                .map(|z| (z - p).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(near < 2e-3, "{p} not in {:?}", des.poles);
        }
        assert!(spectral_radius(&des.poles) < 1.0);
        assert!(des.margins.gain_margin_db > 3.0, "{:?}", des.margins);
        assert!(des.margins.phase_margin_deg > 30.0, "{:?}", des.margins);
        assert!(Controller::new(des.config).is_ok());
    }
    for p in &d.observer_poles {
        let (wn, _) = s_of(*p, linear::TS_S);
        assert!((wn - 1000.0).abs() < 1.0, "{wn}");
    }
}

/// `L(z) = K/(z(z − 1))` (an integrator behind one sample of delay),
/// Ts = 1: the phase reaches −180° at ω = π/3 where |L| = K, so GM = 1/K;
/// |L| = 1 at ω_c = 2·asin(K/2), PM = 90° − 1.5·ω_c.
#[test]
fn margins_of_a_delayed_integrator_are_the_analytic_ones() {
    let k = 0.5;
    let l = Loop {
        a_ol: DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 0.0]),
        b_in: DVector::from_column_slice(&[0.0, 1.0]),
        f: DVector::from_column_slice(&[-k, 0.0]),
    };
    let m = l.margins(1.0);
    let gm = -20.0 * k.log10();
    let wc = 2.0 * (k / 2.0).asin();
    let pm = 90.0 - 1.5 * wc.to_degrees();
    assert!((m.gain_margin_db - gm).abs() < 0.01, "{m:?} {gm}");
    assert!(
        (m.phase_crossover_rad_s - std::f64::consts::FRAC_PI_3).abs() < 1e-3,
        "{m:?}"
    );
    assert!((m.phase_margin_deg - pm).abs() < 0.05, "{m:?} {pm}");
    assert!((m.gain_crossover_rad_s - wc).abs() < 1e-3, "{m:?} {wc}");
}

#[test]
fn bad_targets_and_impossible_gains_are_errors_not_panics() {
    let p = Plant::nominal();
    for t in [
        Targets {
            pi_zeta: 1.5,
            ..Targets::default()
        },
        Targets {
            pi_omega_n_rad_s: -1.0,
            ..Targets::default()
        },
        Targets {
            sf_omega_n_rad_s: f64::NAN,
            ..Targets::default()
        },
        Targets {
            sf_omega_n_rad_s: 5_000.0,
            ..Targets::default()
        },
    ] {
        assert!(
            matches!(design(&p, &t), Err(DesignError::Target(_))),
            "{t:?}"
        );
    }
    // A motor 1000× weaker needs gains beyond the firmware's i16 formats.
    let weak = Plant {
        k_t_nm_per_a: p.k_t_nm_per_a * 1e-3,
        ..p
    };
    let e = design(&weak, &Targets::default()).unwrap_err();
    assert!(matches!(e, DesignError::OutOfRange { .. }), "{e}");
}

/// Print the design for the paper's plant and the shipped presets' poles
/// on the same loop (run with --nocapture).
#[test]
fn nominal_design_and_the_presets_on_the_delayed_loop() {
    let plant = ParamFile::nominal().plant();
    let t = Targets::default();
    let d = design(&plant, &t).unwrap();
    let s = SampledPlant::new(&plant, linear::TS_S, t.compute_delay_s, t.measurement);
    let (kp, ki) = pi_from_wire(&presets::PI_ANTI_WINDUP).unwrap();
    let preset_pi = eigenvalues(&pi_loop(&s, kp, ki).closed());
    let (k, l) = sf_from_wire(&presets::STATE_FEEDBACK).unwrap();
    let preset_sf = eigenvalues(&sf_loop(&s, &firmware_observer_model(), l, k).closed());
    println!("designed PI {:?} poles {:?}", d.pi.config, d.pi.poles);
    println!(
        "preset PI poles {preset_pi:?} margins {:?}",
        pi_loop(&s, kp, ki).margins(linear::TS_S)
    );
    println!(
        "designed SF {:?} poles {:?}",
        d.state_feedback.config, d.state_feedback.poles
    );
    println!("preset SF poles {preset_sf:?}");
    assert!(spectral_radius(&preset_pi) < 1.0 && spectral_radius(&preset_sf) < 1.0);
}
