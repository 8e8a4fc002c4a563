//! `sledge-bench run`: a built-in sequence or a campaign, judged and
//! recorded; the reports (table, JSON, JUnit, plots).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use sledge_bench::validate_cmd::Validation;
use sledge_judge::campaign::Campaign;
use sledge_judge::plan::{self, RunPlan};
use sledge_link::HostClock;

use crate::local::{run_plans, BuiltIn, CampaignFile, Route};
use crate::port::PortArgs;
use crate::session::{error_run, finish_results, suite_name, write_junit_error, Reports};
use crate::values;

/// Run a built-in sequence or a campaign; without a port, against a
/// built-in virtual device on a pseudo-terminal.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The built-in sequence to run.
    #[arg(value_parser = values::sequence(), required_unless_present = "campaign")]
    pub sequence: Option<plan::BuiltinSequence>,
    /// Campaign file (TOML) instead of a sequence.
    #[arg(long, conflicts_with = "sequence")]
    pub campaign: Option<PathBuf>,
    #[command(flatten)]
    pub port: PortArgs,
    /// Controller preset (aliases pi, sf, pid).
    #[arg(long, value_parser = values::preset(), default_value = "pi-anti-windup")]
    pub controller: plan::Preset,
    /// Recordings folder.
    #[arg(long, env = "SLEDGE_OUT", default_value = "sledge-recordings")]
    pub out: PathBuf,
    /// Print the results as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write a JUnit XML report.
    #[arg(long)]
    pub junit: Option<PathBuf>,
    /// Built-in virtual device: simulated seconds per wall second, or
    /// `max` (as fast as the host keeps up, paced by its heartbeat so the
    /// move watchdog is fed).
    #[arg(long, default_value = "max")]
    pub speed: sledge_virtual::Speed,
    /// Built-in virtual device: plant noise seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Serve the run live over the Foxglove WebSocket protocol (Foxglove:
    /// Open connection) on ADDR (default 127.0.0.1:8765); runs locally.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = sledge_record::live::DEFAULT_ADDR)]
    pub live: Option<std::net::SocketAddr>,
    /// Open the port here even if a running daemon serves it.
    #[arg(long, conflicts_with = "daemon")]
    pub no_daemon: bool,
    /// Send the runs to the running daemon (its board on `--port`, else
    /// its first); recordings are copied into `--out`. Without it, a run
    /// with no port uses the built-in virtual device, never a daemon.
    #[arg(long)]
    pub daemon: bool,
    /// Run the sequence this many times (repetitions 1..=N, at most
    /// 10000; a campaign expands to at most 1000000 runs in all).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=i64::from(sledge_judge::campaign::MAX_REPETITIONS)))]
    pub repeat: u32,
    /// Built-in device: the emulated board, this MSP430 image (default:
    /// SLEDGE_FIRMWARE, else the workspace's `cargo xtask firmware` build
    /// from the current directory up, else next to this binary) in the emulator with the
    /// plant on its pins, instead of the host-compiled core.
    #[arg(long, value_name = "ELF")]
    pub board: Option<Option<PathBuf>>,
    /// Only the campaign run of this name (as a sweep's reproduce command gives it).
    #[arg(long, requires = "campaign")]
    pub only: Option<String>,
    /// Plant variation KEY=VALUE[,…] for every run, on top of the
    /// campaign's (built-in virtual device only; see `virtual --help`).
    #[arg(long = "plant", value_name = "KEY=VALUE,…")]
    pub plant: Vec<sledge_plant::PlantOverrides>,
    /// Built-in virtual device: the plant of this parameter file (as
    /// `identify` writes it), under the campaign's and `--plant` variations.
    #[arg(long)]
    pub params: Option<PathBuf>,
    /// Compare every run with the model of this parameter file (as
    /// `validate` does; overrides a campaign's `[validate]`): the
    /// figures as a note, a drift beyond the threshold as a finding.
    #[arg(long, value_name = "PARAMS")]
    pub validate: Option<PathBuf>,
    /// Drift threshold of `--validate`, % (RMS speed error of the
    /// peak speed, time-constant error).
    #[arg(long, default_value_t = sledge_judge::campaign::DEFAULT_DRIFT_THRESHOLD_PCT, requires = "validate")]
    pub validate_threshold_pct: f64,
}

