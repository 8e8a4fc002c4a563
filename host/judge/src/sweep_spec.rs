//! The `[sweep]` table of a campaign: which plant variations to run.
//!
//! ```toml
//! [sweep]
//! seed = 1                       # master seed (default: [plant] seed, else 0)
//! samples = 20                   # Monte Carlo draws per grid point (default 1)
//! heatmap = ["m_total", "f_coulomb"]  # the two axes of the pass/fail map
//! worst = 3                      # MCAP recordings of the worst N runs
//!
//! [sweep.grid]                   # every combination of these values
//! layout_angle_deg = [0, 90]     # listed values
//! m_total = { from = 0.7, to = 1.3, steps = 5 }
//!
//! [sweep.random]                 # drawn per point, seeded
//! f_coulomb = { uniform = [0.7, 1.3] }
//! k_viscous = { normal = [1.0, 0.1] }    # mean, σ; truncated at ±3σ
//! supply_v = { values = [12, 13, 14] }   # one of these, uniformly
//!
//! [sweep.same]                   # follow another swept key's value
//! k_e = "k_t"                    # a motor change: K_e = K_t (SI)
//! ```
//!
//! Keys are `sledge_plant::PlantOverrides` keys (with unit: absolute,
//! without: factor of the base). Points enumerate the grid in key order
//! (alphabetical, as TOML tables iterate), the last key fastest, then the
//! samples; random draws are rounded to six significant digits. The sweep's plant variations replace
//! `[[variant]]` (give one or the other); `[plant]` is the base of every
//! point.
//!
//! # Reproducibility and shards
//! Point `k` draws from its own generator, seeded from `(seed, k)` only, and
//! run seeds are `(seed, k, repetition)` only, so any subset of the runs (a
//! shard) gives exactly the runs the whole sweep gives, and per-run tables
//! of shards merge by concatenation (see docs/sweeps.md).

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use sledge_plant::{Param, PlantOverrides, Setting};

/// Most plant points one sweep file may describe (on one machine; larger
/// sweeps are split in shards, docs/sweeps.md).
pub const MAX_POINTS: u64 = 1_000_000;

/// How one randomised parameter is drawn.
#[derive(Debug, Clone, PartialEq)]
pub enum Dist {
    Uniform {
        lo: f64,
        hi: f64,
    },
    /// Truncated at ±3σ so every draw is a valid plant.
    Normal {
        mean: f64,
        sd: f64,
    },
    Values(Vec<f64>),
}

impl Dist {
    fn draw(&self, rng: &mut Pcg64) -> f64 {
        match self {
            Dist::Uniform { lo, hi } if hi > lo => rng.gen_range(*lo..=*hi),
            Dist::Uniform { lo, .. } => *lo,
            Dist::Normal { mean, sd } => {
                // Box-Muller, redrawn beyond 3σ (probability 0.27 % each).
                loop {
                    let u1: f64 = rng.gen_range(f64::EPSILON..1.0);
                    let u2: f64 = rng.gen();
                    let z = (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
                    if z.abs() <= 3.0 {
                        return mean + sd * z;
                    }
                }
            }
            Dist::Values(v) => v[rng.gen_range(0..v.len())],
        }
    }

    /// The extreme values a draw can take (all checked up front).
    fn extremes(&self) -> Vec<f64> {
        match self {
            Dist::Uniform { lo, hi } => vec![*lo, *hi],
            Dist::Normal { mean, sd } => vec![mean - 3.0 * sd, mean + 3.0 * sd],
            Dist::Values(v) => v.clone(),
        }
    }
}

/// One swept parameter: which, in which form (absolute or factor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axis {
    pub param: Param,
    pub absolute: bool,
}

impl Axis {
    pub fn key(&self) -> String {
        if self.absolute {
            self.param.absolute_key()
        } else {
            self.param.scale_key().to_string()
        }
    }
    fn setting(&self, v: f64) -> Setting {
        if self.absolute {
            Setting::Absolute(v)
        } else {
            Setting::Scale(v)
        }
    }
}

