use super::synth::{run_data, SynthConfig};
use super::*;
use crate::plan::controller_preset;
use crate::sequences::builtin;
use sledge_protocol::{Event, EventKind, FaultKind, NackReason, SledgeState};

fn plan(name: &str) -> RunPlan {
    builtin(
        name,
        "pi-anti-windup",
        controller_preset("pi-anti-windup").unwrap(),
    )
    .unwrap()
    .remove(0)
}

fn judge(name: &str, cfg: SynthConfig) -> RunResult {
    let p = plan(name);
    let data = run_data(&p, cfg);
    evaluate(&p, &data, &Limits::default())
}

fn measurement<'a>(r: &'a RunResult, prefix: &str) -> Vec<&'a Measurement> {
    r.measurements
        .iter()
        .filter(|m| m.name.starts_with(prefix))
        .collect()
}

fn summary(r: &RunResult) -> String {
    let mut s = format!(
        "verdict {:?}; errors {:?}; notes {:?}\n",
        r.verdict, r.errors, r.notes
    );
    for m in &r.measurements {
        s += &format!("  {} = {:.4} {} {:?}\n", m.name, m.value, m.unit, m.verdict);
    }
    s
}

#[test]
fn ideal_trapezoid_passes_every_sequence() {
    for name in crate::plan::SEQUENCE_NAMES {
        let r = judge(name, SynthConfig::default());
        assert_eq!(r.verdict, Verdict::Pass, "{name}: {}", summary(&r));
        assert!(!measurement(&r, "travel_time").is_empty(), "{name}");
        assert!(!measurement(&r, "arrival_speed").is_empty(), "{name}");
    }
}

#[test]
fn travel_moves_measure_both_directions_with_the_mode_limit() {
    let r = judge("fast-travel", SynthConfig::default());
    let travel = measurement(&r, "travel_time[");
    let names: Vec<&str> = travel.iter().map(|m| m.name.as_str()).collect();
    assert_eq!(names, ["travel_time[1->6]", "travel_time[6->1]"]);
    for m in travel {
        assert_eq!(m.high, Some(0.8));
        assert!(m.value > 0.5 && m.value < 0.8, "{}", m.value);
    }
    let slow = judge("slow-travel", SynthConfig::default());
    let m = measurement(&slow, "travel_time[1->6]")[0];
    assert_eq!(m.high, Some(4.0));
    assert!(m.value > 3.0 && m.value < 4.0, "{}", m.value);
    // The ideal profile tracks its reference exactly.
    let osc = measurement(&slow, "oscillation[1->6]")[0];
    assert!(osc.value < 0.1, "{}", osc.value);
    assert_eq!(osc.unit, "%");
}

#[test]
fn oscillation_of_25_percent_fails_oscillation_only() {
    let cfg = SynthConfig {
        oscillation_fraction: 0.25,
        ..SynthConfig::default()
    };
    for name in ["slow-travel", "fast-travel"] {
        let r = judge(name, cfg);
        assert_eq!(r.verdict, Verdict::Fail, "{}", summary(&r));
        for m in measurement(&r, "oscillation") {
            assert_eq!(m.verdict, Verdict::Fail);
            assert!((m.value - 25.0).abs() < 1.5, "{}", m.value);
        }
        for m in measurement(&r, "travel_time") {
            assert_eq!(m.verdict, Verdict::Pass, "{}", summary(&r));
        }
        assert!(r.moves.iter().all(|m| !m.violation_ticks.is_empty()));
    }
}

#[test]
fn oscillation_just_inside_the_band_passes() {
    let cfg = SynthConfig {
        oscillation_fraction: 0.08,
        ..SynthConfig::default()
    };
    let r = judge("slow-travel", cfg);
    assert_eq!(r.verdict, Verdict::Pass, "{}", summary(&r));
    let osc = measurement(&r, "oscillation[1->6]")[0];
    assert!((osc.value - 8.0).abs() < 0.5, "{}", osc.value);
}

