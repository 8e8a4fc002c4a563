//! A campaign's `[[controller]]` table: a preset, or a kind with its
//! gains in wire units (and an optional stop rule), checked field by field.

use serde::Deserialize;
use sledge_protocol::{ControllerConfig, StopRule};

use crate::plan::{controller_preset, gains_in_range};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawController {
    preset: Option<String>,
    name: Option<String>,
    kind: Option<String>,
    voltage_mv: Option<i64>,
    kp_uv_per_mm_s: Option<i64>,
    ti_us: Option<i64>,
    td_us: Option<i64>,
    ka_ppm: Option<i64>,
    k_current_mv_per_a: Option<i64>,
    k_speed_uv_per_mm_s: Option<i64>,
    k_integral_uv_per_mm: Option<i64>,
    l_current_ua_per_mm_s: Option<i64>,
    l_speed_ppm: Option<i64>,
    stop_fast_approach_mm_s: Option<i64>,
    stop_fast_decel_mm_s2: Option<i64>,
}

/// One `[[controller]]`: gains and, optionally, the stop rule sent after
/// selecting them (`design` computes it from a parameter file).
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignController {
    pub name: String,
    pub config: ControllerConfig,
    pub stop_rule: Option<StopRule>,
}

fn kind_fields(kind: &str) -> Option<&'static [&'static str]> {
    Some(match kind {
        "open-loop" => &["voltage_mv"],
        "pid" => &["kp_uv_per_mm_s", "ti_us", "td_us"],
        "pi-anti-windup" => &["kp_uv_per_mm_s", "ti_us", "ka_ppm"],
        "state-feedback" => &[
            "k_current_mv_per_a",
            "k_speed_uv_per_mm_s",
            "k_integral_uv_per_mm",
            "l_current_ua_per_mm_s",
            "l_speed_ppm",
        ],
        _ => return None,
    })
}

