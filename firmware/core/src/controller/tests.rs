extern crate std;

use super::common::{E_MAX, Q8_SUM_MAX, STATE_LIMIT_Q12, U_MAX_Q12};
use super::pi::V_LIMIT_Q12;
use super::*;
use crate::fixed::{clamp_sym_i32, sat_i16};
use crate::model;
use crate::model::linear;

/// 1 mm/s in Q4 units.
const MM_S: i16 = 16;

fn pid(kp_uv: i32, ti_us: u32, td_us: u32) -> Controller {
    Controller::new(ControllerConfig::Pid {
        kp_uv_per_mm_s: kp_uv,
        ti_us,
        td_us,
    })
    .unwrap()
}

fn pi(kp_uv: i32, ti_us: u32, ka_ppm: u32) -> Controller {
    Controller::new(ControllerConfig::PiAntiWindup {
        kp_uv_per_mm_s: kp_uv,
        ti_us,
        ka_ppm,
    })
    .unwrap()
}

fn volts(c: &mut Controller, r: i16, y: i16) -> i16 {
    c.step(r, y, 1).voltage_mv
}

#[test]
fn pid_proportional_step_by_hand() {
    // K_P = 190 mV per mm/s, e = 50 mm/s: u = 9,500 mV, then constant.
    let mut c = pid(190_000, 0, 0);
    assert_eq!(volts(&mut c, 50 * MM_S, 0), 9_500);
    assert_eq!(volts(&mut c, 50 * MM_S, 0), 9_500);
    // e drops to 20 mm/s: u(k) = u(k-1) + K_P·(20 − 50) = 3,800 mV.
    assert_eq!(volts(&mut c, 20 * MM_S, 0), 3_800);
}

#[test]
fn pid_full_difference_equation_by_hand() {
    // K_P = 100 mV/(mm/s), T_I = 40 ms (Ts/T_I = 0.1), T_D = 8 ms
    // (T_D/Ts = 2), e = 10 mm/s from k = 0 on:
    // u0 = 100·(1 + 0.1 + 2)·10                     = 3,100
    // u1 = u0 + 100·(3.1·10 − (1 + 4)·10)           = 1,200
    // u2 = u1 + 100·(3.1·10 − 5·10 + 2·10)          = 1,300
    // u3 = u2 + 100·(31 − 50 + 20)                  = 1,400
    let mut c = pid(100_000, 40_000, 8_000);
    let u: [i16; 4] = core::array::from_fn(|_| volts(&mut c, 10 * MM_S, 0));
    assert_eq!(u, [3_100, 1_200, 1_300, 1_400]);
}

#[test]
fn pid_integral_only_ramps_by_hand() {
    // K_P = 100, T_I = 40 ms, e = 10: u(k) = 1,100 + 100·k mV.
    let mut c = pid(100_000, 40_000, 0);
    for k in 0..5 {
        assert_eq!(volts(&mut c, 10 * MM_S, 0), 1_100 + 100 * k);
    }
}

#[test]
fn pi_linear_branch_is_eq_17_by_hand() {
    // u0 = 100·(1.1·10 − 0) = 1,100; u1 = 1,100 + 100·(11 − 10) = 1,200;
    // e then drops to 4: u2 = 1,200 + 100·(1.1·4 − 10) = 640.
    let mut c = pi(100_000, 40_000, 10_000_000);
    assert_eq!(volts(&mut c, 10 * MM_S, 0), 1_100);
    assert_eq!(volts(&mut c, 10 * MM_S, 0), 1_200);
    assert_eq!(volts(&mut c, 4 * MM_S, 0), 640);
}

/// The PI's state `v = u_c + K_a·(u_c − u_sat)`, mV.
fn v_mv(c: &Controller) -> i32 {
    match c.law() {
        Law::PiAntiWindup(p) => p.v_q12 >> 12,
        _ => unreachable!(),
    }
}