#[test]
fn arrival_speed_limit_is_0_3_m_s() {
    let slow_arrival = judge(
        "slow-travel",
        SynthConfig {
            arrival_speed_m_s: 0.05,
            ..SynthConfig::default()
        },
    );
    assert_eq!(
        slow_arrival.verdict,
        Verdict::Pass,
        "{}",
        summary(&slow_arrival)
    );
    let m = measurement(&slow_arrival, "arrival_speed[1->6]")[0];
    assert!((m.value - 0.05).abs() < 1e-6);

    let fast_arrival = judge(
        "fast-travel",
        SynthConfig {
            arrival_speed_m_s: 0.35,
            ..SynthConfig::default()
        },
    );
    assert_eq!(
        fast_arrival.verdict,
        Verdict::Fail,
        "{}",
        summary(&fast_arrival)
    );
    for m in measurement(&fast_arrival, "arrival_speed") {
        assert_eq!(m.verdict, Verdict::Fail);
        // Measured on entering the 1 mm band: at or above the 0.35 m/s
        // approach the synthetic device brakes to.
        assert!((0.35 - 1e-6..0.45).contains(&m.value), "{}", m.value);
        assert_eq!(m.high, Some(0.3));
    }
    for m in measurement(&fast_arrival, "claimed_arrival_speed") {
        assert_eq!(m.verdict, Verdict::Pass, "a claim is not judged");
        assert!((m.value - 0.35).abs() < 1e-6);
    }
}

#[test]
fn a_move_without_move_finished_is_judged_from_the_telemetry() {
    let r = judge(
        "slow-travel",
        SynthConfig {
            drop_move_finished: true,
            ..SynthConfig::default()
        },
    );
    // The sledge arrived; only the claim is missing: a finding, not an error.
    assert_eq!(r.verdict, Verdict::Pass, "{}", summary(&r));
    assert!(
        r.findings.iter().any(|f| f.contains("no MoveFinished")),
        "{:?}",
        r.findings
    );
    assert!(!measurement(&r, "travel_time").is_empty());
}

#[test]
fn a_sledge_that_never_arrives_fails_with_where_it_stopped() {
    let r = judge(
        "fast-travel",
        SynthConfig {
            stop_short_first_m: 0.02,
            ..SynthConfig::default()
        },
    );
    assert_eq!(r.verdict, Verdict::Fail, "{}", summary(&r));
    assert!(r.errors.is_empty(), "{:?}", r.errors);
    let done = measurement(&r, "move_completed");
    assert_eq!(done.len(), 1, "{}", summary(&r));
    assert_eq!(done[0].verdict, Verdict::Fail);
    let note = done[0].note.as_deref().unwrap_or("");
    assert!(note.contains("never arrived: at rest -20.00 mm"), "{note}");
    let travel = measurement(&r, "travel_time");
    assert_eq!(travel[0].verdict, Verdict::Fail, "{}", summary(&r));
    assert!(
        r.notes.iter().any(|n| n.contains("never arrived")),
        "{:?}",
        r.notes
    );
}

#[test]
fn a_stall_fault_is_a_failure_of_the_sledge() {
    let r = judge(
        "slow-travel",
        SynthConfig {
            stall_first_move: true,
            ..SynthConfig::default()
        },
    );
    assert_eq!(r.verdict, Verdict::Fail, "{}", summary(&r));
    assert_eq!(measurement(&r, "device_faults")[0].value, 1.0);
}

