//! `sledge-bench check`: a campaign file read and expanded, nothing run;
//! what it holds in the file's own words (keys and wire units), with the
//! number of runs it expands to (a sweep's every point).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::Result;
use sledge_judge::campaign::{Campaign, CampaignController};
use sledge_judge::plan::mode_name;
use sledge_protocol::ControllerConfig;

use crate::stdout::out;

/// Validate a campaign file.
#[derive(clap::Args, Debug)]
pub struct CheckArgs {
    /// Campaign file (TOML).
    pub file: PathBuf,
}

impl CheckArgs {
    pub fn run(self) -> Result<i32> {
        let path = &self.file;
        let campaign = Campaign::load(path)?;
        // Over the memory budget: refused like `run` and `sweep` would (R7).
        let e = sledge_bench::budget::check(&campaign)?;
        out(&format!(
            "{}: ok\n{}",
            path.display(),
            describe(&campaign, e.requires_virtual)
        ))?;
        Ok(0)
    }
}

/// The controller's kind and gains as a campaign file writes them.
pub fn gains(config: &ControllerConfig) -> String {
    let mut s = sledge_bench::model_cmd::config_kind(config).to_string();
    for (k, v) in sledge_bench::model_cmd::config_lines(config) {
        let _ = write!(s, ", {k} = {v}");
    }
    s
}

fn controller_line(c: &CampaignController) -> String {
    let mut line = format!("    {}: {}\n", c.name, gains(&c.config));
    if let Some(r) = c.stop_rule {
        let _ = writeln!(
            line,
            "      end of a fast move: approach {} mm/s, stop rule {} mm/s²",
            r.fast_approach_mm_s, r.fast_decel_mm_s2
        );
    }
    line
}

fn plural(n: u64, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// What `check` prints for a valid campaign: plain text, no Rust types.
/// `requires_virtual` from the budget's sample: the plans are never all
/// made (R7).
pub fn describe(c: &Campaign, requires_virtual: bool) -> String {
    let runs = c.run_count();
    let mut s = format!("campaign `{}`: {}\n", c.name, plural(runs, "run", "runs"));
    if let Some(d) = &c.description {
        let _ = writeln!(s, "  {d}");
    }
    let work = c.sequences.len() as u64 + c.slot_pairs.len() as u64 * c.modes.len() as u64;
    let plants = match &c.sweep {
        Some(sw) => sw.points(),
        None => c.variants.len().max(1) as u64,
    };
    let _ = writeln!(
        s,
        "  {} × {} × {} × {}",
        plural(c.controllers.len() as u64, "controller", "controllers"),
        plural(work, "sequence", "sequences"),
        plural(plants, "plant", "plants"),
        plural(u64::from(c.repetitions), "repetition", "repetitions"),
    );
    let _ = writeln!(s, "  controllers:");
    for ctl in &c.controllers {
        s += &controller_line(ctl);
    }
    if !c.sequences.is_empty() {
        let names: Vec<String> = c.sequences.iter().map(|q| q.name()).collect();
        let _ = writeln!(s, "  sequences: {}", names.join(", "));
    }
    if !c.slot_pairs.is_empty() {
        let pairs: Vec<String> = c
            .slot_pairs
            .iter()
            .map(|(a, b)| format!("{a} → {b}"))
            .collect();
        let modes: Vec<&str> = c.modes.iter().map(|m| mode_name(*m)).collect();
        let _ = writeln!(
            s,
            "  slot pairs: {}, each there and back in {} mode",
            pairs.join(", "),
            modes.join(" and ")
        );
    }
    if let Some(sw) = &c.sweep {
        let mut axes: Vec<String> = sw
            .grid
            .iter()
            .map(|(a, v)| format!("{} ({} values)", a.key(), v.len()))
            .collect();
        axes.extend(
            sw.random
                .iter()
                .map(|(a, _)| format!("{} (random)", a.key())),
        );
        let _ = writeln!(
            s,
            "  sweep: {} ({} sample(s) per grid point, seed {}): {}",
            plural(sw.points(), "plant point", "plant points"),
            sw.samples,
            sw.seed,
            axes.join(", ")
        );
    } else if !c.variants.is_empty() {
        let names: Vec<&str> = c.variants.iter().map(|v| v.name.as_str()).collect();
        let _ = writeln!(s, "  variants: {}", names.join(", "));
    }
    if !c.plant.overrides.is_empty() {
        let _ = writeln!(s, "  plant: {}", c.plant.overrides.to_text());
    }
    if let Some(v) = &c.validate {
        let _ = writeln!(
            s,
            "  validate: against {} (drift threshold {} %)",
            v.params.display(),
            v.threshold_pct
        );
    }
    if requires_virtual {
        s += "  needs the virtual device (plant settings or simulated glass)\n";
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_campaign_is_described_in_its_own_words() {
        let c = Campaign::parse(
            "name = \"t\"\nrepetitions = 2\nsequences = [\"fast-travel\"]\n\
             slot_pairs = [[1, 6]]\nmodes = [\"slow\", \"fast\"]\n\
             [[controller]]\npreset = \"pi-anti-windup\"\n",
            "t.toml",
        )
        .unwrap();
        let text = describe(&c, false);
        assert!(text.contains("campaign `t`: 6 runs"), "{text}");
        assert!(text.contains("pi-anti-windup, kp_uv_per_mm_s = "), "{text}");
        assert!(
            text.contains("1 → 6, each there and back in slow and fast mode"),
            "{text}"
        );
        // No Rust Debug output.
        assert!(
            !text.contains("PiAntiWindup {") && !text.contains("Some("),
            "{text}"
        );
    }
}
