//! The paper's nonlinear sledge model (Sec. 3-4, eq. 1-16) as a simulated
//! bench: DC motor with armature inductance, H-bridge on the 14 V supply,
//! viscous + Coulomb friction with stiction, gravity from the layout angle,
//! end stops, a quadrature encoder read by a 1 MHz capture timer, and a noisy
//! armature-current sensor.
//!
//! # Integration
//! The linear part (eq. 1, 3, 8 and the viscous term of eq. 16) is
//! discretised exactly per sub-step (`PlantParams::step_us`, 50 µs by
//! default) by a matrix exponential, with the Coulomb friction, gravity and
//! armature voltage held over the sub-step (see `disc`). Nonlinear events
//! are located inside the sub-step and the step is split there:
//! * the speed reaching zero: the sledge sticks (Karnopp model). A stuck
//!   sledge stays exactly at rest until the drive force (motor + gravity)
//!   exceeds the static friction (4.6 N), so nothing chatters at zero speed;
//! * the armature current reaching zero while coasting (bridge open);
//! * the end stops (inelastic: the sledge stops there and sticks).
//!
//! # H-bridge
//! Average-voltage model: `pwm_counts ≠ 0` applies
//! `supply · pwm_counts / PWM_PERIOD_COUNTS` (clamped to ±1) and can source
//! and sink current; `brake` shorts the terminals (0 V); `pwm_counts = 0`
//! without brake opens all switches (coast): the current freewheels through
//! two body diodes against the supply until it reaches zero, then the motor
//! is open-circuit. (Regeneration through the diodes when the back-EMF
//! exceeds supply + 2 diode drops is not modelled: on this track it would
//! need more than 2.4 m/s.) Engaged clamps add `clamp_hold_n` of friction.
//!
//! Deterministic: the same parameters, seed and call sequence give the same
//! samples bit for bit.

mod disc;
mod overrides;
mod params;

pub use overrides::{OverrideError, Param, PlantOverrides, Setting, DEFAULT_COMPUTE_DELAY_US};
pub use params::{Integrator, PlantParams};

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

use disc::{Coeffs, Disc};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rand_pcg::Pcg64;
use sledge_core::io::{ActuatorOutputs, SensorInputs, PWM_PERIOD_COUNTS};
use sledge_protocol::{SimCommand, SimFault};

/// What the H-bridge does to the motor terminals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Drive {
    /// Bridge drives this average armature voltage, V.
    Voltage(f64),
    /// Terminals shorted.
    Brake,
    /// All switches open.
    Coast,
}

impl Drive {
    /// The board's H-bridge: what `outputs` does with a `supply_v` supply.
    pub fn from_outputs(outputs: &ActuatorOutputs, supply_v: f64) -> Self {
        Self::from_outputs_scaled(outputs, supply_v, PWM_PERIOD_COUNTS.unsigned_abs().into())
    }

    /// The same with `period_counts` compare counts meaning full supply.
    pub fn from_outputs_scaled(
        outputs: &ActuatorOutputs,
        supply_v: f64,
        period_counts: u32,
    ) -> Self {
        if outputs.brake {
            Drive::Brake
        } else if outputs.pwm_counts == 0 {
            Drive::Coast
        } else {
            let duty =
                (f64::from(outputs.pwm_counts) / f64::from(period_counts.max(1))).clamp(-1.0, 1.0);
            Drive::Voltage(duty * supply_v)
        }
    }
}

/// Which end stop the sledge rests against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndStop {
    /// Beyond slot 1 (the homing reference).
    Lower,
    /// Beyond the last slot.
    Upper,
}

/// Ground truth of the simulated bench (not visible to the firmware).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantState {
    /// Simulated time since construction, µs.
    pub time_us: u64,
    /// Sledge position from slot 1, m.
    pub position_m: f64,
    /// Sledge speed, m/s, positive towards the last slot.
    pub speed_m_s: f64,
    /// Armature current, A.
    pub current_a: f64,
    /// Voltage across the armature terminals in the last sub-step, V.
    pub armature_voltage_v: f64,
    /// Motor force on the wire K_t·i/r_M, N.
    pub motor_force_n: f64,
    /// Held by static friction (or an end stop).
    pub stuck: bool,
    pub end_stop: Option<EndStop>,
    /// Encoder count the board reads.
    pub encoder_count: i32,
    pub glass_open: bool,
    pub clamps_engaged: bool,
    /// Total moving mass including added mass, kg.
    pub moving_mass_kg: f64,
    pub layout_angle_deg: f64,
}

#[derive(Debug, Clone, Copy)]
enum Elec {
    /// Bridge holds the terminal voltage.
    Driven(f64),
    /// Coasting with current flowing: terminals clamped by the diodes; the
    /// current stops at zero.
    Freewheel(f64),
    /// Coasting with no current.
    Open,
}

#[derive(Debug, Clone, Copy)]
struct Patch {
    from_m: f64,
    to_m: f64,
    extra_n: f64,
}

