//! Plant variations as data: every physical parameter of [`PlantParams`]
//! (and the board's compute delay) set per run, as an absolute value or as a
//! scale factor of its default.
//!
//! One key per parameter and form. The key *with* its unit is the absolute
//! value (`m_total_kg = 0.4`), the same key *without* the unit is a factor
//! of the default (`m_total = 0.7` is −30 %). Text form (CLI, reproduce
//! commands): `m_total=0.7,f_coulomb_n=3.5`. TOML form (campaign `[plant]`,
//! `[[variant]]`, sweep files): one key per line. Unknown keys, values out
//! of range and a scale of a parameter whose default is 0 are errors.
//!
//! Encoder resolution has two keys on purpose: `encoder_counts_per_rev`
//! changes plant *and* core together (a resolution study: the virtual device
//! presents the core a sensor of that resolution in the core's units), while
//! `plant_encoder_counts_per_rev` changes the plant alone (a mismatch test:
//! the core keeps assuming the model's 1,000 counts).

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

/// Default compute time of one control step, µs: from the sample to the
/// new outputs, as the MSP430 image does it (`sledge_core::io`). The base
/// a scaled `compute_delay` setting applies to.
pub const DEFAULT_COMPUTE_DELAY_US: u32 = sledge_core::io::OUTPUT_DELAY_US;

use serde::{Deserialize, Serialize};

use crate::PlantParams;

/// How one parameter is set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setting {
    /// In the parameter's unit.
    Absolute(f64),
    /// Times the base value (1.0 = unchanged).
    Scale(f64),
}

/// The parameters that can vary. `Param::ALL` lists them with their keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Param {
    RA,
    LA,
    KT,
    KE,
    RM,
    MTotal,
    MSledge,
    AddedMass,
    FStatic,
    FCoulomb,
    KViscous,
    Supply,
    DiodeDrop,
    Gravity,
    LayoutAngle,
    /// Plant and core (resolution study).
    EncoderCounts,
    /// Plant only (mismatch test).
    PlantEncoderCounts,
    PwmPeriod,
    SlotPitch,
    InitialPosition,
    EndStopOvertravel,
    CurrentNoise,
    CurrentFullScale,
    IrregularityCount,
    IrregularityMax,
    ClampHold,
    Step,
    /// 0 = `Integrator::FixedStep`, 1 = `Integrator::Exact`.
    Integrator,
    /// Board: time from the sample to the new outputs (lives in the virtual
    /// device's `SimConfig`, not in `PlantParams`).
    ComputeDelay,
}

/// Key without unit, unit suffix, valid absolute range (inclusive), whether
/// the value is a whole number, what it is.
struct Spec {
    key: &'static str,
    unit: &'static str,
    min: f64,
    max: f64,
    integer: bool,
    what: &'static str,
}

const fn spec(
    key: &'static str,
    unit: &'static str,
    min: f64,
    max: f64,
    integer: bool,
    what: &'static str,
) -> Spec {
    Spec {
        key,
        unit,
        min,
        max,
        integer,
        what,
    }
}

impl Param {
    /// Every parameter, in a fixed order (the order of CSV columns).
    pub const ALL: [Param; 29] = [
        Param::RA,
        Param::LA,
        Param::KT,
        Param::KE,
        Param::RM,
        Param::MTotal,
        Param::MSledge,
        Param::AddedMass,
        Param::FStatic,
        Param::FCoulomb,
        Param::KViscous,
        Param::Supply,
        Param::DiodeDrop,
        Param::Gravity,
        Param::LayoutAngle,
        Param::EncoderCounts,
        Param::PlantEncoderCounts,
        Param::PwmPeriod,
        Param::SlotPitch,
        Param::InitialPosition,
        Param::EndStopOvertravel,
        Param::CurrentNoise,
        Param::CurrentFullScale,
        Param::IrregularityCount,
        Param::IrregularityMax,
        Param::ClampHold,
        Param::Step,
        Param::Integrator,
        Param::ComputeDelay,
    ];

