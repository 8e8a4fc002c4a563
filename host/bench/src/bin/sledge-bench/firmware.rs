//! Where the emulated board's MSP430 image is found (`--board` without a
//! path), in order: `SLEDGE_FIRMWARE`; the build output of the workspace
//! the current directory is in (`cargo xtask firmware` builds it there);
//! `sledge-firmware` next to the binary (an installed bench). Nothing is
//! baked in at compile time: an installed binary does not point into the
//! tree it was built in.

use std::path::{Path, PathBuf};

/// The environment variable naming the image.
pub const FIRMWARE_ENV: &str = "SLEDGE_FIRMWARE";

/// The image's path under a workspace root.
pub const WORKSPACE_IMAGE: &str = "firmware/mcu/target/msp430-none-elf/release/sledge-firmware";

/// The image's file name next to the binary.
pub const IMAGE_NAME: &str = "sledge-firmware";

/// No image where one was looked for.
#[derive(Debug, thiserror::Error)]
#[error(
    "no MSP430 image for --board; looked for {}\n(build it with `cargo xtask firmware`, or give --board ELF or {FIRMWARE_ENV}=ELF)",
    tried.iter().map(|t| format!("\n  {t}")).collect::<String>()
)]
pub struct NoImage {
    pub tried: Vec<String>,
}

/// Where to look, in order, with what each place is.
pub fn candidates(
    env: Option<PathBuf>,
    cwd: Option<&Path>,
    exe: Option<&Path>,
) -> Vec<(PathBuf, String)> {
    let mut c = Vec::new();
    if let Some(p) = env {
        let why = format!("{} ({FIRMWARE_ENV})", p.display());
        c.push((p, why));
    }
    if let Some(cwd) = cwd {
        // The current directory or any folder above it that is the
        // workspace (its firmware crate is there).
        for dir in cwd.ancestors() {
            if dir.join("firmware/mcu/Cargo.toml").is_file() {
                let p = dir.join(WORKSPACE_IMAGE);
                let why = format!("{} (the workspace's build output)", p.display());
                c.push((p, why));
                break;
            }
        }
        if !c.iter().any(|(_, w)| w.contains("workspace")) {
            let p = cwd.join(WORKSPACE_IMAGE);
            let why = format!("{} (no workspace above the current directory)", p.display());
            c.push((p, why));
        }
    }
    if let Some(dir) = exe.and_then(Path::parent) {
        let p = dir.join(IMAGE_NAME);
        let why = format!("{} (next to the binary)", p.display());
        c.push((p, why));
    }
    c
}

/// The first candidate that exists, or every place tried.
pub fn find(candidates: Vec<(PathBuf, String)>) -> Result<PathBuf, NoImage> {
    let mut tried = Vec::new();
    for (p, why) in candidates {
        if p.is_file() {
            return Ok(p);
        }
        tried.push(why);
    }
    Err(NoImage { tried })
}

/// `--board`'s image: the path given, else the first of [`candidates`].
/// `SLEDGE_FIRMWARE` set to a file that is not there is an error of its
/// own (not a silent fall back to another image).
pub fn resolve(board: Option<Option<PathBuf>>) -> Result<Option<Option<PathBuf>>, NoImage> {
    let Some(given) = board else { return Ok(None) };
    if let Some(p) = given {
        return Ok(Some(Some(p)));
    }
    let env = std::env::var_os(FIRMWARE_ENV)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from);
    if let Some(p) = &env {
        if !p.is_file() {
            return Err(NoImage {
                tried: vec![format!("{} ({FIRMWARE_ENV}: no such file)", p.display())],
            });
        }
    }
    let cwd = std::env::current_dir().ok();
    let exe = std::env::current_exe().ok();
    find(candidates(env, cwd.as_deref(), exe.as_deref())).map(|p| Some(Some(p)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_image_is_looked_for_in_order_and_every_place_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let ws = dir.path().join("ws");
        let sub = ws.join("campaigns");
        std::fs::create_dir_all(ws.join("firmware/mcu")).unwrap();
        std::fs::create_dir_all(&sub).unwrap();
        std::fs::write(ws.join("firmware/mcu/Cargo.toml"), "").unwrap();
        let bin_dir = dir.path().join("bin");
        std::fs::create_dir_all(&bin_dir).unwrap();
        let exe = bin_dir.join("sledge-bench");
        // Nothing built: every place in the error, in order.
        let Err(e) = find(candidates(None, Some(&sub), Some(&exe))) else {
            panic!("found an image that is not there")
        };
        let text = e.to_string();
        let ws_at = text.find("the workspace's build output").unwrap();
        let exe_at = text.find("next to the binary").unwrap();
        assert!(ws_at < exe_at, "{text}");
        assert!(text.contains("cargo xtask firmware"), "{text}");
        // Next to the binary, then the workspace's output before it.
        std::fs::write(bin_dir.join(IMAGE_NAME), "elf").unwrap();
        let found = find(candidates(None, Some(&sub), Some(&exe))).unwrap();
        assert_eq!(found, bin_dir.join(IMAGE_NAME));
        let built = ws.join(WORKSPACE_IMAGE);
        std::fs::create_dir_all(built.parent().unwrap()).unwrap();
        std::fs::write(&built, "elf").unwrap();
        assert_eq!(
            find(candidates(None, Some(&sub), Some(&exe))).unwrap(),
            built
        );
        // The environment first.
        let env = dir.path().join("mine.elf");
        std::fs::write(&env, "elf").unwrap();
        let got = find(candidates(Some(env.clone()), Some(&sub), Some(&exe))).unwrap();
        assert_eq!(got, env);
    }
}
