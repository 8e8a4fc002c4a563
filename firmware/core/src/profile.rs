//! Speed reference profiles for slow and fast mode (Sec. 6.1-6.2, Fig. 13).
//!
//! Each tick the reference magnitude `v` is advanced by
//! * accelerating: `v += max(a_min·Ts, α·(v_lim − v))`, capped at cruise.
//!   With `α = Ts/τ` and `v_lim` the steady speed at a voltage `u_acc`, this
//!   is exactly the linear model's speed response to `u_acc` (eq. 11), i.e.
//!   the fastest rise the motor can follow with `14 V − u_acc` of headroom
//!   for the controller. Fast mode uses it (time-optimal shape); slow mode
//!   is a plain ramp (α = 0).
//! * braking: position-based, `v² ≤ v_app² + 2·a_dec·(r − d_app)` with `r`
//!   the distance to go, enforced by stepping `v` down by `a_dec·Ts` (at most
//!   a few steps per tick). No square root: one multiply for `v²`, one for
//!   the bound. Because it is position-based, a sledge lagging behind the
//!   reference simply starts braking later, and the reference reaches the
//!   approach speed `v_app` at `d_app` before the slot whatever happened.
//! * approaching: `v = v_app` for the last `d_app`; arrival when `r ≤ 0`.
//!
//! All speeds are Q4 (1/16 mm/s), distances in encoder counts.

use sledge_protocol::Mode;

use crate::fixed::{const_i16, const_i32, mul_i16_i16, mul_u16_u32, shr15_to_i16};
use crate::io::CONTROL_PERIOD_US;
use crate::model::{self, demands, linear};

const TS_S: f64 = CONTROL_PERIOD_US as f64 * 1e-6;
const Q4_PER_M_S: f64 = 16_000.0;

/// One mode's profile parameters in fixed point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProfileParams {
    pub cruise_q4: i16,
    /// Minimum speed increase per tick while accelerating.
    pub accel_step_q4: i16,
    /// α of the exponential rise, Q15 (0 = linear ramp only).
    pub accel_alpha_q15: i16,
    /// Asymptote of the exponential rise.
    pub accel_limit_q4: i16,
    /// Speed decrease per tick while braking (a_dec·Ts).
    pub decel_step_q4: i16,
    /// a_dec, mm/s²: the most any direction brakes at ([`Braking`]).
    pub decel_mm_s2: u16,
    /// `2·a_dec` per count in Q4² units: bound = v_app² + c·(r − d_app).
    pub decel_c_q4sq_per_count: i32,
    pub approach_counts: i32,
    /// Distance beyond `approach_counts` from which braking from cruise
    /// starts: `cruise² / c`, rounded up.
    pub brake_reach_counts: i32,
    /// The end of the move (the compiled one; the device keeps a settable
    /// copy for fast mode, see [`Approach`]).
    pub end: Approach,
}

/// The end of a move: the approach speed and the stop rule. Apart from
/// [`ProfileParams`] so the device can hold a RAM copy a host sets
/// (`Command::SetStopRule`: a board whose mass or friction differ from the
/// paper's coasts further or less far) and pass it to [`Profile::step`]
/// beside the compiled parameters, at no cost in the tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Approach {
    pub approach_q4: i16,
    /// Fastest speed from which the sledge may coast onto the slot:
    /// `approach + approach/4`.
    pub coast_max_q4: i16,
    /// `approach_q4²`, the braking bound at `approach_counts` (once, here,
    /// instead of a multiply every tick).
    pub approach_sq_q4sq: i32,
    /// `2·a_stop` per count in Q4² units: the move ends (brake on) once
    /// `v² ≥ c·r`, i.e. when the shorted motor plus friction will stop the
    /// sledge at the slot. a_stop = (F_c + drag·v_app/2)/M_t from the model.
    pub stop_c_q4sq_per_count: i32,
}

/// Q4 per mm/s.
const Q4_PER_MM_S: u16 = 16;

