//! The quadrature encoder as the board's capture timer sees it: the cell
//! the sledge is in, and the times of the last two edges, worked out on
//! the segment's curve only when a sample asks for them.

use crate::Plant;

/// How an [`EdgeSpan`]'s position runs between its ends.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Shape {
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
pub(crate) struct EdgeSpan {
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

impl Plant {
    pub(crate) fn cell_of(&self, x: f64) -> i64 {
        floor_i64((x - self.enc_offset_m) * self.inv_mpc)
    }

    /// Enters cell `c`, caching its bounds so that staying inside costs two
    /// comparisons instead of a division and a `floor`.
    pub(crate) fn set_cell(&mut self, c: i64) {
        self.cell = c;
        self.cell_lo_m = self.enc_offset_m + c as f64 * self.mpc_m;
        self.cell_hi_m = self.cell_lo_m + self.mpc_m;
    }

    /// Encoder edges between `x0` and `x1`, timestamped as the 1 MHz capture
    /// timer would (whole µs, truncated), position linear in time.
    pub(crate) fn edges(&mut self, x0: f64, x1: f64, t0: f64, t1: f64) {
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
    pub(crate) fn edges_at(&mut self, x0: f64, x1: f64, t0: f64, t1: f64, shape: Shape) {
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
    pub(crate) fn resolve_edges(&mut self) {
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
}
