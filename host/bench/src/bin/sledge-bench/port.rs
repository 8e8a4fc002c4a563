//! Where the board is: `--port`, `--device`, `--baud`.

use anyhow::Result;
use sledge_link::ports::{self, PortSpec};
use sledge_link::DEFAULT_BAUD;

#[derive(clap::Args, Debug, Clone)]
pub struct PortArgs {
    /// Serial device path (e.g. /dev/ttyUSB0, or a /dev/serial/by-id name),
    /// or tcp://HOST:PORT for a port exported as raw TCP (ser2net, labgrid's
    /// NetworkSerialPort).
    #[arg(long, conflicts_with = "device")]
    pub port: Option<String>,
    /// USB identity VID:PID[:SERIAL] (hex), as `sledge-bench ports` shows.
    #[arg(long)]
    pub device: Option<ports::UsbId>,
    /// UART baud rate (the firmware's is 115200 8N1).
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    pub baud: u32,
}

impl PortArgs {
    pub fn spec(&self) -> Result<Option<PortSpec>> {
        Ok(match (&self.port, &self.device) {
            (Some(p), _) => Some(PortSpec::parse(p)?),
            (None, Some(d)) => Some(PortSpec::Usb(d.clone())),
            (None, None) => None,
        })
    }
}