#[test]
fn bench_error_and_missing_steps_are_errors() {
    let p = plan("fast-travel");
    let mut data = run_data(&p, SynthConfig::default());
    data.bench_error = Some("link lost".into());
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error);
    assert!(r.errors[0].contains("link lost"));

    let mut data = run_data(&p, SynthConfig::default());
    data.step_outcomes.truncate(4);
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error, "{}", summary(&r));
    assert!(
        r.errors.iter().any(|e| e.contains("step 4")),
        "{:?}",
        r.errors
    );

    let mut data = run_data(&p, SynthConfig::default());
    data.step_outcomes[1].reply = Reply::Nack(NackReason::GainsOutOfRange);
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error);
    assert!(r.errors[0].contains("GainsOutOfRange"), "{:?}", r.errors);

    assert_eq!(
        evaluate(&p, &RunData::default(), &Limits::default()).verdict,
        Verdict::Error
    );
}

#[test]
fn telemetry_gap_is_a_bench_error() {
    let p = plan("slow-travel");
    let mut data = run_data(&p, SynthConfig::default());
    let mid = data.telemetry.len() / 3;
    data.telemetry.drain(mid..mid + 100);
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error, "{}", summary(&r));
    assert!(
        r.errors.iter().any(|e| e.contains("telemetry gap")),
        "{:?}",
        r.errors
    );

    // Decimated but regular telemetry (50 Hz) is fine.
    let data = super::synth::run_data(
        &p,
        SynthConfig {
            telemetry_every: 5,
            ..SynthConfig::default()
        },
    );
    assert_eq!(
        evaluate(&p, &data, &Limits::default()).verdict,
        Verdict::Pass
    );
}

#[test]
fn limits_override_changes_the_verdict() {
    let p = plan("fast-travel");
    let data = run_data(&p, SynthConfig::default());
    let strict = Limits::from_toml_str("fast_travel_max_s = 0.5\n", "strict.toml").unwrap();
    let r = evaluate(&p, &data, &strict);
    assert_eq!(r.verdict, Verdict::Fail);
    assert_eq!(measurement(&r, "travel_time[1->6]")[0].high, Some(0.5));
    assert_eq!(r.limits, strict);
}

#[test]
fn clamp_engaging_at_speed_fails() {
    let ok = judge("clamp-speed-check", SynthConfig::default());
    let refused = measurement(&ok, "clamp_refused");
    assert_eq!(refused.len(), 1);
    assert_eq!(refused[0].value, 1.0);
    // Every slot 2..6 and back to 1, then the final move's clamp.
    assert_eq!(
        measurement(&ok, "clamp_engage_speed").len(),
        7,
        "{}",
        summary(&ok)
    );
    assert_eq!(measurement(&ok, "arrival_speed").len(), 7);

    let bad = judge(
        "clamp-speed-check",
        SynthConfig {
            clamp_always: true,
            ..SynthConfig::default()
        },
    );
    assert_eq!(bad.verdict, Verdict::Fail, "{}", summary(&bad));
    assert_eq!(measurement(&bad, "clamp_refused")[0].verdict, Verdict::Fail);
}

#[test]
fn glass_opening_must_slow_the_sledge() {
    let ok = judge("glass-open-during-fast", SynthConfig::default());
    let m = measurement(&ok, "glass_slowdown_time")[0];
    assert_eq!(m.verdict, Verdict::Pass);
    // 0.8 → 0.176 m/s at 16 m/s² is about 40 ms.
    assert!(m.value > 0.02 && m.value < 0.08, "{}", m.value);
    // Slowed down mid-move: judged against the slow travel limit.
    assert_eq!(measurement(&ok, "travel_time")[0].high, Some(4.0));
    // The drop is reported, not limited; overshoot judges the fast window.
    let drop = measurement(&ok, "drop_undershoot")[0];
    assert_eq!((drop.low, drop.high), (None, None));
    assert_eq!(measurement(&ok, "overshoot").len(), 1);

    let bad = judge(
        "glass-open-during-fast",
        SynthConfig {
            ignore_glass: true,
            ..SynthConfig::default()
        },
    );
    assert_eq!(bad.verdict, Verdict::Fail, "{}", summary(&bad));
    assert_eq!(
        measurement(&bad, "glass_slowdown_time")[0].verdict,
        Verdict::Fail
    );
}

