//! The parameter file: every model parameter with its unit, its
//! uncertainty and where it came from (the paper, or the identification
//! runs that measured it), in TOML.
//!
//! ```toml
//! format = 1
//! description = "paper values (sledge_core::model)"
//!
//! [r_a]
//! value = 11.1
//! uncertainty = 0.05
//! unit = "ohm"
//! source = "paper Sec. 4.1 (measured directly)"
//! runs = []
//! ```
//!
//! One table per parameter (`r_a`, `l_a`, `k_t`, `k_e`, `r_m`, `m_total`,
//! `m_sledge`, `f_static`, `f_coulomb`, `k_viscous`, `supply`, and the
//! optional `gravity`). The unit is checked, not converted: a file in other
//! units is refused naming the expected one. Nominal values come from
//! `sledge_core::model`, the one place of the paper's numbers.

use std::path::Path;

use serde::{Deserialize, Serialize};
use sledge_core::model;

/// The file format this code reads and writes.
pub const FORMAT: u32 = 1;

/// One estimated quantity.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Estimate {
    pub value: f64,
    /// One standard uncertainty, same unit as `value`.
    pub uncertainty: f64,
    pub unit: String,
    /// Where the value came from (paper section, fit, operator).
    #[serde(default)]
    pub source: String,
    /// The recordings or experiments it was fitted from.
    #[serde(default)]
    pub runs: Vec<String>,
}

impl Estimate {
    pub fn new(value: f64, uncertainty: f64, unit: &str, source: impl Into<String>) -> Self {
        Self {
            value,
            uncertainty,
            unit: unit.to_string(),
            source: source.into(),
            runs: Vec::new(),
        }
    }

    /// Relative standard uncertainty (0 for a zero value).
    pub fn relative_uncertainty(&self) -> f64 {
        if self.value == 0.0 {
            0.0
        } else {
            (self.uncertainty / self.value).abs()
        }
    }

    /// For a paper value printed with `decimals` digits after the point:
    /// half a unit of the last printed digit (the paper gives none).
    fn paper(value: f64, decimals: i32, unit: &str, source: &str) -> Self {
        Self::new(
            value,
            0.5 * 10f64.powi(-decimals),
            unit,
            format!("{source}; uncertainty: half a unit of the last printed digit"),
        )
    }
}

/// A complete set of model parameters (the nonlinear model of Sec. 3-4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamFile {
    pub format: u32,
    #[serde(default)]
    pub description: String,
    /// Armature resistance R_a (eq. 1).
    pub r_a: Estimate,
    /// Armature inductance L_a (eq. 1).
    pub l_a: Estimate,
    /// Torque constant K_t (eq. 3).
    pub k_t: Estimate,
    /// EMF constant K_e (eq. 3).
    pub k_e: Estimate,
    /// Motor shaft (capstan) radius r_M (eq. 8).
    pub r_m: Estimate,
    /// Total equivalent moving mass M_t (eq. 14).
    pub m_total: Estimate,
    /// Mass gravity acts on (eq. 6).
    pub m_sledge: Estimate,
    /// Static friction, break-away force (eq. 16).
    pub f_static: Estimate,
    /// Coulomb friction while moving (eq. 15, 16).
    pub f_coulomb: Estimate,
    /// Viscous friction coefficient K_f (eq. 16).
    pub k_viscous: Estimate,
    /// H-bridge supply.
    pub supply: Estimate,
    /// Gravity force along the track at the bench's layout angle, positive
    /// towards the last slot (eq. 6); absent on a horizontal bench.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<Estimate>,
}

/// Why a parameter file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ParamError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    #[error("{path}: format {found} is not supported (this bench reads format {FORMAT})")]
    Format { path: String, found: u32 },
    #[error("{path}: `{name}`: {message}")]
    Value {
        path: String,
        name: &'static str,
        message: String,
    },
}