#[test]
fn pi_saturated_branch_holds_the_excess_at_kp_e_over_ka() {
    // e = 0.25 m/s held, K_P = 100 mV/(mm/s), T_I = 40 ms, K_a = 10: the
    // saturated line of eq. 17 has its fixed point at u_c − 14 V =
    // K_P·e/K_a = 2.5 V, i.e. v − 14 V = (1 + K_a)·2.5 V = 27.5 V
    // (the decay Ts·K_a/((1+K_a)T_I)·27.5 V = K_P·Ts/T_I·e per period).
    let mut c = pi(100_000, 40_000, 10_000_000);
    for _ in 0..300 {
        let out = c.step(250 * MM_S, 0, 1);
        assert_eq!(out.voltage_mv, U_MAX_MV);
        assert!(out.saturated);
    }
    let excess_uc = (v_mv(&c) - U_MAX_MV as i32) / 11;
    assert!((excess_uc - 2_500).abs() < 20, "{excess_uc}");
    // Without anti-windup (K_a = 0, v = u_c) the same error winds up to
    // the state limit (6 × supply).
    let mut w = pi(100_000, 40_000, 0);
    for _ in 0..300 {
        w.step(250 * MM_S, 0, 1);
    }
    assert_eq!(v_mv(&w), 6 * U_MAX_MV as i32);
}

/// Issue 22: at +14 V with the excess settled, an error of the other sign
/// is answered at the full K_P (the drop K_P·Δe, less the small excess
/// K_P·e/K_a), then the integral ramps at K_P·Ts/T_I. Choosing the branch
/// from the previous u_c answered it at K_P/(1+K_a): 13.5 V instead of
/// 8.8 V with the preset gains, and the difference was never made up.
#[test]
fn pi_answers_a_reversal_on_the_rail_at_full_gain() {
    let cfg = crate::presets::PI_ANTI_WINDUP;
    let ControllerConfig::PiAntiWindup {
        kp_uv_per_mm_s,
        ti_us,
        ka_ppm,
    } = cfg
    else {
        unreachable!()
    };
    // mV per mm/s, per period, dimensionless.
    let kp = kp_uv_per_mm_s as f64 / 1e3;
    let ki = kp * model::TS_S / (ti_us as f64 / 1e6);
    let ka = ka_ppm as f64 / 1e6;
    let leak = model::TS_S * ka / ((1.0 + ka) * ti_us as f64 / 1e6);
    let mut c = Controller::new(cfg).unwrap();
    let e1_mm_s = 20.0;
    // K_P·e = 4.6 V, then the integral takes the output to the rail.
    for _ in 0..400 {
        c.step(20 * MM_S, 0, 1);
    }
    assert_eq!(c.step(20 * MM_S, 0, 1).voltage_mv, U_MAX_MV);
    // v's settled excess, then one period at e = −20 mm/s.
    let x = kp * e1_mm_s * (1.0 + ka) / ka;
    let mut expect = U_MAX_MV as f64 + x - leak * x + kp * (-2.0 * e1_mm_s) - ki * e1_mm_s;
    for k in 0..4 {
        let out = c.step(-20 * MM_S, 0, 1);
        assert!(!out.saturated, "period {k}");
        let got = out.voltage_mv as f64;
        assert!(
            (got - expect).abs() < 30.0,
            "period {k}: {got} mV, expected {expect:.0}"
        );
        expect -= ki * e1_mm_s;
    }
}

/// Discrete first-order plant from the model (ZOH, L neglected), speed
/// in m/s; returns the overshoot over a 0.8 m/s reference step.
fn overshoot_after_saturation(mut c: Controller) -> f64 {
    let a = (-model::TS_S / linear::mechanical_time_constant_s()).exp();
    let gain = linear::force_per_volt_n() / linear::drag_n_per_m_s();
    let (mut v, mut peak) = (0.0f64, 0.0f64);
    for _ in 0..250 {
        let y = (v * 16_000.0) as i16;
        let u = c.step(12_800, y, 1).voltage_mv as f64 / 1e3;
        let coulomb = model::F_COULOMB_N / linear::drag_n_per_m_s();
        v = a * v + (1.0 - a) * (gain * u - coulomb);
        peak = peak.max(v);
    }
    assert!((v - 0.8).abs() < 0.01, "settles at {v}");
    (peak - 0.8) / 0.8
}

