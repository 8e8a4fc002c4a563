//! Robustness sweeps: a campaign's runs over many plant variations, in
//! process ([`lockstep`]), on every core (rayon), each run judged by the
//! evaluator and classified against what the physics allows
//! ([`feasibility`]): `pass`, `fail` (the controller), `infeasible` (no
//! controller could: the bound says why) or `error` (the bench).
//!
//! `sledge-bench sweep FILE` runs a campaign with a `[sweep]` table
//! ([`spec`]) or with `[[variant]]`s; the outputs are in [`report`].

pub mod board;
pub mod compare;
pub mod lockstep;
pub mod merge;
pub mod output;
pub mod record;
pub mod report;
pub mod shard;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use sledge_plant::{OverrideError, PlantOverrides};

use lockstep::Lockstep;
use sledge_judge::campaign::Campaign;
use sledge_judge::eval::{evaluate, Measurement, RunData, RunResult, Verdict};
use sledge_judge::feasibility::{self, Bound};
use sledge_judge::physics::Physics;
use sledge_judge::plan::{mode_name, RunPlan};

/// A sweep run's classification.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    Pass,
    /// Missed a demand the physics allows: the controller's fault.
    Fail,
    /// Missed only demands the physics of this plant rules out.
    Infeasible,
    /// The bench could not judge.
    Error,
}

impl Outcome {
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Pass => "pass",
            Outcome::Fail => "fail",
            Outcome::Infeasible => "infeasible",
            Outcome::Error => "error",
        }
    }
}

/// One run of a sweep, as every output reports it.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRun {
    /// Index in the campaign's run list (stable across shards).
    pub index: usize,
    pub run_name: String,
    pub controller: String,
    pub sequence: String,
    pub mode: &'static str,
    pub repetition: u32,
    pub seed: u64,
    /// The run's plant variations (campaign `[plant]` + its point).
    pub plant: PlantOverrides,
    /// Values of the swept keys, in the form they are swept in.
    pub swept: Vec<(String, f64)>,
    pub outcome: Outcome,
    /// The evaluator's verdict (`fail` for an infeasible run).
    pub verdict: Verdict,
    /// Physical bounds behind an `infeasible` (and any that also hold for a fail).
    pub bounds: Vec<Bound>,
    pub measurements: Vec<Measurement>,
    pub errors: Vec<String>,
    /// Simulated time of the run, s.
    pub sim_s: f64,
    /// The one command that reproduces it on the virtual device over the PTY.
    pub reproduce: String,
    /// `sweep --board --compare`: the same run on the host-compiled core.
    pub core: Option<compare::CoreSide>,
}

impl SweepRun {
    /// Largest value among measurements named `prefix[...]`.
    pub fn worst(&self, prefix: &str) -> Option<f64> {
        self.measurements
            .iter()
            .filter(|m| m.id().kind == prefix && m.value.is_finite())
            .map(|m| m.value)
            .reduce(f64::max)
    }
}

/// What the sweep needs besides the campaign.
#[derive(Debug, Clone, Default)]
pub struct SweepOptions {
    /// The campaign file as given on the command line (for reproduce commands).
    pub file: String,
    /// Worker threads (0 = every core).
    pub threads: usize,
    /// Run only indices `i` with `i % n == shard` (`(shard, n)`).
    pub shard: Option<(usize, usize)>,
    /// Run on this MSP430 image, emulated, instead of the host-compiled core.
    pub board: Option<PathBuf>,
    /// With `board`: run each on the host-compiled core too, side by side.
    pub compare_core: bool,
}

/// Throughput of one sweep.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Throughput {
    pub runs: usize,
    pub threads: usize,
    pub simulated_s: f64,
    pub wall_s: f64,
    pub cpu_s: f64,
}

impl Throughput {
    pub fn per_wall_s(&self) -> f64 {
        self.simulated_s / self.wall_s.max(1e-9)
    }
    pub fn per_cpu_s(&self) -> f64 {
        self.simulated_s / self.cpu_s.max(1e-9)
    }
    pub fn summary(&self) -> String {
        format!(
            "{} runs, {:.0} simulated s in {:.2} s wall on {} threads: {:.0}× real time (wall), {:.0}× per CPU s ({:.2} CPU s)",
            self.runs,
            self.simulated_s,
            self.wall_s,
            self.threads,
            self.per_wall_s(),
            self.per_cpu_s(),
            self.cpu_s
        )
    }
}

