//! The one run loop of the binary's commands: the port (or the built-in
//! virtual device, started from power-up for every run), every plan run and
//! recorded, the reason later runs did not start; or the daemon.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use sledge_bench::runner::{run_plan, RunOutcome, RunSettings};
use sledge_bench::{daemon, report};
use sledge_judge::plan::RunPlan;
use sledge_link::ports::PortSpec;
use sledge_link::{serial_connector, LinkConfig, LinkHandle};
use tokio_util::sync::CancellationToken;

use crate::port::PortArgs;
use crate::session::{judged, Judged};

/// A campaign file as read: its name and bytes (recorded with every run).
pub type CampaignFile = Option<(String, Vec<u8>)>;

/// Opens the port (or starts the built-in virtual device), runs every plan,
/// records each one. The built-in device is started again (from power-up)
/// for every run, in lock step with this host, with the run's seed
/// (`[plant] seed`, per repetition, else `--seed`) and plant variations.
#[allow(clippy::too_many_arguments)]
pub async fn run_local(
    plans: Vec<RunPlan>,
    spec: Option<PortSpec>,
    baud: u32,
    out: &Path,
    built_in: BuiltIn,
    campaign: CampaignFile,
    live: Option<std::sync::Arc<sledge_record::live::LiveView>>,
    part_of: Option<(usize, usize)>,
) -> Result<(Vec<RunOutcome>, Option<String>)> {
    let BuiltIn { speed, seed, board } = built_in;
    let cancel = CancellationToken::new();
    crate::signals::spawn_signal_watch(cancel.clone());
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
    // Progress on stderr: stdout carries the report (or the JSON). A bar
    // on a terminal (a line per run above it), else a line per run as it
    // ends; `-q` none.
    // The bar's cursor codes go where colour codes may (not with NO_COLOR).
    let mut progress = if sledge_bench::console::quiet() {
        report::Progress::lines(plans.len(), Box::new(std::io::sink()))
    } else if sledge_bench::console::color_stderr() {
        report::Progress::stderr(plans.len())
    } else {
        report::Progress::lines(plans.len(), Box::new(std::io::stderr()))
    };
    if let Some((done, total)) = part_of {
        progress = progress.part_of(done, total);
    }
    let verbose = sledge_bench::console::verbose();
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
        if progress.is_bar() || verbose {
            progress.start_run(&plan);
        }
        tracing::info!(run = %plan.run_name, port = %settings.port, "run started");
        let mut out = match run_plan(l, &plan, &settings, &cancel).await {
            Ok(o) => o,
            Err(e) => {
                // Nothing to record into: stop, report what was judged.
                stopped = Some(format!("cannot record: {e}; later runs not started"));
                break;
            }
        };
        if spec.is_none() {
            // The built-in device: its image and plant pacing too.
            if let Some(d) = out.device.as_mut() {
                d.image = board.as_ref().map(|b| {
                    let p = b
                        .clone()
                        .unwrap_or_else(sledge_virtual::board::default_image);
                    std::fs::canonicalize(&p)
                        .or_else(|_| std::path::absolute(&p))
                        .unwrap_or(p)
                        .display()
                        .to_string()
                });
                if let Some(p) = d.plant.as_mut() {
                    p.speed = Some(speed.to_string());
                }
            }
        }
        progress.finish_run(&out.result);
        tracing::info!(
            run = %plan.run_name,
            verdict = out.result.verdict.as_str(),
            link = %out.counters.summary(),
            "run judged"
        );
        if verbose {
            sledge_bench::note!("    {}", out.counters.summary());
        }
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
pub struct BuiltIn {
    pub speed: sledge_virtual::Speed,
    pub seed: u64,
    pub board: Option<Option<PathBuf>>,
}

/// What a built-in virtual device is started with.
#[derive(Debug, Clone, PartialEq)]
pub struct VirtualKey {
    seed: u64,
    plant: sledge_plant::PlantOverrides,
}

/// The PTY link path of the built-in device, in a private directory made
/// on first use (removed when `dir` is dropped).
pub fn virtual_link_path(dir: &mut Option<tempfile::TempDir>) -> Result<PathBuf> {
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

pub fn start_virtual(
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

/// Where `run` sends its plans (R3 of the reliability round: never a
/// board by surprise).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Route {
    /// `--daemon`: the running daemon (its board on `--port`, else its first).
    Daemon,
    /// `--no-daemon`: open the port (or start the built-in device) here.
    Local,
    /// Neither: without a port, the built-in virtual device; with a port,
    /// the daemon if it serves that port, else the port directly.
    Auto,
}

/// Runs the plans where `route` says; the reason later runs did not start,
/// if any. Recordings a daemon made are copied into `out`.
#[allow(clippy::too_many_arguments)]
pub async fn run_plans(
    plans: &[RunPlan],
    port: &PortArgs,
    route: Route,
    out: &Path,
    built_in: BuiltIn,
    campaign_file: CampaignFile,
    live: Option<std::sync::Arc<sledge_record::live::LiveView>>,
) -> Result<(Vec<Judged>, Option<String>)> {
    let spec = port.spec()?;
    if spec.is_some() && built_in.board.is_some() {
        bail!("--board starts the emulated board; it does not go with a port");
    }
    let via_daemon = match (route, &spec) {
        (Route::Daemon, _) => true,
        // Asking is a courtesy: a socket that cannot be trusted (another
        // user's, R20) is said and the run goes on here, never fails.
        (Route::Auto, Some(s)) => match daemon::client::serves(s).await {
            Ok(serves) => serves,
            Err(e) => {
                sledge_bench::note!("warning: not asking a daemon ({e}); running here");
                false
            }
        },
        (Route::Auto, None) | (Route::Local, _) => false,
    };
    if via_daemon {
        // Plant variations need a built-in device per run, not a board.
        if let Some(p) = plans.iter().find(|p| !p.plant.is_empty()) {
            bail!(
                "run {} sets plant parameters ({}): a daemon's board cannot take them",
                p.run_name,
                p.plant
            );
        }
        if live.is_some() || built_in.board.is_some() {
            bail!("--live and --board run here, not through the daemon (drop --daemon)");
        }
        let cancel = CancellationToken::new();
        crate::signals::spawn_signal_watch(cancel.clone());
        match daemon::client::try_run(plans, spec.as_ref(), &cancel).await? {
            Some((runs, stopped)) => {
                // The daemon answers at the end: each run's line then.
                if !sledge_bench::console::quiet() {
                    let mut lines =
                        report::Progress::lines(plans.len(), Box::new(std::io::stderr()));
                    for r in &runs {
                        lines.finish_run(&r.result);
                    }
                }
                let runs = runs
                    .into_iter()
                    .map(|mut o| {
                        o.recording = o.recording.and_then(|r| into_out(&r, out));
                        judged(o)
                    })
                    .collect();
                return Ok((runs, stopped));
            }
            None => bail!(
                "--daemon: no daemon listens on {}",
                daemon::default_socket().display()
            ),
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
        None,
    )
    .await?;
    let runs = outputs.into_iter().map(judged).collect();
    Ok((runs, stopped))
}

/// A daemon's recording, copied into the folder the user named (`--out`),
/// by absolute path; the daemon's own path when it is there already or the
/// copy fails (said on stderr).
fn into_out(recording: &Path, out: &Path) -> Option<PathBuf> {
    let copy = || -> std::io::Result<PathBuf> {
        std::fs::create_dir_all(out)?;
        let out = std::fs::canonicalize(out)?;
        let src = std::fs::canonicalize(recording)?;
        if src.parent() == Some(out.as_path()) {
            return Ok(src);
        }
        let name = src.file_name().unwrap_or_default();
        let dest = out.join(name);
        // Never over an existing file (nor through a symlink planted there).
        let mut to = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&dest)?;
        std::io::copy(&mut std::fs::File::open(&src)?, &mut to)?;
        Ok(dest)
    };
    match copy() {
        Ok(p) => Some(p),
        Err(e) => {
            sledge_bench::note!(
                "warning: cannot copy the daemon's recording {} into {}: {e}",
                recording.display(),
                out.display()
            );
            Some(recording.to_path_buf())
        }
    }
}
