//! `sledge-bench ports`: the serial ports with their USB identities.

use anyhow::Result;
use sledge_link::ports::{self};

use crate::stdout::out;

/// List serial ports with their USB identities.
#[derive(clap::Args, Debug)]
pub struct PortsArgs {
    /// Print the list as JSON.
    #[arg(long)]
    pub json: bool,
}

impl PortsArgs {
    pub fn run(self) -> Result<i32> {
        let json = self.json;
        let list = ports::list()?;
        if json {
            out(&format!("{}\n", serde_json::to_string_pretty(&list)?))?;
        } else {
            out(&ports::render_table(&list))?;
        }
        Ok(0)
    }
}
