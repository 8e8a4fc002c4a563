//! `sledge-bench`: run test sequences against the sledge (board or virtual
//! device), record them as MCAP, judge them, replay and recover recordings.
//!
//! Exit codes: 0 every run passed, 1 a run failed a requirement, 2 the bench
//! could not judge (link, handshake, timeout, bad input).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod values;

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use sledge_bench::report::{ReportRun, RunContext, Session};
use sledge_bench::runner::{run_plan, RunOutput, RunSettings};
use sledge_bench::validate_cmd::Validation;
use sledge_bench::{daemon, report};
use sledge_judge::eval::{RunData, RunResult, StepOutcome, Verdict};
use sledge_judge::plan::{self, RunPlan};
use sledge_link::ports::{self, PortSpec};
use sledge_link::{serial_connector, HostClock, LinkConfig, LinkHandle, DEFAULT_BAUD};
use sledge_record::{self as record, replay};
use tokio_util::sync::CancellationToken;

/// `--version`: the crate version and the git revision it was built from.
const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (git ",
    env!("SLEDGE_GIT_REV"),
    ")"
);

/// Environment variables, listed in `--help`.
const ENVIRONMENT: &str = "\
Environment:
  SLEDGE_BENCH_SOCKET     daemon socket path (default $XDG_RUNTIME_DIR/sledge-bench.sock,
                          else $TMPDIR/sledge-bench-UID/sledge-bench.sock in a 0700 directory)
  XDG_RUNTIME_DIR         where the daemon socket lives by default
  SLEDGE_MCAP_ZSTD_LEVEL  zstd level of recordings' chunks (default 3; 1..=22)
  RUST_LOG                tracing filter for the log on stderr (default warn), e.g. sledge_bench=debug
  NO_COLOR                no colour codes in the log even on a terminal

Exit codes: 0 every run passed, 1 a run failed a requirement, 2 the bench could
not judge (link, handshake, timeout) or the input was bad, 130 interrupted.";

#[derive(Parser)]
#[command(name = "sledge-bench", version = VERSION, about, after_help = ENVIRONMENT)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Args, Debug, Clone)]
struct PortArgs {
    /// Serial device path (e.g. /dev/ttyUSB0).
    #[arg(long, conflicts_with = "device")]
    port: Option<String>,
    /// USB identity VID:PID[:SERIAL] (hex), as `sledge-bench ports` shows.
    #[arg(long)]
    device: Option<ports::UsbId>,
    /// UART baud rate (the firmware's is 115200 8N1).
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    baud: u32,
}

impl PortArgs {
    fn spec(&self) -> Result<Option<PortSpec>> {
        Ok(match (&self.port, &self.device) {
            (Some(p), _) => Some(PortSpec::Path(p.clone())),
            (None, Some(d)) => Some(PortSpec::Usb(d.clone())),
            (None, None) => None,
        })
    }
}