#[test]
fn anti_windup_recovers_from_saturation_without_big_overshoot() {
    let with = overshoot_after_saturation(Controller::new(crate::presets::PI_ANTI_WINDUP).unwrap());
    let ControllerConfig::PiAntiWindup {
        kp_uv_per_mm_s,
        ti_us,
        ..
    } = crate::presets::PI_ANTI_WINDUP
    else {
        unreachable!()
    };
    let without = overshoot_after_saturation(pi(kp_uv_per_mm_s, ti_us, 0));
    assert!(with < 0.05, "with anti-windup {with}");
    assert!(without > 3.0 * with, "without {without}, with {with}");
}

#[test]
fn state_feedback_first_steps_by_hand() {
    let cfg = crate::presets::STATE_FEEDBACK;
    let ControllerConfig::StateFeedback {
        k_current_mv_per_a,
        k_speed_uv_per_mm_s,
        k_integral_uv_per_mm,
        ..
    } = cfg
    else {
        unreachable!()
    };
    let mut c = Controller::new(cfg).unwrap();
    // k = 0: observer at zero, w = 0: u0 = K_v·r, r = 10 mm/s.
    let kv_mv_per_mm_s = k_speed_uv_per_mm_s as f64 / 1e3;
    let u0 = volts(&mut c, 10 * MM_S, 0) as f64;
    assert!((u0 - kv_mv_per_mm_s * 10.0).abs() <= 1.0, "{u0}");
    // k = 1: w = K_int·Ts·e0; observer predicted î1 = γ1·u0 + l1·(0−0),
    // v̂1 = γ2·u0. u1 = w − K_i·î1 + K_v·(r − v̂1).
    let (_, gamma) = linear::discretise(model::TS_S);
    let i1_a = gamma[0] * u0 / 1e3;
    let v1_mm_s = gamma[1] * u0 / 1e3 * 1e3;
    let w_mv = k_integral_uv_per_mm as f64 / 1e3 * model::TS_S * 10.0;
    let expect = w_mv - k_current_mv_per_a as f64 * i1_a + kv_mv_per_mm_s * (10.0 - v1_mm_s);
    let u1 = volts(&mut c, 10 * MM_S, 0) as f64;
    assert!(
        (u1 - expect).abs() < 0.01 * expect.abs() + 2.0,
        "{u1} vs {expect}"
    );
}

#[test]
fn observer_converges_on_the_model() {
    // Drive the discretised model with a constant 8 V from a state the
    // observer does not know; its error shrinks like its poles (≈ 0.0025
    // per period at 10× ω_n = 1,500 rad/s): negligible within 4 periods.
    let (phi, gamma) = linear::discretise(model::TS_S);
    let mut obs = match Controller::new(crate::presets::STATE_FEEDBACK).unwrap().law {
        Law::StateFeedback(s) => s.observer,
        _ => unreachable!(),
    };
    let (mut i, mut v) = (0.3f64, 0.4f64);
    let u = 8.0;
    for _ in 0..6 {
        obs.update(8_000, (v * 16_000.0) as i16);
        let i_n = phi[0][0] * i + phi[0][1] * v + gamma[0] * u;
        v = phi[1][0] * i + phi[1][1] * v + gamma[1] * u;
        i = i_n;
    }
    let (i_hat, v_hat) = obs.estimate();
    assert!(
        (i_hat as f64 / 1e3 - i).abs() < 0.01,
        "î {i_hat} mA vs {i} A"
    );
    assert!(
        (v_hat as f64 / 16_000.0 - v).abs() < 0.002,
        "v̂ {v_hat} vs {v}"
    );
}

#[test]
fn open_loop_follows_direction_and_range_is_checked() {
    let mut c = Controller::new(ControllerConfig::OpenLoop { voltage_mv: 6_500 }).unwrap();
    assert_eq!(c.step(0, 0, 1).voltage_mv, 6_500);
    assert_eq!(c.step(0, 0, -1).voltage_mv, -6_500);
    assert!(Controller::new(ControllerConfig::OpenLoop {
        voltage_mv: -14_001
    })
    .is_err());
}

