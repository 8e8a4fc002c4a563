//! `cargo xtask msrv`: the workspace's `rust-version` is honest. Every
//! member declares it (inherited from the workspace), and no locked
//! dependency that builds on Linux declares a newer one. The code itself is
//! held to it by clippy's `incompatible_msrv` lint (the `clippy` step).
//! Cheap: one `cargo metadata`, no build (CI runs it before clippy).

use anyhow::{bail, Context, Result};

use crate::sh::{cargo, output};

/// A `rust-version` as numbers: `1.88` is `[1, 88, 0]`.
pub fn version(v: &str) -> Option<[u64; 3]> {
    let mut parts = v.trim().split('.');
    let mut out = [0; 3];
    for slot in &mut out {
        match parts.next() {
            Some(p) => *slot = p.parse().ok()?,
            None => break,
        }
    }
    if parts.next().is_some() {
        return None;
    }
    Some(out)
}

/// The problems in `cargo metadata`'s JSON: members without the declared
/// version, dependencies that need a newer one.
pub fn problems(metadata: &serde_json::Value) -> Result<(String, Vec<String>)> {
    let members: Vec<&str> = metadata["workspace_members"]
        .as_array()
        .context("cargo metadata: no workspace_members")?
        .iter()
        .filter_map(|m| m.as_str())
        .collect();
    let packages = metadata["packages"]
        .as_array()
        .context("cargo metadata: no packages")?;
    let rv = |p: &serde_json::Value| p["rust_version"].as_str().map(str::to_string);
    let mut declared: Option<String> = None;
    let mut problems = Vec::new();
    for p in packages
        .iter()
        .filter(|p| p["id"].as_str().is_some_and(|id| members.contains(&id)))
    {
        let name = p["name"].as_str().unwrap_or("?");
        match (rv(p), &declared) {
            (None, _) => problems.push(format!(
                "{name}: no rust-version (add `rust-version.workspace = true`)"
            )),
            (Some(v), None) => declared = Some(v),
            (Some(v), Some(d)) if &v != d => {
                problems.push(format!("{name}: rust-version {v}, the workspace's is {d}"))
            }
            _ => {}
        }
    }
    let Some(declared) = declared else {
        bail!("no workspace member declares a rust-version");
    };
    let Some(ours) = version(&declared) else {
        bail!("rust-version `{declared}` is not a version");
    };
    for p in packages {
        let (Some(v), Some(name)) = (rv(p), p["name"].as_str()) else {
            continue;
        };
        match version(&v) {
            Some(theirs) if theirs > ours => problems.push(format!(
                "{name} {} needs Rust {v}, the workspace declares {declared}",
                p["version"].as_str().unwrap_or("?")
            )),
            Some(_) => {}
            None => problems.push(format!("{name}: rust-version `{v}` is not a version")),
        }
    }
    Ok((declared, problems))
}

/// `cargo xtask msrv`
pub fn run() -> Result<()> {
    let json = output(cargo().args([
        "metadata",
        "--format-version",
        "1",
        "--locked",
        "--filter-platform",
        "x86_64-unknown-linux-gnu",
    ]))?;
    let metadata: serde_json::Value =
        serde_json::from_str(&json).context("cargo metadata's output is not JSON")?;
    let (declared, problems) = problems(&metadata)?;
    if !problems.is_empty() {
        bail!(
            "rust-version {declared} is not honest:\n  {}",
            problems.join("\n  ")
        );
    }
    let n = metadata["packages"].as_array().map_or(0, Vec::len);
    println!("rust-version {declared}: every member declares it, none of {n} packages needs newer");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn meta(member_rv: Option<&str>, dep_rv: &str) -> serde_json::Value {
        json!({
            "workspace_members": ["a 0.1.0 (path+file:///ws/a)"],
            "packages": [
                {"id": "a 0.1.0 (path+file:///ws/a)", "name": "a", "version": "0.1.0", "rust_version": member_rv},
                {"id": "dep 1.0.0", "name": "dep", "version": "1.0.0", "rust_version": dep_rv},
                {"id": "old 1.0.0", "name": "old", "version": "1.0.0", "rust_version": null},
            ]
        })
    }

    #[test]
    fn versions_compare_as_numbers() {
        assert_eq!(version("1.88"), Some([1, 88, 0]));
        assert_eq!(version("1.88.1"), Some([1, 88, 1]));
        assert!(version("1.9").unwrap() < version("1.88").unwrap());
        assert_eq!(version("1.x"), None);
        assert_eq!(version("1.2.3.4"), None);
    }

    #[test]
    fn a_dependency_newer_than_the_declared_version_is_a_problem() {
        let (d, p) = problems(&meta(Some("1.89"), "1.88.0")).unwrap();
        assert_eq!(d, "1.89");
        assert!(p.is_empty(), "{p:?}");
        let (_, p) = problems(&meta(Some("1.85"), "1.88")).unwrap();
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(p[0].contains("dep 1.0.0 needs Rust 1.88"), "{p:?}");
        assert!(problems(&meta(None, "1.0")).is_err());
    }
}