/// Every run of a sweep, in index order, and the figures.
#[derive(Debug, Clone, Serialize)]
pub struct SweepResult {
    pub name: String,
    pub runs: Vec<SweepRun>,
    pub throughput: Throughput,
    /// Swept keys, in file order.
    pub axes: Vec<String>,
    pub heatmap: Option<(String, String)>,
    pub worst: u32,
    /// Runs of the whole campaign (a shard has fewer in `runs`).
    pub runs_total: usize,
    /// `(I, N)` when this is shard I of N.
    pub shard: Option<(usize, usize)>,
    /// SHA-256 of the campaign's expanded run list ([`plans_fingerprint`]):
    /// shards merge only with the runs they were cut from.
    pub plans_sha256: String,
    /// How many shard results were merged into this one (0: run here).
    pub merged_shards: usize,
    /// The image the runs ran on (`sweep --board`); `None`: the host core.
    pub board: Option<PathBuf>,
}

/// SHA-256 (hex) of a campaign's run list: the same for the same runs,
/// whatever the file's comments or layout, different when any plan,
/// plant, seed or limit differs.
/// Takes the plans one at a time: a campaign's are made as they are
/// hashed, never held together (R7).
pub fn plans_fingerprint<P: std::borrow::Borrow<RunPlan>>(
    plans: impl IntoIterator<Item = P>,
) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    for p in plans {
        // A plan always serializes (plain data); an error would hash as empty.
        h.update(serde_json::to_vec(p.borrow()).unwrap_or_default());
        h.update([0u8]);
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

/// CPU time of this process (user + system), s.
pub fn process_cpu_s() -> f64 {
    use nix::sys::resource::{getrusage, UsageWho};
    getrusage(UsageWho::RUSAGE_SELF)
        .map(|u| {
            let t = |tv: nix::sys::time::TimeVal| tv.tv_sec() as f64 + tv.tv_usec() as f64 * 1e-6;
            t(u.user_time()) + t(u.system_time())
        })
        .unwrap_or(f64::NAN)
}

/// The virtual device a plan runs on (as `sledge-bench run` starts its
/// built-in device; a test holds the two equal).
pub fn sim_config(plan: &RunPlan) -> Result<sledge_virtual::SimConfig, OverrideError> {
    sledge_virtual::SimConfig::of_plan(plan.plant_seed.unwrap_or(0), &plan.plant)
}

/// Runs `plan` in lock step and judges it; `keep_bytes` keeps the wire
/// bytes for an MCAP.
pub fn run_one(plan: &RunPlan, keep_bytes: bool) -> (RunResult, RunData, Option<Lockstep>, f64) {
    run_on(plan, sim_config(plan), keep_bytes)
}

/// [`run_one`] on the device `config` built for `plan`.
fn run_on(
    plan: &RunPlan,
    config: Result<sledge_virtual::SimConfig, OverrideError>,
    keep_bytes: bool,
) -> (RunResult, RunData, Option<Lockstep>, f64) {
    match config {
        Ok(config) => {
            let plant = config.plant.clone();
            let (data, ls) = Lockstep::new(config, keep_bytes).run(plan);
            let r = sledge_judge::eval::evaluate_on(plan, &data, &plan.limits, plant);
            let s = ls.sim_seconds();
            (r, data, Some(ls), s)
        }
        Err(e) => {
            let data = RunData {
                bench_error: Some(format!("plant: {e}")),
                ..RunData::default()
            };
            (evaluate(plan, &data, &plan.limits), data, None, 0.0)
        }
    }
}

/// Judges `r` against the physics of its plant (`None`: a plant the
/// device could not be built with, an error).
pub fn classify(plan: &RunPlan, r: &RunResult, phys: Option<&Physics>) -> (Outcome, Vec<Bound>) {
    let Some(phys) = phys else {
        return (Outcome::Error, Vec::new());
    };
    let (bounds, stuck) = feasibility::explain(plan, r, phys);
    let outcome = match r.verdict {
        Verdict::Pass => Outcome::Pass,
        Verdict::Error if stuck => Outcome::Infeasible,
        Verdict::Error => Outcome::Error,
        Verdict::Fail => {
            let all_explained = r
                .failed_measurements()
                .all(|m| bounds.iter().any(|b| b.measurement == m.name));
            if all_explained {
                Outcome::Infeasible
            } else {
                Outcome::Fail
            }
        }
    };
    let bounds = if stuck && bounds.is_empty() {
        vec![Bound {
            measurement: "break-away".into(),
            why: sledge_judge::physics::stuck_why(phys),
        }]
    } else {
        bounds
    };
    (outcome, bounds)
}

fn shell_quote(s: &str) -> String {
    if s.chars()
        .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The command that reruns `plan` of `file` over the PTY (on the emulated
/// `board` when the sweep ran there).
pub fn reproduce_command(file: &str, plan: &RunPlan, board: Option<&Path>) -> String {
    let board = board.map_or_else(String::new, |b| {
        format!("--board {} ", shell_quote(&b.display().to_string()))
    });
    format!(
        "sledge-bench run {board}--campaign {} --only {}",
        shell_quote(file),
        shell_quote(&plan.run_name)
    )
}

/// Runs every plan of `campaign` or of the shard on the thread pool. Each
/// worker makes its run's plan from the index when it starts it: the
/// campaign's plans are never all in memory (R7), only the results.
pub fn run_sweep(
    campaign: &Campaign,
    opts: &SweepOptions,
    mut on_progress: impl FnMut(usize, usize) + Send,
) -> Result<SweepResult, rayon::ThreadPoolBuildError> {
    // `parse` bounds a campaign to MAX_RUNS, far below usize::MAX.
    let runs_total = usize::try_from(campaign.run_count()).unwrap_or(usize::MAX);
    let plans_sha256 = plans_fingerprint(campaign.plan_iter());
    let plans: Vec<usize> = (0..runs_total)
        .filter(|i| opts.shard.is_none_or(|(k, n)| i % n == k))
        .collect();
    let axes = axes_of(campaign);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads)
        .build()?;
    let threads = pool.current_num_threads();
    let total = plans.len();
    let done = AtomicUsize::new(0);
    let finished = AtomicBool::new(false);
    let started = Instant::now();
    let cpu0 = process_cpu_s();
    let runs: Vec<SweepRun> = std::thread::scope(|scope| {
        // The progress is looked at every 50 ms: a wake-up per run (a
        // channel) cost the workers context switches.
        let progress = scope.spawn(|| {
            let mut shown = 0;
            loop {
                let last = finished.load(Ordering::Acquire);
                let n = done.load(Ordering::Relaxed);
                if n != shown {
                    on_progress(n, total);
                    shown = n;
                }
                if last {
                    return;
                }
                std::thread::park_timeout(Duration::from_millis(50));
            }
        });
        let runs = pool.install(|| {
            plans
                .par_iter()
                .filter_map(|&index| {
                    let plan = campaign.plan_at(index as u64)?;
                    let run = match &opts.board {
                        None => sweep_run(index, &plan, &opts.file, &axes),
                        Some(elf) => {
                            let mut run = describe(
                                index,
                                &plan,
                                &opts.file,
                                &axes,
                                judge_plan_on_board(&plan, elf),
                                Some(elf),
                            );
                            if opts.compare_core {
                                run.core = Some(compare::CoreSide::of(judge_plan(&plan)));
                            }
                            run
                        }
                    };
                    done.fetch_add(1, Ordering::Relaxed);
                    Some(run)
                })
                .collect()
        });
        finished.store(true, Ordering::Release);
        progress.thread().unpark();
        runs
    });
    let throughput = Throughput {
        runs: runs.len(),
        threads,
        simulated_s: runs.iter().map(|r| r.sim_s).sum(),
        wall_s: started.elapsed().as_secs_f64(),
        cpu_s: process_cpu_s() - cpu0,
    };
    Ok(SweepResult {
        name: campaign.name.clone(),
        runs,
        throughput,
        heatmap: heatmap_of(campaign, &axes),
        worst: campaign.sweep.as_ref().map_or(0, |s| s.worst),
        axes,
        runs_total,
        shard: opts.shard,
        plans_sha256,
        merged_shards: 0,
        board: opts.board.clone(),
    })
}

/// The swept keys of `campaign`, in file order (`[sweep]` axes, else the
/// keys its `[[variant]]`s set).
pub fn axes_of(campaign: &Campaign) -> Vec<String> {
    match &campaign.sweep {
        Some(s) => s.axes().iter().map(|a| a.key()).collect(),
        None => {
            let mut keys: Vec<String> = Vec::new();
            for v in &campaign.variants {
                for (p, s) in v.overrides.iter() {
                    let k = match s {
                        sledge_plant::Setting::Absolute(_) => p.absolute_key(),
                        sledge_plant::Setting::Scale(_) => p.scale_key().to_string(),
                    };
                    if !keys.contains(&k) {
                        keys.push(k);
                    }
                }
            }
            keys
        }
    }
}

/// The heat map's two keys: the file's `heatmap`, else the first two axes.
fn heatmap_of(campaign: &Campaign, axes: &[String]) -> Option<(String, String)> {
    campaign
        .sweep
        .as_ref()
        .and_then(|s| s.heatmap.clone())
        .or_else(|| match axes {
            [x, y, ..] => Some((x.clone(), y.clone())),
            _ => None,
        })
}

/// Value of swept key `key` in `o` (the setting as given).
fn swept_value(o: &PlantOverrides, key: &str) -> Option<f64> {
    let (p, _) = sledge_plant::Param::from_key(key)?;
    match o.get(p)? {
        sledge_plant::Setting::Absolute(v) | sledge_plant::Setting::Scale(v) => Some(v),
    }
}

/// What a sweep of `c` holds per run, bytes: the largest of its sampled
/// plans run and judged, its record's JSON × 7/4 (in memory against JSON:
/// 7.13 / 4.79 KB in `benches/sweep.rs`, with a margin; `tests/sweep_memory.rs` holds a
/// sweep to it), plus the reproduce command's file name.
pub fn result_bytes_per_run(c: &Campaign, file: &str) -> u64 {
    let sample = crate::budget::sample_plans(c);
    fn json_len(v: &impl Serialize) -> u64 {
        serde_json::to_vec(v).map_or(0, |v| v.len() as u64)
    }
    let Some(plan) = sample.iter().max_by_key(|p| json_len(*p)) else {
        return 0;
    };
    let run = sweep_run(0, plan, file, &axes_of(c));
    json_len(&run) * 7 / 4
        + file.len() as u64
        // Controller names differ in length; the longest counts, twice (name and run name).
        + 2 * c.controllers.iter().map(|k| k.name.len() as u64).max().unwrap_or(0)
}

fn sweep_run(index: usize, plan: &RunPlan, file: &str, axes: &[String]) -> SweepRun {
    describe(index, plan, file, axes, judge_plan(plan), None)
}

/// [`judge_plan`] on the MSP430 image `elf`, emulated with the same plant:
/// the same host side, evaluator and physics.
pub fn judge_plan_on_board(plan: &RunPlan, elf: &Path) -> Judged {
    let config = sim_config(plan);
    let phys = config
        .as_ref()
        .ok()
        .map(|c| Physics::of(&c.plant, &plan.sim_setup));
    let (result, _data, _ls, sim_s) = run_on_board(plan, config, elf, false);
    Judged::of(plan, result, phys.as_ref(), sim_s)
}

/// [`run_one`] on the MSP430 image `elf`, emulated.
pub fn run_one_on_board(
    plan: &RunPlan,
    elf: &Path,
    keep_bytes: bool,
) -> (RunResult, RunData, Option<Lockstep<board::Board>>, f64) {
    run_on_board(plan, sim_config(plan), elf, keep_bytes)
}

fn run_on_board(
    plan: &RunPlan,
    config: Result<sledge_virtual::SimConfig, OverrideError>,
    elf: &Path,
    keep_bytes: bool,
) -> (RunResult, RunData, Option<Lockstep<board::Board>>, f64) {
    let failed = |why: String| {
        let data = RunData {
            bench_error: Some(why),
            ..RunData::default()
        };
        (evaluate(plan, &data, &plan.limits), data, None, 0.0)
    };
    let config = match config {
        Ok(c) => c,
        Err(e) => return failed(format!("plant: {e}")),
    };
    let plant = config.plant.clone();
    match board::Board::new(config, elf, keep_bytes) {
        Ok(b) => {
            let (data, ls) = Lockstep::on(b, keep_bytes).run(plan);
            let r = sledge_judge::eval::evaluate_on(plan, &data, &plan.limits, plant);
            let s = ls.sim_seconds();
            (r, data, Some(ls), s)
        }
        Err(e) => failed(format!("emulated board: {e}")),
    }
}

/// Runs `plan` in process and judges it, physics included: what a sweep
/// records of one run.
pub fn judge_plan(plan: &RunPlan) -> Judged {
    // The plant is built once a run: for the device, the evaluator and
    // the physics.
    let config = sim_config(plan);
    let phys = config
        .as_ref()
        .ok()
        .map(|c| Physics::of(&c.plant, &plan.sim_setup));
    let (result, _data, _ls, sim_s) = run_on(plan, config, false);
    Judged::of(plan, result, phys.as_ref(), sim_s)
}

/// What a run's judgement adds to its plan: all a shard's file must keep.
#[derive(Debug, Clone)]
pub struct Judged {
    pub outcome: Outcome,
    pub verdict: Verdict,
    pub bounds: Vec<Bound>,
    pub measurements: Vec<Measurement>,
    pub errors: Vec<String>,
    pub sim_s: f64,
}

impl Judged {
    /// `result` of `plan`, classified against the physics of its plant.
    fn of(plan: &RunPlan, result: RunResult, phys: Option<&Physics>, sim_s: f64) -> Judged {
        let (outcome, bounds) = classify(plan, &result, phys);
        Judged {
            outcome,
            verdict: result.verdict,
            bounds,
            measurements: result.measurements,
            errors: result.errors,
            sim_s,
        }
    }
}

/// The report's view of run `index` (`plan`) of the campaign `file`.
fn describe(
    index: usize,
    plan: &RunPlan,
    file: &str,
    axes: &[String],
    j: Judged,
    board: Option<&Path>,
) -> SweepRun {
    SweepRun {
        index,
        run_name: plan.run_name.clone(),
        controller: plan.controller_name.clone(),
        sequence: plan.sequence.name(),
        mode: mode_name(plan.mode),
        repetition: plan.repetition,
        seed: plan.plant_seed.unwrap_or(0),
        plant: plan.plant.clone(),
        swept: axes
            .iter()
            .filter_map(|k| swept_value(&plan.plant, k).map(|v| (k.clone(), v)))
            .collect(),
        outcome: j.outcome,
        verdict: j.verdict,
        bounds: j.bounds,
        measurements: j.measurements,
        errors: j.errors,
        sim_s: j.sim_s,
        reproduce: reproduce_command(file, plan, board),
        core: None,
    }
}

#[cfg(test)]
mod closed_loop_tests;

#[cfg(test)]
mod tests {
    use super::*;

    const CAMPAIGN: &str = r#"
name = "feas"
sequences = ["fast-travel"]

[[controller]]
preset = "pi-anti-windup"

[[variant]]
name = "nominal"

[[variant]]
# 10 V: top speed 0.57 m/s, no controller travels 0.5 m in 0.8 s. (At
# 9-9.5 V the saturated PI also arrives at slot 1 above 0.3 m/s: a fail.)
name = "weak"
supply_v = 10

[[variant]]
# 20 N of stiction against 8.2 N of stall force: it cannot move at all.
name = "stuck"
f_static_n = 20

[[variant]]
# Physically fine (14 V, nominal mass), but the sledge drags 2× Coulomb.
name = "sticky"
f_coulomb = 2
"#;

    #[test]
    fn the_judges_plant_is_the_sweeps_and_the_clis_device() {
        for text in [
            "",
            "supply_v=10",
            "supply=1.2",
            "m_total=0.7,f_coulomb=1.3",
            "slot_pitch_m=0.08,layout_angle_deg=-90",
            "compute_delay=1.5",
            "encoder_counts_per_rev=500",
        ] {
            let overrides: PlantOverrides = text.parse().unwrap();
            let plan = RunPlan {
                plant: overrides.clone(),
                ..a_plan()
            };
            let sweep = sim_config(&plan).unwrap();
            // What `run` starts as its built-in device (the CLI's path).
            let cli = sledge_virtual::VirtualArgs {
                seed: 0,
                plant: vec![overrides.clone()],
                ..Default::default()
            }
            .config()
            .unwrap()
            .sim;
            let judge = sledge_judge::physics::plant_of(&overrides).unwrap();
            assert_eq!(judge, sweep.plant, "{text}");
            assert_eq!(cli.plant, sweep.plant, "{text}");
            assert_eq!(
                (cli.seed, cli.compute_delay_us, cli.baud, cli.encoder_study),
                (
                    sweep.seed,
                    sweep.compute_delay_us,
                    sweep.baud,
                    sweep.encoder_study
                ),
                "{text}"
            );
            assert_eq!(
                cli.device.slot_pitch_um, sweep.device.slot_pitch_um,
                "{text}"
            );
        }
    }

    fn a_plan() -> RunPlan {
        sledge_judge::sequences::builtin(
            "fast-travel",
            "pi",
            sledge_judge::plan::controller_preset("pi").unwrap(),
        )
        .unwrap()
        .remove(0)
    }

    fn sweep(text: &str) -> SweepResult {
        let c = Campaign::parse(text, "feas.toml").unwrap_or_else(|e| panic!("{e}"));
        let opts = SweepOptions {
            file: "feas.toml".into(),
            threads: 2,
            shard: None,
            ..Default::default()
        };
        run_sweep(&c, &opts, |_, _| {}).unwrap()
    }

    #[test]
    fn infeasible_is_told_apart_from_fail_in_every_output() {
        let r = sweep(CAMPAIGN);
        let by = |name: &str| {
            r.runs
                .iter()
                .find(|x| x.run_name.contains(&format!("/{name}/")))
                .unwrap_or_else(|| panic!("{name}"))
        };
        assert_eq!(by("nominal").outcome, Outcome::Pass);
        let weak = by("weak");
        assert_eq!(
            weak.outcome,
            Outcome::Infeasible,
            "{:#?}",
            weak.measurements
        );
        assert_eq!(weak.verdict, Verdict::Fail, "the evaluator says fail");
        assert!(
            weak.bounds
                .iter()
                .any(|b| b.why.contains("minimum travel time")),
            "{:?}",
            weak.bounds
        );
        let stuck = by("stuck");
        assert_eq!(stuck.outcome, Outcome::Infeasible, "{:?}", stuck.errors);
        assert!(stuck.bounds[0].why.contains("cannot break the sledge away"));
        let sticky = by("sticky");
        // Still within the physics: whatever it measures is the controller's.
        assert_ne!(sticky.outcome, Outcome::Infeasible, "{:?}", sticky.bounds);

        let csv = report::to_csv(&r);
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(rows.len(), 1 + 4);
        let outcome_col = rows[0].split(',').position(|h| h == "outcome").unwrap();
        let weak_row = rows.iter().find(|l| l.contains("/weak/")).unwrap();
        assert_eq!(weak_row.split(',').nth(outcome_col), Some("infeasible"));
        let json = report::to_json(&r);
        assert_eq!(json["groups"][0]["infeasible"], 2);
        assert_eq!(
            json["groups"][0]["pass"].as_u64().unwrap()
                + json["groups"][0]["fail"].as_u64().unwrap()
                + json["groups"][0]["error"].as_u64().unwrap(),
            2
        );
        let weak_json = json["runs"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["run_name"].as_str().unwrap().contains("/weak/"))
            .unwrap();
        assert_eq!(weak_json["outcome"], "infeasible");
        assert_eq!(weak_json["verdict"], "fail");
        let table = report::table(&r);
        assert!(table.contains("infeasible"), "{table}");
        // Pass rate is over the feasible runs: 2 feasible runs here.
        let c = report::counts(r.runs.iter());
        assert_eq!(c.infeasible, 2);
        assert_eq!(c.pass_rate().unwrap(), c.pass as f64 / 2.0, "{c:?}");
        // Homing from power-up, then 1 -> 6 -> 1 with the clamps.
        assert!(by("nominal").sim_s > 3.0, "{}", by("nominal").sim_s);
        assert!(r.throughput.simulated_s >= r.runs.iter().map(|x| x.sim_s).sum::<f64>() - 1e-9);
    }

    #[test]
    fn heat_map_marks_infeasible_cells_and_sweeps_are_reproducible() {
        let text = r#"
name = "hm"
sequences = ["fast-travel"]
[[controller]]
preset = "pi-anti-windup"
[sweep]
seed = 4
[sweep.grid]
supply_v = [9, 14]
m_total = [0.9, 1.1]
"#;
        let a = sweep(text);
        let svg = report::heatmap_svg(&a, "m_total", "supply_v").unwrap();
        assert!(svg.contains("class=\"cell infeasible\""), "{svg}");
        assert!(svg.contains("class=\"cell pass\""), "{svg}");
        assert!(report::spread_svg(&a).contains("class=\"run pass\""));
        // Same file, same runs: seeds, plants, measurements, outcomes.
        let b = sweep(text);
        let key = |r: &SweepResult| {
            r.runs
                .iter()
                .map(|x| {
                    (
                        x.seed,
                        x.plant.to_text(),
                        format!("{:?}", x.measurements),
                        x.outcome,
                    )
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(key(&a), key(&b));
        // A shard gives exactly its share of the whole.
        let c = Campaign::parse(text, "hm.toml").unwrap();
        let opts = SweepOptions {
            file: "hm.toml".into(),
            threads: 1,
            shard: Some((1, 2)),
            ..Default::default()
        };
        let shard = run_sweep(&c, &opts, |_, _| {}).unwrap();
        let whole: Vec<_> = key(&a).into_iter().skip(1).step_by(2).collect();
        assert_eq!(key(&shard), whole);
    }
}
