//! `sledge-bench virtual`: the virtual device on a pseudo-terminal.

use std::path::PathBuf;

use anyhow::Result;

/// Serve the virtual device on a pseudo-terminal (stdin hooks:
/// `unplug MS`, `garbage N`, `reset`).
#[derive(clap::Args, Debug)]
pub struct ServeArgs {
    #[command(flatten)]
    pub args: sledge_virtual::VirtualArgs,
    /// The plant of this parameter file (as `identify` writes it),
    /// under `--plant` variations: the virtual twin of a board.
    #[arg(long)]
    pub params: Option<PathBuf>,
}

impl ServeArgs {
    pub async fn run(self) -> Result<i32> {
        let ServeArgs { mut args, params } = self;
        args.board = crate::firmware::resolve(args.board)?;
        if let Some(file) = &params {
            args.plant
                .insert(0, sledge_bench::model_cmd::params_overrides(file)?);
        }
        sledge_virtual::serve(args).await?;
        Ok(0)
    }
}
