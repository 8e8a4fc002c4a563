//! `cargo xtask setup` and `cargo xtask ci`: everything CI runs, in order,
//! each step timed, stopping at the first failure.

use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Debian 12 packages the build needs: Debian's rustc 1.96 with its library
/// source for `-Z build-std` on msp430, lld and llvm tools for the image,
/// mspdebug for the simulated CPU, libudev/pkg-config for serialport.
pub const DEBIAN_PACKAGES: &[&str] = &[
    "rustc-web",
    "cargo-web",
    "rust-web-src",
    // clippy for the firmware crate, which only Debian's toolchain builds.
    "rust-web-clippy",
    "lld-16",
    "llvm-22",
    "mspdebug",
    "libudev-dev",
    "pkg-config",
    // xmllint: the JUnit report is validated against Jenkins' junit-10.xsd.
    "libxml2-utils",
];

/// Debian's toolchain, called by absolute path: the rustup one earlier on
/// PATH has no library source for build-std.
const DEBIAN_CARGO: &str = "/usr/bin/cargo";
const DEBIAN_RUSTC: &str = "/usr/bin/rustc";

/// The workspace root (this crate lives in `<root>/xtask`).
pub fn workspace_root() -> PathBuf {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    manifest.parent().map(PathBuf::from).unwrap_or(manifest)
}

/// The cargo that runs us (rustup's toolchain cargo under `cargo xtask`).
fn cargo() -> Command {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.current_dir(workspace_root());
    cmd
}

/// Runs `cmd` with inherited stdio; an error names the command and status.
pub fn run_cmd(cmd: &mut Command) -> Result<()> {
    let shown = format!("{cmd:?}");
    println!("+ {shown}");
    let status = cmd
        .status()
        .with_context(|| format!("could not start {shown}"))?;
    if !status.success() {
        bail!("{shown} failed with {status}");
    }
    Ok(())
}

fn is_installed(pkg: &str) -> Result<bool> {
    let out = Command::new("dpkg-query")
        .args(["-W", "-f=${Status}", pkg])
        .stderr(Stdio::null())
        .output()
        .context("dpkg-query not found: `cargo xtask setup` needs Debian (12)")?;
    Ok(out.status.success() && String::from_utf8_lossy(&out.stdout) == "install ok installed")
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

fn missing_packages() -> Result<Vec<&'static str>> {
    let mut missing = Vec::new();
    for &pkg in DEBIAN_PACKAGES {
        if !is_installed(pkg)? {
            missing.push(pkg);
        }
    }
    Ok(missing)
}

/// Installs whatever of [`DEBIAN_PACKAGES`] is missing (a no-op when all are
/// present, so it is safe to run on every CI start), then the readers the
/// format tests use.
pub fn setup() -> Result<()> {
    debian_packages()?;
    test_readers()
}

/// The tools users open recordings with, which the tests read them with:
/// Foxglove's TypeScript MCAP reader (pinned in `tests/js/package-lock.json`,
/// installed with the machine's Node.js) and Python's `mcap` package.
fn test_readers() -> Result<()> {
    let js = workspace_root().join("tests").join("js");
    run_cmd(
        Command::new("npm")
            .args(["ci", "--no-audit", "--no-fund", "--loglevel=error"])
            .current_dir(&js),
    )
    .context("setup: npm (Node.js 20) is needed for the Foxglove reader tests")?;
    let req = workspace_root()
        .join("tests")
        .join("py")
        .join("requirements.txt");
    run_cmd(
        Command::new("python3")
            .args([
                "-m",
                "pip",
                "install",
                "-q",
                "--disable-pip-version-check",
                "-r",
            ])
            .arg(&req),
    )
    .context("setup: python3 with pip is needed for the Python reader tests")
}

fn debian_packages() -> Result<()> {
    let missing = missing_packages()?;
    if missing.is_empty() {
        println!(
            "setup: all {} Debian packages present ({})",
            DEBIAN_PACKAGES.len(),
            DEBIAN_PACKAGES.join(" ")
        );
        return Ok(());
    }
    if !is_root() {
        bail!(
            "setup: missing Debian packages: {0}\n\
             run `cargo xtask setup` as root, or: sudo apt-get install -y {0}",
            missing.join(" ")
        );
    }
    println!("setup: installing {}", missing.join(" "));
    run_cmd(
        Command::new("apt-get")
            .arg("update")
            .env("DEBIAN_FRONTEND", "noninteractive"),
    )?;
    run_cmd(
        Command::new("apt-get")
            .args(["install", "-y", "--no-install-recommends"])
            .args(&missing)
            .env("DEBIAN_FRONTEND", "noninteractive"),
    )?;
    let still = missing_packages()?;
    if !still.is_empty() {
        bail!("setup: still missing after apt-get: {}", still.join(" "));
    }
    Ok(())
}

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

type StepFn = fn() -> Result<()>;

/// CI steps in order; names are what `--skip` takes. The firmware step
/// comes before the tests: the emulator's tests run the images it builds.
const STEPS: &[(&str, StepFn)] = &[
    ("setup", setup),
    ("fmt", fmt),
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
                "clippy",
                "protocol-msp430",
                "firmware",
                "test",
                "fuzz"
            ]
        );
    }
}
