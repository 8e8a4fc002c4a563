//! `cargo xtask setup`: the Debian packages the build needs and the
//! readers the format tests use. Below ci and firmware, which both call it.

use anyhow::{bail, Context, Result};
use std::process::{Command, Stdio};

use crate::sh::{run_cmd, workspace_root};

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