    fn spec(self) -> Spec {
        use Param::*;
        match self {
            RA => spec("r_a", "ohm", 0.01, 1e3, false, "armature resistance"),
            LA => spec("l_a", "h", 1e-6, 1.0, false, "armature inductance"),
            KT => spec("k_t", "nm_per_a", 1e-4, 10.0, false, "torque constant"),
            KE => spec("k_e", "v_s_per_rad", 1e-4, 10.0, false, "EMF constant"),
            RM => spec("r_m", "m", 1e-4, 0.1, false, "capstan radius"),
            MTotal => spec(
                "m_total",
                "kg",
                0.01,
                100.0,
                false,
                "equivalent moving mass",
            ),
            MSledge => spec("m_sledge", "kg", 0.0, 100.0, false, "mass gravity pulls"),
            AddedMass => spec(
                "added_mass",
                "kg",
                0.0,
                100.0,
                false,
                "extra mass on the sledge",
            ),
            FStatic => spec("f_static", "n", 0.0, 1e3, false, "static friction"),
            FCoulomb => spec("f_coulomb", "n", 0.0, 1e3, false, "Coulomb friction"),
            KViscous => spec(
                "k_viscous",
                "n_per_m_s",
                1e-6,
                1e3,
                false,
                "viscous friction",
            ),
            Supply => spec("supply", "v", 0.0, 100.0, false, "H-bridge supply"),
            DiodeDrop => spec("diode_drop", "v", 0.0, 5.0, false, "bridge diode drop"),
            Gravity => spec("g", "m_s2", 0.0, 100.0, false, "gravity"),
            LayoutAngle => spec("layout_angle", "deg", -90.0, 90.0, false, "layout angle"),
            EncoderCounts => spec(
                "encoder_counts",
                "per_rev",
                1.0,
                1e6,
                true,
                "encoder resolution, plant and core (resolution study)",
            ),
            PlantEncoderCounts => spec(
                "plant_encoder_counts",
                "per_rev",
                1.0,
                1e6,
                true,
                "encoder resolution of the plant alone (mismatch test)",
            ),
            PwmPeriod => spec(
                "pwm_period",
                "counts",
                1.0,
                65_535.0,
                true,
                "bridge full scale in PWM counts (core: 400)",
            ),
            SlotPitch => spec(
                "slot_pitch",
                "m",
                1e-3,
                1.0,
                false,
                "slot pitch, plant and core",
            ),
            InitialPosition => spec(
                "initial_position",
                "m",
                -1.0,
                10.0,
                false,
                "rest position at power-up",
            ),
            EndStopOvertravel => spec(
                "end_stop_overtravel",
                "m",
                0.0,
                0.1,
                false,
                "end stop beyond the end slots",
            ),
            CurrentNoise => spec(
                "current_noise",
                "ma",
                0.0,
                1e4,
                false,
                "current sensor noise σ",
            ),
            CurrentFullScale => spec(
                "current_full_scale",
                "ma",
                1.0,
                32_767.0,
                false,
                "current sensor full scale",
            ),
            IrregularityCount => spec(
                "irregularity_count",
                "bumps",
                0.0,
                10_000.0,
                true,
                "friction bumps along the track",
            ),
            IrregularityMax => spec(
                "irregularity_max",
                "n",
                0.0,
                1e3,
                false,
                "largest friction bump",
            ),
            ClampHold => spec("clamp_hold", "n", 0.0, 1e4, false, "clamp holding friction"),
            Step => spec("step", "us", 1.0, 4_000.0, true, "integration sub-step"),
            Integrator => spec(
                "integrator",
                "kind",
                0.0,
                1.0,
                true,
                "integration scheme: 0 fixed 50 µs steps, 1 exact between events",
            ),
            ComputeDelay => spec(
                "compute_delay",
                "us",
                0.0,
                3_999.0,
                true,
                "board compute delay",
            ),
        }
    }