/// Friction irregularities along the track, tabulated once from the seed.
#[derive(Debug, Clone)]
struct FrictionMap {
    x0_m: f64,
    inv_dx: f64,
    table_n: Vec<f64>,
    /// `cum_n_m[k]` = the integral of the (linearly interpolated) table
    /// from the first grid point to the `k`-th, N·m: a segment's mean
    /// friction over the path it covers is then two look-ups.
    cum_n_m: Vec<f64>,
}

impl FrictionMap {
    const DX_M: f64 = 0.25e-3;
    /// A bump's Gaussian is left out where it is below e^-TAIL_Z (2.9e-20)
    /// of its height.
    const TAIL_Z: f64 = 45.0;
    /// Grid points between fresh `exp` calls in a bump's recurrence.
    const EXACT_EVERY: usize = 32;

    fn new(p: &PlantParams, rng: &mut Pcg64) -> Self {
        use rand::Rng;
        let x0 = p.lower_stop_m();
        let x1 = p.upper_stop_m();
        if p.irregularity_count == 0 || p.irregularity_max_n <= 0.0 || x1 <= x0 {
            return Self {
                x0_m: x0,
                inv_dx: 1.0 / Self::DX_M,
                table_n: Vec::new(),
                cum_n_m: Vec::new(),
            };
        }
        let (w_lo, w_hi) = (
            p.irregularity_width_min_m
                .min(p.irregularity_width_max_m)
                .max(1e-5),
            p.irregularity_width_max_m
                .max(p.irregularity_width_min_m)
                .max(1e-5),
        );
        let bumps: Vec<(f64, f64, f64)> = (0..p.irregularity_count)
            .map(|_| {
                let c = rng.gen_range(x0..=x1);
                let a = p.irregularity_max_n * rng.gen_range(0.2..=1.0);
                let s = if w_hi > w_lo {
                    rng.gen_range(w_lo..w_hi)
                } else {
                    w_lo
                };
                (c, a, s)
            })
            .collect();
        let n = ((x1 - x0) / Self::DX_M).ceil() as usize + 2;
        // Bump by bump, only where its Gaussian is above e^-Z of its
        // height (`FrictionMap::TAIL_Z`): a tail term is then below 3e-21 N,
        // 10^5 times under the rounding unit of the Coulomb friction it is
        // added to, and a bump costs 9.5 σ of `exp` calls either side
        // instead of the whole track (they were a tenth of a sweep run's
        // CPU time, much of it in exp's underflow path).
        //
        // Along the grid a Gaussian is a product recurrence: with
        // d = x - c, g(x + dx) = g(x)·r and r(x + dx) = r(x)·q, where
        // r = exp(-(2·d·dx + dx²)/(2s²)) and q = exp(-dx²/s²); `exp` is
        // called afresh every `Self::EXACT_EVERY` points, so the rounding
        // the products gather stays below 1e-13 of a bump.
        let mut table_n = vec![0.0; n];
        let dx = Self::DX_M;
        for &(c, a, s) in &bumps {
            let reach = (2.0 * Self::TAIL_Z * s * s).sqrt() + 2.0 * dx;
            let inv_2s2 = 1.0 / (2.0 * s * s);
            let q = (-2.0 * dx * dx * inv_2s2).exp();
            let k0 = ((c - reach - x0) / dx).floor().max(0.0) as usize;
            let k1 = (((c + reach - x0) / dx).ceil().max(0.0) as usize).min(n);
            let (mut g, mut r) = (0.0, 0.0);
            for (j, t) in table_n.iter_mut().take(k1).skip(k0).enumerate() {
                if j % Self::EXACT_EVERY == 0 {
                    let d = x0 + (k0 + j) as f64 * dx - c;
                    g = a * (-d * d * inv_2s2).exp();
                    r = (-(2.0 * d * dx + dx * dx) * inv_2s2).exp();
                }
                *t += g;
                g *= r;
                r *= q;
            }
        }
        let mut cum_n_m = Vec::with_capacity(n);
        let mut sum = 0.0;
        cum_n_m.push(0.0);
        for w in table_n.windows(2) {
            sum += 0.5 * (w[0] + w[1]) * Self::DX_M;
            cum_n_m.push(sum);
        }
        Self {
            x0_m: x0,
            inv_dx: 1.0 / Self::DX_M,
            table_n,
            cum_n_m,
        }
    }

    /// The integral of [`FrictionMap::at`] from the table's start to
    /// `x_m` (inside the table), N·m: exact for the linear interpolation.
    #[inline]
    fn integral(&self, x_m: f64) -> f64 {
        // A non-empty table has at least two points (`new`); u32 indices
        // convert to and from f64 in one instruction, usize ones do not.
        let last = (self.table_n.len() - 1) as u32;
        let f = ((x_m - self.x0_m) * self.inv_dx)
            .max(0.0)
            .min(f64::from(last));
        let k = (f as u32).min(last - 1);
        let t = f - f64::from(k);
        let k = k as usize;
        let (a, b) = (self.table_n[k], self.table_n[k + 1]);
        self.cum_n_m[k] + Self::DX_M * t * (a + 0.5 * t * (b - a))
    }

