//! `sledge-bench ports`: the serial ports with their USB identities and
//! `/dev/serial/by-id` names; `--probe` says which answers as a sledge board.

use anyhow::Result;
use sledge_link::ports::{self, PortSpec};
use sledge_link::DEFAULT_BAUD;

use crate::stdout::out;

/// List serial ports with their USB identities.
#[derive(clap::Args, Debug)]
pub struct PortsArgs {
    /// Print the list as JSON.
    #[arg(long)]
    pub json: bool,
    /// Open each port and say whether a sledge board answers (and, if
    /// not, why: silent, text, another baud rate, garbage). Exit 0 when
    /// one does, 1 when none does.
    #[arg(long)]
    pub probe: bool,
    /// Probe these ports (paths or tcp://HOST:PORT) instead of the listed ones.
    #[arg(long, requires = "probe")]
    pub port: Vec<String>,
    /// Baud rate for `--probe` (other usual rates are tried when the
    /// bytes look like another one).
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    pub baud: u32,
}

impl PortsArgs {
    pub async fn run(self) -> Result<i32> {
        let PortsArgs {
            json,
            probe,
            port,
            baud,
        } = self;
        if probe {
            let specs: Vec<PortSpec> = if port.is_empty() {
                ports::list()?
                    .into_iter()
                    .map(|p| PortSpec::Path(p.path))
                    .collect()
            } else {
                port.iter()
                    .map(|p| PortSpec::parse(p))
                    .collect::<Result<_, _>>()?
            };
            let mut found = Vec::new();
            for s in &specs {
                found.push(sledge_bench::probe::probe(s, baud).await);
            }
            if json {
                out(&format!("{}\n", serde_json::to_string_pretty(&found)?))?;
            } else if found.is_empty() {
                out("no serial ports found\n")?;
            } else {
                for p in &found {
                    out(&format!("{}\n", p.line()))?;
                }
            }
            return Ok(if found.iter().any(|p| p.device.is_some()) {
                0
            } else {
                1
            });
        }
        let list = ports::list()?;
        if json {
            out(&format!("{}\n", serde_json::to_string_pretty(&list)?))?;
        } else {
            out(&ports::render_table(&list))?;
        }
        Ok(0)
    }
}