impl ParamFile {
    /// The paper's values, from `sledge_core::model`.
    pub fn nominal() -> Self {
        Self {
            format: FORMAT,
            description: "paper values (sledge_core::model)".into(),
            r_a: Estimate::paper(
                model::R_A_OHM,
                1,
                "ohm",
                "paper Sec. 4.1, measured directly",
            ),
            l_a: Estimate::paper(model::L_A_H, 6, "H", "paper Sec. 4.1, Fig. 7"),
            k_t: Estimate::paper(model::K_T_NM_PER_A, 3, "N*m/A", "paper Sec. 4.1"),
            k_e: Estimate::paper(model::K_E_V_S_PER_RAD, 3, "V*s/rad", "paper Sec. 4.1"),
            r_m: Estimate::paper(
                model::R_M_M,
                4,
                "m",
                "derived from the paper's open-loop runs (sledge_core::model::R_M_M)",
            ),
            m_total: Estimate::paper(model::M_TOTAL_KG, 2, "kg", "paper Sec. 4.2, eq. 14"),
            m_sledge: Estimate::paper(
                model::M_SLEDGE_KG,
                2,
                "kg",
                "bench assumption (sledge_core::model::M_SLEDGE_KG)",
            ),
            f_static: Estimate::paper(model::F_STATIC_N, 1, "N", "paper Sec. 4.3, Newton meter"),
            f_coulomb: Estimate::paper(model::F_COULOMB_N, 2, "N", "paper Sec. 4.3.2, eq. 15"),
            k_viscous: Estimate::paper(
                model::K_VISCOUS_N_PER_M_S,
                2,
                "N*s/m",
                "paper Sec. 4.3.1, coast-down",
            ),
            supply: Estimate::paper(model::SUPPLY_V, 1, "V", "paper Sec. 4.3.1"),
            gravity: None,
        }
    }

    /// Every parameter with its name and expected unit, in file order.
    pub fn entries(&self) -> Vec<(&'static str, &'static str, &Estimate)> {
        let mut v = vec![
            ("r_a", "ohm", &self.r_a),
            ("l_a", "H", &self.l_a),
            ("k_t", "N*m/A", &self.k_t),
            ("k_e", "V*s/rad", &self.k_e),
            ("r_m", "m", &self.r_m),
            ("m_total", "kg", &self.m_total),
            ("m_sledge", "kg", &self.m_sledge),
            ("f_static", "N", &self.f_static),
            ("f_coulomb", "N", &self.f_coulomb),
            ("k_viscous", "N*s/m", &self.k_viscous),
            ("supply", "V", &self.supply),
        ];
        if let Some(g) = &self.gravity {
            v.push(("gravity", "N", g));
        }
        v
    }

    /// Parses and checks a file's text; `path` only names it in errors.
    pub fn parse(text: &str, path: &str) -> Result<Self, ParamError> {
        // The parser's own message quotes the offending line; a file that
        // is not a parameter file (`/proc/self/environ`) must not have its
        // contents put on stderr (R8): the line and column, and what was
        // expected, only.
        let file: ParamFile = toml::from_str(text).map_err(|e| ParamError::Parse {
            path: path.to_string(),
            message: match e.span() {
                Some(span) => {
                    let before = &text.as_bytes()[..span.start.min(text.len())];
                    let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
                    let col = before.iter().rev().take_while(|&&b| b != b'\n').count() + 1;
                    format!("line {line}, column {col}: {}", e.message())
                }
                None => e.message().to_string(),
            },
        })?;
        if file.format != FORMAT {
            return Err(ParamError::Format {
                path: path.to_string(),
                found: file.format,
            });
        }
        file.check(path)?;
        Ok(file)
    }

    pub fn load(path: &Path) -> Result<Self, ParamError> {
        let name = path.display().to_string();
        let io = |source| ParamError::Io {
            path: name.clone(),
            source,
        };
        // A regular file only: not a FIFO, a device or /proc's pseudo-files
        // of the environment (R8).
        let meta = std::fs::metadata(path).map_err(io)?;
        if !meta.is_file() {
            return Err(io(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "not a regular file (a parameter file as `identify` writes it)",
            )));
        }
        let text = std::fs::read_to_string(path).map_err(io)?;
        Self::parse(&text, &name)
    }

    pub fn to_toml(&self) -> String {
        // Serialising plain data with finite floats cannot fail.
        toml::to_string_pretty(self).unwrap_or_default()
    }

    fn check(&self, path: &str) -> Result<(), ParamError> {
        let err = |name: &'static str, message: String| ParamError::Value {
            path: path.to_string(),
            name,
            message,
        };
        for (name, unit, e) in self.entries() {
            if e.unit != unit {
                return Err(err(
                    name,
                    format!(
                        "unit `{}` is not `{unit}` (units are checked, not converted)",
                        e.unit
                    ),
                ));
            }
            if !e.value.is_finite() || !e.uncertainty.is_finite() || e.uncertainty < 0.0 {
                return Err(err(
                    name,
                    format!(
                        "value {} ± {} must be finite with a non-negative uncertainty",
                        e.value, e.uncertainty
                    ),
                ));
            }
            // Every physical parameter but the gravity term is positive
            // (friction may be zero).
            let friction = matches!(name, "f_static" | "f_coulomb" | "k_viscous");
            let ok = match name {
                "gravity" => true,
                _ if friction => e.value >= 0.0,
                _ => e.value > 0.0,
            };
            if !ok {
                return Err(err(name, format!("value {} must be positive", e.value)));
            }
        }
        if self.f_static.value + 1e-9 < self.f_coulomb.value {
            return Err(err(
                "f_static",
                format!(
                    "static friction {} N below the Coulomb friction {} N",
                    self.f_static.value, self.f_coulomb.value
                ),
            ));
        }
        Ok(())
    }

    /// The linear-model numbers the design and validation use.
    pub fn plant(&self) -> Plant {
        Plant {
            r_a_ohm: self.r_a.value,
            l_a_h: self.l_a.value,
            k_t_nm_per_a: self.k_t.value,
            k_e_v_s_per_rad: self.k_e.value,
            r_m_m: self.r_m.value,
            m_total_kg: self.m_total.value,
            k_viscous_n_per_m_s: self.k_viscous.value,
            f_coulomb_n: self.f_coulomb.value,
            supply_v: self.supply.value,
        }
    }
}