#[derive(Subcommand)]
enum Cmd {
    /// Run a built-in sequence or a campaign; without a port, against a
    /// built-in virtual device on a pseudo-terminal.
    Run {
        /// The built-in sequence to run.
        #[arg(value_parser = values::sequence(), required_unless_present = "campaign")]
        sequence: Option<plan::BuiltinSequence>,
        /// Campaign file (TOML) instead of a sequence.
        #[arg(long, conflicts_with = "sequence")]
        campaign: Option<PathBuf>,
        #[command(flatten)]
        port: PortArgs,
        /// Controller preset (`sledge_core::presets`; aliases pi, sf, pid).
        #[arg(long, value_parser = values::preset(), default_value = "pi-anti-windup")]
        controller: plan::Preset,
        /// Recordings folder.
        #[arg(long, default_value = "sledge-recordings")]
        out: PathBuf,
        /// Print the results as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// Write a JUnit XML report.
        #[arg(long)]
        junit: Option<PathBuf>,
        /// Built-in virtual device: simulated seconds per wall second, or
        /// `max` (as fast as the host keeps up, paced by its heartbeat so the
        /// move watchdog is fed; see host/virtual/README.md).
        #[arg(long, default_value = "max")]
        speed: sledge_virtual::Speed,
        /// Built-in virtual device: plant noise seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Serve the run live over the Foxglove WebSocket protocol (Foxglove:
        /// Open connection) on ADDR (default 127.0.0.1:8765); runs locally.
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = sledge_record::live::DEFAULT_ADDR)]
        live: Option<std::net::SocketAddr>,
        /// Open the port directly even if a daemon is running.
        #[arg(long)]
        no_daemon: bool,
        /// Run the sequence this many times (repetitions 1..=N, at most
        /// 10000; a campaign expands to at most 1000000 runs in all).
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=i64::from(sledge_judge::campaign::MAX_REPETITIONS)))]
        repeat: u32,
        /// Built-in device: the emulated board, this MSP430 image (default:
        /// the one `cargo xtask firmware` built) in the emulator with the
        /// plant on its pins, instead of the host-compiled core.
        #[arg(long, value_name = "ELF")]
        board: Option<Option<PathBuf>>,
        /// Only the campaign run of this name (as a sweep's reproduce command gives it).
        #[arg(long, requires = "campaign")]
        only: Option<String>,
        /// Plant variation KEY=VALUE[,…] for every run, on top of the
        /// campaign's (built-in virtual device only; see `virtual --help`).
        #[arg(long = "plant", value_name = "KEY=VALUE,…")]
        plant: Vec<sledge_plant::PlantOverrides>,
        /// Built-in virtual device: the plant of this parameter file (as
        /// `identify` writes it), under the campaign's and `--plant` variations.
        #[arg(long)]
        params: Option<PathBuf>,
        /// Compare every run with the model of this parameter file (as
        /// `validate` does; overrides a campaign's `[validate]`): the
        /// figures as a note, a drift beyond the threshold as a finding.
        #[arg(long, value_name = "PARAMS")]
        validate: Option<PathBuf>,
        /// Drift threshold of `--validate`, % (RMS speed error of the
        /// peak speed, time-constant error).
        #[arg(long, default_value_t = sledge_judge::campaign::DEFAULT_DRIFT_THRESHOLD_PCT, requires = "validate")]
        validate_threshold_pct: f64,
    },
    /// Run a campaign's runs over plant variations ([sweep] or [[variant]]s)
    /// in process on every core: table, JSON, per-run CSV, heat map, spread
    /// plot, worst-run MCAPs, a reproduce command per run.
    Sweep {
        /// Campaign file (TOML) with a [sweep] table or [[variant]]s.
        file: PathBuf,
        /// Output folder (default sledge-sweeps/NAME).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the whole result as JSON on stdout instead of the table.
        #[arg(long)]
        json: bool,
        /// Worker threads (default: every core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
        /// Run only shard I of N (runs with index % N == I), e.g. 0/4.
        #[arg(long, value_parser = parse_shard)]
        shard: Option<(usize, usize)>,
        /// MCAP recordings of the worst N runs (default: the file's `worst`).
        #[arg(long)]
        worst: Option<u32>,
        /// Merge shards of FILE (their --out folders or sweep.json files)
        /// instead of running: the outputs the whole sweep gives.
        #[arg(long, num_args = 1.., value_name = "SHARD", conflicts_with = "shard")]
        merge: Vec<PathBuf>,
    },
    /// List serial ports with their USB identities.
    Ports {
        /// Print the list as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Validate a campaign file.
    Check {
        /// Campaign file (TOML).
        file: PathBuf,
    },
    /// Re-judge a recording from its raw frames.
    Replay {
        /// MCAP recording (as `run` or the daemon wrote it).
        file: PathBuf,
        /// Judge against these limits (TOML) instead of the recorded ones.
        #[arg(long)]
        limits: Option<PathBuf>,
        /// Print the result as JSON on stdout (docs/report.schema.json).
        #[arg(long)]
        json: bool,
        /// Re-stream the device→host bytes to this port at the original pace.
        #[arg(long)]
        to: Option<String>,
        /// Baud rate of the `--to` port.
        #[arg(long, default_value_t = DEFAULT_BAUD)]
        baud: u32,
        /// Also print the device events with their ticks (stderr).
        #[arg(long)]
        events: bool,
    },
    /// Rewrite a recording cut short (killed daemon) as a complete indexed file.
    Recover {
        /// The cut MCAP file (it is only read).
        file: PathBuf,
        /// Output file (default: FILE with `.recovered.mcap`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Serve the virtual device on a pseudo-terminal (stdin hooks:
    /// `unplug MS`, `garbage N`, `reset`).
    Virtual {
        #[command(flatten)]
        args: sledge_virtual::VirtualArgs,
        /// The plant of this parameter file (as `identify` writes it),
        /// under `--plant` variations: the virtual twin of a board.
        #[arg(long)]
        params: Option<PathBuf>,
    },
    /// Stay attached to a board, record continuously, take run requests.
    ///
    /// The socket is `$SLEDGE_BENCH_SOCKET`, else
    /// `$XDG_RUNTIME_DIR/sledge-bench.sock`, else
    /// `$TMPDIR/sledge-bench-UID/sledge-bench.sock` in a directory of mode
    /// 0700; only the daemon's own user may connect. A request is one JSON
    /// line of at most 64 MiB, sent within 10 s of connecting; at most 64
    /// clients are served at once.
    Daemon(daemon::DaemonArgs),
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
    Identify {
        #[command(flatten)]
        port: PortArgs,
        /// Parameter file to write.
        #[arg(long, default_value = "identified.toml")]
        params_out: PathBuf,
        /// What telemetry cannot measure (r_M, L_a, supply, sledge mass)
        /// comes from this file; default: the paper's values.
        #[arg(long)]
        base: Option<PathBuf>,
        /// The known mass for eq. (14), g.
        #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u16).range(20..=2000))]
        added_mass_g: u16,
        /// A board: do not wait for the operator to put the mass on (it is
        /// already prepared, e.g. by a fixture).
        #[arg(long)]
        yes: bool,
        /// Recordings folder.
        #[arg(long, default_value = "sledge-recordings")]
        out: PathBuf,
        /// Built-in virtual device: plant variations (`KEY=VALUE,…`, as `virtual --plant`).
        #[arg(long = "plant", value_name = "KEY=VALUE,…")]
        plant: Vec<sledge_plant::PlantOverrides>,
        /// Built-in virtual device: simulated seconds per wall second, or `max`.
        #[arg(long, default_value = "max")]
        speed: sledge_virtual::Speed,
        /// Built-in virtual device: plant noise seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Built-in device: the emulated board, this MSP430 image (default:
        /// the one `cargo xtask firmware` built) in the emulator with the
        /// plant (`--plant`) on its pins: identify's board path (the
        /// image's protocol, timing and ADC) without a board.
        #[arg(long, value_name = "ELF")]
        board: Option<Option<PathBuf>>,
    },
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
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::from(2);
        }
    };
    let code = match rt.block_on(dispatch(cli.cmd)) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            2
        }
    };
    // Background tasks (a live view, a serial reader) must not keep the
    // process alive past its verdict.
    rt.shutdown_background();
    ExitCode::from(u8::try_from(code).unwrap_or(2))
}

