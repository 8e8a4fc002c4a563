//! `sledge-bench recover`: a recording cut short, rewritten whole.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use sledge_record::{self as record};

use crate::stdout::out;

/// Rewrite a recording cut short (killed daemon) as a complete indexed file.
#[derive(clap::Args, Debug)]
pub struct RecoverArgs {
    /// The cut MCAP file (it is only read).
    pub file: PathBuf,
    /// Output file (default: FILE with `.recovered.mcap`); never FILE
    /// itself, and never an existing file unless `--force`.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replace an existing output file.
    #[arg(long)]
    pub force: bool,
}

impl RecoverArgs {
    pub async fn run(self) -> Result<i32> {
        let RecoverArgs {
            file,
            out: dest,
            force,
        } = self;
        let dest = dest.unwrap_or_else(|| recovered_name(&file));
        // The source is only read (R15): never its own output, whatever
        // the spelling of the path (links, `./`, `..`).
        let same = match (std::fs::canonicalize(&file), std::fs::canonicalize(&dest)) {
            (Ok(a), Ok(b)) => a == b,
            _ => false,
        };
        if same {
            bail!(
                "--out {} is the recording itself; recover writes a new file and only reads {}",
                dest.display(),
                file.display()
            );
        }
        if !force && std::fs::symlink_metadata(&dest).is_ok() {
            bail!(
                "{} exists; not replacing it (pass --force to)",
                dest.display()
            );
        }
        // Ctrl-C or SIGTERM (any number of them) asks the walk to stop;
        // the `.mcap.part` is removed and the exit is 130 (R14).
        let stop = std::sync::Arc::new(record::Stop::default());
        // Handlers installed before the `.part` exists (at creation, not
        // at the task's first poll).
        use tokio::signal::unix::{signal, SignalKind};
        let mut int = signal(SignalKind::interrupt())?;
        let mut term = signal(SignalKind::terminate())?;
        let watch = {
            let stop = stop.clone();
            tokio::spawn(async move {
                loop {
                    tokio::select! {
                        _ = int.recv() => {}
                        _ = term.recv() => {}
                    }
                    stop.set();
                }
            })
        };
        let r = {
            let (stop, file, dest) = (stop.clone(), file.clone(), dest.clone());
            tokio::task::spawn_blocking(move || record::recover_until(&file, &dest, &stop)).await
        };
        watch.abort();
        let r = match r? {
            Err(record::RecordError::Interrupted) => {
                sledge_bench::note!(
                    "recover interrupted: {} not written (nothing left behind)",
                    dest.display()
                );
                return Ok(130);
            }
            r => r?,
        };
        out(&format!(
            "recovered {} messages from {} into {}{}\n",
            r.messages,
            file.display(),
            r.output.display(),
            r.cut
                .as_deref()
                .map(|c| format!(" (source ended: {c})"))
                .unwrap_or_default()
        ))?;
        Ok(0)
    }
}

fn recovered_name(file: &Path) -> PathBuf {
    let stem = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into());
    file.with_file_name(format!("{stem}.recovered.mcap"))
}
