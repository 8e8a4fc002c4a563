//! `cargo xtask ci`: everything CI runs, in order, each step timed,
//! stopping at the first failure. The top of xtask: it runs the other
//! commands' steps.

use anyhow::{bail, Result};
use std::process::Command;
use std::time::{Duration, Instant};

use crate::setup::setup;
use crate::sh::{cargo, run_cmd, workspace_root, DEBIAN_CARGO, DEBIAN_RUSTC};

/// Builds `sledge-protocol` for the MCU with Debian's rustc and build-std,
/// in its own target dir so it never fights the host build's lock.
pub fn protocol_msp430() -> Result<()> {
    for tool in [DEBIAN_CARGO, DEBIAN_RUSTC] {
        if !std::path::Path::new(tool).exists() {
            bail!("{tool} not found: run `cargo xtask setup` (as root) first");
        }
    }
    let target_dir = workspace_root().join("target").join("msp430");
    let mut cmd = Command::new(DEBIAN_CARGO);
    cmd.current_dir(workspace_root())
        .env("RUSTC_BOOTSTRAP", "1")
        .env("RUSTC", DEBIAN_RUSTC)
        // The outer rustup-run cargo's choices must not leak into this one.
        .env_remove("RUSTUP_TOOLCHAIN")
        .env_remove("RUSTC_WRAPPER")
        .env_remove("RUSTFLAGS")
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        // The workspace's release profile is tuned for the sweeps' host
        // binaries (whole-program LTO); a library for the MCU gains nothing
        // from it but a slower `core`.
        .env("CARGO_PROFILE_RELEASE_LTO", "false")
        .env("CARGO_PROFILE_RELEASE_CODEGEN_UNITS", "16")
        .args([
            "build",
            "-p",
            "sledge-protocol",
            "--target",
            "msp430-none-elf",
            "-Z",
            "build-std=core",
            "--release",
            "--target-dir",
        ])
        .arg(&target_dir);
    run_cmd(&mut cmd)
}

fn fmt() -> Result<()> {
    run_cmd(cargo().args(["fmt", "--all", "--check"]))?;
    // The fuzz crates and the firmware crate are their own workspaces.
    for krate in ["protocol/fuzz", "host/bench/fuzz", "firmware/mcu"] {
        run_cmd(
            cargo()
                .args(["fmt", "--check", "--manifest-path"])
                .arg(format!("{krate}/Cargo.toml")),
        )?;
    }
    Ok(())
}

fn clippy() -> Result<()> {
    run_cmd(cargo().args([
        "clippy",
        "--workspace",
        "--all-targets",
        "--",
        "-D",
        "warnings",
    ]))?;
    crate::firmware::clippy()
}

fn test() -> Result<()> {
    run_cmd(cargo().args(["test", "--workspace"]))
}

fn firmware_ci() -> Result<()> {
    crate::firmware::run(&["ci".to_string()])
}

/// No import cycle between any crate's modules, no non-test file over
/// 1,000 lines (`cargo xtask layers`).
fn layers() -> Result<()> {
    crate::layers::run(&[])
}

type StepFn = fn() -> Result<()>;

/// CI steps in order; names are what `--skip` takes. The firmware step
/// comes before the tests: the emulator's tests run the images it builds.
const STEPS: &[(&str, StepFn)] = &[
    ("setup", setup),
    ("fmt", fmt),
    ("layers", layers),
    ("msrv", crate::msrv::run),
    ("clippy", clippy),
    ("protocol-msp430", protocol_msp430),
    ("firmware", firmware_ci),
    ("test", test),
    ("fuzz", crate::fuzz::ci),
];

fn secs(d: Duration) -> String {
    format!("{:.1} s", d.as_secs_f64())
}

/// Step names given with `--skip`, each checked against [`STEPS`].
fn parse_skips(args: &[String]) -> Result<Vec<&'static str>> {
    let mut skip = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--skip" => {
                let Some(name) = it.next() else {
                    bail!("--skip needs a step name");
                };
                let Some((known, _)) = STEPS.iter().find(|(n, _)| n == name) else {
                    bail!(
                        "unknown step `{name}`; steps: {}",
                        STEPS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(" ")
                    );
                };
                skip.push(*known);
            }
            other => bail!("ci: unknown argument `{other}` (only --skip STEP)"),
        }
    }
    Ok(skip)
}

/// `cargo xtask ci [--skip STEP]...`
pub fn run(args: &[String]) -> Result<()> {
    let skip = parse_skips(args)?;
    if !skip.contains(&"firmware") {
        // The firmware step builds the MSP430 images; the tests that run
        // them fail instead of skipping when they are missing.
        std::env::set_var("SLEDGE_REQUIRE_FIRMWARE", "1");
    }

    let start = Instant::now();
    let mut done: Vec<(&str, String)> = Vec::new();
    let total = STEPS.len();
    for (i, (name, step)) in STEPS.iter().enumerate() {
        if skip.contains(name) {
            println!("==> [{}/{total}] {name}: skipped", i + 1);
            done.push((name, "skipped".into()));
            continue;
        }
        println!("==> [{}/{total}] {name}", i + 1);
        let t = Instant::now();
        let result = step();
        let took = secs(t.elapsed());
        match result {
            Ok(()) => {
                println!("<== [{}/{total}] {name}: ok in {took}", i + 1);
                done.push((name, format!("ok {took}")));
            }
            Err(e) => {
                println!("<== [{}/{total}] {name}: FAILED after {took}", i + 1);
                done.push((name, format!("FAILED {took}")));
                summary(&done, start.elapsed());
                return Err(e.context(format!("ci step `{name}` failed")));
            }
        }
    }
    summary(&done, start.elapsed());
    Ok(())
}

fn summary(done: &[(&str, String)], total: Duration) {
    println!("ci summary:");
    for (name, what) in done {
        println!("  {name:<16} {what}");
    }
    println!("  {:<16} {}", "total", secs(total));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(a: &[&str]) -> Vec<String> {
        a.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn skips_are_parsed_and_checked() {
        assert_eq!(parse_skips(&[]).unwrap(), Vec::<&str>::new());
        assert_eq!(
            parse_skips(&args(&["--skip", "firmware", "--skip", "setup"])).unwrap(),
            vec!["firmware", "setup"]
        );
        assert!(parse_skips(&args(&["--skip"])).is_err());
        assert!(parse_skips(&args(&["--skip", "nope"])).is_err());
        assert!(parse_skips(&args(&["--fast"])).is_err());
    }

    #[test]
    fn steps_run_in_the_documented_order() {
        let names: Vec<&str> = STEPS.iter().map(|(n, _)| *n).collect();
        assert_eq!(
            names,
            [
                "setup",
                "fmt",
                "layers",
                "msrv",
                "clippy",
                "protocol-msp430",
                "firmware",
                "test",
                "fuzz"
            ]
        );
    }
}