#[test]
fn verdict_order_and_exit_codes() {
    assert_eq!(
        Verdict::worst([Verdict::Pass, Verdict::Fail]),
        Verdict::Fail
    );
    assert_eq!(
        Verdict::worst([Verdict::Error, Verdict::Fail, Verdict::Pass]),
        Verdict::Error
    );
    assert_eq!(Verdict::worst([]), Verdict::Pass);
    assert_eq!(
        [Verdict::Pass, Verdict::Fail, Verdict::Error].map(Verdict::exit_code),
        [0, 1, 2]
    );
}

#[test]
fn unsorted_telemetry_gives_the_same_verdict() {
    let p = plan("fast-travel");
    let data = run_data(&p, SynthConfig::default());
    let mut shuffled = data.clone();
    shuffled.telemetry.reverse();
    shuffled.events.reverse();
    let a = evaluate(&p, &data, &Limits::default());
    let b = evaluate(&p, &shuffled, &Limits::default());
    assert_eq!(a.measurements, b.measurements);
}

#[test]
fn steps_not_run_are_one_error_not_many() {
    let p = plan("fast-travel");
    let mut data = run_data(&p, SynthConfig::default());
    for o in data.step_outcomes.iter_mut().skip(4) {
        o.reply = Reply::NotSent;
    }
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error);
    assert_eq!(r.errors.len(), 1, "{:?}", r.errors);
    assert!(r.errors[0].contains("step 4") && r.errors[0].contains("not run"));
}

#[test]
fn mid_move_clamp_refused_as_moving_counts_as_refused() {
    // The core refuses any clamp while moving with `Nack(Moving)`, before
    // looking at the speed; that is a refusal too.
    let p = plan("clamp-speed-check");
    let mut data = run_data(&p, SynthConfig::default());
    let o = data
        .step_outcomes
        .iter_mut()
        .find(|o| o.during.is_some())
        .unwrap();
    o.during.as_mut().unwrap().reply = Reply::Nack(NackReason::Moving);
    data.events
        .retain(|e| !matches!(e.kind, EventKind::ClampRefused { .. }));
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Pass, "{}", summary(&r));
    let m = measurement(&r, "clamp_refused")[0];
    assert_eq!(m.value, 1.0);
    let note = m.note.as_deref().unwrap();
    assert!(note.contains("Moving") && note.contains("0.8"), "{note}");
}

#[test]
fn clamp_request_acted_on_after_arrival_cannot_test_refusal() {
    let p = plan("clamp-speed-check");
    let mut data = run_data(&p, SynthConfig::default());
    // The device acknowledged and engaged at rest after the move finished
    // (a virtual device running faster than the host).
    let index = data
        .step_outcomes
        .iter()
        .position(|o| o.during.is_some())
        .unwrap();
    let o = &mut data.step_outcomes[index];
    o.during.as_mut().unwrap().reply = Reply::Ack;
    let end = o.end_tick.unwrap();
    data.events
        .retain(|e| !matches!(e.kind, EventKind::ClampRefused { .. }));
    data.events.push(Event {
        tick: end,
        kind: EventKind::ClampEngaged { speed_um_s: 0 },
    });
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error, "{}", summary(&r));
    assert!(r.errors[0].contains("refusal not tested"), "{:?}", r.errors);
    // Acknowledged with nothing following: the bench cannot tell either.
    data.events.pop();
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error, "{}", summary(&r));
}

#[test]
fn a_watchdog_fault_is_the_bench_failing() {
    let p = plan("slow-travel");
    let mut data = run_data(&p, SynthConfig::default());
    // The host stopped talking mid-move: the device stops, no MoveFinished.
    let finished = data
        .events
        .iter()
        .position(|e| matches!(e.kind, EventKind::MoveFinished { .. }))
        .unwrap();
    let tick = data.events[finished].tick;
    data.events[finished] = Event {
        tick,
        kind: EventKind::Fault {
            kind: FaultKind::Watchdog,
        },
    };
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error, "{}", summary(&r));
    assert!(
        r.errors.iter().any(|e| e.contains("Watchdog")),
        "{:?}",
        r.errors
    );
    assert_eq!(measurement(&r, "device_faults")[0].value, 0.0);
}

