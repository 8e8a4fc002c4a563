//! How long re-judging an hour of 250 Hz telemetry takes (target: < 1 s).
//!
//! `cargo bench -p sledge-bench --bench evaluate` prints the figures.

use std::time::{Duration, Instant};

use sledge_judge::eval::synth::{run_data, SynthConfig};
use sledge_judge::eval::{evaluate, Limits};
use sledge_judge::plan::{controller_preset, SequenceKind, Step};
use sledge_judge::sequences::plan_for;
use sledge_protocol::ModeRequest;

const HOUR_SAMPLES: usize = 3_600 * 250;

fn main() {
    let controller = controller_preset("pi-anti-windup").expect("preset");
    let mut plan = plan_for(
        SequenceKind::SlowTravel,
        ModeRequest::Slow,
        "pi-anti-windup",
        controller,
        1,
    )
    .expect("plan");
    // Repeat the 1 → 6 → 1 body until the synthetic run covers an hour.
    let body: Vec<Step> = plan.steps[3..].to_vec();
    let mut data = run_data(&plan, SynthConfig::default());
    while data.telemetry.len() < HOUR_SAMPLES {
        let reps = (HOUR_SAMPLES / data.telemetry.len().max(1)).max(1);
        for _ in 0..reps {
            plan.steps.extend_from_slice(&body);
        }
        data = run_data(
            &plan,
            SynthConfig {
                oscillation_fraction: 0.05,
                ..SynthConfig::default()
            },
        );
    }
    let moves = plan
        .steps
        .iter()
        .filter(|s| matches!(s, Step::MoveTo { judged: true, .. }))
        .count();

    let limits = Limits::default();
    let mut best = Duration::MAX;
    let mut result = None;
    for _ in 0..5 {
        let t0 = Instant::now();
        let r = evaluate(&plan, &data, &limits);
        best = best.min(t0.elapsed());
        result = Some(r);
    }
    let result = result.expect("ran");
    let recorded_s = data.telemetry.len() as f64 / 250.0;
    println!(
        "evaluate: {} telemetry samples ({:.0} s at 250 Hz), {} events, {} judged moves, {} measurements",
        data.telemetry.len(),
        recorded_s,
        data.events.len(),
        moves,
        result.measurements.len()
    );
    println!(
        "evaluate: best of 5 {:.1} ms, {:.1} M samples/s, verdict {}",
        best.as_secs_f64() * 1e3,
        data.telemetry.len() as f64 / best.as_secs_f64() / 1e6,
        result.verdict.as_str()
    );
}