async fn dispatch(cmd: Cmd) -> Result<i32> {
    match cmd {
        Cmd::Ports { json } => {
            let list = ports::list()?;
            if json {
                out(&format!("{}\n", serde_json::to_string_pretty(&list)?))?;
            } else {
                out(&ports::render_table(&list))?;
            }
            Ok(0)
        }
        Cmd::Check { file } => check(&file),
        Cmd::Sweep {
            file,
            out,
            json,
            threads,
            shard,
            worst,
            merge,
        } => sweep_cmd(&file, out, json, threads, shard, worst, &merge).await,
        Cmd::Recover { file, out: dest } => {
            let dest = dest.unwrap_or_else(|| recovered_name(&file));
            let r = record::recover(&file, &dest)?;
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
        Cmd::Replay {
            file,
            limits,
            json,
            to,
            baud,
            events,
        } => replay_cmd(&file, limits.as_deref(), json, to, baud, events).await,
        Cmd::Virtual { mut args, params } => {
            if let Some(file) = &params {
                args.plant
                    .insert(0, sledge_bench::model_cmd::params_overrides(file)?);
            }
            sledge_virtual::serve(args).await?;
            Ok(0)
        }
        Cmd::Daemon(args) => daemon::run(args).await.map(|_| 0),
        Cmd::Status => ask_daemon(daemon::Request::Status).await,
        Cmd::Stop => ask_daemon(daemon::Request::Stop).await,
        Cmd::Design(args) => sledge_bench::model_cmd::design_cmd(args),
        Cmd::Identify {
            port,
            params_out,
            base,
            added_mass_g,
            yes,
            out,
            plant,
            speed,
            seed,
            board,
        } => {
            identify_cmd(
                port,
                &params_out,
                base.as_deref(),
                added_mass_g,
                yes,
                &out,
                &plant,
                BuiltIn { speed, seed, board },
            )
            .await
        }
        Cmd::Validate(args) => sledge_bench::validate_cmd::validate_cmd(args),
        Cmd::Params => {
            print!("{}", sledge_ident::ParamFile::nominal().to_toml());
            Ok(0)
        }
        Cmd::Run {
            sequence,
            campaign,
            port,
            controller,
            out,
            json,
            junit,
            speed,
            seed,
            no_daemon,
            repeat,
            board,
            only,
            plant,
            params,
            validate,
            validate_threshold_pct,
            live,
        } => {
            let started = HostClock::default().now_ns();
            let suite = suite_name(
                sequence.map(plan::BuiltinSequence::name),
                campaign.as_deref(),
            );
            let (mut plans, campaign_file) =
                match build_plans(sequence, campaign.as_deref(), controller, repeat) {
                    Ok(p) => p,
                    Err(e) => {
                        // No plan to name: the report holds the error alone.
                        write_junit_error(junit.as_deref(), &suite, started, &format!("{e:#}"));
                        return Err(e);
                    }
                };
            if let Some(name) = &only {
                plans.retain(|p| p.run_name == *name);
                if plans.is_empty() {
                    bail!("no run named `{name}` in the campaign (`sledge-bench check` lists its size)");
                }
            }
            if let Some(file) = &params {
                let base = sledge_bench::model_cmd::params_overrides(file)?;
                for p in &mut plans {
                    p.plant = base.merged(&p.plant);
                    p.requires_virtual = true;
                }
            }
            for o in &plant {
                for p in &mut plans {
                    p.plant = p.plant.merged(o);
                    p.requires_virtual = true;
                }
            }
            // Read before anything runs: a bad file is an error, not a
            // campaign without its comparison.
            let validation = match (&validate, campaign.as_deref()) {
                (Some(file), _) => Some(Validation::load(file, validate_threshold_pct, 200)?),
                (None, Some(path)) => {
                    match sledge_judge::campaign::Campaign::load(path)?.validate {
                        Some(v) => Some(
                            Validation::load(&v.params, v.threshold_pct, 200)
                                .with_context(|| format!("[validate] of {}", path.display()))?,
                        ),
                        None => None,
                    }
                }
                (None, None) => None,
            };
            let reports = Reports {
                json,
                junit: junit.clone(),
                suite,
                started,
                plots: true,
            };
            let live = match live {
                Some(addr) => {
                    let view = sledge_record::live::LiveView::start(addr).await?;
                    eprintln!("live: ws://{} (Foxglove: Open connection)", view.addr());
                    Some(view)
                }
                None => None,
            };
            let built_in = BuiltIn { speed, seed, board };
            let ran = run_plans(
                &plans,
                &port,
                no_daemon,
                &out,
                built_in,
                campaign_file,
                live,
            )
            .await;
            match ran {
                Ok((mut runs, stopped)) => {
                    if let Some(v) = &validation {
                        for (r, data) in &mut runs {
                            if let Some(d) = data {
                                v.annotate(&mut r.result, d);
                            }
                        }
                    }
                    finish_results(runs, &reports, stopped.as_deref())
                }
                Err(e) => {
                    // The bench failed before judging: still a report, one
                    // error per planned run, so CI shows what did not run.
                    let why = format!("{e:#}");
                    let runs = plans.iter().map(|p| error_run(p, &why)).collect();
                    finish_results(runs, &reports, Some(&why))
                }
            }
        }
    }
}

async fn ask_daemon(req: daemon::Request) -> Result<i32> {
    let socket = daemon::default_socket();
    let answer = daemon::client::request(&socket, req).await?;
    out(&format!("{}\n", serde_json::to_string_pretty(&answer)?))?;
    Ok(match answer {
        daemon::Answer::Error { .. } => 2,
        _ => 0,
    })
}

fn recovered_name(file: &Path) -> PathBuf {
    let stem = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into());
    file.with_file_name(format!("{stem}.recovered.mcap"))
}