    /// Key of the scale form (`m_total`).
    pub fn scale_key(self) -> &'static str {
        self.spec().key
    }

    /// Key of the absolute form (`m_total_kg`).
    pub fn absolute_key(self) -> String {
        let s = self.spec();
        format!("{}_{}", s.key, s.unit)
    }

    /// What the parameter is, for help texts.
    pub fn description(self) -> &'static str {
        self.spec().what
    }

    /// Parses either key form.
    pub fn from_key(key: &str) -> Option<(Param, bool)> {
        Param::ALL.iter().find_map(|&p| {
            if key == p.scale_key() {
                Some((p, false))
            } else if key == p.absolute_key() {
                Some((p, true))
            } else {
                None
            }
        })
    }

    /// The value of this parameter in `p` (the compute delay is not in
    /// `PlantParams`: `compute_delay_us` is passed in).
    pub fn get(self, p: &PlantParams, compute_delay_us: u32) -> f64 {
        use Param::*;
        match self {
            RA => p.r_a_ohm,
            LA => p.l_a_h,
            KT => p.k_t_nm_per_a,
            KE => p.k_e_v_s_per_rad,
            RM => p.r_m_m,
            MTotal => p.m_total_kg,
            MSledge => p.m_sledge_kg,
            AddedMass => p.added_mass_kg,
            FStatic => p.f_static_n,
            FCoulomb => p.f_coulomb_n,
            KViscous => p.k_viscous_n_per_m_s,
            Supply => p.supply_v,
            DiodeDrop => p.diode_drop_v,
            Gravity => p.g_m_s2,
            LayoutAngle => p.layout_angle_deg,
            EncoderCounts | PlantEncoderCounts => f64::from(p.encoder_counts_per_rev),
            PwmPeriod => f64::from(p.pwm_period_counts),
            SlotPitch => p.slot_pitch_m,
            InitialPosition => p.initial_position_m,
            EndStopOvertravel => p.end_stop_overtravel_m,
            CurrentNoise => p.current_noise_ma,
            CurrentFullScale => p.current_full_scale_ma,
            IrregularityCount => f64::from(p.irregularity_count),
            IrregularityMax => p.irregularity_max_n,
            ClampHold => p.clamp_hold_n,
            Step => f64::from(p.step_us),
            Integrator => match p.integrator {
                crate::Integrator::FixedStep => 0.0,
                crate::Integrator::Exact => 1.0,
            },
            ComputeDelay => f64::from(compute_delay_us),
        }
    }

    fn set(self, p: &mut PlantParams, compute_delay_us: &mut u32, v: f64) {
        use Param::*;
        // Whole-number parameters are rounded and range-checked before this.
        let n = v.round() as u32;
        match self {
            RA => p.r_a_ohm = v,
            LA => p.l_a_h = v,
            KT => p.k_t_nm_per_a = v,
            KE => p.k_e_v_s_per_rad = v,
            RM => p.r_m_m = v,
            MTotal => p.m_total_kg = v,
            MSledge => p.m_sledge_kg = v,
            AddedMass => p.added_mass_kg = v,
            FStatic => p.f_static_n = v,
            FCoulomb => p.f_coulomb_n = v,
            KViscous => p.k_viscous_n_per_m_s = v,
            Supply => p.supply_v = v,
            DiodeDrop => p.diode_drop_v = v,
            Gravity => p.g_m_s2 = v,
            LayoutAngle => p.layout_angle_deg = v,
            EncoderCounts | PlantEncoderCounts => p.encoder_counts_per_rev = n,
            PwmPeriod => p.pwm_period_counts = n,
            SlotPitch => p.slot_pitch_m = v,
            InitialPosition => p.initial_position_m = v,
            EndStopOvertravel => p.end_stop_overtravel_m = v,
            CurrentNoise => p.current_noise_ma = v,
            CurrentFullScale => p.current_full_scale_ma = v,
            IrregularityCount => p.irregularity_count = n,
            IrregularityMax => p.irregularity_max_n = v,
            ClampHold => p.clamp_hold_n = v,
            Step => p.step_us = n,
            Integrator => {
                p.integrator = if n == 1 {
                    crate::Integrator::Exact
                } else {
                    crate::Integrator::FixedStep
                }
            }
            ComputeDelay => *compute_delay_us = n,
        }
    }
}