#[test]
fn out_of_range_gains_are_refused() {
    let bad = [
        ControllerConfig::Pid {
            kp_uv_per_mm_s: -5,
            ti_us: 0,
            td_us: 0,
        },
        ControllerConfig::Pid {
            kp_uv_per_mm_s: i32::MAX,
            ti_us: 0,
            td_us: 0,
        },
        ControllerConfig::PiAntiWindup {
            kp_uv_per_mm_s: 200_000,
            ti_us: 1_000, // below Ts
            ka_ppm: 0,
        },
        ControllerConfig::StateFeedback {
            k_current_mv_per_a: 0,
            k_speed_uv_per_mm_s: 0,
            k_integral_uv_per_mm: 0, // no integral action
            l_current_ua_per_mm_s: 0,
            l_speed_ppm: 500_000,
        },
        ControllerConfig::StateFeedback {
            k_current_mv_per_a: 0,
            k_speed_uv_per_mm_s: 0,
            k_integral_uv_per_mm: 1_000_000,
            l_current_ua_per_mm_s: 0,
            l_speed_ppm: 2_500_000, // unstable observer
        },
    ];
    for cfg in bad {
        assert_eq!(Controller::new(cfg), Err(GainError::OutOfRange), "{cfg:?}");
    }
    for cfg in [
        crate::presets::PI_ANTI_WINDUP,
        crate::presets::ZIEGLER_NICHOLS_PID,
        crate::presets::STATE_FEEDBACK,
        crate::presets::OPEN_LOOP_SLOW,
    ] {
        assert!(Controller::new(cfg).is_ok(), "{cfg:?}");
    }
}

// ----- no gains from the wire overflow: the laws against i64 -----

/// `saturate` in unbounded integers.
fn wide_saturate(u_q12: i64) -> Output {
    let mv = (u_q12 + (1 << 11)) >> 12;
    let lim = U_MAX_MV as i64;
    Output {
        voltage_mv: mv.clamp(-lim, lim) as i16,
        saturated: mv > lim || mv < -lim,
    }
}

fn wide_coef(c: Coef) -> i64 {
    (c.raw as i64) << c.shl
}

fn clamp_wide(x: i64, limit: i32) -> i32 {
    x.clamp(-(limit as i64), limit as i64) as i32
}

/// One step of the same difference equations in `i64`, where nothing
/// can overflow: only the laws' own saturations (of the `i16`
/// differences, the clamped states, the output). The observer is the
/// real one (its own sums are bounded by `Observer::new`, and the tests
/// run with overflow checks).
fn wide_step(law: &mut Law, reference_q4: i16, measured_q4: i16, direction: i8) -> Output {
    let e = sat_i16(reference_q4 as i32 - measured_q4 as i32);
    let w = |x: i16| x as i64;
    match law {
        Law::OpenLoop { voltage_mv } => Output {
            voltage_mv: if direction < 0 {
                -*voltage_mv
            } else {
                *voltage_mv
            },
            saturated: false,
        },
        Law::Pid(p) => {
            let de = sat_i16(e as i32 - p.e1 as i32);
            let d2e = sat_i16(e as i32 - 2 * p.e1 as i32 + p.e2 as i32);
            let du = 16 * (w(p.kp_q8) * w(de) + w(p.kd_q8) * w(d2e)) + wide_coef(p.ki) * w(e);
            let u_new = p.u_q12 as i64 + du;
            p.u_q12 = clamp_wide(u_new, U_MAX_Q12);
            p.e2 = p.e1;
            p.e1 = e;
            wide_saturate(u_new)
        }
        Law::PiAntiWindup(p) => {
            let de = sat_i16(e as i32 - p.e1 as i32);
            let excess_4mv = ((p.v_q12 - clamp_sym_i32(p.v_q12, U_MAX_Q12)) >> 14) as i16;
            let du = 16 * w(p.kp_q8) * w(de) + wide_coef(p.ki) * w(e)
                - ((w(p.leak_q15) * w(excess_4mv)) >> 1);
            p.v_q12 = clamp_wide(p.v_q12 as i64 + du, V_LIMIT_Q12);
            p.e1 = e;
            wide_saturate(p.v_q12 as i64)
        }
        Law::StateFeedback(s) => {
            let (i_ma, v_q4) = s.observer.estimate();
            let ev = sat_i16(reference_q4 as i32 - v_q4 as i32);
            let u =
                s.w_q12 as i64 - 4 * w(s.k_current_q10) * w(i_ma) + 16 * w(s.k_speed_q8) * w(ev);
            let out = wide_saturate(u);
            let pushes_out = out.saturated && e != 0 && ((e > 0) == (out.voltage_mv > 0));
            if !pushes_out {
                s.w_q12 = clamp_wide(s.w_q12 as i64 + w(s.k_int_q12) * w(e), STATE_LIMIT_Q12);
            }
            s.observer.update(out.voltage_mv, measured_q4);
            out
        }
    }
}