type CampaignFile = Option<(String, Vec<u8>)>;

fn build_plans(
    sequence: Option<plan::BuiltinSequence>,
    campaign: Option<&Path>,
    controller: plan::Preset,
    repeat: u32,
) -> Result<(Vec<RunPlan>, CampaignFile)> {
    if let Some(path) = campaign {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let plans = campaign_plans(path)?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "campaign.toml".into());
        return Ok((plans, Some((name, bytes))));
    }
    let Some(seq) = sequence else {
        bail!("give a sequence or --campaign FILE");
    };
    let gains = controller.config();
    let canonical = controller.name();
    let sequence = seq.kind();
    let mode = plan::sequence_mode(sequence).unwrap_or(sledge_protocol::ModeRequest::Slow);
    let plans = (1..=repeat)
        .map(|rep| plan::plan_for(sequence, mode, canonical, gains, rep))
        .collect::<Result<Vec<_>, _>>()?;
    Ok((plans, None))
}

fn campaign_plans(path: &Path) -> Result<Vec<RunPlan>> {
    Ok(sledge_judge::campaign::Campaign::load(path)?.plans())
}

fn parse_shard(s: &str) -> std::result::Result<(usize, usize), String> {
    let bad = || format!("shard must be I/N with 0 <= I < N, not `{s}`");
    let (i, n) = s.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (i.parse().map_err(|_| bad())?, n.parse().map_err(|_| bad())?);
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok((i, n))
}

#[allow(clippy::too_many_arguments)]
async fn sweep_cmd(
    file: &Path,
    out: Option<PathBuf>,
    json: bool,
    threads: usize,
    shard: Option<(usize, usize)>,
    worst: Option<u32>,
    merge: &[PathBuf],
) -> Result<i32> {
    use sledge_bench::sweep::{self, report as sr, Outcome};
    use std::io::IsTerminal;
    let campaign = sledge_judge::campaign::Campaign::load(file)?;
    let bytes = std::fs::read(file).with_context(|| format!("reading {}", file.display()))?;
    let out = out.unwrap_or_else(|| PathBuf::from("sledge-sweeps").join(&campaign.name));
    let file_arg = file.display().to_string();
    let result = if merge.is_empty() {
        let opts = sweep::SweepOptions {
            file: file_arg,
            threads,
            shard,
        };
        let total = campaign.plans().len();
        eprintln!("sweep `{}`: {total} runs", campaign.name);
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(total as u64);
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} runs, eta {eta}",
            ) {
                bar.set_style(style);
            }
            bar
        });
        let mut next_line = 0.1;
        let result = tokio::task::block_in_place(|| {
            sweep::run_sweep(&campaign, &opts, |done, total| match &bar {
                Some(b) => b.set_position(done as u64),
                None => {
                    let f = done as f64 / total.max(1) as f64;
                    if f >= next_line || done == total {
                        eprintln!("  {done}/{total} runs");
                        next_line = (f * 10.0).floor() / 10.0 + 0.1;
                    }
                }
            })
        })?;
        if let Some(b) = bar {
            b.finish_and_clear();
        }
        result
    } else {
        let r = sweep::merge::merge(&campaign, &file_arg, merge)?;
        eprintln!(
            "sweep `{}`: {} runs merged from {} shards",
            campaign.name,
            r.runs.len(),
            merge.len()
        );
        r
    };
    let n_worst = worst.unwrap_or(result.worst) as usize;
    let name = file
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "sweep.toml".into());
    let written = tokio::task::block_in_place(|| {
        sweep::output::write_all(
            &out,
            &result,
            &campaign.plans(),
            Some((name, bytes)),
            n_worst,
        )
    });
    // The result reaches stdout even when the folder could not take it.
    // A full or closed stdout is an error, not a panic (`out`).
    if json {
        self::out(&format!(
            "{}\n",
            serde_json::to_string_pretty(&sr::to_json(&result))?
        ))?;
    } else {
        self::out(&sr::table(&result))?;
    }
    for p in written? {
        eprintln!("wrote {}", p.display());
    }
    eprintln!("{}", result.throughput.summary());
    // Infeasible runs are the physics, not a failure of the controller.
    let has = |o: Outcome| result.runs.iter().any(|r| r.outcome == o);
    Ok(if has(Outcome::Error) {
        2
    } else if has(Outcome::Fail) {
        1
    } else {
        0
    })
}

fn check(path: &Path) -> Result<i32> {
    let campaign = sledge_judge::campaign::Campaign::load(path)?;
    out(&format!("{}: ok, {}", path.display(), campaign.summary()))?;
    Ok(0)
}