/// Why an override is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OverrideError {
    #[error("unknown plant parameter `{0}` (known: {known})", known = known_keys())]
    UnknownKey(String),
    #[error("`{key}`: `{value}` is not a number")]
    NotANumber { key: String, value: String },
    #[error("`{key}` = {value}: {why}")]
    OutOfRange {
        key: String,
        value: f64,
        why: String,
    },
    #[error("`{0}` given twice (one parameter, one setting)")]
    Twice(String),
    #[error("`{0}`: expected KEY=VALUE")]
    Syntax(String),
    #[error("`encoder_counts` (plant and core) and `plant_encoder_counts` (plant only) exclude each other")]
    EncoderBoth,
}

fn known_keys() -> String {
    Param::ALL
        .iter()
        .map(|p| format!("{}[_{}]", p.scale_key(), p.spec().unit))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A set of parameter settings: the one type the CLI, campaigns and sweeps
/// share. Empty = the base plant.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PlantOverrides {
    settings: BTreeMap<Param, Setting>,
}

impl PlantOverrides {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn is_empty(&self) -> bool {
        self.settings.is_empty()
    }

    pub fn iter(&self) -> impl Iterator<Item = (Param, Setting)> + '_ {
        self.settings.iter().map(|(&p, &s)| (p, s))
    }

    pub fn get(&self, p: Param) -> Option<Setting> {
        self.settings.get(&p).copied()
    }

    /// Sets one parameter (replacing an earlier setting of it), checking the
    /// value against the default plant.
    pub fn set(&mut self, p: Param, s: Setting) -> Result<(), OverrideError> {
        let key = match s {
            Setting::Absolute(_) => p.absolute_key(),
            Setting::Scale(_) => p.scale_key().to_string(),
        };
        let v = match s {
            Setting::Absolute(v) | Setting::Scale(v) => v,
        };
        let bad = |why: String| OverrideError::OutOfRange {
            key: key.clone(),
            value: v,
            why,
        };
        if !v.is_finite() {
            return Err(bad("must be finite".into()));
        }
        if let Setting::Scale(f) = s {
            if f < 0.0 {
                return Err(bad("a scale factor must not be negative".into()));
            }
            if p.get(&PlantParams::default(), 200) == 0.0 {
                return Err(bad(format!(
                    "the default is 0, so a factor cannot change it: give `{}`",
                    p.absolute_key()
                )));
            }
        }
        let other_encoder = match p {
            Param::EncoderCounts => Some(Param::PlantEncoderCounts),
            Param::PlantEncoderCounts => Some(Param::EncoderCounts),
            _ => None,
        };
        if other_encoder.is_some_and(|o| self.settings.contains_key(&o)) {
            return Err(OverrideError::EncoderBoth);
        }
        // Range check on the default plant (the base a campaign may change
        // further is checked again in `apply`).
        let spec = p.spec();
        let abs = match s {
            Setting::Absolute(v) => v,
            Setting::Scale(f) => f * p.get(&PlantParams::default(), 200),
        };
        check_range(&key, v, abs, &spec)?;
        self.settings.insert(p, s);
        Ok(())
    }

    /// Parses `KEY=VALUE` and sets it.
    pub fn set_text(&mut self, item: &str) -> Result<(), OverrideError> {
        let (k, v) = item
            .split_once('=')
            .ok_or_else(|| OverrideError::Syntax(item.to_string()))?;
        let (k, v) = (k.trim(), v.trim());
        let (p, absolute) =
            Param::from_key(k).ok_or_else(|| OverrideError::UnknownKey(k.to_string()))?;
        let x: f64 = v.parse().map_err(|_| OverrideError::NotANumber {
            key: k.to_string(),
            value: v.to_string(),
        })?;
        self.set(
            p,
            if absolute {
                Setting::Absolute(x)
            } else {
                Setting::Scale(x)
            },
        )
    }

    /// `self` with `other`'s settings on top (a per-run variant over the
    /// campaign's `[plant]`).
    pub fn merged(&self, other: &PlantOverrides) -> PlantOverrides {
        let mut out = self.clone();
        for (p, s) in other.iter() {
            if p == Param::EncoderCounts {
                out.settings.remove(&Param::PlantEncoderCounts);
            }
            if p == Param::PlantEncoderCounts {
                out.settings.remove(&Param::EncoderCounts);
            }
            out.settings.insert(p, s);
        }
        out
    }

    /// Whether the core follows the plant's encoder resolution (a
    /// resolution study) rather than keeping its own (a mismatch test).
    pub fn encoder_study(&self) -> bool {
        self.settings.contains_key(&Param::EncoderCounts)
    }

    /// Applies the settings to `params` (scale factors of the values in
    /// `params`) and to the board's `compute_delay_us`.
    pub fn apply(
        &self,
        params: &mut PlantParams,
        compute_delay_us: &mut u32,
    ) -> Result<(), OverrideError> {
        for (p, s) in self.iter() {
            let spec = p.spec();
            let (key, given, v) = match s {
                Setting::Absolute(v) => (p.absolute_key(), v, v),
                Setting::Scale(f) => (
                    p.scale_key().to_string(),
                    f,
                    f * p.get(params, *compute_delay_us),
                ),
            };
            check_range(&key, given, v, &spec)?;
            p.set(params, compute_delay_us, v);
        }
        Ok(())
    }

    /// The text form, `key=value,…` (parses back to the same settings).
    pub fn to_text(&self) -> String {
        self.iter()
            .map(|(p, s)| match s {
                Setting::Absolute(v) => format!("{}={v}", p.absolute_key()),
                Setting::Scale(f) => format!("{}={f}", p.scale_key()),
            })
            .collect::<Vec<_>>()
            .join(",")
    }

    /// Builds overrides from `(key, number)` pairs (a TOML table), all
    /// problems at once.
    pub fn from_pairs<'a>(
        pairs: impl IntoIterator<Item = (&'a str, f64)>,
    ) -> Result<PlantOverrides, Vec<OverrideError>> {
        let mut out = PlantOverrides::new();
        let mut errors = Vec::new();
        for (k, v) in pairs {
            let Some((p, absolute)) = Param::from_key(k) else {
                errors.push(OverrideError::UnknownKey(k.to_string()));
                continue;
            };
            if out.settings.contains_key(&p) {
                errors.push(OverrideError::Twice(k.to_string()));
                continue;
            }
            let s = if absolute {
                Setting::Absolute(v)
            } else {
                Setting::Scale(v)
            };
            if let Err(e) = out.set(p, s) {
                errors.push(e);
            }
        }
        if errors.is_empty() {
            Ok(out)
        } else {
            Err(errors)
        }
    }
}