/// `2·a_stop` per count in Q4² units per mm/s² of a_stop, Q8
/// (`2·mpc·16,000²/1,000·256`).
const STOP_C_PER_MM_S2_Q8: u32 =
    const_i32(2.0 * model::metres_per_count() * Q4_PER_M_S * Q4_PER_M_S * 1e-3 * 256.0) as u32;

impl Approach {
    /// From a [`sledge_protocol::StopRule`]'s approach speed (mm/s) and
    /// stop deceleration (mm/s²), both in the rule's range (checked by the
    /// caller: ≤ 300 mm/s and ≤ 30,000 mm/s² keep every product below
    /// its bound, see the asserts below). Formed when the rule is set,
    /// never in the tick.
    pub fn from_rule(approach_mm_s: u16, stop_decel_mm_s2: u16) -> Approach {
        let a = (approach_mm_s * Q4_PER_MM_S) as i16;
        Approach {
            approach_q4: a,
            coast_max_q4: a + a / 4,
            approach_sq_q4sq: mul_i16_i16(a, a),
            stop_c_q4sq_per_count: ((stop_decel_mm_s2 as u32 * STOP_C_PER_MM_S2_Q8) >> 8) as i32,
        }
    }
}

/// How one move brakes and when it lets the sledge coast onto the slot:
/// per direction, because gravity helps one way and hinders the other
/// (eq. 6). Formed when the move starts (divisions: never in the tick)
/// from the compiled profile, its end and the resistance homing measured
/// ([`crate::load`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Braking {
    /// `2·a_dec` per count in Q4² units (see [`ProfileParams`]).
    pub decel_c_q4sq_per_count: i32,
    /// `2·a_stop` per count in Q4² units (see [`Approach`]).
    pub stop_c_q4sq_per_count: i32,
    /// Distance beyond the approach from which braking from cruise starts
    /// (< 2^15, asserted for the compiled profiles, bounded by
    /// `DECEL_MIN_MM_S2` for the others).
    pub brake_reach_counts: i16,
    /// a_dec·Ts, Q4 per tick.
    pub decel_step_q4: i16,
}

/// Fast mode's approach speed downhill on a tilted player, mm/s: the coast
/// onto the slot has only the friction against it there (gravity
/// cancelled), ~4.5 m/s² at −30 % friction, and the firmware does not know
/// the mass: from 0.2 m/s that coast is 4-6 mm, from 0.12 m/s 1.6-2.2 mm
/// (the end stop is 3 mm beyond the slot). Costs ~7 ms of travel.
pub const DOWNHILL_APPROACH_MM_S: u16 = 120;

/// The share of the deceleration −14 V achieves (at the approach speed)
/// that the reference asks for: the rest lets the loop catch up. 0.72 of
/// the horizontal paper plant's 21.4 m/s² is just above the compiled
/// 15 m/s² (which stays the cap), so a horizontal player brakes as before;
/// downhill at 90° it is 12.2 m/s², where −14 V gives 17 m/s².
const BRAKE_SHARE_Q12: i32 = const_i32(0.72 * 4_096.0);
/// Slowest stop deceleration the stop rule assumes, mm/s²: a coast that
/// slow (friction about cancelled by residual gravity) fires the rule
/// early; the sledge then stops short and approaches again.
const STOP_DECEL_MIN_MM_S2: i32 = 500;
/// Slowest braking the reference is given, mm/s² (its distance must fit
/// 16 bits: 0.8 m/s from 2 m/s² is 160 mm, 2,800 counts).
const DECEL_MIN_MM_S2: i32 = 2_000;
/// 1/M_t, mm/s² per mN in Q12 (eq. 8's total moving mass).
const ACCEL_PER_MN_Q12: i32 = const_i32(4_096.0 / model::M_TOTAL_KG);
/// Speed drag (EMF + viscous, motor shorted or driven), mN per Q4 speed
/// unit in Q16.
const DRAG_PER_Q4_Q16: i32 = const_i32(linear::drag_n_per_m_s() * 4_096.0);
/// Force of the full reverse supply at standstill, mN.
const SUPPLY_FORCE_MN: i32 = const_i32(linear::force_per_volt_n() * model::SUPPLY_V * 1e3);

