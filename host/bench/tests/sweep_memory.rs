//! A sweep's memory (R7), counted by the allocator: it holds its results,
//! about what `result_bytes_per_run` promises (what the budget check uses),
//! and never the campaign's expanded plans.

use sledge_bench::sweep::{result_bytes_per_run, run_sweep, SweepOptions};
use sledge_judge::campaign::Campaign;

#[path = "support/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

#[test]
fn a_sweep_holds_its_results_not_its_plans() {
    // Long run names and a defined sequence with many steps: plans of a
    // few KB each, so holding them all would show.
    let mut text = String::from(
        "name = \"memory-of-a-sweep-with-a-long-name\"\nrepetitions = 2\n\
         sequences = [\"slot-tour\"]\n\
         [[sequence]]\nname = \"slot-tour\"\nmode = \"fast\"\nsteps = [",
    );
    for k in 0..24 {
        text += &format!("{{ wait_ms = {} }}, ", 1 + k);
    }
    text += "{ move_to = 6 }]\n[[controller]]\nname = \"a-controller-with-a-long-name\"\npreset = \"pi-anti-windup\"\n\
             [sweep]\nseed = 3\nsamples = 400\n[sweep.random]\nm_total = { uniform = [0.9, 1.1] }\n";
    let c = Campaign::parse(&text, "memory.toml").unwrap();
    let runs = c.run_count() as usize;
    assert_eq!(runs, 800);
    let plans_bytes: usize = c
        .plan_iter()
        .map(|p| serde_json::to_vec(&p).unwrap().len())
        .sum();
    let promised = result_bytes_per_run(&c, "memory.toml") as usize;
    let opts = SweepOptions {
        file: "memory.toml".into(),
        threads: 2,
        shard: None,
        ..Default::default()
    };
    let before = counting_alloc::start();
    let r = run_sweep(&c, &opts, |_, _| {}).unwrap();
    let (held, peak) = counting_alloc::now();
    assert_eq!(r.runs.len(), runs);
    let held = held.saturating_sub(before);
    let transient = peak.saturating_sub(before).saturating_sub(held);
    // What the budget check assumed per run covers what the result holds,
    // and is not wildly above it.
    assert!(
        held <= promised * runs,
        "held {held} B > {promised} B × {runs}"
    );
    assert!(
        held * 3 >= promised * runs,
        "held {held} B, far below {promised} B × {runs}"
    );
    // Above the results, the sweep's peak is its threads' runs in flight
    // (a simulation each, the fingerprint's one plan), not the campaign.
    assert!(
        transient < plans_bytes / 2,
        "{transient} B above the results at the peak, the plans are {plans_bytes} B"
    );
}