fn check_range(key: &str, given: f64, v: f64, spec: &Spec) -> Result<(), OverrideError> {
    let bad = |why: String| OverrideError::OutOfRange {
        key: key.to_string(),
        value: given,
        why,
    };
    if !v.is_finite() {
        return Err(bad("must be finite".into()));
    }
    if v < spec.min || v > spec.max {
        return Err(bad(format!(
            "{} must be {}..={} {} (this gives {v})",
            spec.what, spec.min, spec.max, spec.unit
        )));
    }
    if spec.integer && (v - v.round()).abs() > 1e-9 {
        return Err(bad(format!(
            "{} is a whole number (this gives {v})",
            spec.what
        )));
    }
    Ok(())
}

impl FromStr for PlantOverrides {
    type Err = OverrideError;
    /// `key=value[,key=value…]`; empty = no override.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut out = PlantOverrides::new();
        for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            let key = item.split_once('=').map_or(item, |(k, _)| k.trim());
            let param = Param::from_key(key).map(|(p, _)| p);
            if param.is_some_and(|p| out.settings.contains_key(&p)) {
                return Err(OverrideError::Twice(key.to_string()));
            }
            out.set_text(item)?;
        }
        Ok(out)
    }
}

impl fmt::Display for PlantOverrides {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_text())
    }
}

impl Serialize for PlantOverrides {
    fn serialize<S: serde::Serializer>(&self, ser: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = ser.serialize_map(Some(self.settings.len()))?;
        for (p, s) in self.iter() {
            match s {
                Setting::Absolute(v) => m.serialize_entry(&p.absolute_key(), &v)?,
                Setting::Scale(f) => m.serialize_entry(p.scale_key(), &f)?,
            }
        }
        m.end()
    }
}

