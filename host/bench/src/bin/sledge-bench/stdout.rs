//! Standard output that a reader may close (`sledge_bench::console`).

use anyhow::{Context, Result};

/// Writes to stdout; a reader that went away (`| head`, `| true`) ends
/// the output quietly instead of a panic. Returns whether it was written.
pub fn out(text: &str) -> Result<bool> {
    sledge_bench::console::out(text).context("writing to stdout")
}