    /// [`FrictionMap::mean`] from `x0_m` to `x1_m` and from there to `x2_m`.
    fn means(&self, x0_m: f64, x1_m: f64, x2_m: f64) -> (f64, f64) {
        if self.table_n.is_empty() {
            return (0.0, 0.0);
        }
        let (g0, g1, g2) = (
            self.integral(x0_m),
            self.integral(x1_m),
            self.integral(x2_m),
        );
        let mean = |ga: f64, gb: f64, xa: f64, xb: f64| {
            if (xb - xa).abs() < 1e-9 {
                self.at(0.5 * (xa + xb))
            } else {
                (gb - ga) / (xb - xa)
            }
        };
        (mean(g0, g1, x0_m, x1_m), mean(g1, g2, x1_m, x2_m))
    }

    /// The mean of [`FrictionMap::at`] over the path from `xa_m` to
    /// `xb_m`, N: what a segment that covers it at a steady speed feels
    /// on average, however many bumps it crosses.
    fn mean(&self, xa_m: f64, xb_m: f64) -> f64 {
        if self.table_n.is_empty() {
            return 0.0;
        }
        let dx = xb_m - xa_m;
        if dx.abs() < 1e-9 {
            return self.at(0.5 * (xa_m + xb_m));
        }
        (self.integral(xb_m) - self.integral(xa_m)) / dx
    }

    fn at(&self, x_m: f64) -> f64 {
        if self.table_n.is_empty() {
            return 0.0;
        }
        let last = self.table_n.len() - 1;
        let f = ((x_m - self.x0_m) * self.inv_dx).clamp(0.0, last as f64);
        let k = (f as usize).min(last.saturating_sub(1));
        let t = f - k as f64;
        self.table_n[k] * (1.0 - t) + self.table_n[(k + 1).min(last)] * t
    }
}

/// How an [`EdgeSpan`]'s position runs between its ends.
#[derive(Debug, Clone, Copy)]
enum Shape {
    /// A straight line (the fixed-step scheme's sub-steps).
    Line,
    /// The cubic Hermite curve through the ends' speeds: tangents
    /// `(h·v0, h·v1)`, m (speeds `(v0, v1)`, m/s, when given to
    /// [`Plant::edges_at`]).
    Cubic(f64, f64),
    /// The quintic Hermite curve through the ends' speeds and
    /// accelerations `(v0, v1, a0, a1)`, m/s and m/s².
    Quintic(f64, f64, f64, f64),
}

/// An integration segment from `(t0, x0)` to `(t1, x1)` that crossed the
/// encoder's cell boundaries from cell `c0` into cell `c1`.
#[derive(Debug, Clone, Copy)]
struct EdgeSpan {
    x0: f64,
    x1: f64,
    t0: f64,
    t1: f64,
    /// The curve between the ends the edges are timed on.
    shape: Shape,
    c0: i64,
    c1: i64,
}

impl EdgeSpan {
    /// Cell boundary of the `j`-th edge from the end (0 = last), m.
    fn boundary_m(&self, j: i64, offset_m: f64, mpc_m: f64) -> f64 {
        let k = if self.c1 > self.c0 {
            self.c1 - j
        } else {
            self.c1 + 1 + j
        };
        offset_m + k as f64 * mpc_m
    }

    /// Capture time at fraction `f` of the segment, µs: whole µs,
    /// truncated, as the 1 MHz capture timer counts.
    fn time_us(&self, f: f64) -> u64 {
        // Truncation is the capture timer's floor (time is positive).
        (self.t0 + f * (self.t1 - self.t0)) as u64
    }

    /// Capture times of the last edge and, if `both`, of the one before
    /// it (in this span), µs.
    fn edge_times_us(&self, offset_m: f64, mpc_m: f64, both: bool) -> (u64, Option<u64>) {
        let b0 = self.boundary_m(0, offset_m, mpc_m);
        let b1 = both.then(|| self.boundary_m(1, offset_m, mpc_m));
        let (x0, x1) = (self.x0, self.x1);
        let linear = |b: f64| ((b - x0) / (x1 - x0)).clamp(0.0, 1.0);
        let (curve, tangent_end) = match self.shape {
            Shape::Line => {
                return (
                    self.time_us(linear(b0)),
                    b1.map(|b| self.time_us(linear(b))),
                )
            }
            Shape::Cubic(m0, m1) => (Curve::cubic(x1 - x0, m0, m1), m1),
            Shape::Quintic(v0, v1, a0, a1) => {
                let h_s = (self.t1 - self.t0) * 1e-6;
                (Curve::quintic(x1 - x0, h_s, (v0, v1), (a0, a1)), h_s * v1)
            }
        };
        // Both edges lie within a count or two of the end: Newton's first
        // step from the end (where the slope is h·v1) starts each, a better
        // start than the chord; the two solves do not wait for each other.
        let inv_end = 1.0 / tangent_end;
        let start = |b: f64| {
            let f = 1.0 - (x1 - b) * inv_end;
            if (0.0..=1.0).contains(&f) {
                f
            } else {
                linear(b)
            }
        };
        let f0 = curve.solve(b0 - x0, start(b0));
        let prev = b1.map(|b| self.time_us(curve.solve(b - x0, start(b))));
        (self.time_us(f0), prev)
    }
}

