//! One module per subcommand, each a clap `Args` struct with a `run`
//! (the manner of probe-rs's `cmd/`).

pub mod check;
pub mod completions;
pub mod daemon;
pub mod flash;
pub mod identify;
pub mod man;
pub mod ports;
pub mod recover;
pub mod replay;
pub mod run;
pub mod serve;
pub mod sweep;