/// Opens the port (or starts the built-in virtual device), runs every plan,
/// records each one. The built-in device is started again (from power-up)
/// for every run, in lock step with this host, with the run's seed
/// (`[plant] seed`, per repetition, else `--seed`) and plant variations.
#[allow(clippy::too_many_arguments)]
async fn run_local(
    plans: Vec<RunPlan>,
    spec: Option<PortSpec>,
    baud: u32,
    out: &Path,
    built_in: BuiltIn,
    campaign: CampaignFile,
    live: Option<std::sync::Arc<sledge_record::live::LiveView>>,
) -> Result<(Vec<RunOutput>, Option<String>)> {
    let BuiltIn { speed, seed, board } = built_in;
    let cancel = CancellationToken::new();
    spawn_signal_watch(cancel.clone());
    if let (Some(s), Some(p)) = (&spec, plans.iter().find(|p| !p.plant.is_empty())) {
        bail!(
            "run {} sets plant parameters ({}): those need the built-in virtual device, not {s}",
            p.run_name,
            p.plant
        );
    }
    let mut settings = RunSettings {
        out_dir: out.to_path_buf(),
        port: spec.as_ref().map(|s| s.to_string()).unwrap_or_default(),
        baud,
        virtual_seed: None,
        campaign,
        live,
    };
    // Keeps the built-in virtual device alive while its link is used.
    let mut device: Option<(VirtualKey, sledge_virtual::VirtualHandle)> = None;
    let mut link: Option<LinkHandle> = None;
    // The built-in device's PTY link lives here; removed on the way out.
    let mut virtual_dir: Option<tempfile::TempDir> = None;
    let mut outputs = Vec::new();
    let mut stopped = None;
    // Progress on stderr: stdout carries the report (or the JSON).
    let mut progress = report::Progress::lines(plans.len(), Box::new(std::io::stderr()));
    for mut plan in plans {
        if cancel.is_cancelled() {
            break;
        }
        let port = match &spec {
            Some(s) => s.clone(),
            None => {
                let key = VirtualKey {
                    seed: plan.plant_seed.unwrap_or(seed),
                    plant: plan.plant.clone(),
                };
                // Every run from power-up (lock step): the same seed, plant
                // and sequence give the same run, alone (`--only`) or in a
                // campaign.
                {
                    // Close the old link before its device goes away.
                    if let Some(old) = link.take() {
                        old.shutdown();
                        old.closed().await;
                    }
                    if let Some((_, old)) = device.take() {
                        tokio::task::spawn_blocking(move || old.stop()).await??;
                    }
                    let handle = start_virtual(&key, speed, baud, board.clone(), &mut virtual_dir)?;
                    device = Some((key.clone(), handle));
                }
                plan.plant_seed = Some(key.seed);
                settings.virtual_seed = Some(key.seed);
                PortSpec::Path(virtual_link_path(&mut virtual_dir)?.display().to_string())
            }
        };
        settings.port = port.to_string();
        if link.is_none() {
            // The built-in device runs in lock step with this host: the same
            // seed, plant and sequence give the same run at any `--speed`.
            let cfg = if spec.is_none() && board.is_none() {
                LinkConfig::lockstep()
            } else {
                LinkConfig::default()
            };
            let connect = LinkHandle::connect(serial_connector(port.clone(), baud), cfg);
            link = Some(tokio::select! {
                l = connect => l.with_context(|| format!("connecting to {port}"))?,
                _ = cancel.cancelled() => bail!("cancelled while connecting to {port}"),
            });
        }
        let Some(l) = link.as_ref() else { continue };
        progress.start_run(&plan);
        let out = match run_plan(l, &plan, &settings, &cancel).await {
            Ok(o) => o,
            Err(e) => {
                // Nothing to record into: stop, report what was judged.
                stopped = Some(format!("cannot record: {e}; later runs not started"));
                break;
            }
        };
        progress.finish_run(&out.result);
        eprintln!("    {}", out.counters.summary());
        let failed = out.record_error.clone();
        outputs.push(out);
        if let Some(e) = failed {
            stopped = Some(format!("recording failed: {e}; later runs not started"));
            break;
        }
    }
    progress.finish();
    drop(link);
    if let Some((_, d)) = device {
        tokio::task::spawn_blocking(move || d.stop()).await??;
    }
    drop(virtual_dir);
    Ok((outputs, stopped))
}

/// The built-in device's options of `run`: speed, plant seed, and the
/// emulated board's image (`--board`).
struct BuiltIn {
    speed: sledge_virtual::Speed,
    seed: u64,
    board: Option<Option<PathBuf>>,
}

