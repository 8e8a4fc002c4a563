//! A sweep's memory (R7), counted by the allocator: it holds its results,
//! about what `result_bytes_per_run` promises (what the budget check uses),
//! and never the campaign's expanded plans.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use sledge_bench::sweep::{result_bytes_per_run, run_sweep, SweepOptions};
use sledge_judge::campaign::Campaign;

struct Counting;

static IN_USE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call goes to `System` unchanged; only counters are added.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = IN_USE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        IN_USE.fetch_sub(layout.size(), Ordering::Relaxed);
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            IN_USE.fetch_sub(layout.size(), Ordering::Relaxed);
            let now = IN_USE.fetch_add(new_size, Ordering::Relaxed) + new_size;
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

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
    let before = IN_USE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let r = run_sweep(&c, &opts, |_, _| {}).unwrap();
    let (held, peak) = (IN_USE.load(Ordering::Relaxed), PEAK.load(Ordering::Relaxed));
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