/// Drives `c` and the `i64` evaluation side by side: identical outputs
/// and states every step, outputs within the supply.
fn check_against_wide(mut c: Controller, inputs: &[(i16, i16, i8, u8)]) {
    let mut wide = *c.law();
    for &(r, y, dir, hold) in inputs {
        for _ in 0..hold {
            let out = c.step(r, y, dir);
            let exact = wide_step(&mut wide, r, y, dir);
            assert_eq!(out, exact, "r {r} y {y} {:?}", c.config());
            assert_eq!(c.law(), &wide, "r {r} y {y}");
            assert!(out.voltage_mv.unsigned_abs() <= U_MAX_MV as u16);
        }
    }
}

/// Speeds and references at the extremes: the estimator's ±i16::MAX,
/// i16::MIN (a saturated difference), the cruise speeds, rest.
fn extreme_speed() -> impl proptest::strategy::Strategy<Value = i16> {
    use proptest::prelude::*;
    prop_oneof![
        3 => prop::sample::select(&[
            i16::MAX, -i16::MAX, i16::MIN, 12_800, -12_800, 2_560, -2_560, 1, -1, 0
        ][..]),
        1 => any::<i16>(),
    ]
}

/// Segments `(reference, measured, direction, periods held)`: long
/// saturations and sign flips.
fn extreme_inputs() -> impl proptest::strategy::Strategy<Value = std::vec::Vec<(i16, i16, i8, u8)>>
{
    use proptest::prelude::*;
    prop::collection::vec(
        (
            extreme_speed(),
            extreme_speed(),
            prop::sample::select(&[1i8, -1][..]),
            prop_oneof![1u8..=3, 1u8..=80],
        ),
        1..16,
    )
}

/// Any wire configuration: the full `i32`/`u32` ranges, mixed with the
/// ranges around the acceptance limits so that many are accepted.
fn any_config() -> impl proptest::strategy::Strategy<Value = ControllerConfig> {
    use proptest::prelude::*;
    let i32s = |lo: i32, hi: i32| {
        prop_oneof![
            6 => lo..=hi,
            1 => any::<i32>(),
            1 => prop::sample::select(&[i32::MIN, i32::MAX, 0, -1, 1][..]),
        ]
    };
    let u32s = |lo: u32, hi: u32| {
        prop_oneof![
            2 => lo..=hi,
            1 => any::<u32>(),
            1 => prop::sample::select(&[u32::MAX, 0, 1, 4_000][..]),
        ]
    };
    prop_oneof![
        any::<i16>().prop_map(|voltage_mv| ControllerConfig::OpenLoop { voltage_mv }),
        (
            i32s(0, 2_100_000),
            // T_I < Ts too: the PID's integral coefficient then needs
            // the `<< 8` format.
            prop_oneof![2 => 0u32..=4_000, 1 => u32s(0, 50_000)],
            u32s(0, 20_000)
        )
            .prop_map(|(kp_uv_per_mm_s, ti_us, td_us)| ControllerConfig::Pid {
                kp_uv_per_mm_s,
                ti_us,
                td_us,
            }),
        (
            i32s(0, 2_100_000),
            u32s(3_000, 200_000),
            u32s(0, 100_000_000)
        )
            .prop_map(|(kp_uv_per_mm_s, ti_us, ka_ppm)| {
                ControllerConfig::PiAntiWindup {
                    kp_uv_per_mm_s,
                    ti_us,
                    ka_ppm,
                }
            }),
        (
            i32s(-33_000, 33_000),
            i32s(-2_100_000, 2_100_000),
            i32s(-33_000_000, 33_000_000),
            i32s(-16_500, 16_500),
            i32s(-10_000, 1_010_000),
        )
            .prop_map(|(kc, kv, ki, l1, l2)| ControllerConfig::StateFeedback {
                k_current_mv_per_a: kc,
                k_speed_uv_per_mm_s: kv,
                k_integral_uv_per_mm: ki,
                l_current_ua_per_mm_s: l1,
                l_speed_ppm: l2,
            }),
    ]
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2_000))]

    /// Any configuration is refused, or its controller, driven at the
    /// extremes, never overflows (overflow checks are on in tests),
    /// stays within the supply and equals the law in `i64`.
    #[test]
    fn any_accepted_gains_are_exact_and_within_the_supply(
        cfg in any_config(),
        inputs in extreme_inputs(),
    ) {
        if let Ok(c) = Controller::new(cfg) {
            check_against_wide(c, &inputs);
        }
    }
}

