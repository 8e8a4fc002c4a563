//! `cargo xtask firmware`: the MSP430F149 image (build, Intel HEX, flash and
//! RAM use against the chip's budget), the simulator tests (`__mspabi_*`
//! helpers, processor-in-the-loop against the host build of `sledge-core`)
//! and the cycle budgets. The simulator side lives in the host crate
//! `host/fw-sim` (`fw-sim`), which needs `sledge-core` and the emulator and
//! so cannot be part of xtask (anyhow + std only).

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::sh::{cargo, output, run_quiet, workspace_root, DEBIAN_CARGO, DEBIAN_RUSTC};

const USAGE: &str = "\
usage: cargo xtask firmware [command]

commands:
  build (default)   build the images, write the Intel HEX, print flash/RAM use
                    (fails above the chip, or above 48 KB of flash for the
                    production image)
  helpers           run the __mspabi_* helper vectors on the simulated CPU
  pil               processor-in-the-loop: MSP430 core vs host core, bit for bit
  cycles            cycles of the control steps, telemetry encoding and tick
                    ISR on mspdebug's simulator (static worst case, the
                    cross-check), then `budgets`
  budgets           the image on the emulated board for a scripted campaign:
                    worst interrupt cycles, interrupts-off window, UART
                    overruns, stack and RAM against their budgets (fails
                    when one is exceeded: tick <= 2,560 cycles, RAM <= 1,536 B)
  ci                build + budgets + helpers + pil + cycles + emulated
                    budgets (fails on any miss)
  clippy            lint the firmware crate (all images) with Debian's clippy
                    for msp430, warnings are errors (CI's clippy step runs it)
  flash [DRIVER]    program the board with mspdebug over JTAG (-j; default
                    driver: uif; rf2500 is Spy-Bi-Wire only and refused);
                    `sledge-bench flash` also checks the board's build id
";

/// Called directly: `cargo clippy` would find rustup's `cargo-clippy` in
/// `~/.cargo/bin` first.
const DEBIAN_CARGO_CLIPPY: &str = "/usr/bin/cargo-clippy";
/// Tools the build and the simulator tests call, by the path or name used.
const TOOLS: &[&str] = &[
    DEBIAN_CARGO,
    DEBIAN_RUSTC,
    "/usr/lib/rustlib/src/rust/library/core/Cargo.toml",
    "/usr/bin/ld.lld-16",
    "/usr/bin/llvm-objcopy-22",
    "/usr/bin/llvm-size-22",
    "/usr/bin/llvm-nm-22",
    "/usr/bin/llvm-objdump-22",
    "/usr/bin/mspdebug",
    DEBIAN_CARGO_CLIPPY,
    "/usr/bin/clippy-driver",
];

/// F149 main flash 0x1100..0xFFDF (the vectors 0xFFE0..0xFFFF are separate).
pub const FLASH_BYTES: u64 = 0xEEE0;
/// The production image's flash budget (issue 22): 48 KB of the chip's
/// 59.7 KB, so the firmware keeps room to grow and for a bootloader.
pub const PRODUCTION_FLASH_BUDGET_BYTES: u64 = 48 * 1_024;
/// The image the budget applies to (the test images carry test code).
const PRODUCTION_IMAGE: &str = "sledge-firmware";
/// F149 RAM 0x0200..0x09FF.
pub const RAM_BYTES: u64 = 0x0800;
/// Images in `firmware/mcu/src/bin`.
const IMAGES: &[&str] = &["sledge-firmware", "pil", "mspabi-test"];

pub fn run(args: &[String]) -> Result<()> {
    let cmd = args.first().map(String::as_str).unwrap_or("build");
    match cmd {
        "build" => build().map(|_| ()),
        "helpers" => {
            let dir = build()?;
            fw_sim(&["helpers"], &dir)
        }
        "pil" => {
            let dir = build()?;
            fw_sim(&["pil"], &dir)
        }
        "cycles" => {
            let dir = build()?;
            // mspdebug's static figures as the cross-check, then the
            // emulator's measured ones, which fail the command.
            fw_sim(&["cycles"], &dir)?;
            emulated_budgets(&dir)
        }
        "budgets" => {
            let dir = build()?;
            emulated_budgets(&dir)
        }
        "ci" => {
            let dir = build()?;
            check_budgets(&dir)?;
            fw_sim(&["ci"], &dir)?;
            emulated_budgets(&dir)
        }
        "clippy" => clippy(),
        "flash" => {
            let driver = args.get(1).map(String::as_str).unwrap_or("uif");
            let dir = build()?;
            flash(&dir, driver)
        }
        "help" | "-h" | "--help" => {
            print!("{USAGE}");
            Ok(())
        }
        other => {
            eprint!("{USAGE}");
            bail!("unknown firmware command `{other}`")
        }
    }
}

fn mcu_dir() -> PathBuf {
    workspace_root().join("firmware").join("mcu")
}

/// Installs the Debian packages if a tool is missing (as root), otherwise
/// says what to run.
fn ensure_tools() -> Result<()> {
    let missing: Vec<&str> = TOOLS
        .iter()
        .copied()
        .filter(|t| !Path::new(t).exists())
        .collect();
    if missing.is_empty() {
        return Ok(());
    }
    println!(
        "firmware: missing {}; running `cargo xtask setup`",
        missing.join(", ")
    );
    crate::setup::setup().context(
        "install the MSP430 toolchain: apt-get update && apt-get install -y \
         rustc-web cargo-web rust-web-src rust-web-clippy lld-16 llvm-22 mspdebug",
    )?;
    for t in TOOLS {
        if !Path::new(t).exists() {
            bail!("{t} still missing after setup");
        }
    }
    Ok(())
}

/// `cargo clippy --all-targets -D warnings` on the firmware crate with
/// Debian's toolchain (a check build: no codegen, in the images' target
/// dir). PATH is narrowed to the system's so that `cargo-clippy` runs
/// Debian's cargo, not the rustup shim.
pub fn clippy() -> Result<()> {
    ensure_tools()?;
    let mcu = mcu_dir();
    println!("firmware: clippy (Debian toolchain, msp430-none-elf)");
    run_quiet(
        Command::new(DEBIAN_CARGO_CLIPPY)
            .current_dir(&mcu)
            .args(["clippy", "--all-targets", "--target-dir"])
            .arg(mcu.join("target"))
            .args(["--", "-D", "warnings"])
            .env("RUSTC_BOOTSTRAP", "1")
            .env("RUSTC", DEBIAN_RUSTC)
            .env("CARGO", DEBIAN_CARGO)
            .env("PATH", "/usr/bin:/bin")
            .env_remove("RUSTUP_TOOLCHAIN")
            .env_remove("RUSTC_WRAPPER")
            .env_remove("RUSTC_WORKSPACE_WRAPPER")
            .env_remove("RUSTFLAGS")
            .env_remove("CARGO_ENCODED_RUSTFLAGS")
            .env_remove("CARGO_TARGET_DIR")
            .env_remove("CARGO_BUILD_TARGET"),
    )
}

/// Builds every image with Debian's toolchain in `firmware/mcu/target`,
/// writes `sledge-firmware.hex`, prints the memory use; returns the ELF dir.
fn build() -> Result<PathBuf> {
    ensure_tools()?;
    let mcu = mcu_dir();
    let target_dir = mcu.join("target");
    println!("firmware: building MSP430F149 images (Debian rustc, build-std)");
    run_quiet(
        Command::new(DEBIAN_CARGO)
            .current_dir(&mcu)
            .args(["build", "--release", "--target-dir"])
            .arg(&target_dir)
            .env("RUSTC_BOOTSTRAP", "1")
            .env("RUSTC", DEBIAN_RUSTC)
            .env_remove("RUSTUP_TOOLCHAIN")
            .env_remove("RUSTC_WRAPPER")
            .env_remove("RUSTFLAGS")
            .env_remove("CARGO_ENCODED_RUSTFLAGS")
            .env_remove("CARGO_TARGET_DIR")
            .env_remove("CARGO_BUILD_TARGET"),
    )?;
    let dir = target_dir.join("msp430-none-elf").join("release");
    let elf = dir.join("sledge-firmware");
    let hex = dir.join("sledge-firmware.hex");
    run_quiet(
        Command::new("llvm-objcopy-22")
            .args(["-O", "ihex"])
            .arg(&elf)
            .arg(&hex),
    )?;
    println!("firmware: ELF {}", elf.display());
    println!("firmware: HEX {}", hex.display());
    for image in IMAGES {
        let use_ = memory_use(&dir.join(image))?;
        println!(
            "firmware: {image:<16} flash {:>6} B of {} ({:>4.1} %)   RAM static {:>5} B of {} ({:>4.1} %), {} B left for the stack",
            use_.flash,
            FLASH_BYTES,
            100.0 * use_.flash as f64 / FLASH_BYTES as f64,
            use_.ram,
            RAM_BYTES,
            100.0 * use_.ram as f64 / RAM_BYTES as f64,
            RAM_BYTES.saturating_sub(use_.ram),
        );
    }
    let helpers = referenced_helpers(&elf)?;
    println!("firmware: __mspabi helpers linked: {}", helpers.join(" "));
    Ok(dir)
}

struct MemoryUse {
    /// .text + .rodata + .data initialisers (vectors excluded).
    flash: u64,
    /// .data + .bss + .noinit.
    ram: u64,
}

fn memory_use(elf: &Path) -> Result<MemoryUse> {
    let text = output(Command::new("llvm-size-22").arg("-A").arg(elf))?;
    let mut flash = 0;
    let mut ram = 0;
    for line in text.lines() {
        let mut f = line.split_whitespace();
        let (Some(name), Some(size)) = (f.next(), f.next()) else {
            continue;
        };
        let Ok(size) = size.parse::<u64>() else {
            continue;
        };
        match name {
            ".text" | ".rodata" => flash += size,
            ".data" => {
                flash += size;
                ram += size
            }
            ".bss" | ".noinit" => ram += size,
            _ => {}
        }
    }
    if flash == 0 {
        bail!("{}: no .text section found", elf.display());
    }
    Ok(MemoryUse { flash, ram })
}

fn referenced_helpers(elf: &Path) -> Result<Vec<String>> {
    let text = output(Command::new("llvm-nm-22").arg(elf))?;
    let mut names: Vec<String> = text
        .lines()
        .filter_map(|l| l.split_whitespace().nth(2))
        .filter(|n| n.starts_with("__mspabi_"))
        .map(str::to_string)
        .collect();
    names.sort();
    names.dedup();
    Ok(names)
}

/// Fails when an image does not fit. The stack check (static RAM + the
/// deepest stack measured in the simulator) is `fw-sim`'s.
fn check_budgets(dir: &Path) -> Result<()> {
    for image in IMAGES {
        let use_ = memory_use(&dir.join(image))?;
        if use_.flash > FLASH_BYTES {
            bail!("{image}: flash {} B exceeds {FLASH_BYTES} B", use_.flash);
        }
        if *image == PRODUCTION_IMAGE && use_.flash > PRODUCTION_FLASH_BUDGET_BYTES {
            bail!(
                "{image}: flash {} B exceeds the budget of {PRODUCTION_FLASH_BUDGET_BYTES} B",
                use_.flash
            );
        }
        if use_.ram > RAM_BYTES {
            bail!("{image}: static RAM {} B exceeds {RAM_BYTES} B", use_.ram);
        }
    }
    println!(
        "firmware: flash and static RAM within the F149's budget, \
         {PRODUCTION_IMAGE} within {PRODUCTION_FLASH_BUDGET_BYTES} B of flash"
    );
    Ok(())
}

/// Runs the image tests' host side (`host/fw-sim`, on the root workspace)
/// with the cargo that runs xtask. Dev profile, like the tests: the
/// emulator and the plant are optimised in it (root Cargo.toml), and the
/// build is shared with the test step.
fn fw_sim(args: &[&str], elf_dir: &Path) -> Result<()> {
    run_quiet(
        cargo()
            .args(["run", "--quiet", "-p", "sledge-fw-sim", "--"])
            .args(args)
            .arg(elf_dir),
    )
}

/// The production image in the emulator (`host/msp430-emu`) with the
/// plant, for a scripted campaign: the budgets measured on the image
/// itself (`host/virtual/examples/board_budgets.rs`). Debug profile: the
/// emulator and the plant are optimised in it anyway, and the test step
/// reuses the build.
fn emulated_budgets(elf_dir: &Path) -> Result<()> {
    println!("firmware: budgets measured by the emulator");
    run_quiet(
        cargo()
            .args([
                "run",
                "--quiet",
                "-p",
                "sledge-virtual",
                "--example",
                "board_budgets",
                "--",
            ])
            .arg(elf_dir.join("sledge-firmware")),
    )
}

fn flash(dir: &Path, driver: &str) -> Result<()> {
    // The F149 speaks 4-wire JTAG only; mspdebug's FET drivers default to
    // Spy-Bi-Wire unless given -j (mspdebug ui/main.c, fet_core.c).
    if driver == "rf2500" {
        bail!(
            "rf2500 (eZ430, LaunchPad) is Spy-Bi-Wire only and cannot program the \
             MSP430F149 (JTAG only): use uif, olimex, olimex-iso, olimex-iso-mk2 or tilib"
        );
    }
    let hex = dir.join("sledge-firmware.hex");
    println!(
        "firmware: programming {} with mspdebug -j {driver}",
        hex.display()
    );
    run_quiet(
        Command::new("mspdebug")
            .arg("-j")
            .arg(driver)
            .arg(format!("prog {}", hex.display()))
            .arg(format!("verify {}", hex.display())),
    )
}