impl Braking {
    /// The compiled braking and `e`'s stop rule (the paper's horizontal
    /// player).
    pub const fn compiled(p: &ProfileParams, e: &Approach) -> Braking {
        Braking {
            decel_c_q4sq_per_count: p.decel_c_q4sq_per_count,
            stop_c_q4sq_per_count: e.stop_c_q4sq_per_count,
            brake_reach_counts: p.brake_reach_counts as i16,
            decel_step_q4: p.decel_step_q4,
        }
    }

    /// For a move whose motion is resisted by `resistance_mn` while driven
    /// and `coast_resistance_mn` while coasting (see
    /// [`crate::load::LoadEstimate`]). The braking is `BRAKE_SHARE` of what
    /// −14 V achieves, at most the compiled rate; the stop rule is the
    /// model's `a_stop = (F + drag·v_app/2)/M_t` with the measured force,
    /// unless `keep_stop_rule` (a host's `SetStopRule` wins).
    pub fn for_load(
        p: &ProfileParams,
        e: &Approach,
        resistance_mn: i32,
        coast_resistance_mn: i32,
        keep_stop_rule: bool,
    ) -> Braking {
        let mut b = Braking::compiled(p, e);
        let app = e.approach_q4.max(0) as i32;
        if !keep_stop_rule {
            let f = coast_resistance_mn + ((app * DRAG_PER_Q4_Q16) >> 17);
            let a =
                ((f.clamp(0, 20_000) * ACCEL_PER_MN_Q12) >> 12).clamp(STOP_DECEL_MIN_MM_S2, 30_000);
            b.stop_c_q4sq_per_count = mm_s2_to_c(a);
        }
        let f = SUPPLY_FORCE_MN + resistance_mn + ((app * DRAG_PER_Q4_Q16) >> 16);
        let avail = (f.clamp(0, 30_000) * ACCEL_PER_MN_Q12) >> 12;
        let a = ((avail * BRAKE_SHARE_Q12) >> 12).max(DECEL_MIN_MM_S2);
        if a < p.decel_mm_s2 as i32 {
            b.decel_c_q4sq_per_count = mm_s2_to_c(a);
            b.decel_step_q4 = ((a * 64 + 500) / 1_000) as i16;
            let v = p.cruise_q4 as i32;
            b.brake_reach_counts = (v * v / b.decel_c_q4sq_per_count + 1) as i16;
        }
        b
    }
}

/// `2·a` per count in Q4² units for `a` in mm/s² (≤ 30,000).
fn mm_s2_to_c(a_mm_s2: i32) -> i32 {
    ((a_mm_s2 as u32 * STOP_C_PER_MM_S2_Q8) >> 8) as i32
}

// In range the rule's values keep `Profile::step`'s products inside their
// types: coast_max (375 mm/s) in i16 Q4, the stop constant below
// i32::MAX / 2_048 (the 16×32-bit product with r ≤ 2,048).
const _: () = assert!(300 * 16 + 300 * 16 / 4 <= i16::MAX as i32);
const _: () = assert!(30_000 * STOP_C_PER_MM_S2_Q8 < u32::MAX);
const _: () = assert!((30_000 * STOP_C_PER_MM_S2_Q8) >> 8 < (i32::MAX / 2_048) as u32);