impl RawController {
    fn gains(&self) -> [(&'static str, Option<i64>); 10] {
        [
            ("voltage_mv", self.voltage_mv),
            ("kp_uv_per_mm_s", self.kp_uv_per_mm_s),
            ("ti_us", self.ti_us),
            ("td_us", self.td_us),
            ("ka_ppm", self.ka_ppm),
            ("k_current_mv_per_a", self.k_current_mv_per_a),
            ("k_speed_uv_per_mm_s", self.k_speed_uv_per_mm_s),
            ("k_integral_uv_per_mm", self.k_integral_uv_per_mm),
            ("l_current_ua_per_mm_s", self.l_current_ua_per_mm_s),
            ("l_speed_ppm", self.l_speed_ppm),
        ]
    }

    /// The controller with its stop rule, or what is wrong.
    pub(crate) fn controller(&self) -> Result<CampaignController, String> {
        let (name, config) = self.config()?;
        let stop_rule = match (self.stop_fast_approach_mm_s, self.stop_fast_decel_mm_s2) {
            (None, None) => None,
            (Some(v), Some(a)) => {
                let check =
                    |field: &str, x: i64, range: std::ops::RangeInclusive<u16>, unit: &str| {
                        u16::try_from(x)
                            .ok()
                            .filter(|x| range.contains(x))
                            .ok_or_else(|| {
                                format!(
                                "controller `{name}`: `{field}` = {x} is outside {}..={} {unit} \
                                 (the firmware would refuse it with GainsOutOfRange)",
                                range.start(),
                                range.end()
                            )
                            })
                    };
                Some(StopRule {
                    fast_approach_mm_s: check(
                        "stop_fast_approach_mm_s",
                        v,
                        StopRule::APPROACH_MM_S,
                        "mm/s",
                    )?,
                    fast_decel_mm_s2: check(
                        "stop_fast_decel_mm_s2",
                        a,
                        StopRule::DECEL_MM_S2,
                        "mm/s²",
                    )?,
                })
            }
            _ => {
                return Err(format!(
                    "controller `{name}`: give both `stop_fast_approach_mm_s` and \
                     `stop_fast_decel_mm_s2`, or neither"
                ))
            }
        };
        Ok(CampaignController {
            name,
            config,
            stop_rule,
        })
    }

    /// Builds the config or says what is wrong (without a line; the caller adds it).
    fn config(&self) -> Result<(String, ControllerConfig), String> {
        if let Some(preset) = &self.preset {
            if self.kind.is_some() || self.gains().iter().any(|(_, v)| v.is_some()) {
                return Err(format!(
                    "controller `{preset}`: give either `preset` or `kind` with gains, not both"
                ));
            }
            let config = controller_preset(preset).map_err(|e| e.to_string())?;
            return Ok((self.name.clone().unwrap_or_else(|| preset.clone()), config));
        }
        let Some(kind) = &self.kind else {
            return Err("controller needs `preset = \"…\"` or `kind = \"…\"` with gains".into());
        };
        let name = self
            .name
            .clone()
            .ok_or_else(|| format!("custom controller of kind `{kind}` needs a `name`"))?;
        let Some(fields) = kind_fields(kind) else {
            return Err(format!(
                "controller `{name}`: unknown kind `{kind}` (known: open-loop, pid, pi-anti-windup, state-feedback)"
            ));
        };
        for (field, value) in self.gains() {
            if value.is_some() && !fields.contains(&field) {
                return Err(format!(
                    "controller `{name}`: `{field}` does not belong to kind `{kind}` (fields: {})",
                    fields.join(", ")
                ));
            }
        }
        let get = |field: &str| -> Result<i64, String> {
            self.gains()
                .iter()
                .find(|(f, _)| *f == field)
                .and_then(|(_, v)| *v)
                .ok_or_else(|| format!("controller `{name}`: missing `{field}`"))
        };
        fn fit<T: TryFrom<i64>>(name: &str, field: &str, v: i64) -> Result<T, String> {
            T::try_from(v).map_err(|_| {
                format!("controller `{name}`: `{field}` = {v} is out of range for its type")
            })
        }
        let config = match kind.as_str() {
            "open-loop" => ControllerConfig::OpenLoop {
                voltage_mv: fit(&name, "voltage_mv", get("voltage_mv")?)?,
            },
            "pid" => ControllerConfig::Pid {
                kp_uv_per_mm_s: fit(&name, "kp_uv_per_mm_s", get("kp_uv_per_mm_s")?)?,
                ti_us: fit(&name, "ti_us", get("ti_us")?)?,
                td_us: fit(&name, "td_us", get("td_us")?)?,
            },
            "pi-anti-windup" => ControllerConfig::PiAntiWindup {
                kp_uv_per_mm_s: fit(&name, "kp_uv_per_mm_s", get("kp_uv_per_mm_s")?)?,
                ti_us: fit(&name, "ti_us", get("ti_us")?)?,
                ka_ppm: fit(&name, "ka_ppm", get("ka_ppm")?)?,
            },
            _ => ControllerConfig::StateFeedback {
                k_current_mv_per_a: fit(&name, "k_current_mv_per_a", get("k_current_mv_per_a")?)?,
                k_speed_uv_per_mm_s: fit(
                    &name,
                    "k_speed_uv_per_mm_s",
                    get("k_speed_uv_per_mm_s")?,
                )?,
                k_integral_uv_per_mm: fit(
                    &name,
                    "k_integral_uv_per_mm",
                    get("k_integral_uv_per_mm")?,
                )?,
                l_current_ua_per_mm_s: fit(
                    &name,
                    "l_current_ua_per_mm_s",
                    get("l_current_ua_per_mm_s")?,
                )?,
                l_speed_ppm: fit(&name, "l_speed_ppm", get("l_speed_ppm")?)?,
            },
        };
        if !gains_in_range(config) {
            return Err(format!(
                "controller `{name}`: gains out of range (the firmware would refuse them with GainsOutOfRange)"
            ));
        }
        Ok((name, config))
    }
}