#[test]
fn presets_are_exact_at_the_extremes() {
    let flips: std::vec::Vec<(i16, i16, i8, u8)> = [
        (12_800, -i16::MAX, 1, 60),
        (-12_800, i16::MAX, -1, 60),
        (12_800, -i16::MAX, 1, 1),
        (-12_800, i16::MAX, -1, 1),
        (0, i16::MIN, 1, 5),
        (12_800, 12_000, 1, 100),
    ]
    .into_iter()
    .cycle()
    .take(40)
    .collect();
    for cfg in [
        crate::presets::PI_ANTI_WINDUP,
        crate::presets::ZIEGLER_NICHOLS_PID,
        crate::presets::STATE_FEEDBACK,
        crate::presets::OPEN_LOOP_SLOW,
    ] {
        check_against_wide(Controller::new(cfg).unwrap(), &flips);
    }
}

#[test]
fn reviewers_high_gain_pid_saturates_instead_of_wrapping() {
    // K_P = 1 kV/(m/s), T_I = 1 ms: K_P·Ts/T_I·e reaches 2^37 in Q12 at
    // the largest error. Before: `<< 8` wrapped, the sum panicked (or
    // flipped sign in release). Now it saturates towards the error.
    // From the second period of each segment on (the first may be
    // dominated by K_P·Δe), the output sits on the rail of the error.
    let segments = [
        (12_800, -i16::MAX),
        (-12_800, i16::MAX),
        (2_560, 0),
        (-2_560, 0),
    ];
    let mut c = pid(1_000_000, 1_000, 0);
    for (r, y) in segments.repeat(3) {
        c.step(r, y, 1);
        for _ in 0..20 {
            let out = c.step(r, y, 1);
            assert!(out.saturated);
            assert_eq!(
                out.voltage_mv,
                U_MAX_MV * (r as i32 - y as i32).signum() as i16
            );
        }
    }
    let flips: std::vec::Vec<_> = segments.iter().map(|&(r, y)| (r, y, 1, 7)).collect();
    check_against_wide(pid(1_000_000, 1_000, 0), &flips.repeat(10));
    // K_P = 2 kV/(m/s), T_I = Ts/8: K_P·Ts/T_I·e clamps already in its
    // `<< 8` (2^36 at the largest error).
    let c = pid(2_000_000, 500, 0);
    assert_eq!(
        c.law,
        Law::Pid(Pid {
            ki: Coef {
                raw: 16_000,
                shl: 8
            },
            ..match c.law {
                Law::Pid(p) => p,
                _ => unreachable!(),
            }
        })
    );
    check_against_wide(c, &flips.repeat(10));
    // The accepted edge of the PID's proportional + derivative range,
    // K_P(1 + T_D/Ts) = 3 kV/(m/s) in Q8: 32,000 + 17,152 = 3·2^14.
    let edge = pid(2_000_000, 1_000, 2_144);
    let Law::Pid(p) = edge.law() else {
        unreachable!()
    };
    assert_eq!(p.kp_q8 as i32 + p.kd_q8 as i32, Q8_SUM_MAX / E_MAX);
    let flips = [(i16::MAX, i16::MIN, 1, 3), (i16::MIN, i16::MAX, 1, 3)];
    check_against_wide(edge, &flips.repeat(20));
}

