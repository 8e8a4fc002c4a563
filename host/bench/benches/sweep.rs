//! Throughput of `sledge-bench sweep`: fast-travel runs from power-up
//! (homing, 1 → 6 → 1 with the clamps), each its own plant (mass and
//! Coulomb friction ±30 %, Monte Carlo), in process on every core, once
//! with the fixed-step integrator and once with the exact one, in the same
//! process.
//!
//! `cargo bench -p sledge-bench --bench sweep` prints, per integrator:
//! simulated seconds per wall second (all cores) and per CPU second, runs
//! per second, the wall time a 10,000-run sweep would take at that rate,
//! and how many verdicts the two integrators agree on.
//! `SWEEP_BENCH_RUNS=N` sets the runs per integrator (default 1,000);
//! `SWEEP_BENCH_ONLY=fixed|exact` runs one integrator only (profiling).
//! Memory (R7): the heap's peak during each sweep and what its result
//! holds, per run (a counting allocator), beside what the expanded plans
//! alone would take (the budget's estimate): the plans are made run by
//! run, only the results are held.

use sledge_bench::sweep::{run_sweep, SweepOptions, SweepResult};
use sledge_judge::campaign::Campaign;

fn campaign(runs: usize, integrator: u8) -> Campaign {
    let text = format!(
        r#"
name = "bench"
sequences = ["fast-travel"]
[[controller]]
preset = "pi-anti-windup"
[plant]
integrator_kind = {integrator}
[sweep]
seed = 11
samples = {runs}
[sweep.random]
m_total = {{ uniform = [0.7, 1.3] }}
f_coulomb = {{ uniform = [0.7, 1.3] }}
"#
    );
    Campaign::parse(&text, "bench.toml").expect("bench campaign")
}

#[path = "../tests/support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

fn run(runs: usize, integrator: u8) -> SweepResult {
    let c = campaign(runs, integrator);
    let opts = SweepOptions {
        file: "bench.toml".into(),
        threads: 0,
        shard: None,
        ..Default::default()
    };
    run_sweep(&c, &opts, |_, _| {}).expect("thread pool")
}

/// FNV-1a over every run's outcome and measurements: an optimisation that
/// must not change results keeps it.
fn digest(r: &SweepResult) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for run in &r.runs {
        let text = format!("{:?}{:?}{:?}", run.outcome, run.measurements, run.sim_s);
        for b in text.bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

fn main() {
    let runs: usize = std::env::var("SWEEP_BENCH_RUNS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1_000);
    let only = std::env::var("SWEEP_BENCH_ONLY").ok();
    let mut results = Vec::new();
    for (name, key, kind) in [
        ("fixed-step (50 µs)", "fixed", 0u8),
        (
            "exact (≤ 1 ms; resting, creeping, cruising: 4 ms)",
            "exact",
            1,
        ),
    ] {
        if only.as_deref().is_some_and(|o| o != key) {
            continue;
        }
        let before = counting_alloc::start();
        let r = run(runs, kind);
        let (held, peak) = counting_alloc::now();
        let t = r.throughput;
        let per_run_wall = t.wall_s / t.runs.max(1) as f64;
        println!("sweep, {name}:");
        println!("  {}", t.summary());
        println!(
            "  {:.0}× real time per core (simulated s per CPU s), {:.0} runs/s, {:.1} s simulated per run",
            t.per_cpu_s(),
            t.runs as f64 / t.wall_s,
            t.simulated_s / t.runs.max(1) as f64
        );
        println!(
            "  10,000 runs would take {:.1} s of wall time on these {} threads",
            per_run_wall * 10_000.0,
            t.threads
        );
        println!(
            "  digest of every run's outcome and measurements: {:016x} (same code, same digest)",
            digest(&r)
        );
        let plans_per_run = sledge_bench::budget::estimate(&campaign(runs, kind)).per_run;
        let json_per_run = r
            .runs
            .iter()
            .map(|x| serde_json::to_vec(x).map_or(0, |v| v.len()))
            .sum::<usize>() as f64
            / 1024.0
            / r.runs.len().max(1) as f64;
        let per_run = |b: usize| b.saturating_sub(before) as f64 / 1024.0 / t.runs.max(1) as f64;
        println!(
            "  heap: peak {:.1} MiB during the sweep, {:.2} KB per run at the peak, {:.2} KB per run held in the result ({:.2} KB as JSON); the expanded plans alone would be {:.2} KB per run more",
            peak.saturating_sub(before) as f64 / 1048576.0,
            per_run(peak),
            per_run(held),
            json_per_run,
            plans_per_run as f64 / 1024.0
        );
        results.push(r);
    }
    let [a, b] = &results[..] else { return };
    let same = a
        .runs
        .iter()
        .zip(&b.runs)
        .filter(|(x, y)| x.outcome == y.outcome)
        .count();
    println!(
        "outcomes agree on {same} of {} runs (pass/fail/infeasible/error)",
        a.runs.len()
    );
}