/// A segment's position from its start over the fraction `f` of it, m,
/// `p(f) = ((((c5·f + c4)·f + c3)·f + c2)·f + c1)·f`: a cubic Hermite
/// curve through both ends' position and speed (c4 = c5 = 0), or, where
/// the speed changes within a long segment (the current's transient after
/// a new voltage, L/R ≈ 0.9 ms, bends x(t) more than a cubic follows), the
/// quintic through their accelerations too, which the exact scheme knows
/// from the segment's own linear dynamics (error O(h⁶)).
#[derive(Debug, Clone, Copy)]
enum Curve {
    Cubic { m0: f64, c2: f64, c3: f64 },
    Quintic([f64; 5]),
}

impl Curve {
    /// Through `d` m with tangents `m0 = h·v0`, `m1 = h·v1`.
    fn cubic(d: f64, m0: f64, m1: f64) -> Self {
        Curve::Cubic {
            m0,
            c2: 3.0 * d - 2.0 * m0 - m1,
            c3: m0 + m1 - 2.0 * d,
        }
    }

    /// Through `d` m in `h_s` with speeds `v` and accelerations `a` at the ends.
    fn quintic(d: f64, h_s: f64, v: (f64, f64), a: (f64, f64)) -> Self {
        let (v0, v1) = (h_s * v.0, h_s * v.1);
        let (a0, a1) = (h_s * h_s * a.0, h_s * h_s * a.1);
        Curve::Quintic([
            v0,
            0.5 * a0,
            10.0 * d - 6.0 * v0 - 4.0 * v1 - 0.5 * (3.0 * a0 - a1),
            -15.0 * d + 8.0 * v0 + 7.0 * v1 + 0.5 * (3.0 * a0 - 2.0 * a1),
            6.0 * d - 3.0 * v0 - 3.0 * v1 - 0.5 * (a0 - a1),
        ])
    }

    /// The curve and its first two derivatives at `f`.
    #[inline(always)]
    fn eval(&self, f: f64) -> (f64, f64, f64) {
        match *self {
            Curve::Cubic { m0, c2, c3 } => (
                ((c3 * f + c2) * f + m0) * f,
                (3.0 * c3 * f + 2.0 * c2) * f + m0,
                6.0 * c3 * f + 2.0 * c2,
            ),
            Curve::Quintic([c1, c2, c3, c4, c5]) => {
                // Estrin's scheme: shorter chains of dependent operations.
                let f2 = f * f;
                (
                    f * ((c1 + c2 * f) + f2 * ((c3 + c4 * f) + f2 * c5)),
                    (c1 + 2.0 * c2 * f) + f2 * ((3.0 * c3 + 4.0 * c4 * f) + f2 * (5.0 * c5)),
                    (2.0 * c2 + 6.0 * c3 * f) + f2 * (12.0 * c4 + 20.0 * c5 * f),
                )
            }
        }
    }

    /// The fraction where the curve reaches `y`, by Newton from `f`
    /// (monotone: no speed reversal inside an exact segment). Newton
    /// converges quadratically: the error after a step `s` is about
    /// p''/(2p')·s², so it stops once that is below 1e-12 of the segment
    /// (4 ps in 4 ms; the timer counts µs).
    #[inline(always)]
    fn solve(&self, y: f64, mut f: f64) -> f64 {
        for _ in 0..4 {
            let (p, dp, _) = self.eval(f);
            if dp == 0.0 {
                break;
            }
            let step = (p - y) / dp;
            f = (f - step).clamp(0.0, 1.0);
            let ddp = self.eval(f).2;
            if (ddp * step * step).abs() < 2e-12 * dp.abs() {
                break;
            }
        }
        f
    }
}

/// The simulated sledge bench.
#[derive(Debug, Clone)]
pub struct Plant {
    p: PlantParams,
    coeffs: Coeffs,
    /// The sub-step's discretisation, made when first needed (the exact
    /// scheme mostly never does).
    step: Option<Disc>,
    /// Discretisations for sub-steps shorter than `step_us`, by length in µs.
    short: Vec<Option<Disc>>,
    /// Discretisations of the exact scheme's segments, by length in µs.
    exact: Vec<(u32, Disc)>,
    friction: FrictionMap,
    patches: Vec<Patch>,
    jam: bool,
    encoder_dead: bool,
    current_high: bool,
    glass_open: bool,
    clamps: bool,
    added_mass_kg: f64,
    layout_angle_deg: f64,
    gravity_n: f64,

    time_us: u64,
    i_a: f64,
    v_m_s: f64,
    x_m: f64,
    stuck: bool,
    u_v: f64,

    enc_offset_m: f64,
    inv_mpc: f64,
    mpc_m: f64,
    lower_stop_m: f64,
    upper_stop_m: f64,
    cell: i64,
    cell_lo_m: f64,
    cell_hi_m: f64,
    count: i64,
    /// Capture times of the last two edges, µs, up to `edge_span`.
    last_edge_us: Option<u64>,
    prev_edge_us: Option<u64>,
    /// The newest integration segment that crossed edges, not yet timed.
    edge_span: Option<EdgeSpan>,
    /// The span before it, when the newest crossed one edge only (its last
    /// edge is then the one before the last), not yet timed.
    older_span: Option<EdgeSpan>,

    noise: Option<Normal<f64>>,
    rng: Pcg64,
}