const fn params(
    cruise_m_s: f64,
    accel_min_m_s2: f64,
    accel_voltage_v: f64,
    decel_m_s2: f64,
    approach_m_s: f64,
    approach_m: f64,
) -> ProfileParams {
    let alpha = if accel_voltage_v > 0.0 {
        TS_S / linear::mechanical_time_constant_s()
    } else {
        0.0
    };
    ProfileParams {
        cruise_q4: const_i16(cruise_m_s * Q4_PER_M_S),
        accel_step_q4: const_i16(accel_min_m_s2 * TS_S * Q4_PER_M_S),
        accel_alpha_q15: const_i16(alpha * 32_768.0),
        accel_limit_q4: const_i16(linear::steady_speed_m_s(accel_voltage_v) * Q4_PER_M_S),
        decel_step_q4: const_i16(decel_m_s2 * TS_S * Q4_PER_M_S),
        decel_mm_s2: const_i32(decel_m_s2 * 1e3) as u16,
        decel_c_q4sq_per_count: const_i32(
            2.0 * decel_m_s2 * model::metres_per_count() * Q4_PER_M_S * Q4_PER_M_S,
        ),
        approach_counts: const_i32(approach_m / model::metres_per_count()),
        brake_reach_counts: {
            let c = 2.0 * decel_m_s2 * model::metres_per_count() * Q4_PER_M_S * Q4_PER_M_S;
            let v = cruise_m_s * Q4_PER_M_S;
            const_i32(v * v / c + 1.0)
        },
        end: Approach {
            approach_q4: const_i16(approach_m_s * Q4_PER_M_S),
            approach_sq_q4sq: {
                let a = const_i16(approach_m_s * Q4_PER_M_S) as i32;
                a * a
            },
            coast_max_q4: {
                let a = const_i16(approach_m_s * Q4_PER_M_S);
                a + a / 4
            },
            stop_c_q4sq_per_count: const_i32(
                2.0 * (model::F_COULOMB_N + linear::drag_n_per_m_s() * approach_m_s / 2.0)
                    / model::M_TOTAL_KG
                    * model::metres_per_count()
                    * Q4_PER_M_S
                    * Q4_PER_M_S,
            ),
        },
    }
}

/// Slow mode: 0.16 m/s cruise, 0.8 m/s² rise (0.2 s: the stiction
/// breakaway at ~7.9 V has settled before cruise starts; 1.6 m/s² left
/// ~9 % ringing in the cruise window with PI), 1.6 m/s² braking, 0.05 m/s
/// over the last 2 mm. Travel 1→6 ≈ 3.6 s against the 4 s demand.
pub const SLOW: ProfileParams = params(demands::SLOW_SPEED_M_S, 0.8, 0.0, 1.6, 0.05, 2.0e-3);

/// Fast mode: 0.8 m/s cruise, rising along the model's response to the
/// full 14 V (the time-optimal rise: nothing faster exists, so the
/// controller runs saturated and the anti-windup earns its keep), 15 m/s²
/// braking (−14 V gives ~22-27 m/s² between 0.3 and 0.8 m/s: the margin
/// lets the loop catch up with the reference; at 18 m/s² 3 of 70 one-slot
/// bench moves entered the 2 mm approach still at ~0.3 m/s and arrived at
/// 0.29-0.31 m/s, with 15 m/s² the worst of 140 was 0.24 m/s, for ~5 ms
/// more travel), 0.2 m/s over the last 2 mm.
pub const FAST: ProfileParams = params(
    demands::FAST_SPEED_M_S,
    2.0,
    model::SUPPLY_V,
    15.0,
    0.2,
    2.0e-3,
);

// The braking products are formed as 16×32 multiplies: their distance
// factor must fit 16 bits and the constants be positive.
const _: () = assert!(SLOW.accel_alpha_q15 >= 0 && FAST.accel_alpha_q15 >= 0);
const _: () = assert!(SLOW.brake_reach_counts < 32_768 && FAST.brake_reach_counts < 32_768);
const _: () = assert!(SLOW.decel_c_q4sq_per_count > 0 && FAST.decel_c_q4sq_per_count > 0);
const _: () = assert!(SLOW.end.stop_c_q4sq_per_count > 0 && FAST.end.stop_c_q4sq_per_count > 0);
const _: () = assert!(
    SLOW.end.stop_c_q4sq_per_count < i32::MAX / 2_048
        && FAST.end.stop_c_q4sq_per_count < i32::MAX / 2_048
);

/// Reference fall per tick when the cruise speed drops (glass opened during
/// a fast move): 8 m/s², 0.8 → 0.16 m/s in 80 ms. Steeper falls make the
/// controllers saturate at −14 V and the sledge undershoot (the speed
/// measurement lags the truth by ~2 ms, i.e. ~0.1 m/s at −40 m/s²).
pub const MODE_DROP_STEP_Q4: i16 = const_i16(8.0 * TS_S * Q4_PER_M_S);

pub const fn for_mode(mode: Mode) -> &'static ProfileParams {
    match mode {
        Mode::Slow => &SLOW,
        Mode::Fast => &FAST,
    }
}