impl RunArgs {
    pub async fn run(self) -> Result<i32> {
        let RunArgs {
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
            daemon,
            repeat,
            board,
            only,
            plant,
            params,
            validate,
            validate_threshold_pct,
            live,
        } = self;
        let board = crate::firmware::resolve(board)?;
        // `--board` runs the emulated board, not SLEDGE_PORT's.
        let port = if board.is_some() {
            port.without_env()
        } else {
            port
        };
        // Paths in reports and messages are absolute (R3).
        let out = std::path::absolute(&out).with_context(|| format!("--out {}", out.display()))?;
        let started = HostClock::default().now_ns();
        // The campaign file is read and parsed once, expanded once.
        let loaded = campaign.as_deref().map(|path| {
            Campaign::read(path).with_context(|| format!("campaign {}", path.display()))
        });
        let suite = suite_name(
            sequence.map(plan::BuiltinSequence::name),
            campaign.as_deref(),
            loaded
                .as_ref()
                .and_then(|l| l.as_ref().ok())
                .map(|(c, _)| c),
        );
        let campaign_validate = loaded
            .as_ref()
            .and_then(|l| l.as_ref().ok())
            .and_then(|(c, _)| c.validate.clone());
        let (mut plans, campaign_file) =
            match build_plans(sequence, campaign.as_deref(), loaded, controller, repeat) {
                Ok(p) => p,
                Err(e) => {
                    // No plan to name: the report holds the error alone.
                    write_junit_error(junit.as_deref(), &suite, started, &crate::errors::text(&e));
                    return Err(e);
                }
            };
        if let Some(name) = &only {
            plans.retain(|p| p.run_name == *name);
            if plans.is_empty() {
                bail!(
                    "no run named `{name}` in the campaign (`sledge-bench check` lists its size)"
                );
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
            (None, Some(path)) => match campaign_validate {
                Some(v) => Some(
                    Validation::load(&v.params, v.threshold_pct, 200)
                        .with_context(|| format!("[validate] of {}", path.display()))?,
                ),
                None => None,
            },
            (None, None) => None,
        };
        let reports = Reports {
            json,
            junit: junit.clone(),
            suite,
            started,
            plots: true,
        };
        if live.is_some() && speed == sledge_virtual::Speed::Max && port.spec()?.is_none() {
            sledge_bench::note!(
                "warning: --live at --speed max: the built-in device's run is over in a \
                 fraction of a second; --speed 1 shows it in real time"
            );
        }
        let live = match live {
            Some(addr) => {
                let view = sledge_record::live::LiveView::start(addr).await?;
                sledge_bench::note!("live: ws://{} (Foxglove: Open connection)", view.addr());
                Some(view)
            }
            None => None,
        };
        let built_in = BuiltIn { speed, seed, board };
        let route = match (daemon, no_daemon) {
            (true, _) => Route::Daemon,
            (false, true) => Route::Local,
            (false, false) => Route::Auto,
        };
        let ran = run_plans(&plans, &port, route, &out, built_in, campaign_file, live).await;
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
                let why = crate::errors::text(&e);
                let runs = plans.iter().map(|p| error_run(p, &why)).collect();
                finish_results(runs, &reports, Some(&why))
            }
        }
    }
}

fn build_plans(
    sequence: Option<plan::BuiltinSequence>,
    campaign: Option<&Path>,
    loaded: Option<Result<(Campaign, Vec<u8>)>>,
    controller: plan::Preset,
    repeat: u32,
) -> Result<(Vec<RunPlan>, CampaignFile)> {
    if let (Some(path), Some(loaded)) = (campaign, loaded) {
        let (campaign, bytes) = loaded?;
        // Refused before its plans are made when they would not fit (R7).
        sledge_bench::budget::check(&campaign)?;
        let plans = campaign.plans();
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
    let mode = plan::sequence_mode(&sequence).unwrap_or(sledge_protocol::ModeRequest::Slow);
    let plans = (1..=repeat)
        .map(|rep| sledge_judge::sequences::plan_for(sequence.clone(), mode, canonical, gains, rep))
        .collect::<Result<Vec<_>, _>>()?;
    Ok((plans, None))
}
