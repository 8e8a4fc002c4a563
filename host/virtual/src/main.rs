//! `sledge-virtual`: the virtual device on its own, the same as
//! `sledge-bench virtual` (which calls [`sledge_virtual::serve`]).
#![forbid(unsafe_code)]

use clap::Parser;

/// Serve a virtual BeoSound 9000 sledge on a pseudo-terminal.
#[derive(Debug, Parser)]
#[command(version)]
struct Cli {
    #[command(flatten)]
    args: sledge_virtual::VirtualArgs,
}

#[tokio::main]
async fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .init();
    match sledge_virtual::serve(Cli::parse().args).await {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("sledge-virtual: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
