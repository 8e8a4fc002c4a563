//! `sledge-bench check`: a campaign file read and expanded, nothing run.

use std::path::PathBuf;

use anyhow::Result;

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
        let campaign = sledge_judge::campaign::Campaign::load(path)?;
        // Over the memory budget: refused like `run` and `sweep` would (R7).
        let e = sledge_bench::budget::check(&campaign)?;
        out(&format!(
            "{}: ok, {}",
            path.display(),
            summary(&campaign, &e)
        ))?;
        Ok(0)
    }
}

/// The campaign's summary from its counts and a sample of its plans: the
/// plans are never all made (`Campaign::summary` expands them, R7).
fn summary(c: &sledge_judge::campaign::Campaign, e: &sledge_bench::budget::Estimate) -> String {
    let mut out = format!(
        "campaign `{}`: {} runs ({} controller(s) × {} sequence(s) + {} slot pair(s) × {} mode(s), × {} repetition(s))\n",
        c.name,
        e.runs,
        c.controllers.len(),
        c.sequences.len(),
        c.slot_pairs.len(),
        c.modes.len(),
        c.repetitions
    );
    for ctl in &c.controllers {
        out += &format!("  controller {}: {:?}\n", ctl.name, ctl.config);
        if let Some(r) = ctl.stop_rule {
            out += &format!(
                "    end of a fast move: approach {} mm/s, stop rule {} mm/s²\n",
                r.fast_approach_mm_s, r.fast_decel_mm_s2
            );
        }
    }
    if c.modes.is_empty() {
        out += "  modes: (built-in sequences only)\n";
    } else {
        let modes: Vec<&str> = c
            .modes
            .iter()
            .map(|m| sledge_judge::plan::mode_name(*m))
            .collect();
        out += &format!("  modes: {}\n", modes.join(", "));
    }
    if e.requires_virtual {
        out += "  needs the virtual device (plant settings or simulated glass)\n";
    }
    out
}
