//! `sledge-bench`: run test sequences against the sledge (board or virtual
//! device), record them as MCAP, judge them, replay and recover recordings.
//! One module per subcommand in `cmd/`; this file parses and dispatches.

#![forbid(unsafe_code)]

use std::process::ExitCode;

use anyhow::Result;
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use sledge_bench::console::{self, ColorChoice, Verbosity};

#[cfg(test)]
mod cli_tests;
mod cmd;
mod errors;
mod firmware;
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
    /// Colour codes: on a terminal unless NO_COLOR is set (`auto`),
    /// `always` or `never`.
    #[arg(long, value_enum, value_name = "WHEN", default_value_t = ColorChoice::Auto, global = true)]
    color: ColorChoice,
    /// Only the summary: no progress, no tables, no paths.
    #[arg(long, short, global = true, conflicts_with = "verbose")]
    quiet: bool,
    /// Every run's measurement table and link counters, every recording's
    /// path.
    #[arg(long, short, global = true)]
    verbose: bool,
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
    /// Print the paper's parameter file (TOML), the starting point for
    /// `design --params` and `virtual --params`.
    Params,
    /// Print a shell completion script (bash, zsh, fish, elvish, powershell).
    Completions(cmd::completions::CompletionsArgs),
    /// Print the manual page (roff), or write one per command.
    Man(cmd::man::ManArgs),
}

impl Cmd {
    /// The board options of the commands that talk to one.
    fn port_args(&mut self) -> Option<&mut port::PortArgs> {
        match self {
            Cmd::Run(a) => Some(&mut a.port),
            Cmd::Identify(a) => Some(&mut a.port),
            _ => None,
        }
    }
}

/// Exit codes, mapped in one place: 0 every run passed, 1 a run failed a
/// requirement, 2 the bench could not judge or the input was bad (clap's
/// usage errors are 2 too), 130 interrupted.
fn main() -> ExitCode {
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    // `--json`: bad input is an error document on stdout too.
    let json = args.iter().any(|a| a == "--json");
    let early_color = early_color_choice(&args);
    let cli = match parse(&args, early_color) {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            let usage = !matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            );
            if usage && json {
                json_error(&e.to_string());
            }
            e.exit()
        }
    };
    let verbosity = if cli.quiet {
        Verbosity::Quiet
    } else if cli.verbose {
        Verbosity::Verbose
    } else {
        Verbosity::Normal
    };
    console::configure(cli.color, verbosity);
    init_log();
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
            let why = errors::text(&e);
            sledge_bench::note!("error: {why}");
            if json && !console::wrote_stdout() {
                json_error(&why);
            }
            2
        }
    };
    // Background tasks (a live view, a serial reader) must not keep the
    // process alive past its verdict.
    rt.shutdown_background();
    ExitCode::from(u8::try_from(code).unwrap_or(2))
}

/// The command line, with `--port`/`--device` given on it preferred over
/// `SLEDGE_PORT`/`SLEDGE_DEVICE` (clap counts the environment as given).
fn parse(args: &[std::ffi::OsString], color: ColorChoice) -> Result<Cli, clap::Error> {
    let cmd = Cli::command().color(match color {
        ColorChoice::Always => clap::ColorChoice::Always,
        ColorChoice::Never => clap::ColorChoice::Never,
        ColorChoice::Auto => clap::ColorChoice::Auto,
    });
    let matches = cmd.try_get_matches_from(args)?;
    let mut cli = Cli::from_arg_matches(&matches)?;
    if let (Some(port), Some((_, sub))) = (cli.cmd.port_args(), matches.subcommand()) {
        port.sources_from(sub)?;
    }
    Ok(cli)
}

/// `--color` before clap has parsed it (for clap's own messages), and
/// `NO_COLOR`.
fn early_color_choice(args: &[std::ffi::OsString]) -> ColorChoice {
    let mut choice = ColorChoice::Auto;
    let mut it = args.iter().filter_map(|a| a.to_str());
    while let Some(a) = it.next() {
        let v = match a.strip_prefix("--color") {
            Some("") => it.next(),
            Some(rest) => rest.strip_prefix('='),
            None => None,
        };
        choice = match v {
            Some("always") => ColorChoice::Always,
            Some("never") => ColorChoice::Never,
            Some("auto") => ColorChoice::Auto,
            _ => choice,
        };
    }
    let no_color = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty());
    if choice == ColorChoice::Auto && no_color {
        ColorChoice::Never
    } else {
        choice
    }
}

/// The log on stderr: `RUST_LOG` (e.g. `sledge_bench=info`), default
/// `warn`; a filter that does not parse is said, not silently dropped.
fn init_log() {
    let (filter, bad) = match std::env::var("RUST_LOG") {
        Ok(s) if !s.trim().is_empty() => match tracing_subscriber::EnvFilter::try_new(&s) {
            Ok(f) => (f, None),
            Err(e) => (tracing_subscriber::EnvFilter::new("warn"), Some((s, e))),
        },
        _ => (tracing_subscriber::EnvFilter::new("warn"), None),
    };
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // Colour codes only for a person at a terminal, not in CI logs.
        .with_ansi(console::color_stderr())
        .init();
    if let Some((s, e)) = bad {
        sledge_bench::note!("warning: RUST_LOG={s} is not a filter ({e}); logging warnings only");
    }
}

/// The `--json` report of a session that judged nothing: `error` says why.
fn json_error(why: &str) {
    use sledge_bench::report;
    let started = sledge_link::HostClock::default().now_ns();
    let mut session = report::Session::ending_now("sledge-bench", started);
    session.stopped = Some(why.trim_end().to_string());
    let _ = console::out(&format!("{}\n", report::to_json_string(&[], &session)));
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
        Cmd::Completions(a) => a.run(Cli::command()),
        Cmd::Man(a) => a.run(Cli::command()),
        Cmd::Params => {
            stdout::out(&sledge_ident::ParamFile::nominal().to_toml())?;
            Ok(0)
        }
    }
}
