//! `sledge-bench`: run test sequences against the sledge (board or virtual
//! device), record them as MCAP, judge them, replay and recover recordings.
//! One module per subcommand in `cmd/`; this file parses and dispatches.

#![forbid(unsafe_code)]

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[cfg(test)]
mod cli_tests;
mod cmd;
mod help;
mod local;
mod port;
mod session;
mod signals;
mod stdout;
mod values;

#[derive(Parser)]
#[command(name = "sledge-bench", version = help::VERSION, about, after_help = help::ENVIRONMENT)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a built-in sequence or a campaign; without a port, against a
    /// built-in virtual device on a pseudo-terminal.
    Run(cmd::run::RunArgs),
    /// Run a campaign's runs over plant variations ([sweep] or [[variant]]s)
    /// in process on every core: table, JSON, per-run CSV, heat map, spread
    /// plot, worst-run MCAPs, a reproduce command per run.
    Sweep(cmd::sweep::SweepArgs),
    /// List serial ports with their USB identities and by-id names;
    /// `--probe` says which answers as a sledge board.
    Ports(cmd::ports::PortsArgs),
    /// Program the board with mspdebug over JTAG (`--dry-run` prints the
    /// commands), then check its build id against the image's.
    Flash(cmd::flash::FlashArgs),
    /// Validate a campaign file.
    Check(cmd::check::CheckArgs),
    /// Re-judge a recording from its raw frames.
    Replay(cmd::replay::ReplayArgs),
    /// Rewrite a recording cut short (killed daemon) as a complete indexed file.
    Recover(cmd::recover::RecoverArgs),
    /// Serve the virtual device on a pseudo-terminal (stdin hooks:
    /// `unplug MS`, `garbage N`, `reset`).
    Virtual(cmd::serve::ServeArgs),
    /// Stay attached to a board, record continuously, take run requests
    /// (`daemon --help`: the socket and its limits).
    Daemon(cmd::daemon::DaemonArgs),
    /// Ask a running daemon for its boards, links and recordings (JSON).
    Status,
    /// Ask a running daemon to stop (recordings are finished).
    Stop,
    /// Design PI and state-feedback gains from a parameter file (pole
    /// placement on the sampled, delayed loop); prints poles and margins,
    /// writes a campaign with `--campaign`.
    Design(sledge_bench::model_cmd::DesignArgs),
    /// Identify the plant (Sec. 4): open-loop steps, braking, an added mass
    /// and a break-away ramp through the ordinary protocol; writes the
    /// parameter file, a fit report and the recordings.
    Identify(cmd::identify::IdentifyArgs),
    /// Replay recorded voltages through the model of a parameter file and
    /// compare (Fig. 12): RMS speed error, time-constant error, overlay
    /// plot; a drift above the threshold is a finding (exit 1).
    Validate(sledge_bench::validate_cmd::ValidateArgs),
    /// Print the paper's parameter file (TOML, `sledge_core::model`), the
    /// starting point for `design --params` and `virtual --params`.
    Params,
}

/// Exit codes, mapped in one place: 0 every run passed, 1 a run failed a
/// requirement, 2 the bench could not judge or the input was bad (clap's
/// usage errors are 2 too), 130 interrupted.
fn main() -> ExitCode {
    use std::io::IsTerminal;
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        // Colour codes only for a person at a terminal, not in CI logs.
        .with_ansi(std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none())
        .init();
    let cli = Cli::parse();
    let rt = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => {
            sledge_bench::note!("error: cannot start the runtime: {e}");
            return ExitCode::from(2);
        }
    };
    let code = match rt.block_on(dispatch(cli.cmd)) {
        Ok(code) => code,
        Err(e) => {
            sledge_bench::note!("error: {e:#}");
            2
        }
    };
    // Background tasks (a live view, a serial reader) must not keep the
    // process alive past its verdict.
    rt.shutdown_background();
    ExitCode::from(u8::try_from(code).unwrap_or(2))
}

async fn dispatch(cmd: Cmd) -> Result<i32> {
    signals::survive_file_size_limit();
    use sledge_bench::daemon::Request;
    match cmd {
        Cmd::Run(a) => a.run().await,
        Cmd::Sweep(a) => a.run().await,
        Cmd::Ports(a) => a.run().await,
        Cmd::Flash(a) => a.run().await,
        Cmd::Check(a) => a.run(),
        Cmd::Replay(a) => a.run().await,
        Cmd::Recover(a) => a.run().await,
        Cmd::Virtual(a) => a.run().await,
        Cmd::Daemon(a) => a.run().await,
        Cmd::Status => cmd::daemon::ask(Request::Status).await,
        Cmd::Stop => cmd::daemon::ask(Request::Stop).await,
        Cmd::Design(a) => match &a.robust {
            Some(sweep) => sledge_bench::robust::run(
                sweep,
                a.params.as_deref(),
                &a.targets(),
                a.campaign.as_ref(),
                a.json,
            ),
            None => sledge_bench::model_cmd::design_cmd(a),
        },
        Cmd::Identify(a) => a.run().await,
        Cmd::Validate(a) => sledge_bench::validate_cmd::validate_cmd(a),
        Cmd::Params => {
            stdout::out(&sledge_ident::ParamFile::nominal().to_toml())?;
            Ok(0)
        }
    }
}
