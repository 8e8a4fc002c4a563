//! Finding the images `cargo xtask firmware` builds.

#![allow(dead_code)]

use std::path::PathBuf;

/// The directory with the MSP430 images: `SLEDGE_FIRMWARE_DIR`, else the
/// one `cargo xtask firmware` writes. `None` (the test is skipped, and says
/// so) when the images were not built, unless `SLEDGE_REQUIRE_FIRMWARE` is
/// set: CI builds the images first and sets it, so there a missing image
/// fails the test.
pub fn images_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("SLEDGE_FIRMWARE_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR"))
                .join("../../firmware/mcu/target/msp430-none-elf/release")
        });
    if dir.join("sledge-firmware").exists() {
        return Some(dir);
    }
    if std::env::var_os("SLEDGE_REQUIRE_FIRMWARE").is_some() {
        panic!(
            "no MSP430 images in {} (run `cargo xtask firmware` first)",
            dir.display()
        );
    }
    eprintln!(
        "SKIPPED: no MSP430 images in {} (run `cargo xtask firmware`)",
        dir.display()
    );
    None
}

pub fn have_mspdebug() -> bool {
    let ok = std::process::Command::new("mspdebug")
        .arg("--version")
        .output()
        .is_ok();
    if !ok {
        if std::env::var_os("SLEDGE_REQUIRE_FIRMWARE").is_some() {
            panic!("mspdebug not found (cargo xtask setup)");
        }
        eprintln!("SKIPPED: mspdebug not installed (cargo xtask setup)");
    }
    ok
}