#[test]
fn a_fault_left_by_the_previous_run_is_not_this_runs() {
    let p = plan("fast-travel");
    let clean = evaluate(
        &p,
        &run_data(&p, SynthConfig::default()),
        &Limits::default(),
    );
    assert_eq!(clean.verdict, Verdict::Pass, "{}", summary(&clean));
    let mut data = run_data(&p, SynthConfig::default());
    let first = data
        .step_outcomes
        .iter()
        .find_map(|o| o.start_tick)
        .unwrap();
    assert!(first > 0);
    // The previous run ended in an emergency stop; the runner's Reset
    // cleared it before this run's first step.
    for (tick, kind) in [
        (
            first - 1,
            EventKind::Fault {
                kind: FaultKind::EmergencyStop,
            },
        ),
        (first - 1, EventKind::FaultCleared),
    ] {
        data.events.insert(0, Event { tick, kind });
    }
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Pass, "{}", summary(&r));
    // The same fault inside the run is the bench failing.
    let mut data = run_data(&p, SynthConfig::default());
    data.events.push(Event {
        tick: first + 1,
        kind: EventKind::Fault {
            kind: FaultKind::EmergencyStop,
        },
    });
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error, "{}", summary(&r));
}

/// Tiny deterministic generator so the test needs no extra dependency.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

#[test]
fn mangled_data_never_panics_and_verdicts_stay_consistent() {
    let replies = [
        Reply::Ack,
        Reply::NoReply,
        Reply::NotSent,
        Reply::Nack(NackReason::Moving),
        Reply::Nack(NackReason::SpeedTooHigh {
            speed_um_s: 900_000,
        }),
    ];
    for name in crate::plan::SEQUENCE_NAMES {
        let p = plan(name);
        let clean = run_data(&p, SynthConfig::default());
        for seed in 0..40u64 {
            let mut rng = Lcg(seed * 7919 + 1);
            let mut data = clean.clone();
            for _ in 0..rng.below(200) {
                let len = data.telemetry.len();
                match rng.below(4) {
                    0 if len > 0 => {
                        data.telemetry.remove(rng.below(len));
                    }
                    1 if len > 0 => data.telemetry[rng.below(len)].tick = rng.next() as u32,
                    2 if !data.events.is_empty() => {
                        let i = rng.below(data.events.len());
                        data.events[i].tick = rng.next() as u32;
                    }
                    _ if !data.step_outcomes.is_empty() => {
                        let i = rng.below(data.step_outcomes.len());
                        let o = &mut data.step_outcomes[i];
                        o.reply = replies[rng.below(replies.len())];
                        if rng.below(3) == 0 {
                            o.start_tick = None;
                            o.end_tick = Some(rng.next() as u32);
                        }
                        if rng.below(5) == 0 {
                            o.step = rng.next() as u32 % 40;
                        }
                    }
                    _ => {}
                }
            }
            let r = evaluate(&p, &data, &Limits::default());
            assert_eq!(
                r.verdict == Verdict::Error,
                !r.errors.is_empty(),
                "{name} seed {seed}: {}",
                summary(&r)
            );
            if r.verdict == Verdict::Pass {
                assert!(r.measurements.iter().all(|m| m.verdict == Verdict::Pass));
            }
        }
    }
}