/// The state-feedback preset with another observer current gain.
fn state_feedback_with_l_current(l_current_ua_per_mm_s: i32) -> ControllerConfig {
    let ControllerConfig::StateFeedback {
        k_current_mv_per_a,
        k_speed_uv_per_mm_s,
        k_integral_uv_per_mm,
        l_speed_ppm,
        ..
    } = crate::presets::STATE_FEEDBACK
    else {
        unreachable!()
    };
    ControllerConfig::StateFeedback {
        k_current_mv_per_a,
        k_speed_uv_per_mm_s,
        k_integral_uv_per_mm,
        l_current_ua_per_mm_s,
        l_speed_ppm,
    }
}

#[test]
fn gains_whose_steps_could_overflow_are_refused() {
    // Accepted before, overflowing at extreme inputs: K_P·Δe + K_P·T_D/Ts·Δ²e
    // beyond i32 (one Q8 unit over the edge), and an observer current
    // row whose four products exceed i32.
    for cfg in [
        ControllerConfig::Pid {
            kp_uv_per_mm_s: 2_000_000,
            ti_us: 1_000,
            td_us: 2_145,
        },
        ControllerConfig::Pid {
            kp_uv_per_mm_s: 2_000_000,
            ti_us: 0,
            td_us: 4_000,
        },
        state_feedback_with_l_current(14_976),
        state_feedback_with_l_current(-15_542),
    ] {
        assert_eq!(Controller::new(cfg), Err(GainError::OutOfRange), "{cfg:?}");
    }
    for l in [14_975, -15_541] {
        let c = Controller::new(state_feedback_with_l_current(l)).unwrap();
        let flips = [(i16::MAX, i16::MIN, 1, 40), (i16::MIN, i16::MAX, 1, 40)];
        check_against_wide(c, &flips.repeat(5));
    }
}

#[test]
fn extreme_integral_times_do_not_overflow_the_conversion() {
    // 125·T_I·(1 + K_a) reached 2^71: an i64 overflow in `new`.
    let c = Controller::new(ControllerConfig::PiAntiWindup {
        kp_uv_per_mm_s: 2_000_000,
        ti_us: u32::MAX,
        ka_ppm: u32::MAX,
    })
    .unwrap();
    let Law::PiAntiWindup(p) = c.law() else {
        unreachable!()
    };
    // Ts·K_a/((1 + K_a)T_I) rounds to 0.
    assert_eq!(p.leak_q15, 0);
}

#[test]
fn reset_to_starts_every_law_from_the_feed_forward() {
    // At zero error the first output is the preloaded voltage (gravity's,
    // `crate::load`), and the PI's and PID's integral holds it (the state
    // feedback's observer, which knows no gravity, expects the sledge to
    // move under it: at rest its speed estimate pulls the output down).
    for cfg in [
        crate::presets::PI_ANTI_WINDUP,
        crate::presets::STATE_FEEDBACK,
        crate::presets::ZIEGLER_NICHOLS_PID,
    ] {
        let mut c = Controller::new(cfg).unwrap();
        c.reset_to(4_200);
        let first = c.step(0, 0, 1).voltage_mv;
        assert!((first - 4_200).abs() <= 1, "{cfg:?}: {first}");
        for _ in 0..20 {
            c.step(0, 0, 1);
        }
        let later = c.step(0, 0, 1).voltage_mv;
        if !matches!(cfg, ControllerConfig::StateFeedback { .. }) {
            assert!((later - 4_200).abs() <= 50, "{cfg:?}: {later}");
        }
        c.reset_to(0);
        assert_eq!(c.step(0, 0, 1).voltage_mv, 0, "{cfg:?}");
    }
}
