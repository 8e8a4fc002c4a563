//! A sweep's files, written all or nothing: everything goes into a staging
//! folder inside `--out` first (each file synced, so a full disk shows
//! here and not later), and only when all of it is on disk are the files
//! renamed into place, under a lock so two sweeps into one folder do not
//! interleave. A sweep that fails to write leaves the folder as it was.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use sledge_judge::campaign::Campaign;

use super::{record, report, SweepResult};

#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    #[error("creating {path}: {source}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("writing {path}: {source} (nothing of this sweep was written to {out})")]
    Write {
        path: PathBuf,
        out: PathBuf,
        source: std::io::Error,
    },
    #[error("recording a worst run in {out}: {source} (nothing of this sweep was written)")]
    Record {
        out: PathBuf,
        source: sledge_record::RecordError,
    },
    #[error("moving {path} into place: {source}")]
    Commit {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// The folder holding the worst runs' MCAPs (replaced by every sweep).
pub const WORST_DIR: &str = "worst";

/// Every file of a sweep except its MCAPs, by name.
fn texts(result: &SweepResult) -> Result<Vec<(&'static str, String)>, serde_json::Error> {
    let mut files = vec![
        ("runs.csv", report::to_csv(result)),
        (
            "sweep.json",
            serde_json::to_string_pretty(&report::to_json(result))?,
        ),
        ("spread.svg", report::spread_svg(result)),
    ];
    if let Some((x, y)) = &result.heatmap {
        if let Some(svg) = report::heatmap_svg(result, x, y) {
            files.push(("heatmap.svg", svg));
        }
    }
    Ok(files)
}

fn write_synced(path: &Path, text: &[u8]) -> std::io::Result<()> {
    let mut f = File::create(path)?;
    f.write_all(text)?;
    f.sync_all()
}

/// Writes `result`'s table, JSON, plots and the MCAPs of its `n_worst`
/// worst runs (made again from `plans`' run at their index, with
/// `campaign` attached) into `out`; returns the files as they end up there.
pub fn write_all(
    out: &Path,
    result: &SweepResult,
    plans: &Campaign,
    campaign: Option<(String, Vec<u8>)>,
    n_worst: usize,
) -> Result<Vec<PathBuf>, OutputError> {
    let create = |path: &Path| {
        std::fs::create_dir_all(path).map_err(|source| OutputError::Create {
            path: path.to_path_buf(),
            source,
        })
    };
    create(out)?;
    let staging = tempfile::Builder::new()
        .prefix(".sweep-staging-")
        .tempdir_in(out)
        .map_err(|source| OutputError::Create {
            path: out.join(".sweep-staging-*"),
            source,
        })?;
    let write_err = |path: PathBuf, source| OutputError::Write {
        path,
        out: out.to_path_buf(),
        source,
    };
    let files =
        texts(result).map_err(|e| write_err(staging.path().join("sweep.json"), e.into()))?;
    let mut staged: Vec<(PathBuf, PathBuf)> = Vec::new();
    for (name, text) in &files {
        let p = staging.path().join(name);
        write_synced(&p, text.as_bytes()).map_err(|e| write_err(p.clone(), e))?;
        staged.push((p, out.join(name)));
    }
    let mut mcaps: Vec<PathBuf> = Vec::new();
    if n_worst > 0 {
        let dir = staging.path().join(WORST_DIR);
        create(&dir)?;
        for run in record::worst_runs(&result.runs, n_worst) {
            // The result's indices are the campaign's own.
            let Some(plan) = plans.plan_at(run.index as u64) else {
                continue;
            };
            let p = record::record_run(&dir, &plan, campaign.clone(), result.board.as_deref())
                .map_err(|source| OutputError::Record {
                    out: out.to_path_buf(),
                    source,
                })?;
            mcaps.push(p);
        }
    }
    // Everything is on disk: swap it in, one sweep at a time. The lock is
    // opened without following a symlink planted in its place, and never
    // truncated (R2): nothing is written outside `out`.
    let lock_path = out.join(".sweep.lock");
    let lock = {
        use std::os::unix::fs::OpenOptionsExt;
        std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .custom_flags(nix::fcntl::OFlag::O_NOFOLLOW.bits())
            .open(&lock_path)
    }
    .map_err(|source| OutputError::Create {
        path: lock_path.clone(),
        source,
    })?;
    lock.lock().map_err(|source| OutputError::Create {
        path: lock_path,
        source,
    })?;
    let commit = |from: &Path, to: &Path| {
        std::fs::rename(from, to).map_err(|source| OutputError::Commit {
            path: to.to_path_buf(),
            source,
        })
    };
    // Outputs of an earlier sweep this one does not make are not left
    // behind to be taken for its own.
    if !files.iter().any(|(n, _)| *n == "heatmap.svg") {
        let _ = std::fs::remove_file(out.join("heatmap.svg"));
    }
    let worst = out.join(WORST_DIR);
    // A `worst` that is a symlink is not followed: the link goes, a real
    // folder takes its place.
    if std::fs::symlink_metadata(&worst).is_ok_and(|m| m.file_type().is_symlink()) {
        let _ = std::fs::remove_file(&worst);
    }
    if let Ok(entries) = std::fs::read_dir(&worst) {
        for e in entries.flatten() {
            if e.path().extension().is_some_and(|x| x == "mcap") {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
    let mut written = Vec::new();
    for (from, to) in staged {
        commit(&from, &to)?;
        written.push(to);
    }
    if !mcaps.is_empty() {
        create(&worst)?;
        for from in mcaps {
            let to = worst.join(from.file_name().unwrap_or_default());
            commit(&from, &to)?;
            written.push(to);
        }
    }
    if let Ok(d) = File::open(out) {
        let _ = d.sync_all();
    }
    drop(lock);
    Ok(written)
}