/// The numbers of the linear model (eq. 9 with the viscous friction in the
/// matrix), SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    pub r_a_ohm: f64,
    pub l_a_h: f64,
    pub k_t_nm_per_a: f64,
    pub k_e_v_s_per_rad: f64,
    pub r_m_m: f64,
    pub m_total_kg: f64,
    pub k_viscous_n_per_m_s: f64,
    pub f_coulomb_n: f64,
    pub supply_v: f64,
}

impl Plant {
    /// The paper's plant (`sledge_core::model`).
    pub fn nominal() -> Self {
        ParamFile::nominal().plant()
    }

    /// Speed-proportional drag with L_a neglected (EMF + viscous), N/(m/s).
    pub fn drag_n_per_m_s(&self) -> f64 {
        self.k_t_nm_per_a * self.k_e_v_s_per_rad / (self.r_a_ohm * self.r_m_m * self.r_m_m)
            + self.k_viscous_n_per_m_s
    }

    /// Mechanical time constant with L_a neglected, s (eq. 12 made
    /// consistent, see `sledge_core::model::linear`).
    pub fn time_constant_s(&self) -> f64 {
        self.m_total_kg / self.drag_n_per_m_s()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_round_trips_and_matches_the_core_model() {
        let p = ParamFile::nominal();
        let text = p.to_toml();
        let back = ParamFile::parse(&text, "nominal.toml").unwrap();
        assert_eq!(back, p);
        let tau = p.plant().time_constant_s();
        let core = model::linear::mechanical_time_constant_s();
        assert!((tau - core).abs() < 1e-12, "{tau} {core}");
        assert!(
            text.contains("[r_a]") && text.contains("unit = \"ohm\""),
            "{text}"
        );
    }

    #[test]
    fn bad_files_are_refused_with_the_parameter_named() {
        let good = ParamFile::nominal().to_toml();
        let cases = [
            (
                good.replace("unit = \"ohm\"", "unit = \"mohm\""),
                "`r_a`: unit `mohm`",
            ),
            (good.replace("format = 1", "format = 2"), "format 2"),
            (
                good.replace("value = 11.1", "value = -11.1"),
                "`r_a`: value -11.1",
            ),
            (good.replace("value = 11.1", "value = nan"), "`r_a`"),
            (
                good.replace("value = 4.6", "value = 1.0"),
                "`f_static`: static friction",
            ),
            (good.replace("[r_a]", "[r_a]\nbogus = 1"), "unknown field"),
            (good.replace("[k_viscous]", "[k_viscouz]"), "k_viscouz"),
            ("format = 1".to_string(), "missing field"),
            ("\u{0}garbage".to_string(), "x.toml"),
        ];
        for (text, want) in cases {
            let e = ParamFile::parse(&text, "x.toml").unwrap_err().to_string();
            assert!(e.contains(want), "want {want:?} in {e}");
            assert!(e.starts_with("x.toml"), "{e}");
        }
        let missing = ParamFile::load(Path::new("/nonexistent/p.toml")).unwrap_err();
        assert!(missing.to_string().contains("/nonexistent/p.toml"));
    }
}
