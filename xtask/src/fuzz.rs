//! `cargo xtask fuzz [SECONDS] [TARGET]...`: coverage-guided fuzzing with
//! libFuzzer on the stable toolchain, for a bounded time per target.
//!
//! cargo-fuzz needs nightly (for its sanitizer flags), which this machine
//! cannot fetch. The coverage instrumentation libFuzzer feeds on
//! (`-Cpasses=sancov-module` and the `sanitizer-coverage-*` LLVM options) is
//! stable, so we build the `cargo fuzz`-layout crates directly with those
//! flags (what `cargo fuzz build --sanitizer none` passes) and run the
//! binaries with libFuzzer's own options. Building for an explicit `--target`
//! keeps the flags off build scripts and proc-macros, as cargo-fuzz does.
//!
//! Each target starts from its seed corpus kept in the repository
//! (`<crate>/fuzz/seeds/<target>/`, plus the example campaigns for
//! `campaign`); what libFuzzer finds new goes to `target/fuzz/corpus/`, a
//! crash to `target/fuzz/artifacts/<target>/` and fails the command.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use crate::sh::{cargo, run_cmd, workspace_root};

/// The fuzz crates (`cargo fuzz` layout, each its own workspace) and their
/// targets.
const CRATES: &[(&str, &[&str])] = &[
    ("protocol/fuzz", &["decode", "codec"]),
    ("host/bench/fuzz", &["request", "campaign", "evaluate"]),
];

/// Seconds per target in `cargo xtask ci`.
pub const CI_SECONDS: u32 = 20;

/// What `cargo fuzz build --sanitizer none` gives rustc, plus debug
/// assertions and overflow checks so arithmetic bugs crash.
const RUSTFLAGS: &str = "-Cpasses=sancov-module \
    -Cllvm-args=-sanitizer-coverage-level=4 \
    -Cllvm-args=-sanitizer-coverage-inline-8bit-counters \
    -Cllvm-args=-sanitizer-coverage-pc-table \
    -Cllvm-args=-sanitizer-coverage-trace-compares \
    --cfg fuzzing -Cdebug-assertions -Coverflow-checks";

fn host_triple() -> Result<String> {
    let out = Command::new("rustc")
        .arg("-vV")
        .output()
        .context("fuzz: running `rustc -vV`")?;
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .find_map(|l| l.strip_prefix("host: "))
        .map(str::to_string)
        .context("fuzz: `rustc -vV` printed no host triple")
}

fn fuzz_dir() -> PathBuf {
    workspace_root().join("target").join("fuzz")
}

/// Builds every target of `krate` into `target/fuzz`; returns the binaries'
/// directory.
fn build(krate: &str, triple: &str) -> Result<PathBuf> {
    let mut cmd = cargo();
    cmd.current_dir(workspace_root().join(krate))
        .env("RUSTFLAGS", RUSTFLAGS)
        .env_remove("CARGO_ENCODED_RUSTFLAGS")
        .args(["build", "--release", "--bins", "--target", triple])
        .arg("--target-dir")
        .arg(fuzz_dir());
    run_cmd(&mut cmd)?;
    Ok(fuzz_dir().join(triple).join("release"))
}

/// Seed inputs for `target` besides its kept corpus.
fn extra_seeds(target: &str) -> Vec<PathBuf> {
    match target {
        "campaign" => vec![workspace_root().join("campaigns")],
        _ => Vec::new(),
    }
}

fn run_target(bin_dir: &Path, krate: &str, target: &str, seconds: u32) -> Result<()> {
    let corpus = fuzz_dir().join("corpus").join(target);
    let artifacts = fuzz_dir().join("artifacts").join(target);
    std::fs::create_dir_all(&corpus)?;
    std::fs::create_dir_all(&artifacts)?;
    let seeds = workspace_root().join(krate).join("seeds").join(target);
    let t = Instant::now();
    let mut cmd = Command::new(bin_dir.join(target));
    cmd.arg(format!("-max_total_time={seconds}"))
        .arg("-rss_limit_mb=2048")
        .arg("-timeout=10")
        .arg("-print_final_stats=1")
        .arg(format!("-artifact_prefix={}/", artifacts.display()))
        .arg(&corpus);
    if seeds.is_dir() {
        cmd.arg(&seeds);
    }
    for s in extra_seeds(target) {
        if s.is_dir() {
            cmd.arg(s);
        }
    }
    run_cmd(&mut cmd).with_context(|| {
        format!(
            "fuzz target `{target}` failed: the input is in {}",
            artifacts.display()
        )
    })?;
    println!(
        "fuzz {target}: no failure in {:.1} s",
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Fuzzes `targets` (all when empty) for `seconds` each.
pub fn fuzz_for(seconds: u32, targets: &[String]) -> Result<()> {
    for t in targets {
        if !CRATES.iter().any(|(_, ts)| ts.contains(&t.as_str())) {
            bail!(
                "fuzz: unknown target `{t}`; targets: {}",
                all_targets().join(" ")
            );
        }
    }
    let triple = host_triple()?;
    for (krate, names) in CRATES {
        let chosen: Vec<&str> = names
            .iter()
            .copied()
            .filter(|n| targets.is_empty() || targets.iter().any(|t| t == n))
            .collect();
        if chosen.is_empty() {
            continue;
        }
        let bins = build(krate, &triple)?;
        for name in chosen {
            run_target(&bins, krate, name, seconds)?;
        }
    }
    Ok(())
}

fn all_targets() -> Vec<&'static str> {
    CRATES
        .iter()
        .flat_map(|(_, ts)| ts.iter().copied())
        .collect()
}

/// `cargo xtask fuzz [SECONDS] [TARGET]...` (default 30 s, every target).
pub fn run(args: &[String]) -> Result<()> {
    let (seconds, targets): (u32, Vec<String>) = match args.split_first() {
        None => (30, Vec::new()),
        Some((s, rest)) => (
            s.parse()
                .with_context(|| format!("fuzz: `{s}` is not a number of seconds"))?,
            rest.to_vec(),
        ),
    };
    fuzz_for(seconds, &targets)
}

/// The CI step: every target for [`CI_SECONDS`].
pub fn ci() -> Result<()> {
    fuzz_for(CI_SECONDS, &[])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_target_has_its_source_and_seeds() {
        for (krate, targets) in CRATES {
            let dir = workspace_root().join(krate);
            let manifest = std::fs::read_to_string(dir.join("Cargo.toml")).unwrap();
            for t in *targets {
                assert!(
                    dir.join("fuzz_targets").join(format!("{t}.rs")).is_file(),
                    "{krate}: no fuzz_targets/{t}.rs"
                );
                assert!(
                    manifest.contains(&format!("name = \"{t}\"")),
                    "{krate}: {t} not a [[bin]]"
                );
                let seeds = dir.join("seeds").join(t);
                let n = std::fs::read_dir(&seeds).map(|d| d.count()).unwrap_or(0);
                assert!(
                    n > 0 || !extra_seeds(t).is_empty(),
                    "{}: no seeds",
                    seeds.display()
                );
            }
        }
    }

    #[test]
    fn unknown_targets_are_refused_before_building() {
        let e = fuzz_for(1, &["nope".to_string()]).unwrap_err();
        assert!(e.to_string().contains("unknown target `nope`"), "{e}");
    }
}