#[test]
fn glass_opened_only_after_arrival_is_a_bench_error() {
    let p = plan("glass-open-during-fast");
    let mut data = run_data(&p, SynthConfig::default());
    let step = data
        .step_outcomes
        .iter()
        .position(|o| o.during.is_some())
        .unwrap();
    let end = data.step_outcomes[step].end_tick.unwrap();
    // Move the glass opening (and the mode change) past the arrival.
    for e in data.events.iter_mut() {
        if matches!(
            e.kind,
            EventKind::GlassOpened | EventKind::ModeChanged { .. }
        ) {
            e.tick = end;
        }
    }
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error, "{}", summary(&r));
    assert!(r.errors[0].contains("after arriving"), "{:?}", r.errors);
}

#[test]
fn a_timed_out_step_is_named_when_the_rest_was_not_run() {
    let p = plan("fast-travel");
    let mut data = run_data(&p, SynthConfig::default());
    data.step_outcomes[4].timed_out = true;
    for o in data.step_outcomes.iter_mut().skip(5) {
        o.reply = Reply::NotSent;
    }
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error);
    assert!(
        r.errors[0].contains("step 4 (clamp) timed out"),
        "{:?}",
        r.errors
    );
}

#[test]
fn a_dip_after_the_glass_drop_is_reported_and_a_slow_recovery_fails() {
    let p = plan("glass-open-during-fast");
    let clean = run_data(&p, SynthConfig::default());
    let opened = clean
        .events
        .iter()
        .find(|e| e.kind == EventKind::GlassOpened)
        .unwrap()
        .tick;
    // Find the start of the slow cruise window after the drop.
    let slow_start = clean
        .telemetry
        .iter()
        .find(|t| {
            t.tick > opened && t.state == SledgeState::Cruising && t.speed_setpoint_um_s < 200_000
        })
        .unwrap()
        .tick;
    let dip = |data: &mut RunData, ticks: u32, speed_um_s: i32| {
        for t in data.telemetry.iter_mut() {
            if (slow_start..slow_start + ticks).contains(&t.tick) {
                t.speed_um_s = speed_um_s;
            }
        }
    };
    // A 40 ms dip to 0.10 m/s (37 % below 0.16) inside the settle time.
    let mut data = clean.clone();
    dip(&mut data, 10, 100_000);
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Pass, "{}", summary(&r));
    let drop = measurement(&r, "drop_undershoot")[0];
    assert!((drop.value - 37.5).abs() < 0.1, "{}", drop.value);
    // Still 37 % low 200 ms later: the oscillation after settling fails.
    let mut data = clean;
    dip(&mut data, 50, 100_000);
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Fail, "{}", summary(&r));
    assert_eq!(measurement(&r, "oscillation")[0].verdict, Verdict::Fail);
}

#[test]
fn travel_ends_at_the_slot_band_and_the_claim_is_reported_beside_it() {
    let r = judge("fast-travel", SynthConfig::default());
    for label in ["1->6", "6->1"] {
        let travel = measurement(&r, &format!("travel_time[{label}]"))[0];
        let claim = measurement(&r, &format!("claimed_travel_time[{label}]"))[0];
        let bound = measurement(&r, &format!("travel_time_bound[{label}]"))[0];
        // The band is entered 1 mm before the tick the synthetic device
        // reports arrival at: a few ms earlier than its claim.
        assert!(travel.value < claim.value, "{}", summary(&r));
        assert!(claim.value - travel.value < 0.02, "{}", summary(&r));
        assert!(
            bound.value < travel.value && bound.value > 0.5,
            "{}",
            summary(&r)
        );
        assert_eq!(claim.high, None, "claims are not judged");
        let rest = measurement(&r, &format!("rest_error[{label}]"))[0];
        assert!(rest.value < 1e-6, "{}", summary(&r));
        assert_eq!(rest.unit, "mm");
    }
    assert!(r.findings.is_empty(), "{:?}", r.findings);
    assert!(r.moves.iter().all(|m| m
        .track
        .as_ref()
        .is_some_and(|t| t.slot_reached.is_some() && t.rest.is_some())));
}