/// `floor` without the libm call (the x86-64 baseline has no `roundsd`);
/// saturates like `as`.
fn floor_i64(y: f64) -> i64 {
    let c = y as i64;
    if (c as f64) > y {
        c - 1
    } else {
        c
    }
}

/// `x.round()` (half away from zero) for |x| < 2^52 without the libm call
/// (the x86-64 baseline has no `roundsd`): the integer part is exact, so is
/// the fraction left. NaN gives 0.0, as `round() as i16` then does.
fn round_small(x: f64) -> f64 {
    let i = x as i64;
    let frac = x - i as f64;
    if frac >= 0.5 {
        (i + 1) as f64
    } else if frac <= -0.5 {
        (i - 1) as f64
    } else {
        i as f64
    }
}

/// Below this the rest of a split sub-step is dropped, s.
const MIN_SEGMENT_S: f64 = 1e-12;

impl Plant {
    /// A bench at rest at `params.initial_position_m`, current zero, encoder
    /// count zero, with friction irregularities and noise drawn from `seed`.
    pub fn new(params: PlantParams, seed: u64) -> Self {
        let mut map_rng = Pcg64::seed_from_u64(seed ^ 0x5eed_f41c_7109_0001);
        let friction = FrictionMap::new(&params, &mut map_rng);
        // Separate streams: the friction map and encoder phase do not shift
        // the noise sequence (and vice versa).
        let rng = Pcg64::seed_from_u64(seed);
        let mpc = params.metres_per_count();
        let phase = {
            use rand::Rng;
            map_rng.gen_range(0.1..0.9)
        };
        let x0 = params
            .initial_position_m
            .clamp(params.lower_stop_m(), params.upper_stop_m());
        let enc_offset_m = x0 - phase * mpc;
        let noise = Normal::new(0.0, params.current_noise_ma)
            .ok()
            .filter(|_| params.current_noise_ma > 0.0);
        let mut plant = Self {
            coeffs: Coeffs::new(&params, params.m_total_kg),
            step: None,
            short: Vec::new(),
            exact: Vec::new(),
            friction,
            patches: Vec::new(),
            jam: false,
            encoder_dead: false,
            current_high: false,
            glass_open: params.glass_open,
            clamps: false,
            added_mass_kg: params.added_mass_kg.max(0.0),
            layout_angle_deg: params.layout_angle_deg,
            gravity_n: 0.0,
            time_us: 0,
            i_a: 0.0,
            v_m_s: 0.0,
            x_m: x0,
            stuck: true,
            u_v: 0.0,
            enc_offset_m,
            inv_mpc: 1.0 / mpc,
            mpc_m: mpc,
            lower_stop_m: params.lower_stop_m(),
            upper_stop_m: params.upper_stop_m(),
            cell: 0,
            cell_lo_m: 0.0,
            cell_hi_m: 0.0,
            count: 0,
            last_edge_us: None,
            prev_edge_us: None,
            edge_span: None,
            older_span: None,
            noise,
            rng,
            p: params,
        };
        plant.p.step_us = plant.p.step_us.max(1);
        plant.set_cell(plant.cell_of(x0));
        plant.rebuild();
        plant
    }

    pub fn params(&self) -> &PlantParams {
        &self.p
    }

    /// Recompute everything that depends on mass and angle.
    fn rebuild(&mut self) {
        let m = self.p.m_total_kg + self.added_mass_kg;
        self.coeffs = Coeffs::new(&self.p, m);
        self.step = None;
        self.short.clear();
        self.exact.clear();
        // eq. (6): positive Φ lifts the last slot, so gravity pulls towards slot 1.
        self.gravity_n = -(self.p.m_sledge_kg + self.added_mass_kg)
            * self.p.g_m_s2
            * self.layout_angle_deg.to_radians().sin();
    }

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

    pub fn advance(&mut self, outputs: &ActuatorOutputs, duration_us: u32) {
        self.clamps = outputs.clamps_engaged;
        let drive = Drive::from_outputs_scaled(outputs, self.p.supply_v, self.p.pwm_period_counts);
        self.advance_drive(drive, duration_us);
    }

    /// Hold an explicit bridge state for `duration_us` (identification runs
    /// and tests that need voltages finer than one PWM count).
    pub fn advance_drive(&mut self, drive: Drive, duration_us: u32) {
        if self.p.integrator == Integrator::Exact {
            self.advance_exact(drive, duration_us);
        } else {
            self.advance_fixed(drive, duration_us);
        }
    }

