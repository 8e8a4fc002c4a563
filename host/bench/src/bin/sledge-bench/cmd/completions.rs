//! `sledge-bench completions SHELL`: the shell's completion script on
//! stdout (clap_complete), from the same command line the binary parses.

use anyhow::Result;

use crate::stdout::out;

/// Print a shell completion script.
#[derive(clap::Args, Debug)]
#[command(after_help = "\
Install, e.g.:
  bash: sledge-bench completions bash > ~/.local/share/bash-completion/completions/sledge-bench
  zsh:  sledge-bench completions zsh > ~/.zfunc/_sledge-bench   (with fpath+=~/.zfunc)
  fish: sledge-bench completions fish > ~/.config/fish/completions/sledge-bench.fish")]
pub struct CompletionsArgs {
    /// The shell to complete in.
    #[arg(value_enum)]
    pub shell: clap_complete::Shell,
}

impl CompletionsArgs {
    pub fn run(self, mut cmd: clap::Command) -> Result<i32> {
        let mut script = Vec::new();
        clap_complete::generate(self.shell, &mut cmd, "sledge-bench", &mut script);
        out(&String::from_utf8_lossy(&script))?;
        Ok(0)
    }
}