/// Phase of a move, mirrored by `SledgeState`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Accelerating,
    Cruising,
    Decelerating,
    Approaching,
    Arrived,
}

/// Reference generator of one move.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Profile {
    v_q4: i16,
    phase: Phase,
}

impl Default for Profile {
    fn default() -> Self {
        Self::new()
    }
}

impl Profile {
    pub const fn new() -> Self {
        Profile {
            v_q4: 0,
            phase: Phase::Accelerating,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Reference magnitude, Q4.
    pub fn speed_q4(&self) -> i16 {
        self.v_q4
    }

    /// After coasting to a stop short of the slot: approach it again.
    pub fn resume_approach(&mut self) {
        self.phase = Phase::Approaching;
        self.v_q4 = 0;
    }

    /// `Stop`: the reference falls by one braking step per tick to zero.
    pub fn brake(&mut self, b: &Braking) -> i16 {
        self.phase = Phase::Decelerating;
        self.v_q4 = (self.v_q4 as i32 - b.decel_step_q4 as i32).max(0) as i16;
        self.v_q4
    }

    /// Advances one tick; `remaining_counts` is the distance still to go in
    /// the direction of travel (≤ 0 once the slot is reached or passed),
    /// `speed_q4` the measured speed along it; `e` is the end of the move
    /// (`p.end` or the device's settable copy), `b` the braking and stop
    /// rule of this move's direction ([`Braking`]). Returns the reference
    /// magnitude (Q4, ≥ 0); `Phase::Arrived` means: brake now, the sledge
    /// coasts to the slot.
    // Inlined into its one caller (`Device::step_move`): passed, the fifth
    // argument went on the stack (16 cycles more in the tick).
    #[inline(always)]
    pub fn step(
        &mut self,
        p: &ProfileParams,
        e: &Approach,
        b: &Braking,
        remaining_counts: i32,
        speed_q4: i16,
    ) -> i16 {
        if self.phase == Phase::Arrived {
            return 0;
        }
        let v = speed_q4.max(0);
        // Coasting to the slot only from about the approach speed (faster,
        // the profile brakes actively and much harder). Those stop
        // distances are a few mm, far below 2,048 counts, which keeps the
        // product inside i32.
        // `r` is 1..=2,048 where the product is formed (16 bits: two
        // hardware 16×16 multiplies instead of the 32×32 helper).
        let coasts_there = v <= e.coast_max_q4
            && remaining_counts > 0
            && remaining_counts <= 2_048
            // v² only when the cheap tests pass.
            && mul_u16_u32(remaining_counts as u16, b.stop_c_q4sq_per_count as u32) as i32
                <= mul_i16_i16(v, v);
        if remaining_counts <= 0 || coasts_there {
            self.phase = Phase::Arrived;
            self.v_q4 = 0;
            return 0;
        }
        if remaining_counts <= p.approach_counts {
            self.phase = Phase::Approaching;
            self.v_q4 = e.approach_q4;
            return self.v_q4;
        }
        // In i16: 0 ≤ v ≤ i16::MAX throughout (same values as in i32: the
        // sum saturates only above cruise, where `min` cuts it anyway).
        let mut v: i16 = self.v_q4;
        if matches!(self.phase, Phase::Accelerating | Phase::Cruising) && v < p.cruise_q4 {
            // limit, v ≥ 0: the difference cannot overflow; the Q15 product
            // of two non-negative i16 is below 2^30.
            let rise = shr15_to_i16(mul_i16_i16(
                p.accel_alpha_q15,
                (p.accel_limit_q4 - v).max(0),
            ))
            .max(p.accel_step_q4);
            v = v.saturating_add(rise).min(p.cruise_q4);
        }
        // A drop of the cruise speed (glass opened: fast → slow) takes
        // effect at once: the reference falls at the fast braking rate
        // (0.8 → 0.16 m/s in 36 ms) whatever this mode's own rate is.
        if v > p.cruise_q4 {
            v = (v - MODE_DROP_STEP_Q4).max(p.cruise_q4);
        }
        let before_braking = v;
        let over = remaining_counts - p.approach_counts;
        // Beyond this distance the braking bound cannot bite (v ≤ cruise):
        // skip the multiply, which also keeps c·over inside i32.
        let bound = if over >= b.brake_reach_counts as i32 {
            i32::MAX
        } else {
            // 0 < over < brake_reach_counts (< 2^15): 16 bits.
            e.approach_sq_q4sq + mul_u16_u32(over as u16, b.decel_c_q4sq_per_count as u32) as i32
        };
        // v > approach > 0 before each step, so `v − step` cannot overflow.
        let mut n = 0;
        while n < 4 && v > e.approach_q4 && mul_i16_i16(v, v) > bound {
            v = (v - b.decel_step_q4).max(e.approach_q4);
            n += 1;
        }
        if v < before_braking || self.phase == Phase::Decelerating {
            self.phase = Phase::Decelerating;
        } else if v >= p.cruise_q4 {
            self.phase = Phase::Cruising;
        } else if self.phase != Phase::Cruising {
            self.phase = Phase::Accelerating;
        }
        self.v_q4 = v;
        self.v_q4
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::SLOT_PITCH_M;
    extern crate std;

    /// Integrates the reference of a move over `distance_m`, assuming the
    /// sledge follows it exactly. Returns (travel time s, arrival speed m/s,
    /// peak speed m/s).
    fn integrate(p: &ProfileParams, distance_m: f64) -> (f64, f64, f64) {
        integrate_with(p, &p.end, distance_m)
    }

    fn integrate_with(p: &ProfileParams, e: &Approach, distance_m: f64) -> (f64, f64, f64) {
        let mpc = model::metres_per_count();
        let target = distance_m / mpc;
        let mut prof = Profile::new();
        let mut pos = 0.0f64;
        let mut t = 0.0;
        let mut last_v = 0.0;
        let mut peak: f64 = 0.0;
        for _ in 0..10_000 {
            let remaining = (target - pos).floor() as i32;
            let b = Braking::compiled(p, e);
            let v =
                prof.step(p, e, &b, remaining, (last_v * Q4_PER_M_S) as i16) as f64 / Q4_PER_M_S;
            if prof.phase() == Phase::Arrived {
                return (t, last_v, peak);
            }
            peak = peak.max(v);
            pos += v * TS_S / mpc;
            last_v = v;
            t += TS_S;
        }
        panic!("profile never arrived");
    }

    #[test]
    fn fast_profile_meets_the_travel_time_with_margin() {
        let (t, v_arr, peak) = integrate(&FAST, 5.0 * SLOT_PITCH_M);
        assert!(t < demands::FAST_TRAVEL_MAX_S - 0.03, "travel {t} s");
        assert!(v_arr < demands::CLAMP_SPEED_MAX_M_S, "arrival {v_arr}");
        assert!((peak - demands::FAST_SPEED_M_S).abs() < 1e-3, "peak {peak}");
    }

    #[test]
    fn slow_profile_meets_the_travel_time() {
        let (t, v_arr, peak) = integrate(&SLOW, 5.0 * SLOT_PITCH_M);
        assert!(t < demands::SLOW_TRAVEL_MAX_S - 0.2, "travel {t} s");
        assert!(v_arr <= 0.05 + 1e-3, "arrival {v_arr}");
        assert!((peak - demands::SLOW_SPEED_M_S).abs() < 1e-3, "peak {peak}");
    }

    #[test]
    fn short_move_never_reaches_cruise_and_still_arrives_slowly() {
        let (_, v_arr, peak) = integrate(&FAST, SLOT_PITCH_M);
        assert!(v_arr < demands::CLAMP_SPEED_MAX_M_S);
        assert!(peak <= demands::FAST_SPEED_M_S + 1e-3);
    }

    #[test]
    fn a_rule_of_the_compiled_values_is_the_compiled_end() {
        // The compiled constants in the rule's units, back through
        // `from_rule`: the same end (the stop constant within rounding).
        let per_mm_s2 = 2.0 * model::metres_per_count() * Q4_PER_M_S * Q4_PER_M_S * 1e-3;
        for p in [&SLOW, &FAST] {
            let a = (p.end.stop_c_q4sq_per_count as f64 / per_mm_s2).round() as u16;
            let v = (p.end.approach_q4 / 16) as u16;
            let e = Approach::from_rule(v, a);
            assert_eq!(e.approach_q4, p.end.approach_q4);
            assert_eq!(e.coast_max_q4, p.end.coast_max_q4);
            assert_eq!(e.approach_sq_q4sq, p.end.approach_sq_q4sq);
            let rel = e.stop_c_q4sq_per_count as f64 / p.end.stop_c_q4sq_per_count as f64 - 1.0;
            assert!(rel.abs() < 2e-4, "a {a} mm/s²: {e:?} vs {:?}", p.end);
        }
        let top = Approach::from_rule(300, 30_000);
        assert!(top.stop_c_q4sq_per_count < i32::MAX / 2_048);
        assert_eq!(top.coast_max_q4, 6_000);
    }

    #[test]
    fn a_weaker_stop_rule_brakes_earlier_and_a_slower_approach_arrives_slower() {
        // Half the deceleration: coasting from the same speed needs twice
        // the distance, so the rule fires at twice the remaining distance.
        let v = FAST.end.approach_q4;
        let fires_at = |e: &Approach| {
            (1..2_048)
                .find(|&r| {
                    let mut prof = Profile::new();
                    prof.step(&FAST, e, &Braking::compiled(&FAST, e), r, v);
                    prof.phase() != Phase::Arrived
                })
                .unwrap()
        };
        let half = Approach {
            stop_c_q4sq_per_count: FAST.end.stop_c_q4sq_per_count / 2,
            ..FAST.end
        };
        let (f, h) = (fires_at(&FAST.end), fires_at(&half));
        assert!((h as f64 / f as f64 - 2.0).abs() < 0.05, "{f} vs {h}");
        // A slower approach: the reference ends at it, a little later.
        let d = 5.0 * SLOT_PITCH_M;
        let (t_fast, v_fast, _) = integrate(&FAST, d);
        let slow_end = Approach::from_rule(120, 4_000);
        let (t_slow, v_slow, _) = integrate_with(&FAST, &slow_end, d);
        assert!(
            v_slow <= 0.120 + 1e-3 && v_slow < v_fast,
            "{v_slow} vs {v_fast}"
        );
        assert!(
            t_slow > t_fast && t_slow < t_fast + 0.02,
            "{t_slow} vs {t_fast}"
        );
    }

    #[test]
    fn braking_bound_is_respected_every_tick() {
        // v² ≤ v_app² + 2·a·(r − d_app) + one decel step of slack.
        let mpc = model::metres_per_count();
        let target = (5.0 * SLOT_PITCH_M / mpc) as i32;
        let mut prof = Profile::new();
        let mut pos = 0.0f64;
        while prof.phase() != Phase::Arrived {
            let r = target - pos as i32;
            let b = Braking::compiled(&FAST, &FAST.end);
            let v = prof.step(&FAST, &FAST.end, &b, r, 0) as f64;
            if prof.phase() == Phase::Decelerating {
                let c = FAST.decel_c_q4sq_per_count as f64;
                let app = FAST.end.approach_q4 as f64;
                let bound = (app * app + c * (r - FAST.approach_counts) as f64).sqrt();
                assert!(
                    v <= bound + FAST.decel_step_q4 as f64,
                    "v {v} bound {bound}"
                );
            }
            pos += v / Q4_PER_M_S * TS_S / mpc;
        }
    }

    #[test]
    fn braking_follows_the_direction_and_keeps_the_horizontal_player() {
        let f_c = (model::F_COULOMB_N * 1e3) as i32;
        // Horizontal, nominal: exactly the compiled braking and a stop rule
        // within rounding of the compiled one.
        for p in [&SLOW, &FAST] {
            let b = Braking::for_load(p, &p.end, f_c, f_c, false);
            let c = Braking::compiled(p, &p.end);
            assert_eq!(b.decel_c_q4sq_per_count, c.decel_c_q4sq_per_count);
            assert_eq!(b.decel_step_q4, c.decel_step_q4);
            let rel = b.stop_c_q4sq_per_count as f64 / c.stop_c_q4sq_per_count as f64 - 1.0;
            assert!(rel.abs() < 0.01, "{rel}");
        }
        // Downhill at 90° (gravity 2.45 N helps the motion): softer braking,
        // the slow profile's 1.6 m/s² untouched.
        let g = (model::M_SLEDGE_KG * model::G_M_S2 * 1e3) as i32;
        let down = Braking::for_load(&FAST, &FAST.end, f_c - g, f_c, false);
        let a = down.decel_step_q4 as f64 / 64.0;
        assert!((11.0..13.5).contains(&a), "{a} m/s²");
        let slow_down = Braking::for_load(&SLOW, &SLOW.end, f_c - g, f_c, false);
        assert_eq!(slow_down.decel_step_q4, SLOW.decel_step_q4);
        // A coast that gravity about cancels: the slowest stop rule.
        let weak = Braking::for_load(&FAST, &FAST.end, 0, -2_000, false);
        assert_eq!(weak.stop_c_q4sq_per_count, mm_s2_to_c(STOP_DECEL_MIN_MM_S2));
        // A host's stop rule wins.
        let e = Approach::from_rule(150, 9_000);
        let kept = Braking::for_load(&FAST, &e, f_c - g, f_c - g, true);
        assert_eq!(kept.stop_c_q4sq_per_count, e.stop_c_q4sq_per_count);
        // The braking reach fits the 16-bit product at the slowest rate.
        let slowest = Braking::for_load(&FAST, &FAST.end, -30_000, 0, false);
        let v = FAST.cruise_q4 as i32;
        assert!(v * v / slowest.decel_c_q4sq_per_count < i16::MAX as i32);
        assert!(slowest.brake_reach_counts > 0);
        assert_eq!(slowest.decel_c_q4sq_per_count, mm_s2_to_c(DECEL_MIN_MM_S2));
    }

    /// Time-optimal 1 → 6 on the model (L_a neglected, Coulomb friction):
    /// +14 V, optionally holding `cap_m_s`, then −14 V so that the sledge
    /// reaches the slot exactly at the clamp speed. Returns seconds.
    fn bang_bang_s(distance_m: f64, cap_m_s: Option<f64>) -> f64 {
        let f_v = linear::force_per_volt_n();
        let c = linear::drag_n_per_m_s();
        let m = model::M_TOTAL_KG;
        let u = model::SUPPLY_V;
        let h = 1e-4;
        let v_end = demands::CLAMP_SPEED_MAX_M_S;
        // Distance and time needed to brake from v to v_end at −14 V.
        let brake = |mut v: f64| {
            let (mut x, mut t) = (0.0, 0.0);
            while v > v_end {
                v += h * (-f_v * u - model::F_COULOMB_N - c * v) / m;
                x += h * v;
                t += h;
            }
            (x, t)
        };
        let (mut x, mut v, mut t) = (0.0f64, 0.0f64, 0.0f64);
        loop {
            let (xb, tb) = brake(v);
            if x + xb >= distance_m {
                return t + tb;
            }
            let a = (f_v * u - model::F_COULOMB_N - c * v) / m;
            v = match cap_m_s {
                Some(cap) => (v + h * a).min(cap),
                None => v + h * a,
            };
            x += h * v;
            t += h;
        }
    }

    #[test]
    fn fast_profile_is_close_to_the_time_optimal_move() {
        let d = 5.0 * SLOT_PITCH_M;
        let free = bang_bang_s(d, None);
        let capped = bang_bang_s(d, Some(demands::FAST_SPEED_M_S));
        let (ours, _, _) = integrate(&FAST, d);
        std::println!(
            "1→6 fast: bang-bang {free:.3} s, bang-bang capped at 0.8 m/s {capped:.3} s, \
             profile reference {ours:.3} s ({:+.1} % vs capped)",
            (ours / capped - 1.0) * 100.0
        );
        assert!(free < capped && capped < ours);
        assert!(ours < capped * 1.08, "{ours} vs {capped}");
    }
}
