//! `sledge-bench identify`: the plant identified through the ordinary
//! protocol (Sec. 4), a parameter file and its fit report written.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use sledge_judge::plan::RunPlan;

use crate::local::{run_local, BuiltIn};
use crate::port::PortArgs;

/// Identify the plant (Sec. 4): open-loop steps, braking, an added mass
/// and a break-away ramp through the ordinary protocol; writes the
/// parameter file, a fit report and the recordings.
#[derive(clap::Args, Debug)]
pub struct IdentifyArgs {
    #[command(flatten)]
    pub port: PortArgs,
    /// Parameter file to write.
    #[arg(long, default_value = "identified.toml")]
    pub params_out: PathBuf,
    /// What telemetry cannot measure (r_M, L_a, supply, sledge mass)
    /// comes from this file; default: the paper's values.
    #[arg(long)]
    pub base: Option<PathBuf>,
    /// The known mass for eq. (14), g.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u16).range(20..=2000))]
    pub added_mass_g: u16,
    /// A board: do not wait for the operator to put the mass on (it is
    /// already prepared, e.g. by a fixture).
    #[arg(long)]
    pub yes: bool,
    /// Recordings folder.
    #[arg(long, env = "SLEDGE_OUT", default_value = "sledge-recordings")]
    pub out: PathBuf,
    /// Built-in virtual device: plant variations (`KEY=VALUE,…`, as `virtual --plant`).
    #[arg(long = "plant", value_name = "KEY=VALUE,…")]
    pub plant: Vec<sledge_plant::PlantOverrides>,
    /// Built-in virtual device: simulated seconds per wall second, or `max`.
    #[arg(long, default_value = "max")]
    pub speed: sledge_virtual::Speed,
    /// Built-in virtual device: plant noise seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Built-in device: the emulated board, this MSP430 image (default:
    /// SLEDGE_FIRMWARE, else the workspace's `cargo xtask firmware` build
    /// from the current directory up, else next to this binary) in the emulator with the
    /// plant (`--plant`) on its pins: identify's board path (the
    /// image's protocol, timing and ADC) without a board.
    #[arg(long, value_name = "ELF")]
    pub board: Option<Option<PathBuf>>,
}

impl IdentifyArgs {
    pub async fn run(self) -> Result<i32> {
        let IdentifyArgs {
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
        } = self;
        let board = crate::firmware::resolve(board)?;
        let port = if board.is_some() {
            port.without_env()
        } else {
            port
        };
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
}

/// Waits for the operator (a board has no simulation command for the mass).
fn operator(prompt: &str, yes: bool) -> Result<()> {
    if yes {
        sledge_bench::note!("{prompt} (--yes: not waiting)");
        return Ok(());
    }
    sledge_bench::note!("{prompt}, then press Enter");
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
    let run = |mut plan: RunPlan, phase: (usize, usize)| {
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
            let (outs, stopped) = run_local(
                vec![plan],
                spec,
                port.baud,
                out,
                built_in,
                None,
                None,
                Some(phase),
            )
            .await?;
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
    // Counted as phases of the whole: the probe, then its plans (the
    // coast-down only where the probe allows it: 5 or 4 in all).
    let (probe_plan, moves) = ident_cmd::probe_plan();
    let o = run(probe_plan, (0, ident_cmd::MAX_PHASES)).await?;
    recordings.extend(o.recording.clone());
    let probe = ident_cmd::probe(&o.data, moves, &base)
        .map_err(|e| anyhow::anyhow!("identify-probe: {e}"))?;
    let design =
        ident_cmd::StepDesign::for_probe(&probe, &base, added_mass_g, !board).map_err(|e| {
            anyhow::anyhow!("identify-probe: the bench cannot be identified open loop: {e}")
        })?;
    sledge_bench::note!("identify-probe: {}", design.note);
    let added_mass_g = design.mass_g;
    let plans = ident_cmd::plans(!board, &design);
    let phases = 1 + plans.len();
    for (k, (plan, tags)) in plans.into_iter().enumerate() {
        let mass_run = plan.run_name == "identify-added-mass";
        if board && mass_run {
            operator(&format!("put the {added_mass_g} g mass on the sledge"), yes)?;
        }
        let name = plan.run_name.clone();
        let o = run(plan, (1 + k, phases)).await?;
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
    crate::stdout::out(&text)?;
    sledge_bench::say!(
        "parameters: {}\nreport: {}",
        params_out.display(),
        report_path.display()
    );
    Ok(0)
}