impl<'de> Deserialize<'de> for PlantOverrides {
    fn deserialize<D: serde::Deserializer<'de>>(de: D) -> Result<Self, D::Error> {
        let raw = BTreeMap::<String, f64>::deserialize(de)?;
        PlantOverrides::from_pairs(raw.iter().map(|(k, v)| (k.as_str(), *v))).map_err(|errs| {
            serde::de::Error::custom(
                errs.iter()
                    .map(ToString::to_string)
                    .collect::<Vec<_>>()
                    .join("; "),
            )
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scale_and_absolute_forms() {
        let o: PlantOverrides = "m_total=0.7, f_coulomb_n=3.5,layout_angle_deg=-90"
            .parse()
            .unwrap();
        let mut p = PlantParams::default();
        let mut delay = 200;
        o.apply(&mut p, &mut delay).unwrap();
        assert!((p.m_total_kg - 0.7 * 0.57).abs() < 1e-12);
        assert_eq!(p.f_coulomb_n, 3.5);
        assert_eq!(p.layout_angle_deg, -90.0);
        assert_eq!(delay, 200);
        // The text form parses back to the same settings.
        let back: PlantOverrides = o.to_text().parse().unwrap();
        assert_eq!(back, o);
    }

    #[test]
    fn every_parameter_round_trips_through_both_keys() {
        for p in Param::ALL {
            let base = p.get(&PlantParams::default(), 200);
            let mut o = PlantOverrides::new();
            o.set(p, Setting::Absolute(base))
                .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(Param::from_key(&p.absolute_key()), Some((p, true)));
            assert_eq!(Param::from_key(p.scale_key()), Some((p, false)));
            let mut params = PlantParams::default();
            let mut delay = 200;
            o.apply(&mut params, &mut delay).unwrap();
            assert_eq!(params, PlantParams::default(), "{p:?}");
        }
    }

    #[test]
    fn bad_input_is_refused_with_a_reason() {
        let err = |s: &str| s.parse::<PlantOverrides>().unwrap_err().to_string();
        assert!(err("mass=0.7").contains("unknown plant parameter `mass`"));
        assert!(err("m_total=abc").contains("not a number"));
        assert!(err("m_total=-1").contains("negative"));
        assert!(err("m_total=inf").contains("finite"));
        assert!(err("m_total_kg=0").contains("0.01..="));
        assert!(err("layout_angle=2").contains("give `layout_angle_deg`"));
        assert!(err("layout_angle_deg=91").contains("-90..=90"));
        assert!(err("encoder_counts_per_rev=1.5").contains("whole number"));
        assert!(err("m_total").contains("KEY=VALUE"));
        assert!(err("m_total=1,m_total_kg=0.5").contains("twice"));
        assert!(
            err("encoder_counts_per_rev=500,plant_encoder_counts_per_rev=500").contains("exclude")
        );
        assert!(err("compute_delay_us=4000").contains("..=3999"));
        assert!("".parse::<PlantOverrides>().unwrap().is_empty());
    }

    #[test]
    fn scale_applies_to_the_given_base_and_is_checked_there() {
        let o: PlantOverrides = "r_a=2".parse().unwrap();
        let mut p = PlantParams {
            r_a_ohm: 600.0,
            ..PlantParams::default()
        };
        let mut d = 200;
        assert!(o.apply(&mut p, &mut d).is_err(), "1200 Ω is out of range");
    }

    #[test]
    fn variants_replace_and_encoder_forms_replace_each_other() {
        let base: PlantOverrides = "m_total=0.7,encoder_counts_per_rev=500".parse().unwrap();
        assert!(base.encoder_study());
        let v: PlantOverrides = "m_total=1.3,plant_encoder_counts_per_rev=2000"
            .parse()
            .unwrap();
        let m = base.merged(&v);
        assert_eq!(m.get(Param::MTotal), Some(Setting::Scale(1.3)));
        assert!(!m.encoder_study());
        assert_eq!(
            m.get(Param::PlantEncoderCounts),
            Some(Setting::Absolute(2000.0))
        );
    }
}