/// Waits for the operator (a board has no simulation command for the mass).
fn operator(prompt: &str, yes: bool) -> Result<()> {
    if yes {
        eprintln!("{prompt} (--yes: not waiting)");
        return Ok(());
    }
    eprintln!("{prompt}, then press Enter");
    let mut line = String::new();
    if std::io::stdin().read_line(&mut line)? == 0 {
        bail!("no operator on stdin to confirm `{prompt}` (pass --yes for unattended runs)");
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
async fn identify_cmd(
    port: PortArgs,
    params_out: &Path,
    base: Option<&Path>,
    added_mass_g: u16,
    yes: bool,
    out: &Path,
    plant: &[sledge_plant::PlantOverrides],
    built_in: BuiltIn,
) -> Result<i32> {
    use sledge_bench::ident_cmd;
    let BuiltIn {
        speed,
        seed,
        board: emulated,
    } = built_in;
    let base = match base {
        Some(p) => sledge_ident::ParamFile::load(p)?,
        None => sledge_ident::ParamFile::nominal(),
    };
    let spec = port.spec()?;
    if spec.is_some() && emulated.is_some() {
        bail!("--board starts the emulated board; it does not go with a port");
    }
    if let Some(Some(elf)) = &emulated {
        if !elf.exists() {
            bail!("--board {}: no such MSP430 image", elf.display());
        }
    }
    // A board on a port: no simulation commands, an operator for the mass.
    let board = spec.is_some();
    let overrides = plant
        .iter()
        .fold(sledge_plant::PlantOverrides::default(), |a, b| a.merged(b));
    let mut segments = Vec::new();
    let mut bursts = Vec::new();
    let mut recordings = Vec::new();
    let run = |mut plan: RunPlan| {
        plan.plant = overrides.clone();
        let spec = spec.clone();
        let emulated = emulated.clone();
        async move {
            let name = plan.run_name.clone();
            let built_in = BuiltIn {
                speed,
                seed,
                board: emulated,
            };
            let (outs, stopped) =
                run_local(vec![plan], spec, port.baud, out, built_in, None, None).await?;
            if let Some(why) = stopped {
                bail!("{name}: {why}");
            }
            let Some(o) = outs.into_iter().next() else {
                bail!("{name}: no run output");
            };
            if let Some(e) = &o.data.bench_error {
                bail!("{name}: {e}");
            }
            Ok(o)
        }
    };
    // The probe first: the open-loop steps are chosen for what it saw.
    let (probe_plan, moves) = ident_cmd::probe_plan();
    let o = run(probe_plan).await?;
    recordings.extend(o.recording.clone());
    let probe = ident_cmd::probe(&o.data, moves, &base)
        .map_err(|e| anyhow::anyhow!("identify-probe: {e}"))?;
    let design =
        ident_cmd::StepDesign::for_probe(&probe, &base, added_mass_g, !board).map_err(|e| {
            anyhow::anyhow!("identify-probe: the bench cannot be identified open loop: {e}")
        })?;
    eprintln!("identify-probe: {}", design.note);
    let added_mass_g = design.mass_g;
    for (plan, tags) in ident_cmd::plans(!board, &design) {
        let mass_run = plan.run_name == "identify-added-mass";
        if board && mass_run {
            operator(&format!("put the {added_mass_g} g mass on the sledge"), yes)?;
        }
        let name = plan.run_name.clone();
        let o = run(plan).await?;
        segments.extend(ident_cmd::segments(&name, &o.data, &tags));
        bursts.extend(ident_cmd::bursts(&name, &o.data));
        recordings.extend(o.recording);
        if board && mass_run {
            operator(
                &format!("take the {added_mass_g} g mass off the sledge"),
                yes,
            )?;
        }
    }
    let (file, report) =
        sledge_ident::identify::identify(&segments, &bursts, &base, sledge_core::model::TS_S)?;
    let text = format!(
        "{}\n{}",
        report.render(),
        recordings
            .iter()
            .map(|r| format!("recording: {}\n", r.display()))
            .collect::<String>()
    );
    std::fs::write(params_out, file.to_toml())
        .with_context(|| format!("writing {}", params_out.display()))?;
    let report_path = params_out.with_extension("report.txt");
    std::fs::write(&report_path, &text)
        .with_context(|| format!("writing {}", report_path.display()))?;
    print!("{text}");
    println!(
        "parameters: {}\nreport: {}",
        params_out.display(),
        report_path.display()
    );
    Ok(0)
}

/// What a built-in virtual device is started with.
#[derive(Debug, Clone, PartialEq)]
struct VirtualKey {
    seed: u64,
    plant: sledge_plant::PlantOverrides,
}

/// The PTY link path of the built-in device, in a private directory made
/// on first use (removed when `dir` is dropped).
fn virtual_link_path(dir: &mut Option<tempfile::TempDir>) -> Result<PathBuf> {
    if dir.is_none() {
        *dir = Some(
            tempfile::Builder::new()
                .prefix("sledge-bench-virtual-")
                .tempdir()?,
        );
    }
    let d = dir
        .as_ref()
        .map(|d| d.path().to_path_buf())
        .unwrap_or_default();
    Ok(d.join("virtual-tty"))
}

fn start_virtual(
    key: &VirtualKey,
    speed: sledge_virtual::Speed,
    baud: u32,
    board: Option<Option<PathBuf>>,
    dir: &mut Option<tempfile::TempDir>,
) -> Result<sledge_virtual::VirtualHandle> {
    let args = sledge_virtual::VirtualArgs {
        seed: key.seed,
        speed,
        baud,
        plant: vec![key.plant.clone()],
        // Lock step needs the host-compiled core (the emulated board's
        // firmware clock is not the gate's).
        lockstep: board.is_none(),
        board,
        ..Default::default()
    };
    let mut config = args.config()?;
    config.link = Some(virtual_link_path(dir)?);
    Ok(sledge_virtual::spawn_pty(config)?)
}

/// First Ctrl-C (or SIGTERM): cancel (motor off, recording finished).
/// A second one: leave at once.
fn spawn_signal_watch(cancel: CancellationToken) {
    tokio::spawn(async move {
        let mut term =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
        let mut signals = 0;
        loop {
            let term_recv = async {
                match term.as_mut() {
                    Some(t) => t.recv().await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                r = tokio::signal::ctrl_c() => {
                    if r.is_err() {
                        return;
                    }
                }
                _ = term_recv => {}
            }
            signals += 1;
            if signals == 1 {
                eprintln!(
                    "stopping: motor off, finishing the recording (Ctrl-C again to quit now)"
                );
                cancel.cancel();
            } else {
                eprintln!("stopped: quitting without waiting");
                std::process::exit(130);
            }
        }
    });
}

/// One judged run: result, data (for the plot), recording.
type Ran = (RunResult, Option<RunData>, Option<PathBuf>);

/// What the reports of a command say about the whole session.
struct Reports {
    json: bool,
    junit: Option<PathBuf>,
    /// Campaign name, or the sequence.
    suite: String,
    started: u64,
    /// New recordings: plot each beside its file and name both (not replay).
    plots: bool,
}

/// Reports the runs; `stopped` says why later runs did not start (a bench
/// error: exit 2 whatever the verdicts).
fn finish_results(runs: Vec<Judged>, reports: &Reports, stopped: Option<&str>) -> Result<i32> {
    let code = Verdict::worst(runs.iter().map(|(r, _)| r.result.verdict)).exit_code();
    emit_report(runs, reports)?;
    if let Some(why) = stopped {
        eprintln!("error: {why}");
        return Ok(code.max(2));
    }
    Ok(code)
}

/// A judged run with its context, and the data for its plot.
type Judged = (ReportRun, Option<RunData>);

/// `Ran` with what the reports say about it.
fn judged(
    (result, data, recording): Ran,
    started_unix_ns: Option<u64>,
    wall_s: Option<f64>,
) -> Judged {
    let ctx = RunContext {
        run_id: recording.as_deref().and_then(run_id),
        device_s: data
            .as_ref()
            .and_then(|d| RunContext::device_time_s(&result, d)),
        recording,
        plot: None,
        started_unix_ns,
        wall_s,
    };
    (ReportRun { result, ctx }, data)
}

/// Runs the plans on the daemon when one answers (and no live view is
/// asked for), else locally; the reason later runs did not start, if any.
#[allow(clippy::too_many_arguments)]
async fn run_plans(
    plans: &[RunPlan],
    port: &PortArgs,
    no_daemon: bool,
    out: &Path,
    built_in: BuiltIn,
    campaign_file: CampaignFile,
    live: Option<std::sync::Arc<sledge_record::live::LiveView>>,
) -> Result<(Vec<Judged>, Option<String>)> {
    let spec = port.spec()?;
    if spec.is_some() && built_in.board.is_some() {
        bail!("--board starts the emulated board; it does not go with a port");
    }
    // Plant variations need a built-in device per run, not the daemon's port.
    let own_plant = plans.iter().any(|p| !p.plant.is_empty());
    if !no_daemon && !own_plant && live.is_none() && built_in.board.is_none() {
        if let Some((runs, stopped)) = daemon::client::try_run(plans, spec.as_ref()).await? {
            let runs = runs
                .into_iter()
                .map(|(r, d, p)| judged((r, Some(d), p), None, None))
                .collect();
            return Ok((runs, stopped));
        }
    }
    let (outputs, stopped) = run_local(
        plans.to_vec(),
        spec,
        port.baud,
        out,
        built_in,
        campaign_file,
        live,
    )
    .await?;
    let runs = outputs
        .into_iter()
        .map(|o| {
            let (started, wall) = (o.started_unix_ns, o.wall_s);
            judged(
                (o.result, Some(o.data), o.recording),
                Some(started),
                Some(wall),
            )
        })
        .collect();
    Ok((runs, stopped))
}

fn run_id(recording: &Path) -> Option<String> {
    recording
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
}

/// The suite the reports name: the campaign's name (its file stem when it
/// cannot be read), or the sequence.
fn suite_name(sequence: Option<&str>, campaign: Option<&Path>) -> String {
    match (campaign, sequence) {
        (Some(path), _) => sledge_judge::campaign::Campaign::load(path)
            .map(|c| c.name)
            .unwrap_or_else(|_| {
                path.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "campaign".into())
            }),
        (None, Some(seq)) => seq.to_string(),
        (None, None) => "sledge-bench".into(),
    }
}

/// The judged result of a plan that never ran: `error`, every step unsent.
fn error_run(plan: &RunPlan, why: &str) -> Judged {
    let data = RunData {
        bench_error: Some(why.to_string()),
        step_outcomes: (0..plan.steps.len() as u32)
            .map(StepOutcome::not_sent)
            .collect(),
        ..RunData::default()
    };
    let mut result = sledge_judge::eval::evaluate(plan, &data, &plan.limits);
    // Nothing ran, so nothing was measured (no "0 faults: pass" row).
    result.measurements.clear();
    (
        ReportRun {
            result,
            ctx: RunContext::default(),
        },
        None,
    )
}

/// A JUnit report with one error case when not even the plans could be made.
fn write_junit_error(path: Option<&Path>, suite: &str, started: u64, why: &str) {
    let Some(path) = path else { return };
    let xml = report::junit_bench_error(suite, why, &Session::ending_now(suite, started));
    if let Err(e) = xml.map_err(anyhow::Error::from).and_then(|x| {
        std::fs::write(path, x).with_context(|| format!("writing {}", path.display()))
    }) {
        eprintln!("error: JUnit report: {e:#}");
    }
}

/// Writes to stdout; a reader that went away (`| head`, `| true`) ends
/// the output quietly instead of a panic. Returns whether it was written.
fn out(text: &str) -> Result<bool> {
    use std::io::Write;
    static GONE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    if GONE.load(std::sync::atomic::Ordering::Relaxed) {
        return Ok(false);
    }
    let mut o = std::io::stdout().lock();
    match o.write_all(text.as_bytes()).and_then(|_| o.flush()) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            GONE.store(true, std::sync::atomic::Ordering::Relaxed);
            Ok(false)
        }
        Err(e) => Err(anyhow::anyhow!("writing to stdout: {e}")),
    }
}

