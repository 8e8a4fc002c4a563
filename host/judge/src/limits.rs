//! Pass/fail limits: B&O's demands (Sec. 6.1) by default, overridable from a
//! TOML file (`--limits FILE`) or a campaign's `[limits]` table.

use std::path::Path;

use serde::{Deserialize, Serialize};
use sledge_core::model::{self, demands};

/// Every limit the evaluator applies. Fields missing from a file keep their
/// default; unknown fields are an error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Limits {
    /// Travel time limit in slow mode, s. Applies to slot 1 ↔ 6 and, as the
    /// same absolute limit, to every shorter move.
    pub slow_travel_max_s: f64,
    /// Travel time limit in fast mode, s (same scaling rule as slow).
    pub fast_travel_max_s: f64,
    /// Peak deviation of the speed from the cruise reference after settling,
    /// percent of the cruise speed (see `eval` module doc).
    pub oscillation_max_percent: f64,
    /// Overshoot beyond the cruise reference when entering cruise, percent of
    /// the cruise speed (the paper's design criterion, Sec. 6.2).
    pub overshoot_max_percent: f64,
    /// Time after the start of a cruise phase excluded from the oscillation
    /// measurement (not from the overshoot), s. One mechanical time constant
    /// of the model, τ = M_t/(K_t·K_e/(R_a·r_M²) + K_f) ≈ 113 ms
    /// (`model::linear::mechanical_time_constant_s`; eq. 12 as printed gives
    /// 35 ms and is dimensionally wrong): the reference enters cruise along
    /// the model's own rise, so what is left after one τ is the loop's
    /// ripple, and the transition itself is judged by `overshoot`.
    pub oscillation_settle_s: f64,
    /// Speed when the sledge enters the slot band (see `slot_tolerance_mm`), m/s.
    pub arrival_speed_max_m_s: f64,
    /// Half-width of the band around a slot that counts as "at the slot", mm.
    /// Travel time ends, and the arrival speed is taken, when the measured
    /// position first enters it. The firmware's own slot window: it holds a
    /// slot only within 1 mm of it (`Device::slot_at_position`).
    pub slot_tolerance_mm: f64,
    /// Largest distance from the slot centre where the sledge may come to
    /// rest, mm. Bench choice, pending a figure from B&O (the paper gives
    /// none): the end stops sit 3 mm beyond slots 1 and 6
    /// (`model::END_STOP_OVERTRAVEL_M`), so a rest further out than that
    /// beside an outer slot is on the stop; the same error is accepted at
    /// every slot. A rest outside the firmware's 1 mm window (and inside
    /// this) passes but is reported as a finding.
    pub rest_error_max_mm: f64,
    /// Furthest the sledge may run past the slot centre, mm (then come
    /// back or not). Bench choice: as `rest_error_max_mm` (further past
    /// slot 1 or 6 is the end stop).
    pub slot_overshoot_max_mm: f64,
    /// The position must not change by more than one encoder count for this
    /// long to count as rest, s. Bench choice: one count (57 µm) per 0.1 s is
    /// 0.6 mm/s, far below anything the controllers command.
    pub rest_still_s: f64,
    /// While braking and approaching, how far the speed may exceed the
    /// reference, percent of the mode's cruise speed. The reference a loop
    /// is held to is the highest of the last three periods (`moves::
    /// BRAKING_LAG_TICKS`: estimate, output and current each lag about a
    /// period); the band is the cruise oscillation band.
    pub braking_excess_max_percent: f64,
    /// Largest difference between the firmware's `MoveFinished` travel time
    /// and the measured one before it is a finding, s. The firmware declares
    /// arrival when it brakes to coast the last millimetres; the shorted
    /// motor stops the sledge from the approach speed in well under 50 ms.
    pub claim_time_margin_s: f64,
    /// Largest difference between the firmware's arrival speed and the
    /// measured one before it is a finding, m/s (bench choice: a third of
    /// the clamp limit).
    pub claim_speed_margin_m_s: f64,
    /// Clamps may engage only below this speed, m/s; above it a request
    /// must be refused.
    pub clamp_speed_max_m_s: f64,
    /// From `GlassOpened` to the speed being inside the slow cruise band, s.
    /// Bench choice (the paper gives no figure): a quarter of the fast travel
    /// demand.
    pub glass_slowdown_max_s: f64,
    /// Largest gap between telemetry samples during a move before the data
    /// is considered lost (bench error), s.
    pub telemetry_gap_max_s: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            slow_travel_max_s: demands::SLOW_TRAVEL_MAX_S,
            fast_travel_max_s: demands::FAST_TRAVEL_MAX_S,
            oscillation_max_percent: demands::OSCILLATION_MAX_FRACTION * 100.0,
            overshoot_max_percent: demands::OSCILLATION_MAX_FRACTION * 100.0,
            oscillation_settle_s: settle_s(),
            arrival_speed_max_m_s: demands::CLAMP_SPEED_MAX_M_S,
            slot_tolerance_mm: 1.0,
            rest_error_max_mm: model::END_STOP_OVERTRAVEL_M * 1e3,
            slot_overshoot_max_mm: model::END_STOP_OVERTRAVEL_M * 1e3,
            rest_still_s: 0.1,
            braking_excess_max_percent: demands::OSCILLATION_MAX_FRACTION * 100.0,
            claim_time_margin_s: 0.05,
            claim_speed_margin_m_s: 0.1,
            clamp_speed_max_m_s: demands::CLAMP_SPEED_MAX_M_S,
            glass_slowdown_max_s: demands::FAST_TRAVEL_MAX_S / 4.0,
            telemetry_gap_max_s: 0.1,
        }
    }
}