#[test]
fn hitting_the_end_stop_fails_and_names_the_impact_speed() {
    let r = judge(
        "fast-travel",
        SynthConfig {
            arrival_speed_m_s: 0.14,
            coast_past_m: 10e-3,
            ..SynthConfig::default()
        },
    );
    assert_eq!(r.verdict, Verdict::Fail, "{}", summary(&r));
    for label in ["1->6", "6->1"] {
        let contact = measurement(&r, &format!("end_stop_contact[{label}]"))[0];
        assert_eq!(contact.verdict, Verdict::Fail, "{}", summary(&r));
        let note = contact.note.as_deref().unwrap_or("");
        assert!(note.contains("impact speed 0.140 m/s"), "{note}");
        // 3 mm past the slot: on the stop, and just at the rest limit.
        let rest = measurement(&r, &format!("rest_error[{label}]"))[0];
        assert!((rest.value - 3.0).abs() < 0.01, "{}", rest.value);
        let over = measurement(&r, &format!("slot_overshoot[{label}]"))[0];
        assert!((over.value - 3.0).abs() < 0.01, "{}", over.value);
    }
}

#[test]
fn resting_past_the_rest_limit_fails_and_outside_the_slot_window_is_a_finding() {
    let p = plan("slow-travel");
    let mut cfg = SynthConfig {
        arrival_speed_m_s: 0.05,
        coast_past_m: 1.5e-3,
        ..SynthConfig::default()
    };
    let r = evaluate(&p, &run_data(&p, cfg), &Limits::default());
    assert_eq!(r.verdict, Verdict::Pass, "{}", summary(&r));
    assert_eq!(r.findings.len(), 2, "{:?}", r.findings);
    assert!(r.findings[0].contains("+1.50 mm"), "{:?}", r.findings);
    cfg.coast_past_m = 2.5e-3;
    let tight = Limits {
        rest_error_max_mm: 2.0,
        ..Limits::default()
    };
    let r = evaluate(&p, &run_data(&p, cfg), &tight);
    assert_eq!(r.verdict, Verdict::Fail, "{}", summary(&r));
    assert!(measurement(&r, "rest_error")
        .iter()
        .all(|m| m.verdict == Verdict::Fail));
}

#[test]
fn backing_off_before_the_slot_fails_as_a_reversal() {
    let r = judge(
        "slow-travel",
        SynthConfig {
            back_off_m: 0.5e-3,
            ..SynthConfig::default()
        },
    );
    assert_eq!(r.verdict, Verdict::Fail, "{}", summary(&r));
    for m in measurement(&r, "reversals") {
        assert_eq!(m.verdict, Verdict::Fail, "{}", summary(&r));
        assert_eq!(m.value, 1.0);
    }
    // Nothing else is wrong with the move.
    for m in measurement(&r, "travel_time[") {
        assert_eq!(m.verdict, Verdict::Pass, "{}", summary(&r));
    }
}

#[test]
fn a_claim_far_from_the_measurement_is_a_finding_not_a_failure() {
    let r = judge(
        "fast-travel",
        SynthConfig {
            claim_early_ms: 80,
            ..SynthConfig::default()
        },
    );
    assert_eq!(r.verdict, Verdict::Pass, "{}", summary(&r));
    assert_eq!(r.findings.len(), 2, "{:?}", r.findings);
    assert!(
        r.findings[0].contains("firmware claims"),
        "{:?}",
        r.findings
    );
}

#[test]
fn a_move_never_reaching_the_slot_fails_travel_and_arrival() {
    let p = plan("fast-travel");
    let mut data = run_data(&p, SynthConfig::default());
    // The sledge stops 2 mm short of slot 6 and stays there.
    let goal = 500_000;
    let first_arrival = data
        .telemetry
        .iter()
        .position(|t| t.target_slot == 6 && t.position_um >= goal - 2_000)
        .unwrap();
    let stop_tick = data.telemetry[first_arrival].tick;
    for t in data.telemetry.iter_mut().skip(first_arrival) {
        if t.position_um > goal - 2_000 && t.tick < stop_tick + 400 {
            t.position_um = goal - 2_000;
            t.speed_um_s = 0;
        }
    }
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Fail, "{}", summary(&r));
    let travel = measurement(&r, "travel_time[1->6]")[0];
    assert_eq!(travel.verdict, Verdict::Fail);
    assert!(travel.value.is_nan());
    assert!(travel
        .note
        .as_deref()
        .unwrap_or("")
        .contains("never within 1 mm"));
    assert_eq!(
        measurement(&r, "arrival_speed[1->6]")[0].verdict,
        Verdict::Fail
    );
}

