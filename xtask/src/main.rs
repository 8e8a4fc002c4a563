//! `cargo xtask`: the project's automation, so CI and developers run the
//! same commands (`.ci/run` is just `cargo xtask ci`).
#![forbid(unsafe_code)]

mod ci;
mod firmware;
mod fuzz;
mod layers;
mod msrv;
mod setup;
mod sh;

use anyhow::{bail, Result};
use std::process::ExitCode;

const USAGE: &str = "\
usage: cargo xtask <command> [args]

commands:
  setup                 install the Debian packages the build needs (as root)
  ci [--skip STEP]...   setup, fmt, layers, msrv, clippy, protocol MSP430 check, firmware ci, tests, fuzz
  protocol-msp430       build sledge-protocol for msp430-none-elf (Debian toolchain)
  fuzz [SECS] [TARGET]  libFuzzer on the protocol and bench targets, SECS each (default 30; stable)
  firmware ARGS...      MSP430 image, sizes, cycle budgets, PIL (see `firmware help`)
  layers [--allow CRATE]...  import cycles and files over 1,000 lines (see `layers help`)
  msrv                  every member declares the rust-version, no locked dependency needs newer
";

/// Prints the error chain without anyhow's backtrace (CI sets
/// `RUST_BACKTRACE=1`, which would bury the message).
fn main() -> ExitCode {
    match dispatch() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn dispatch() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some((cmd, rest)) = args.split_first() else {
        eprint!("{USAGE}");
        bail!("no command given");
    };
    match cmd.as_str() {
        "setup" => setup::setup(),
        "ci" => ci::run(rest),
        "protocol-msp430" => ci::protocol_msp430(),
        "fuzz" => fuzz::run(rest),
        "firmware" => firmware::run(rest),
        "layers" => layers::run(rest),
        "msrv" => msrv::run(),
        "help" | "-h" | "--help" => {
            print!("{USAGE}");
            Ok(())
        }
        other => {
            eprint!("{USAGE}");
            bail!("unknown command `{other}`")
        }
    }
}
