//! `sledge-bench sweep`: a campaign over plant variations, in process on
//! every core, or the merge of its shards.

use std::path::{Path, PathBuf};

use anyhow::Result;

use sledge_bench::sweep::shard::ShardSpec;

use crate::stdout::out;

/// Run a campaign's runs over plant variations ([sweep] or [[variant]]s)
/// in process on every core: table, JSON, per-run CSV, heat map, spread
/// plot, worst-run MCAPs, a reproduce command per run.
#[derive(clap::Args, Debug)]
pub struct SweepArgs {
    /// Campaign file (TOML) with a [sweep] table or [[variant]]s.
    pub file: PathBuf,
    /// Output folder (default sledge-sweeps/NAME).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the whole result as JSON on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Worker threads (default: every core).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Run only shard I of N (runs with index % N == I, counted from 0),
    /// e.g. 0/4; `auto` (or `auto/N`) takes it from the job engine:
    /// Kubernetes Indexed Job, Slurm job array or GitLab parallel jobs.
    #[arg(long, value_parser = clap::value_parser!(ShardSpec), value_name = "I/N|auto[/N]")]
    pub shard: Option<ShardSpec>,
    /// Run on the shipped MSP430 image, emulated with the plant on its pins
    /// (default image: SLEDGE_FIRMWARE, else the workspace's `cargo xtask
    /// firmware` build, else next to this binary), instead of the
    /// host-compiled core: one emulator per thread.
    #[arg(long, value_name = "ELF")]
    pub board: Option<Option<PathBuf>>,
    /// With --board: run every run on the host-compiled core too, and list
    /// each run whose outcome differs, with the reason.
    #[arg(long, requires = "board")]
    pub compare: bool,
    /// MCAP recordings of the worst N runs (default: the file's `worst`).
    #[arg(long)]
    pub worst: Option<u32>,
    /// Merge shards of FILE (their --out folders or sweep.json files)
    /// instead of running: the outputs the whole sweep gives.
    #[arg(long, num_args = 1.., value_name = "SHARD", conflicts_with = "shard")]
    pub merge: Vec<PathBuf>,
}

impl SweepArgs {
    pub async fn run(self) -> Result<i32> {
        let SweepArgs {
            file,
            out,
            json,
            threads,
            shard,
            worst,
            merge,
            board,
            compare,
        } = self;
        let board = crate::firmware::resolve(board)?.flatten();
        // Refused once, before any run: not 600 runs each in error.
        if let Some(elf) = board.as_ref().filter(|p| !p.is_file()) {
            anyhow::bail!("--board {}: no such MSP430 image", elf.display());
        }
        if board.is_some() && !merge.is_empty() {
            anyhow::bail!("--merge takes the device from the shards: give it without --board");
        }
        let shard = match shard.map(ShardSpec::resolve).transpose()? {
            Some(s) => {
                if s.from.is_some() && !sledge_bench::console::quiet() {
                    sledge_bench::note!("{s}");
                }
                Some((s.index, s.count))
            }
            None => None,
        };
        let device = Device { board, compare };
        sweep_cmd(&file, out, json, threads, shard, worst, &merge, device).await
    }
}

/// Where the runs run: the host core, or the image (and the core beside it).
struct Device {
    board: Option<PathBuf>,
    compare: bool,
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
    device: Device,
) -> Result<i32> {
    use sledge_bench::sweep::{self, report as sr, Outcome};
    use std::io::IsTerminal;
    // Read, parsed and expanded once.
    let (campaign, bytes) = sledge_judge::campaign::Campaign::read(file)?;
    // Refused before its plans are made when they would not fit (R7).
    // Its plans are made run by run, but its results are held (R7): refused
    // before it starts when they would not fit.
    let file_arg = file.display().to_string();
    let per_run = tokio::task::block_in_place(|| sweep::result_bytes_per_run(&campaign, &file_arg));
    sledge_bench::budget::check_sweep(&campaign, per_run)?;
    // The campaign's name becomes one safe folder name (R2): never a path.
    let out = out.unwrap_or_else(|| {
        PathBuf::from("sledge-sweeps").join(sledge_record::file_component(&campaign.name))
    });
    let result = if merge.is_empty() {
        let opts = sweep::SweepOptions {
            file: file_arg,
            threads,
            shard,
            board: device.board,
            compare_core: device.compare,
        };
        let total = usize::try_from(campaign.run_count())?;
        let quiet = sledge_bench::console::quiet();
        if !quiet {
            sledge_bench::note!("sweep `{}`: {total} runs", campaign.name);
        }
        let terminal = std::io::stderr().is_terminal() && sledge_bench::console::color_stderr();
        let bar = (terminal && !quiet).then(|| {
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
                None if quiet => {}
                None => {
                    let f = done as f64 / total.max(1) as f64;
                    if f >= next_line || done == total {
                        sledge_bench::note!("  {done}/{total} runs");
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
        sledge_bench::note!(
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
        sweep::output::write_all(&out, &result, &campaign, Some((name, bytes)), n_worst)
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
    let written = written?;
    if !sledge_bench::console::quiet() {
        for p in written {
            sledge_bench::note!("wrote {}", p.display());
        }
        sledge_bench::note!("{}", result.throughput.summary());
    }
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
