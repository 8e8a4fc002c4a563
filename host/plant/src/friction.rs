//! The track's friction irregularities, tabulated once per plant so a
//! sub-step looks friction up instead of summing every bump, and the
//! injected friction patches.

use rand_pcg::Pcg64;

use crate::params::PlantParams;

#[derive(Debug, Clone, Copy)]
pub(crate) struct Patch {
    pub(crate) from_m: f64,
    pub(crate) to_m: f64,
    pub(crate) extra_n: f64,
}

/// Friction irregularities along the track, tabulated once from the seed.
#[derive(Debug, Clone)]
pub(crate) struct FrictionMap {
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

    pub(crate) fn new(p: &PlantParams, rng: &mut Pcg64) -> Self {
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
    pub(crate) fn means(&self, x0_m: f64, x1_m: f64, x2_m: f64) -> (f64, f64) {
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
    pub(crate) fn mean(&self, xa_m: f64, xb_m: f64) -> f64 {
        if self.table_n.is_empty() {
            return 0.0;
        }
        let dx = xb_m - xa_m;
        if dx.abs() < 1e-9 {
            return self.at(0.5 * (xa_m + xb_m));
        }
        (self.integral(xb_m) - self.integral(xa_m)) / dx
    }

    pub(crate) fn at(&self, x_m: f64) -> f64 {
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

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
}
