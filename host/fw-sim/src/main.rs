//! `fw-sim`: the MSP430 image's tests on mspdebug's simulated CPU, run by
//! `cargo xtask firmware helpers|pil|cycles|ci`.
#![forbid(unsafe_code)]

mod cycles;
mod helpers;
mod pil;
mod sim;
mod stack;

use anyhow::{bail, Result};
use sledge_pil_layout as layout;
use std::path::PathBuf;

fn main() -> std::process::ExitCode {
    match dispatch() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn dispatch() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(cmd), Some(dir)) = (args.first(), args.get(1)) else {
        bail!("usage: fw-sim helpers|pil|pil-emu|cycles|ci ELF_DIR");
    };
    let dir = PathBuf::from(dir);
    match cmd.as_str() {
        "helpers" => helpers::run(&dir).map(|_| ()),
        "cycles" => cycles::run(&dir),
        "stack" => {
            let (worst, detail) = stack::production_worst(&dir.join("sledge-firmware"))?;
            println!("stack: worst case {worst} B: {detail}");
            Ok(())
        }
        // On the emulator (the test), then on mspdebug (the cross-check).
        "pil" => {
            let (periods, _) = pil::compare(&dir, pil::Sim::Emulator)?;
            pil::compare_with(&dir, pil::Sim::Mspdebug, periods).map(|_| ())
        }
        "pil-emu" => pil::compare(&dir, pil::Sim::Emulator).map(|_| ()),
        // helpers and the PIL comparison run inside `cycles`.
        "ci" => cycles::run(&dir),
        other => bail!("unknown command `{other}`"),
    }
}