    /// The discretisation of one `step_us` sub-step.
    fn step_disc(&mut self) -> Disc {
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
    fn advance_fixed(&mut self, drive: Drive, duration_us: u32) {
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

    /// [`Integrator::Exact`]: whole segments of up to `EXACT_SEGMENT_US`
    /// (up to `EXACT_LONG_SEGMENT_US` at rest or creeping, as far as
    /// `EXACT_TRAVEL_M`), each one step of the exact discretisation when
    /// nothing happens in it; a segment with an event (the sledge stopping or breaking away,
    /// the freewheel current ending, an end stop) is integrated by the
    /// fixed-step scheme instead, which locates the event within 50 µs.
    fn advance_exact(&mut self, drive: Drive, duration_us: u32) {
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

    fn substep(&mut self, drive: Drive, d: &Disc, h_us: u32) {
        let t0 = self.time_us as f64;
        self.segment(drive, d, t0, 0);
        self.time_us += u64::from(h_us);
    }

    /// Friction added on top of the paper's values over the path from
    /// `xa` to `xb`, N: the bumps' mean over it, the rest at its middle.
    fn extra_friction_over_n(&self, xa: f64, xb: f64) -> f64 {
        self.plus_fault_friction_n(self.friction.mean(xa, xb), 0.5 * (xa + xb))
    }

    /// Friction added on top of the paper's values at `x`, N.
    fn extra_friction_n(&self, x: f64) -> f64 {
        self.plus_fault_friction_n(self.friction.at(x), x)
    }

    /// `f` plus the friction of the injected faults and the clamps at `x`, N.
    fn plus_fault_friction_n(&self, mut f: f64, x: f64) -> f64 {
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

    fn elec(&self, drive: Drive) -> Elec {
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
    fn open_mechanical(&self, force: f64, t: f64, e_m: f64) -> (f64, f64) {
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

    fn cell_of(&self, x: f64) -> i64 {
        floor_i64((x - self.enc_offset_m) * self.inv_mpc)
    }

    /// Enters cell `c`, caching its bounds so that staying inside costs two
    /// comparisons instead of a division and a `floor`.
    fn set_cell(&mut self, c: i64) {
        self.cell = c;
        self.cell_lo_m = self.enc_offset_m + c as f64 * self.mpc_m;
        self.cell_hi_m = self.cell_lo_m + self.mpc_m;
    }

    /// Encoder edges between `x0` and `x1`, timestamped as the 1 MHz capture
    /// timer would (whole µs, truncated), position linear in time.
    fn edges(&mut self, x0: f64, x1: f64, t0: f64, t1: f64) {
        self.edges_at(x0, x1, t0, t1, Shape::Line);
    }

    /// As [`Plant::edges`]; with the speeds at both ends (the exact
    /// scheme's long segments) an edge is timed on the cubic Hermite curve
    /// through `(x0, v0)` and `(x1, v1)` (error O(h⁴), a fraction of a µs
    /// over 1 ms), where linear interpolation would be off by up to
    /// a·h²/(8v): hundreds of µs for a sledge accelerating from rest.
    ///
    /// Only the last two edges before a sample reach the board, so the
    /// times are worked out when [`Plant::sample`] asks ([`EdgeSpan`]), not
    /// for every segment the period is integrated in: the same numbers,
    /// computed once or twice per period instead of for every segment.
    fn edges_at(&mut self, x0: f64, x1: f64, t0: f64, t1: f64, shape: Shape) {
        if x1 >= self.cell_lo_m && x1 < self.cell_hi_m {
            return;
        }
        let c1 = self.cell_of(x1);
        let c0 = self.cell;
        if c1 == c0 || x1 == x0 {
            return;
        }
        self.set_cell(c1);
        if self.encoder_dead {
            return;
        }
        self.count += c1 - c0;
        // The cubic's tangents over the span's length.
        let shape = match shape {
            Shape::Cubic(v0, v1) => Shape::Cubic((t1 - t0) * 1e-6 * v0, (t1 - t0) * 1e-6 * v1),
            other => other,
        };
        let span = EdgeSpan {
            x0,
            x1,
            t0,
            t1,
            shape,
            c0,
            c1,
        };
        // One edge: the one before it is the last edge so far (timed when
        // asked); two or more: the earlier spans are not needed.
        self.older_span = if (c1 - c0).abs() < 2 {
            self.edge_span.take()
        } else {
            None
        };
        self.edge_span = Some(span);
    }

    /// Times the last two encoder edges of the newest span (see
    /// [`Plant::edges_at`]).
    fn resolve_edges(&mut self) {
        let (offset, mpc) = (self.enc_offset_m, self.mpc_m);
        if let Some(s) = self.edge_span.take() {
            let (last, prev) = s.edge_times_us(offset, mpc, (s.c1 - s.c0).abs() >= 2);
            let older = self.older_span.take();
            self.prev_edge_us = match (prev, older) {
                (Some(p), _) => Some(p),
                (None, Some(o)) => Some(o.edge_times_us(offset, mpc, false).0),
                (None, None) => self.last_edge_us,
            };
            self.last_edge_us = Some(last);
        }
    }

    fn end_stop(&self) -> Option<EndStop> {
        if self.x_m <= self.lower_stop_m {
            Some(EndStop::Lower)
        } else if self.x_m >= self.upper_stop_m {
            Some(EndStop::Upper)
        } else {
            None
        }
    }

    /// What the board's sensors read now (advances the noise generator).
    pub fn sample(&mut self) -> SensorInputs {
        self.resolve_edges();
        let sat = |d: u64| u16::try_from(d).unwrap_or(u16::MAX);
        let edge_interval_us = match (self.prev_edge_us, self.last_edge_us) {
            (Some(p), Some(l)) => sat(l.saturating_sub(p)),
            _ => u16::MAX,
        };
        let since_edge_us = self
            .last_edge_us
            .map_or(u16::MAX, |l| sat(self.time_us.saturating_sub(l)));
        SensorInputs {
            encoder_count: self.count as i32,
            edge_interval_us,
            since_edge_us,
            current_ma: self.current_reading_ma(),
            glass_open: self.glass_open,
        }
    }

    /// What the current sensor reads now, mA (noise, full scale, the
    /// sensor fault); a burst capture reads it between control periods.
    pub fn current_reading_ma(&mut self) -> i16 {
        let fs = self.p.current_full_scale_ma.clamp(0.0, f64::from(i16::MAX));
        let mut ma = self.i_a * 1e3;
        if let Some(n) = &self.noise {
            ma += n.sample(&mut self.rng);
        }
        if self.current_high {
            ma = fs;
        }
        round_small(ma.clamp(-fs, fs)) as i16
    }

    /// Simulated time since construction, µs (`state().time_us`).
    pub fn time_us(&self) -> u64 {
        self.time_us
    }

    /// Ground truth now.
    pub fn state(&self) -> PlantState {
        PlantState {
            time_us: self.time_us,
            position_m: self.x_m,
            speed_m_s: self.v_m_s,
            current_a: self.i_a,
            armature_voltage_v: self.u_v,
            motor_force_n: self.p.k_t_nm_per_a / self.p.r_m_m * self.i_a,
            stuck: self.stuck,
            end_stop: self.end_stop(),
            encoder_count: self.count as i32,
            glass_open: self.glass_open,
            clamps_engaged: self.clamps,
            moving_mass_kg: self.p.m_total_kg + self.added_mass_kg,
            layout_angle_deg: self.layout_angle_deg,
        }
    }

    /// Friction irregularity at `x_m` (excluding faults and clamps), N.
    pub fn irregularity_n(&self, x_m: f64) -> f64 {
        self.friction.at(x_m)
    }

    pub fn set_glass_open(&mut self, open: bool) {
        self.glass_open = open;
    }

    /// Extra mass on the sledge (moves with it and is pulled by gravity), kg.
    pub fn set_added_mass_kg(&mut self, kg: f64) {
        self.added_mass_kg = if kg.is_finite() { kg.max(0.0) } else { 0.0 };
        self.rebuild();
    }

    /// Layout angle Φ, degrees; +90 = vertical with the last slot up.
    pub fn set_layout_angle_deg(&mut self, deg: f64) {
        self.layout_angle_deg = if deg.is_finite() { deg } else { 0.0 };
        self.rebuild();
    }

    pub fn inject_fault(&mut self, fault: SimFault) {
        match fault {
            SimFault::Jam => self.jam = true,
            SimFault::CurrentSensorHigh => self.current_high = true,
            SimFault::EncoderDead => self.encoder_dead = true,
            SimFault::FrictionPatch {
                from_um,
                to_um,
                extra_mn,
            } => {
                let (a, b) = (f64::from(from_um) * 1e-6, f64::from(to_um) * 1e-6);
                self.patches.push(Patch {
                    from_m: a.min(b),
                    to_m: a.max(b),
                    extra_n: f64::from(extra_mn) * 1e-3,
                });
            }
        }
    }

    pub fn clear_faults(&mut self) {
        self.jam = false;
        self.current_high = false;
        self.encoder_dead = false;
        self.patches.clear();
    }

    /// Apply a simulation control the device acknowledged.
    pub fn apply(&mut self, cmd: &SimCommand) {
        match *cmd {
            SimCommand::SetGlass { open } => self.set_glass_open(open),
            SimCommand::SetAddedMass { mass_g } => self.set_added_mass_kg(f64::from(mass_g) * 1e-3),
            SimCommand::SetLayoutAngle { angle_mdeg } => {
                self.set_layout_angle_deg(f64::from(angle_mdeg) * 1e-3)
            }
            SimCommand::InjectFault(f) => self.inject_fault(f),
            SimCommand::ClearSimFaults => self.clear_faults(),
            // The simulation's, not the plant's (it sends the truth frames).
            SimCommand::SetTruth { .. } => {}
        }
    }

    /// The MCU rebooted: the encoder count and the capture registers live in
    /// the MCU and start from zero; the mechanics are untouched.
    pub fn reboot_board(&mut self) {
        self.count = 0;
        self.last_edge_us = None;
        self.prev_edge_us = None;
        self.edge_span = None;
        self.older_span = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `round_small` is `f64::round` wherever the current sensor reads.
    #[test]
    fn round_small_is_round() {
        let mut rng = Pcg64::seed_from_u64(5);
        use rand::Rng;
        let mut xs: Vec<f64> = (0..100_000).map(|_| rng.gen_range(-3.5e3..3.5e3)).collect();
        for k in -40_000i32..40_000 {
            let h = f64::from(k) * 0.5;
            xs.extend([h, h.next_up(), h.next_down()]);
        }
        xs.extend([
            0.0,
            -0.0,
            0.49999999999999994,
            -0.49999999999999994,
            32_767.0,
            -32_768.0,
        ]);
        for x in xs {
            assert_eq!(round_small(x) as i16, x.round() as i16, "{x}");
            assert_eq!(round_small(x), x.round() + 0.0, "{x}");
        }
        assert_eq!(round_small(f64::NAN) as i16, f64::NAN.round() as i16);
    }

    /// The friction table built bump by bump over each bump's reach is the
    /// whole-track sum of every bump, up to the tails left out (each below
    /// e^-45 of its bump's height) and rounding.
    /// A long segment's friction (`FrictionMap::mean`) is the map's mean
    /// over the path it covers, in either direction, however many grid
    /// cells and bumps that crosses.
    #[test]
    fn friction_mean_is_the_mean_over_the_path() {
        use rand::Rng;
        let p = PlantParams {
            irregularity_count: 12,
            irregularity_width_min_m: 0.3e-3,
            ..PlantParams::default()
        };
        let map = FrictionMap::new(&p, &mut Pcg64::seed_from_u64(5));
        let mut rng = Pcg64::seed_from_u64(6);
        let (lo, hi) = (p.lower_stop_m(), p.upper_stop_m());
        for _ in 0..300 {
            let a = rng.gen_range(lo..hi);
            let len = rng.gen_range(-6e-3..6e-3) * rng.gen_range(0.0..1.0f64).powi(3);
            let b = (a + len).clamp(lo, hi);
            // Midpoint rule on steps far finer than the grid.
            let n = 4_000;
            let step = (b - a) / f64::from(n);
            let sum: f64 = (0..n)
                .map(|k| map.at(a + (f64::from(k) + 0.5) * step))
                .sum();
            let reference = if b == a {
                map.at(a)
            } else {
                sum / f64::from(n)
            };
            let mean = map.mean(a, b);
            assert!(
                (mean - reference).abs() <= 1e-7 * p.irregularity_max_n,
                "{a} -> {b}: {mean} vs {reference}"
            );
        }
        assert_eq!(
            FrictionMap::new(&PlantParams::ideal(), &mut Pcg64::seed_from_u64(1)).mean(0.0, 0.01),
            0.0
        );
    }

    #[test]
    fn friction_map_equals_the_sum_over_every_bump() {
        use rand::Rng;
        for (seed, width_max_m) in [(1u64, 5e-3), (2, 1.2e-3), (3, 40e-3), (4, 0.3)] {
            let p = PlantParams {
                irregularity_count: 12,
                irregularity_width_max_m: width_max_m,
                ..PlantParams::default()
            };
            let mut rng = Pcg64::seed_from_u64(seed);
            let map = FrictionMap::new(&p, &mut rng.clone());
            // The reference: the same draws, every bump at every point.
            let (x0, x1) = (p.lower_stop_m(), p.upper_stop_m());
            let (w_lo, w_hi) = (p.irregularity_width_min_m, p.irregularity_width_max_m);
            let bumps: Vec<(f64, f64, f64)> = (0..p.irregularity_count)
                .map(|_| {
                    let c = rng.gen_range(x0..=x1);
                    let a = p.irregularity_max_n * rng.gen_range(0.2..=1.0);
                    (c, a, rng.gen_range(w_lo..w_hi))
                })
                .collect();
            assert!(map.table_n.len() > 2_000);
            let mut nonzero = 0;
            for (k, &t) in map.table_n.iter().enumerate() {
                let x = x0 + k as f64 * FrictionMap::DX_M;
                let full: f64 = bumps
                    .iter()
                    .map(|&(c, a, s)| a * (-(x - c) * (x - c) / (2.0 * s * s)).exp())
                    .sum();
                let tails = f64::from(p.irregularity_count) * p.irregularity_max_n * (-45f64).exp();
                let err = (t - full).abs();
                // The grid point itself is rounded (ε·|x| ≈ 3e-17 m), which
                // moves a tail value 9.5 σ out by |d|/s²·δx ≈ 3e-13 of
                // itself: both sums are that uncertain, whichever way each
                // gets there (the map by a product recurrence).
                assert!(
                    err <= 1e-12 * full + tails,
                    "seed {seed}, point {k}: {t} vs {full}"
                );
                nonzero += usize::from(t != 0.0);
            }
            assert!(nonzero > 0);
        }
    }

    /// The fast path must be an optimisation only: the general path on the
    /// same run gives the same state, bit for bit.
    #[test]
    fn fast_path_equals_the_general_path() {
        let params = PlantParams {
            initial_position_m: 0.01,
            ..PlantParams::default()
        };
        let mut fast = Plant::new(params.clone(), 9);
        let mut general = Plant::new(params, 9);
        let drives = [
            Drive::Voltage(14.0),
            Drive::Voltage(6.5),
            Drive::Brake,
            Drive::Voltage(-9.0),
            Drive::Coast,
            Drive::Voltage(12.0),
        ];
        let mut moved_fast = 0;
        for (k, &drive) in drives.iter().cycle().take(60).enumerate() {
            let us = 20_000 + 1_000 * k as u32;
            fast.advance_drive(drive, us);
            let d = general.step_disc();
            for _ in 0..us / general.p.step_us {
                general.substep(drive, &d, general.p.step_us);
            }
            assert_eq!(fast.state(), general.state(), "after drive {k}");
            assert_eq!(fast.sample(), general.sample());
            moved_fast += usize::from(!fast.state().stuck);
        }
        assert!(moved_fast > 20);
    }
}
