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
        out(&format!("{}: ok, {}", path.display(), campaign.summary()))?;
        Ok(0)
    }
}
