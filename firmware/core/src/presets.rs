//! Default gains of the three controllers, derived from the paper's printed
//! numbers and from `model` (never copied by hand).

use sledge_protocol::ControllerConfig;

use crate::fixed::const_i32;
use crate::model::{self, R_M_M};

/// 1 V per (m/s) in the wire's µV per (mm/s).
const UV_PER_MM_S_PER_V_PER_M_S: f64 = 1_000.0;
const TS_S: f64 = model::TS_S;

/// PI with anti-windup from the paper's K_P = 2.09, K_I = 0.243 (Sec. 6.3).
///
/// Interpretation: the gains are per rad/s of *motor* speed (ω = ẋ/r_M),
/// and K_I is the incremental form's integral coefficient K_P·Ts/T_I, so
/// T_I = K_P·Ts/K_I = 34.4 ms — the time constant of eq. (12) as the paper
/// computed it, i.e. the classic PI zero on the plant pole that "root
/// locus tuning of the P part" suggests. K_P = 2.09 V/(rad/s) = 230 V/(m/s).
/// K_a ("trial and error", done here in the closed-loop bench) = 10: the
/// excess over the limit settles at K_P·e/K_a and unwinds with the error.
/// Re-checked with the branch decided on the new output (issue 22;
/// 5 masses × 3 Coulomb frictions ±30 %, 4 seeds, horizontal): K_a = 10
/// and 100 pass the same runs (fast 52/60, slow 48/60), K_a = 1 fewer in
/// fast mode (48/60). (With the old branch rule K_a = 1 had looked best.)
pub const PI_ANTI_WINDUP: ControllerConfig = ControllerConfig::PiAntiWindup {
    kp_uv_per_mm_s: const_i32(2.09 / R_M_M * UV_PER_MM_S_PER_V_PER_M_S),
    ti_us: const_i32(2.09 * TS_S / 0.243 * 1e6) as u32,
    ka_ppm: 10_000_000,
};

/// Ziegler-Nichols PID from the paper's K_P = 190, K_I = 1e-3, K_D = 2.5e-4.
///
/// Interpretation: K_I and K_D are the Ziegler-Nichols *times* in seconds,
/// T_I = 1 ms and T_D = 0.25 ms: the quarter-decay rule sets T_I = 2L and
/// T_D = L/2, and the printed pair has exactly that 4:1 ratio (L = 0.5 ms).
/// K_P = 190 V per m/s of sledge speed. With T_I = Ts/4 the integral
/// coefficient K_P·Ts/T_I = 760 V/(m/s) per period times the plant's
/// per-period gain (1 − e^(−Ts/τ))·K ≈ 0.004 (m/s)/V is ≈ 3: the linear loop
/// is unstable and the speed settles into a limit cycle whose size is set by
/// the ±14 V rails. Slow mode: travel 4.5 s ("a little bit over 4 s",
/// Sec. 6.3 (1)), oscillation ~73 % max deviation (stick-slip against
/// eq. (16) included; ~50 % with friction removed).
///
/// **Fast mode differs from the paper** (~4.5 % instead of ~25 %, travel
/// 0.78 s, so it passes): holding 0.8 m/s takes 12.0 V of the 14 V supply,
/// and the limit cycle sits on the upper rail ~65 % of the cruise (~60 % in
/// slow mode). At +14 V the sledge gains only ≈ 1.2 N / 0.57 kg ≈ 2 m/s²,
/// ≈ 1 % of 0.8 m/s per period, against ≈ 19 % of 0.16 m/s per period in
/// slow mode: the upward half of the cycle is clipped. Counter-check
/// (`paper_results`): with the friction removed (0.8 m/s then needs 5.2 V)
/// the same gains oscillate ~13 % in fast mode.
///
/// Other readings, checked in the closed loop (`Simulation`, seeds 1-3,
/// 1 → 6), none better in both modes:
/// * K_I, K_D as the incremental coefficients K_P·Ts/T_I and K_P·T_D/Ts
///   (as `PI_ANTI_WINDUP` reads its K_I): T_I = 760 s, T_D ≈ 5 ns, so a
///   P-only velocity-form law. Slow 4.56 s, max deviation 21-22 %; fast
///   0.85-0.90 s, 12-16 %, which look like the paper's figures, but
///   peak-to-peak is only 1-2.5 %: a steady droop left by the saturated
///   start, not an oscillation, and the 4:1 ratio would be a coincidence.
/// * K_P per rad/s of motor speed (20.9 kV/(m/s); also K_P as PWM duty or
///   per encoder count per period, ≥ 2.6 kV/(m/s)): beyond the i16 gain
///   range; at the 2 kV/(m/s) ceiling, with T_I = 760 s or none, the loop
///   chatters ±14 V every period and the sledge never leaves slot 1 (with
///   T_I = 1 ms the PID's i32 increment overflows at that gain).
/// * 190 mV/(rad/s) = 20.9 V/(m/s), or 190 PWM counts per encoder count per
///   period = 465 V/(m/s), with T_I = 1 ms, T_D = 0.25 ms: slow 3.9 s / 63 %
///   resp. 5.0 s / 70 %, fast 3.4 % resp. 5.5 %.
/// * Grid K_P 5-465 V/(m/s) × T_I 1-100 ms (or none) × T_D 0-1 ms: fast
///   mode reaches ≥ 20 % only with K_P ≤ 20 V/(m/s) and T_I ≥ 35 ms, where
///   slow mode stops on the stiction mid-travel (78-100 %), and which is no
///   reading of the printed numbers. No high-gain setting exceeds ~6 % in
///   fast mode, for the headroom reason above.
pub const ZIEGLER_NICHOLS_PID: ControllerConfig = ControllerConfig::Pid {
    kp_uv_per_mm_s: const_i32(190.0 * UV_PER_MM_S_PER_V_PER_M_S),
    ti_us: const_i32(1.0e-3 * 1e6) as u32,
    td_us: const_i32(2.5e-4 * 1e6) as u32,
};

/// Observer-based state feedback with integral action, from the pole
/// placement in `design` (host test, which recomputes these numbers from
/// `model` and fails if they drift): closed-loop speed poles at
/// ω_n = 150 rad/s, ζ = 0.9, the electrical pole kept at −R_a/L_a, observer
/// poles 10× faster than the speed poles.
pub const STATE_FEEDBACK: ControllerConfig = ControllerConfig::StateFeedback {
    k_current_mv_per_a: 1_652,
    k_speed_uv_per_mm_s: 218_372,
    k_integral_uv_per_mm: 13_195_067,
    l_current_ua_per_mm_s: -557,
    l_speed_ppm: 983_382,
};

/// Open loop at the paper's slow-mode comparison voltage (Fig. 17: 6.5 V).
/// It holds ~0.16 m/s once moving but cannot break the 4.6 N stiction from
/// rest (that needs ~7.9 V): started from standstill it ends in a Stall
/// fault, which `paper_results` shows.
pub const OPEN_LOOP_SLOW: ControllerConfig = ControllerConfig::OpenLoop { voltage_mv: 6_500 };