async fn replay_cmd(
    file: &Path,
    limits: Option<&Path>,
    json: bool,
    to: Option<String>,
    baud: u32,
    events: bool,
) -> Result<i32> {
    let r = replay::load(file)?;
    if events {
        for e in &r.data.events {
            eprintln!("{:>8} {:?}", e.tick, e.kind);
        }
        for (i, o) in r.data.step_outcomes.iter().enumerate() {
            eprintln!("step {i}: {:?} -> {o:?}", r.plan.steps.get(i));
        }
        if let Some(e) = &r.data.bench_error {
            eprintln!("bench error: {e}");
        }
        eprintln!(
            "{} (recomputed from the recorded frames)",
            r.counters.summary()
        );
        let mut sent = std::collections::BTreeMap::<String, usize>::new();
        for m in &r.recording.tx {
            let name = match sledge_protocol::decode::<sledge_protocol::HostMessage>(&m.data) {
                Ok(f) => format!("{:?}", f.message)
                    .split(['(', ' ', '{'])
                    .take(2)
                    .collect::<Vec<_>>()
                    .join(" "),
                Err(e) => format!("undecodable: {e}"),
            };
            *sent.entry(name).or_default() += 1;
        }
        eprintln!("sent: {sent:?}");
    }
    if let Some(why) = &r.truncated {
        eprintln!(
            "note: {} is cut short ({why}); judged up to its end",
            file.display()
        );
    }
    if let Some(port) = to {
        let mut out = tokio_serial::SerialStream::open(&tokio_serial::new(&port, baud))
            .with_context(|| format!("cannot open {port} to re-stream"))?;
        let n = replay::restream(&r.recording, &mut out, &port).await?;
        eprintln!("re-streamed {n} bytes to {port}");
    }
    let limits = match limits {
        Some(p) => sledge_judge::eval::Limits::load(p)?,
        None => r.plan.limits,
    };
    let started = HostClock::default().now_ns();
    let result = sledge_judge::eval::evaluate(&r.plan, &r.data, &limits);
    let reports = Reports {
        json,
        junit: None,
        suite: r.plan.sequence.name(),
        started,
        plots: false,
    };
    // Judged again here: no new recording, no plot.
    let (mut run, data) = judged((result, Some(r.data), None), None, None);
    run.ctx.recording = Some(file.to_path_buf());
    run.ctx.run_id = run_id(file);
    finish_results(vec![(run, data)], &reports, None)
}

