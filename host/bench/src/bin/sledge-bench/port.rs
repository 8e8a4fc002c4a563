//! Where the board is: `--port`, `--device`, `--baud`; `SLEDGE_PORT` and
//! `SLEDGE_DEVICE` when the command line names neither.

use anyhow::{bail, Result};
use clap::parser::ValueSource;
use sledge_link::ports::{self, PortSpec};
use sledge_link::DEFAULT_BAUD;

#[derive(clap::Args, Debug, Clone)]
pub struct PortArgs {
    /// Serial device path (e.g. /dev/ttyUSB0, or a /dev/serial/by-id name),
    /// or tcp://HOST:PORT for a port exported as raw TCP (ser2net, labgrid's
    /// NetworkSerialPort).
    #[arg(long, env = "SLEDGE_PORT")]
    pub port: Option<String>,
    /// USB identity VID:PID[:SERIAL] (hex), as `sledge-bench ports` shows.
    #[arg(long, env = "SLEDGE_DEVICE")]
    pub device: Option<ports::UsbId>,
    /// UART baud rate (the firmware's is 115200 8N1).
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    pub baud: u32,
    /// Which of `port` and `device` came from the environment.
    #[arg(skip)]
    pub from_env: (bool, bool),
}

impl PortArgs {
    /// Notes where `--port` and `--device` came from; both on the command
    /// line is a usage error (as clap's conflict was), the command line
    /// wins over the environment.
    pub fn sources_from(&mut self, m: &clap::ArgMatches) -> Result<(), clap::Error> {
        let env = |id: &str| matches!(m.value_source(id), Some(ValueSource::EnvVariable));
        self.from_env = (env("port"), env("device"));
        if self.port.is_some() && self.device.is_some() && self.from_env == (false, false) {
            return Err(clap::Error::raw(
                clap::error::ErrorKind::ArgumentConflict,
                "--port and --device name the board twice: give one\n",
            ));
        }
        Ok(())
    }

    /// The environment's port or device set aside (`--board` runs the
    /// emulated board, not the board `SLEDGE_PORT` names).
    pub fn without_env(mut self) -> Self {
        if self.from_env.0 {
            self.port = None;
        }
        if self.from_env.1 {
            self.device = None;
        }
        self.from_env = (false, false);
        self
    }

    pub fn spec(&self) -> Result<Option<PortSpec>> {
        Ok(match (&self.port, &self.device, self.from_env) {
            (Some(p), None, _) => Some(PortSpec::parse(p)?),
            (None, Some(d), _) => Some(PortSpec::Usb(d.clone())),
            (None, None, _) => None,
            // The command line's over the environment's.
            (Some(p), Some(_), (false, true)) => Some(PortSpec::parse(p)?),
            (Some(_), Some(d), (true, false)) => Some(PortSpec::Usb(d.clone())),
            (Some(_), Some(_), (true, true)) => {
                bail!("SLEDGE_PORT and SLEDGE_DEVICE are both set: unset one (or give --port or --device)")
            }
            (Some(_), Some(_), (false, false)) => bail!("--port and --device: give one"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{Args, Command, FromArgMatches};

    fn parse(args: &[&str]) -> Result<PortArgs, clap::Error> {
        let m = PortArgs::augment_args(Command::new("t")).try_get_matches_from(args)?;
        let mut p = PortArgs::from_arg_matches(&m)?;
        p.sources_from(&m)?;
        Ok(p)
    }

    #[test]
    fn the_command_line_names_one_board() {
        assert!(parse(&["t", "--port", "/dev/a", "--device", "0403:6001"]).is_err());
        let p = parse(&["t", "--device", "0403:6001"]).unwrap();
        assert!(matches!(p.spec().unwrap(), Some(PortSpec::Usb(_))));
        let mut p = parse(&["t", "--port", "/dev/a"]).unwrap();
        // As if `--device` came from SLEDGE_DEVICE: the command line wins.
        p.device = "0403:6001".parse().ok();
        p.from_env = (false, true);
        assert!(matches!(p.spec().unwrap(), Some(PortSpec::Path(_))));
        p.from_env = (true, true);
        assert!(p.spec().is_err());
        assert!(p.without_env().spec().unwrap().is_none());
    }
}