/// [`Limits::oscillation_settle_s`]: one consistent time constant, rounded to 1 ms.
fn settle_s() -> f64 {
    (model::linear::mechanical_time_constant_s() * 1e3).round() / 1e3
}

#[derive(Debug, thiserror::Error)]
pub enum LimitsError {
    /// toml's message carries line and column.
    #[error("{path}: {error}")]
    Parse {
        path: String,
        /// Not a `#[source]`: the message already carries it, and error
        /// printers that walk the chain would print it twice.
        error: toml::de::Error,
    },
    #[error("{path}: cannot read: {error}")]
    Io { path: String, error: std::io::Error },
    #[error("{path}: limit `{field}` = {value} is out of range (must be finite and > 0; the settle time may be 0)")]
    Invalid {
        path: String,
        field: &'static str,
        value: f64,
    },
}

impl Limits {
    /// Parses a limits document; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Limits, LimitsError> {
        let limits: Limits = toml::from_str(text).map_err(|error| LimitsError::Parse {
            path: origin.to_string(),
            error,
        })?;
        limits.validate(origin)?;
        Ok(limits)
    }

    pub fn load(path: &Path) -> Result<Limits, LimitsError> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|error| LimitsError::Io {
            path: origin.clone(),
            error,
        })?;
        Limits::from_toml_str(&text, &origin)
    }

    /// Rejects limits that would make every verdict meaningless.
    pub fn validate(&self, origin: &str) -> Result<(), LimitsError> {
        let positive: [(&'static str, f64); 15] = [
            ("slow_travel_max_s", self.slow_travel_max_s),
            ("fast_travel_max_s", self.fast_travel_max_s),
            ("oscillation_max_percent", self.oscillation_max_percent),
            ("overshoot_max_percent", self.overshoot_max_percent),
            ("arrival_speed_max_m_s", self.arrival_speed_max_m_s),
            ("clamp_speed_max_m_s", self.clamp_speed_max_m_s),
            ("glass_slowdown_max_s", self.glass_slowdown_max_s),
            ("telemetry_gap_max_s", self.telemetry_gap_max_s),
            ("slot_tolerance_mm", self.slot_tolerance_mm),
            ("rest_error_max_mm", self.rest_error_max_mm),
            ("slot_overshoot_max_mm", self.slot_overshoot_max_mm),
            ("rest_still_s", self.rest_still_s),
            (
                "braking_excess_max_percent",
                self.braking_excess_max_percent,
            ),
            ("claim_time_margin_s", self.claim_time_margin_s),
            ("claim_speed_margin_m_s", self.claim_speed_margin_m_s),
        ];
        let invalid = |field, value| LimitsError::Invalid {
            path: origin.to_string(),
            field,
            value,
        };
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(invalid(field, value));
            }
        }
        let settle = self.oscillation_settle_s;
        if !(settle.is_finite() && settle >= 0.0) {
            return Err(invalid("oscillation_settle_s", settle));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_demands() {
        let l = Limits::default();
        assert_eq!(l.slow_travel_max_s, 4.0);
        assert_eq!(l.fast_travel_max_s, 0.8);
        assert!((l.oscillation_max_percent - 10.0).abs() < 1e-9);
        assert_eq!(l.arrival_speed_max_m_s, 0.3);
        // The consistent τ, not eq. (12) as printed (35 ms).
        assert!(
            (0.105..0.120).contains(&l.oscillation_settle_s),
            "{}",
            l.oscillation_settle_s
        );
    }

    #[test]
    fn file_overrides_only_what_it_names() {
        let l = Limits::from_toml_str("fast_travel_max_s = 1.2\n", "x.toml").unwrap();
        assert_eq!(l.fast_travel_max_s, 1.2);
        assert_eq!(l.slow_travel_max_s, 4.0);
    }

    #[test]
    fn unknown_field_is_reported_with_its_line() {
        let err = Limits::from_toml_str(
            "slow_travel_max_s = 4.0\nfast_travel_max = 0.9\n",
            "lim.toml",
        )
        .unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("lim.toml"), "{msg}");
        assert!(msg.contains("fast_travel_max"), "{msg}");
        assert!(msg.contains("line 2"), "{msg}");
    }

    #[test]
    fn nonsense_values_are_rejected() {
        let err = Limits::from_toml_str("arrival_speed_max_m_s = -0.3\n", "l").unwrap_err();
        assert!(err.to_string().contains("arrival_speed_max_m_s"), "{err}");
        assert!(Limits::from_toml_str("oscillation_settle_s = 0.0\n", "l").is_ok());
        assert!(Limits::from_toml_str("oscillation_settle_s = -1.0\n", "l").is_err());
        assert!(Limits::from_toml_str("slow_travel_max_s = \"4\"\n", "l").is_err());
    }
}