/// The evaluator's report: SVG plots beside their recordings and JUnit
/// first (they must exist even if nobody reads stdout), then tables (or
/// JSON) on stdout.
fn emit_report(runs: Vec<Judged>, reports: &Reports) -> Result<()> {
    use std::io::IsTerminal;
    let session = Session::ending_now(&reports.suite, reports.started);
    let mut runs_out = Vec::with_capacity(runs.len());
    for (mut run, data) in runs {
        if let (true, Some(d), Some(rec)) = (reports.plots, &data, &run.ctx.recording) {
            match write_plot_beside(rec, &run.result, d) {
                Ok(p) => run.ctx.plot = Some(p),
                Err(e) => eprintln!("warning: plot for {}: {e}", run.result.plan.run_name),
            }
        }
        runs_out.push(run);
    }
    let runs = runs_out;
    if let Some(path) = &reports.junit {
        let xml = report::to_junit(&runs, &session)?;
        std::fs::write(path, xml).with_context(|| format!("writing {}", path.display()))?;
    }
    if reports.json {
        out(&format!("{}\n", report::to_json_string(&runs, &session)))?;
    } else {
        let color = std::io::stdout().is_terminal();
        let results: Vec<RunResult> = runs.iter().map(|r| r.result.clone()).collect();
        for r in &results {
            out(&format!("{}\n", report::measurements_table(r, color)))?;
        }
        out(&format!("{}\n", report::summary_table(&results, color)))?;
    }
    // Paths on stderr so stdout stays a clean report (or clean JSON).
    for run in runs.iter().filter(|_| reports.plots) {
        if let Some(p) = &run.ctx.recording {
            eprintln!("recording: {}", p.display());
        }
    }
    for run in &runs {
        if let Some(p) = &run.ctx.plot {
            eprintln!("plot: {}", p.display());
        }
    }
    Ok(())
}

/// `RECORDING.svg`, created exclusively (a recording's name is unique).
fn write_plot_beside(recording: &Path, r: &RunResult, d: &RunData) -> std::io::Result<PathBuf> {
    use std::io::Write;
    let path = recording.with_extension("svg");
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&path)?;
    f.write_all(report::speed_plot_svg(r, d).as_bytes())?;
    Ok(path)
}

#[cfg(test)]
mod cli_tests {
    use super::*;
    use clap::CommandFactory;

    fn undocumented(cmd: &clap::Command, path: &str, out: &mut Vec<String>) {
        for a in cmd.get_arguments() {
            let builtin = matches!(a.get_id().as_str(), "help" | "version");
            if !builtin && a.get_help().is_none() && a.get_long_help().is_none() {
                out.push(format!("{path} {}", a.get_id()));
            }
        }
        for sub in cmd.get_subcommands() {
            if sub.get_about().is_none() && sub.get_name() != "help" {
                out.push(format!("{path} {} (no about)", sub.get_name()));
            }
            undocumented(sub, &format!("{path} {}", sub.get_name()), out);
        }
    }

    #[test]
    fn every_argument_and_command_has_help() {
        Cli::command().debug_assert();
        let mut missing = Vec::new();
        undocumented(&Cli::command(), "sledge-bench", &mut missing);
        assert!(missing.is_empty(), "no help text: {missing:#?}");
    }

    #[test]
    fn help_lists_the_environment_and_typed_values() {
        let help = Cli::command().render_long_help().to_string();
        for var in [
            "SLEDGE_BENCH_SOCKET",
            "XDG_RUNTIME_DIR",
            "RUST_LOG",
            "SLEDGE_MCAP_ZSTD_LEVEL",
        ] {
            assert!(help.contains(var), "{var} not in --help");
        }
        let Err(e) = Cli::try_parse_from(["sledge-bench", "run", "fast-travle"]) else {
            panic!("a misspelt sequence parsed")
        };
        assert!(e.to_string().contains("fast-travel"), "{e}");
        let Err(e) = Cli::try_parse_from(["sledge-bench", "run", "fast-travel", "--speed=-3"])
        else {
            panic!("a negative speed parsed")
        };
        assert!(e.to_string().contains("positive number or `max`"), "{e}");
        let ok = Cli::try_parse_from(["sledge-bench", "run", "fast-travel", "--controller", "sf"]);
        assert!(ok.is_ok());
    }
}