/// A validated `[sweep]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSpec {
    pub seed: u64,
    pub samples: u32,
    pub grid: Vec<(Axis, Vec<f64>)>,
    pub random: Vec<(Axis, Dist)>,
    /// (follower, leader): the follower takes the leader's value at every
    /// point (a new motor changes K_t and K_e together).
    pub same: Vec<(Axis, Axis)>,
    /// Keys of the heat map's x and y axes.
    pub heatmap: Option<(String, String)>,
    pub worst: u32,
}

fn round_sig(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    let r = (v * scale).round() / scale;
    // `{r}` then parses back to exactly `r`.
    r.to_string().parse().unwrap_or(r)
}

/// splitmix64: independent seeds from `(seed, a, b)`.
pub fn mix(seed: u64, a: u64, b: u64) -> u64 {
    let mut z =
        seed ^ a.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ b.wrapping_mul(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl SweepSpec {
    /// Number of plant points: grid combinations × samples.
    pub fn points(&self) -> u64 {
        self.grid
            .iter()
            .map(|(_, v)| v.len() as u64)
            .product::<u64>()
            .saturating_mul(u64::from(self.samples))
    }

    /// Every swept axis, grid first, in file order.
    pub fn axes(&self) -> Vec<Axis> {
        self.grid
            .iter()
            .map(|(a, _)| *a)
            .chain(self.random.iter().map(|(a, _)| *a))
            .collect()
    }

    /// The settings of point `k` (0-based), on top of nothing (the caller
    /// merges it over `[plant]`).
    pub fn point(&self, k: u64) -> PlantOverrides {
        let mut o = PlantOverrides::new();
        let mut rest = k / u64::from(self.samples.max(1));
        // Last grid axis varies fastest.
        let mut values = vec![0.0; self.grid.len()];
        for (i, (_, vals)) in self.grid.iter().enumerate().rev() {
            let n = vals.len() as u64;
            values[i] = vals[(rest % n) as usize];
            rest /= n;
        }
        for ((axis, _), v) in self.grid.iter().zip(values) {
            // Validated in `parse`: every listed value is a valid setting.
            let _ = o.set(axis.param, axis.setting(v));
        }
        let mut rng = Pcg64::seed_from_u64(mix(self.seed, k, 0));
        for (axis, dist) in &self.random {
            // Six significant digits: short reproduce commands, and far
            // below any tolerance of the plant.
            let v = round_sig(dist.draw(&mut rng), 6);
            let _ = o.set(axis.param, axis.setting(v));
        }
        for (follower, leader) in &self.same {
            if let Some(v) = o.get(leader.param) {
                // Validated in `parse`: the same form, the leader swept.
                let _ = o.set(follower.param, v);
            }
        }
        o
    }

    /// Plant seed of point `k`, repetition `rep` (1-based).
    pub fn run_seed(&self, k: u64, rep: u32) -> u64 {
        mix(self.seed, k, u64::from(rep))
    }

    /// Parses the table; every problem at once.
    pub fn parse(t: &toml::Table, default_seed: u64) -> Result<SweepSpec, Vec<String>> {
        let mut problems = Vec::new();
        let mut spec = SweepSpec {
            seed: default_seed,
            samples: 1,
            grid: Vec::new(),
            random: Vec::new(),
            same: Vec::new(),
            heatmap: None,
            worst: 0,
        };
        let mut same_keys: Vec<(String, toml::Value)> = Vec::new();
        for (k, v) in t {
            match (k.as_str(), v) {
                ("seed", toml::Value::Integer(s)) if *s >= 0 => spec.seed = *s as u64,
                ("samples", toml::Value::Integer(n)) if (1..=i64::from(u32::MAX)).contains(n) => {
                    spec.samples = *n as u32
                }
                ("worst", toml::Value::Integer(n)) if (0..=1000).contains(n) => {
                    spec.worst = *n as u32
                }
                ("heatmap", toml::Value::Array(a)) => match &a[..] {
                    [toml::Value::String(x), toml::Value::String(y)] => {
                        spec.heatmap = Some((x.clone(), y.clone()))
                    }
                    _ => problems.push("[sweep] heatmap must be two parameter keys".into()),
                },
                ("grid", toml::Value::Table(g)) => {
                    for (key, val) in g {
                        match axis(key).and_then(|a| grid_values(key, val).map(|v| (a, v))) {
                            Ok((a, vals)) => {
                                for &x in &vals {
                                    check(&mut problems, a, x, key);
                                }
                                spec.grid.push((a, vals));
                            }
                            Err(e) => problems.push(e),
                        }
                    }
                }
                ("random", toml::Value::Table(r)) => {
                    for (key, val) in r {
                        match axis(key).and_then(|a| dist(key, val).map(|d| (a, d))) {
                            Ok((a, d)) => {
                                for x in d.extremes() {
                                    check(&mut problems, a, x, key);
                                }
                                spec.random.push((a, d));
                            }
                            Err(e) => problems.push(e),
                        }
                    }
                }
                ("same", toml::Value::Table(t)) => {
                    same_keys.extend(t.iter().map(|(k, v)| (k.clone(), v.clone())))
                }
                // Known settings out of range: say the range, not "unknown".
                ("samples", v) => problems.push(format!(
                    "[sweep] samples = {v}: must be a whole number 1..={MAX_POINTS} (points on one machine; split bigger sweeps with --shard, docs/sweeps.md)"
                )),
                ("worst", v) => problems.push(format!(
                    "[sweep] worst = {v}: must be a whole number 0..=1000"
                )),
                (other, v) => problems.push(format!(
                    "[sweep] `{other}` = {v} is not a sweep setting (seed ≥ 0, samples ≥ 1, heatmap = [x, y], worst 0..=1000, [sweep.grid], [sweep.random], [sweep.same])"
                )),
            }
        }
        for (key, v) in &same_keys {
            let leader = match v {
                toml::Value::String(l) => l,
                _ => {
                    problems.push(format!(
                        "[sweep.same] `{key}`: give the key it follows, e.g. k_e = \"k_t\""
                    ));
                    continue;
                }
            };
            match (axis(key), axis(leader)) {
                (Ok(f), Ok(l)) => match spec.axes().into_iter().find(|a| a.param == l.param) {
                    Some(swept) if swept.absolute == l.absolute && f.absolute == l.absolute => {
                        spec.same.push((f, swept))
                    }
                    Some(_) => problems.push(format!(
                        "[sweep.same] `{key}` = \"{leader}\": both must be factors or both absolute, as `{leader}` is swept"
                    )),
                    None => problems.push(format!(
                        "[sweep.same] `{key}` follows `{leader}`, which is not in [sweep.grid] or [sweep.random]"
                    )),
                },
                (Err(e), _) | (_, Err(e)) => problems.push(e),
            }
        }
        let axes: Vec<Axis> = spec
            .axes()
            .into_iter()
            .chain(spec.same.iter().map(|(f, _)| *f))
            .collect();
        for (i, a) in axes.iter().enumerate() {
            if axes[..i].iter().any(|b| b.param == a.param) {
                problems.push(format!("[sweep] `{}` is swept twice", a.key()));
            }
        }
        if axes.is_empty() {
            problems.push("[sweep] varies nothing: add [sweep.grid] or [sweep.random]".into());
        }
        if let Some((x, y)) = &spec.heatmap {
            for k in [x, y] {
                if !axes.iter().any(|a| a.key() == *k) {
                    problems.push(format!("[sweep] heatmap axis `{k}` is not swept"));
                }
            }
        }
        if spec.points() > MAX_POINTS {
            problems.push(format!(
                "[sweep] {} plant points exceed {MAX_POINTS} on one machine: split it (docs/sweeps.md)",
                spec.points()
            ));
        }
        if problems.is_empty() {
            Ok(spec)
        } else {
            Err(problems)
        }
    }
}

fn axis(key: &str) -> Result<Axis, String> {
    Param::from_key(key)
        .map(|(param, absolute)| Axis { param, absolute })
        .ok_or_else(|| sledge_plant::OverrideError::UnknownKey(key.to_string()).to_string())
}

fn check(problems: &mut Vec<String>, a: Axis, x: f64, key: &str) {
    let mut o = PlantOverrides::new();
    if let Err(e) = o.set(a.param, a.setting(x)) {
        problems.push(format!("[sweep] `{key}`: {e}"));
    }
}

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(f) => Some(*f),
        toml::Value::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

fn numbers(key: &str, v: &toml::Value) -> Result<Vec<f64>, String> {
    let toml::Value::Array(a) = v else {
        return Err(format!("[sweep] `{key}`: expected a list of numbers"));
    };
    let vals: Option<Vec<f64>> = a.iter().map(number).collect();
    match vals {
        Some(v) if !v.is_empty() => Ok(v),
        _ => Err(format!(
            "[sweep] `{key}`: expected a non-empty list of numbers"
        )),
    }
}

fn grid_values(key: &str, v: &toml::Value) -> Result<Vec<f64>, String> {
    if let toml::Value::Table(t) = v {
        let get = |k: &str| t.get(k).and_then(number);
        let (Some(from), Some(to), Some(steps)) = (get("from"), get("to"), get("steps")) else {
            return Err(format!(
                "[sweep.grid] `{key}`: give a list or {{ from = …, to = …, steps = … }}"
            ));
        };
        if t.len() != 3 || !(1.0..=100_000.0).contains(&steps) || steps.fract() != 0.0 {
            return Err(format!(
                "[sweep.grid] `{key}`: steps must be a whole number 1..=100000 (and nothing but from, to, steps)"
            ));
        }
        let n = steps as usize;
        return Ok((0..n)
            .map(|i| {
                if n == 1 {
                    from
                } else {
                    from + (to - from) * i as f64 / (n - 1) as f64
                }
            })
            .collect());
    }
    numbers(key, v)
}

fn dist(key: &str, v: &toml::Value) -> Result<Dist, String> {
    let bad = || {
        format!(
            "[sweep.random] `{key}`: give {{ uniform = [lo, hi] }}, {{ normal = [mean, sd] }} or {{ values = [..] }}"
        )
    };
    let toml::Value::Table(t) = v else {
        return Err(bad());
    };
    if t.len() != 1 {
        return Err(bad());
    }
    let (kind, arg) = t.iter().next().ok_or_else(bad)?;
    let vals = numbers(key, arg)?;
    match (kind.as_str(), &vals[..]) {
        ("uniform", [lo, hi]) if lo <= hi => Ok(Dist::Uniform { lo: *lo, hi: *hi }),
        ("normal", [mean, sd]) if *sd >= 0.0 => Ok(Dist::Normal {
            mean: *mean,
            sd: *sd,
        }),
        ("values", _) => Ok(Dist::Values(vals)),
        _ => Err(bad()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<SweepSpec, Vec<String>> {
        let t: toml::Table = toml::from_str(text).unwrap();
        SweepSpec::parse(&t, 0)
    }

    #[test]
    fn grid_times_samples_points_reproducible_per_index() {
        let s = parse(
            "seed = 3\nsamples = 4\n[grid]\nlayout_angle_deg = [0, 90]\nm_total = { from = 0.7, to = 1.3, steps = 3 }\n[random]\nf_coulomb = { uniform = [0.7, 1.3] }\nk_viscous = { normal = [1.0, 0.1] }\nsupply_v = { values = [12, 14] }\n",
        )
        .unwrap();
        assert_eq!(s.points(), 2 * 3 * 4);
        let all: Vec<PlantOverrides> = (0..s.points()).map(|k| s.point(k)).collect();
        // The same index gives the same point whatever else is computed.
        assert_eq!(s.point(17), all[17]);
        // Grid: last axis fastest, samples innermost.
        assert_eq!(all[0].get(Param::LayoutAngle), Some(Setting::Absolute(0.0)));
        assert_eq!(
            all[12].get(Param::LayoutAngle),
            Some(Setting::Absolute(90.0))
        );
        assert_eq!(all[4].get(Param::MTotal), Some(Setting::Scale(1.0)));
        let draws: Vec<f64> = all
            .iter()
            .map(|o| match o.get(Param::FCoulomb) {
                Some(Setting::Scale(f)) => f,
                other => panic!("{other:?}"),
            })
            .collect();
        assert!(draws.iter().all(|f| (0.7..=1.3).contains(f)));
        assert!(draws.windows(2).any(|w| w[0] != w[1]));
        assert_ne!(s.run_seed(0, 1), s.run_seed(0, 2));
        assert_ne!(s.run_seed(0, 1), s.run_seed(1, 1));
    }

    #[test]
    fn a_follower_takes_its_leaders_value_at_every_point() {
        let s = parse(
            "samples = 5\n[grid]\nk_t = [0.85, 1.15]\n[random]\nr_a = { uniform = [0.85, 1.2] }\n[same]\nk_e = \"k_t\"\n",
        )
        .unwrap();
        for k in 0..s.points() {
            let o = s.point(k);
            assert_eq!(o.get(Param::KE), o.get(Param::KT), "{k}");
            assert!(o.get(Param::KE).is_some());
        }
        let e = |t: &str| parse(t).unwrap_err().join("\n");
        assert!(e("[grid]\nk_t = [1]\n[same]\nk_e = \"r_a\"\n").contains("not in [sweep.grid]"));
        assert!(e("[grid]\nk_t = [1]\n[same]\nk_e = 2\n").contains("give the key"));
        assert!(e("[grid]\nk_t = [1]\n[same]\nk_t = \"k_t\"\n").contains("swept twice"));
        assert!(
            e("[grid]\nk_t = [1]\n[same]\nk_e_v_s_per_rad = \"k_t\"\n").contains("both must be")
        );
    }

    #[test]
    fn bad_tables_say_what_is_wrong() {
        let e = |t: &str| parse(t).unwrap_err().join("\n");
        assert!(e("[grid]\nmass = [1]\n").contains("unknown plant parameter `mass`"));
        assert!(e("").contains("varies nothing"));
        assert!(e("[grid]\nm_total = [0.5, -1]\n").contains("negative"));
        assert!(e("[random]\nm_total = { normal = [1.0, 0.5] }\n").contains("m_total"));
        assert!(e("[random]\nm_total = { gauss = [1.0, 0.1] }\n").contains("uniform"));
        assert!(e("[grid]\nm_total = []\n").contains("non-empty"));
        assert!(
            e("[grid]\nm_total = [1]\n[random]\nm_total_kg = { uniform = [0.5, 0.6] }\n")
                .contains("swept twice")
        );
        assert!(
            e("heatmap = [\"m_total\", \"f_coulomb\"]\n[grid]\nm_total = [1]\n")
                .contains("`f_coulomb` is not swept")
        );
        assert!(e("samples = 0\n[grid]\nm_total = [1]\n").contains("samples"));
        assert!(e("samples = 2000000\n[grid]\nm_total = [1]\n").contains("exceed"));
        let huge = e("samples = 100000000000\n[random]\nm_total = { uniform = [0.7, 1.3] }\n");
        assert!(
            huge.contains("samples = 100000000000: must be a whole number 1..=1000000"),
            "{huge}"
        );
        assert!(e("worst = -1\n[grid]\nm_total = [1]\n").contains("worst = -1: must be"));
        assert!(e("[grid]\nm_total = { from = 1, to = 2, steps = 2.5 }\n").contains("steps"));
    }
}
