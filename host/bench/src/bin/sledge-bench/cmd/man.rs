//! `sledge-bench man`: the manual page (clap_mangen), from the same
//! command line the binary parses: `sledge-bench.1` on stdout, or a page
//! per command into a folder.

use std::path::PathBuf;

use anyhow::{Context, Result};

use crate::stdout::out;

/// Print the manual page (roff).
#[derive(clap::Args, Debug)]
#[command(after_help = "\
Read it with `sledge-bench man | man -l -`; install with
`sledge-bench man --out-dir ~/.local/share/man/man1`.")]
pub struct ManArgs {
    /// Write one page per command (sledge-bench.1, sledge-bench-run.1, …)
    /// into this folder instead of printing sledge-bench.1.
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
}

impl ManArgs {
    pub fn run(self, cmd: clap::Command) -> Result<i32> {
        let cmd = cmd.name("sledge-bench").bin_name("sledge-bench");
        match self.out_dir {
            Some(dir) => {
                std::fs::create_dir_all(&dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
                clap_mangen::generate_to(cmd, &dir)
                    .with_context(|| format!("writing manual pages into {}", dir.display()))?;
                let mut pages: Vec<PathBuf> = std::fs::read_dir(&dir)
                    .with_context(|| format!("reading {}", dir.display()))?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| p.extension().is_some_and(|x| x == "1"))
                    .collect();
                pages.sort();
                for p in pages {
                    sledge_bench::note!("wrote {}", p.display());
                }
            }
            None => {
                let mut page = Vec::new();
                clap_mangen::Man::new(cmd)
                    .render(&mut page)
                    .context("rendering the manual page")?;
                out(&String::from_utf8_lossy(&page))?;
            }
        }
        Ok(0)
    }
}