/// Tick of the last `MoveFinished`.
fn last_arrival(data: &RunData) -> u32 {
    data.events
        .iter()
        .rev()
        .find(|e| matches!(e.kind, EventKind::MoveFinished { .. }))
        .unwrap()
        .tick
}

#[test]
fn a_sledge_still_moving_when_the_data_ends_cannot_be_judged() {
    let p = plan("slow-travel");
    let mut data = run_data(&p, SynthConfig::default());
    // Cut the data right after the last arrival.
    let last = last_arrival(&data);
    data.telemetry.retain(|t| t.tick <= last + 3);
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error, "{}", summary(&r));
    assert!(
        r.errors.iter().any(|e| e.contains("not seen at rest")),
        "{:?}",
        r.errors
    );
}

#[test]
fn a_sledge_hunting_around_the_slot_fails_to_settle() {
    let p = plan("slow-travel");
    let mut data = run_data(&p, SynthConfig::default());
    let last = last_arrival(&data);
    // After the arrival the sledge swings ±0.3 mm around where it is, for
    // two more seconds of data.
    let tail = *data.telemetry.last().unwrap();
    for k in 1..=500 {
        let mut t = tail;
        t.tick = tail.tick + k;
        data.telemetry.push(t);
    }
    let end = data.telemetry.last().unwrap().tick;
    for o in data.step_outcomes.iter_mut() {
        if o.end_tick == Some(tail.tick) {
            o.end_tick = Some(end);
        }
    }
    for t in data.telemetry.iter_mut().filter(|t| t.tick > last + 10) {
        t.position_um += if t.tick % 16 < 8 { 300 } else { -300 };
    }
    data.truth.clear();
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Fail, "{}", summary(&r));
    assert!(
        !r.errors.iter().any(|e| e.contains("not seen at rest")),
        "{:?}",
        r.errors
    );
    let settled: Vec<_> = r
        .measurements
        .iter()
        .filter(|m| m.name.starts_with("settled["))
        .collect();
    assert_eq!(settled.len(), 1, "{settled:?}");
    assert_eq!(settled[0].verdict, Verdict::Fail);
    assert!(settled[0].note.as_deref().unwrap().contains("hunting"));
}

#[test]
fn a_travel_time_below_the_physical_bound_is_a_bench_error() {
    let p = plan("fast-travel");
    let mut data = run_data(&p, SynthConfig::default());
    // Compress time: every tick after the first move's start counts half.
    let start = data
        .events
        .iter()
        .find(|e| matches!(e.kind, EventKind::MoveStarted { to_slot: 6, .. }))
        .unwrap()
        .tick;
    let squeeze = |t: u32| {
        if t > start {
            start + (t - start) / 2
        } else {
            t
        }
    };
    for t in &mut data.telemetry {
        t.tick = squeeze(t.tick);
    }
    data.telemetry.dedup_by_key(|t| t.tick);
    for e in &mut data.events {
        e.tick = squeeze(e.tick);
    }
    for o in &mut data.step_outcomes {
        o.start_tick = o.start_tick.map(squeeze);
        o.end_tick = o.end_tick.map(squeeze);
    }
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.verdict, Verdict::Error, "{}", summary(&r));
    assert!(
        r.errors
            .iter()
            .any(|e| e.contains("below the physical bound")),
        "{:?}",
        r.errors
    );
}
