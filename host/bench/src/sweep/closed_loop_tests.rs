//! The evaluator on closed-loop data: the real core on the simulated plant
//! in process (the sweeps' lock step), judged with and without plant truth.

use super::lockstep::Lockstep;
use super::sim_config;
use sledge_judge::eval::synth::{run_data, SynthConfig};
use sledge_judge::eval::*;
use sledge_judge::limits::Limits;
use sledge_judge::plan::{controller_preset, RunPlan};
use sledge_judge::sequences::builtin;
#[allow(unused_imports)]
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

/// Closed loop, in process (the sweeps' lock step): the real core on the
/// simulated plant, judged by the evaluator (`truth`: with plant truth).
fn closed_loop_with(
    controller: &str,
    setup: &[sledge_protocol::SimCommand],
    seed: u64,
    truth: bool,
) -> RunResult {
    use sledge_judge::plan::SequenceKind;
    use sledge_judge::sequences::plan_for;
    let mut plan = plan_for(
        SequenceKind::FastTravel,
        sledge_protocol::ModeRequest::Fast,
        controller,
        controller_preset(controller).unwrap(),
        1,
    )
    .unwrap();
    plan.sim_setup.extend_from_slice(setup);
    let sim = sledge_virtual::SimConfig {
        seed,
        ..sledge_virtual::SimConfig::default()
    };
    let ls = Lockstep::new(sim, false);
    let ls = if truth { ls.with_truth() } else { ls };
    let (data, _) = ls.run(&plan);
    evaluate(&plan, &data, &plan.limits)
}

/// The physical bound is the plan's plant's, not the paper's: a lighter,
/// less sticky sledge on a 15 V supply, slot 1 up (short moves downhill),
/// moves slot to slot faster than the paper's plant could. Judged against
/// the paper's plant those moves were "below the physical bound" (a bench
/// error on every such run of a sweep).
#[test]
fn the_travel_time_bound_is_that_of_the_plans_plant() {
    use sledge_judge::plan::SequenceKind;
    use sledge_judge::sequences::plan_for;
    let mut plan = plan_for(
        SequenceKind::ClampSpeedCheck,
        sledge_protocol::ModeRequest::Fast,
        "pi-anti-windup",
        controller_preset("pi").unwrap(),
        1,
    )
    .unwrap();
    for item in [
        "m_total=0.75",
        "f_coulomb=0.75",
        "layout_angle_deg=-80",
        "supply_v=15",
    ] {
        plan.plant.set_text(item).unwrap();
    }
    let config = sim_config(&plan).unwrap();
    let (data, _) = Lockstep::new(config, false).run(&plan);
    let r = evaluate(&plan, &data, &plan.limits);
    assert!(r.errors.is_empty(), "{}", summary(&r));
    // Every move's bound is the run's own plant's: on this lighter, less
    // sticky, higher-supply sledge, slot 1 up, it is below the paper's
    // plant's going down (away from slot 1) and above it going up. (With the PI that recovered at 1/(1+K_a) of its
    // gain, a move even came in under the paper's bound, which judged
    // against that plant was a bench error.)
    let nominal = {
        let mut p = plan.clone();
        p.plant = sledge_plant::PlantOverrides::new();
        p
    };
    let at_paper = evaluate(&nominal, &data, &plan.limits);
    let bounds = |r: &RunResult| -> Vec<(String, f64)> {
        r.measurements
            .iter()
            .filter(|m| m.id().kind == "travel_time_bound")
            .map(|m| (m.name.clone(), m.value))
            .collect()
    };
    let (ours, paper) = (bounds(&r), bounds(&at_paper));
    assert!(
        !ours.is_empty() && ours.len() == paper.len(),
        "{ours:?} {paper:?}"
    );
    for ((name, b), (_, p)) in ours.iter().zip(&paper) {
        let Some((from, to)) = sledge_judge::eval::id::MeasurementId::parse(name).slots() else {
            panic!("{name}: not a move");
        };
        let uphill = to < from;
        assert!(
            if uphill { b > p } else { b < p },
            "{name}: the run's plant's bound {b} s, the paper's {p} s"
        );
    }
}

/// Vertical (either way up) and 30 % heavier: the fast moves downwards
/// used to coast into the end stop after `MoveFinished` (raised while still
/// short of the slot, clamps engaged wherever the sledge then was). Since the
/// core declares arrival only inside the slot window, the heavier sledge and
/// every upward move stop at the slot: no contact, rest within the limit (a
/// contact fails: `hitting_the_end_stop_fails_and_names_the_impact_speed`),
/// but for the heavier sledge with state feedback (below).
/// Upwards, 14 V cannot hold 0.8 m/s against gravity: travel time and
/// oscillation fail. Downwards on the vertical player gravity pushes the
/// sledge on while the host's clamp is on its way (8 ticks, as a board's
/// USB serial can take): where it reaches the stop the bench must say so,
/// as the plant's truth does.
#[test]
fn vertical_and_heavier_fast_moves_stay_off_the_end_stops() {
    use sledge_protocol::SimCommand;
    /// The move up and the move down, on a vertical player.
    type Vertical = Option<(&'static str, &'static str)>;
    let cases: [(&str, Vec<SimCommand>, Vertical); 3] = [
        (
            "vertical, slot 6 up",
            vec![SimCommand::SetLayoutAngle { angle_mdeg: 90_000 }],
            Some(("1->6", "6->1")),
        ),
        (
            "vertical, slot 1 up",
            vec![SimCommand::SetLayoutAngle {
                angle_mdeg: -90_000,
            }],
            Some(("6->1", "1->6")),
        ),
        // +30 % of the total moving mass (0.57 kg).
        (
            "heavier",
            vec![SimCommand::SetAddedMass { mass_g: 171 }],
            None,
        ),
    ];
    let mut downhill_contacts = 0;
    for (what, setup, vertical) in cases {
        for controller in ["pi-anti-windup", "state-feedback"] {
            for seed in 0..2 {
                let r = closed_loop_with(controller, &setup, seed, true);
                let ctx = format!("{what}, {controller}, seed {seed}: {}", summary(&r));
                assert!(r.errors.is_empty(), "{ctx}");
                // The bench never misses a contact the plant made (it also
                // counts coming within its margin of the stop).
                for label in ["1->6", "6->1"] {
                    let tel = measurement(&r, &format!("end_stop_contact[{label}]"));
                    let truth = measurement(&r, &format!("truth.end_stop_contact[{label}]"));
                    assert_eq!((tel.len(), truth.len()), (1, 1), "{ctx}");
                    if truth[0].verdict == Verdict::Fail {
                        assert_eq!(tel[0].verdict, Verdict::Fail, "{label}: {ctx}");
                    }
                }
                let failed: Vec<&str> = r.failed_measurements().map(|m| m.name.as_str()).collect();
                match vertical {
                    Some((up, down)) => {
                        assert!(
                            failed.contains(&format!("travel_time[{up}]").as_str()),
                            "{ctx}"
                        );
                        for m in measurement(&r, &format!("rest_error[{up}]")) {
                            assert_eq!(m.verdict, Verdict::Pass, "{ctx}");
                        }
                        // Upwards the sledge touches a stop only where the
                        // move down left it against one.
                        let contact = |l: &str| {
                            measurement(&r, &format!("end_stop_contact[{l}]"))[0].verdict
                                == Verdict::Fail
                        };
                        assert!(!contact(up) || contact(down), "{ctx}");
                        let stop_rows = ["end_stop_contact", "rest_error", "slot_overshoot"]
                            .map(|n| format!("[{down}]").replace('[', &format!("{n}[")));
                        for n in &failed {
                            let n = n.trim_start_matches("truth.");
                            assert!(
                                n.ends_with(&format!("[{up}]")) || stop_rows.iter().any(|s| s == n),
                                "{n}: {ctx}"
                            );
                        }
                        downhill_contacts +=
                            usize::from(failed.iter().any(|n| n.starts_with("end_stop")));
                    }
                    // Issue 22, open: +30 % mass with state feedback can
                    // coast ~3 mm past slot 6 onto the stop, on the emulated
                    // image too (`run fast-travel --controller state-feedback
                    // --board --plant m_total=1.3`: rest error 3.05 mm); the
                    // firmware's stop assumes the paper's mass. Until it
                    // learns the mass, the bench must name that and only that.
                    None if controller == "state-feedback" => {
                        let stop_rows = [
                            "end_stop_contact[1->6]",
                            "rest_error[1->6]",
                            "slot_overshoot[1->6]",
                        ];
                        for n in &failed {
                            let n = n.trim_start_matches("truth.");
                            assert!(stop_rows.contains(&n), "{n}: {ctx}");
                        }
                    }
                    None => assert_eq!(r.verdict, Verdict::Pass, "{ctx}"),
                }
            }
        }
    }
    // Not every downhill move reaches the stop (so the check above sees both).
    assert!(downhill_contacts < 8, "{downhill_contacts} of 8");
}

#[test]
fn with_plant_truth_the_moves_are_judged_twice_and_estimates_are_scored() {
    let r = closed_loop_with("state-feedback", &[], 1, true);
    assert_eq!(r.verdict, Verdict::Pass, "{}", summary(&r));
    for label in ["1->6", "6->1"] {
        for name in [
            "travel_time",
            "arrival_speed",
            "rest_error",
            "end_stop_contact",
        ] {
            let truth = measurement(&r, &format!("truth.{name}[{label}]"));
            assert_eq!(truth.len(), 1, "{name}: {}", summary(&r));
            assert_eq!(truth[0].verdict, Verdict::Pass, "{}", summary(&r));
        }
        // Telemetry and truth agree on the travel time within a period.
        let tel = measurement(&r, &format!("travel_time[{label}]"))[0].value;
        let truth = measurement(&r, &format!("truth.travel_time[{label}]"))[0].value;
        assert!((tel - truth).abs() <= 0.004 + 1e-9, "{tel} vs {truth}");
        // The encoder is within a count and a bit; the speed estimate lags.
        let pos = measurement(&r, &format!("encoder_position_error[{label}]"))[0].value;
        assert!(pos < 0.2, "{pos} mm");
        let speed = measurement(&r, &format!("speed_estimate_error[{label}]"))[0].value;
        assert!(speed > 0.0 && speed < 0.3, "{speed} m/s");
    }
    assert!(r.moves.iter().all(|m| m.truth.is_some()));
}

#[test]
fn telemetry_that_contradicts_the_truth_is_a_finding() {
    let p = plan("slow-travel");
    let mut data = run_data(&p, SynthConfig::default());
    // Truth: the sledge really stopped 0.5 mm further on than the encoder said.
    let last_start = data
        .events
        .iter()
        .rev()
        .find(|e| matches!(e.kind, EventKind::MoveStarted { .. }))
        .unwrap()
        .tick;
    data.truth = data
        .telemetry
        .iter()
        .map(|t| TruthSample {
            tick: t.tick,
            position_m: f64::from(t.position_um) * 1e-6
                - if t.tick > last_start && t.speed_um_s == 0 {
                    0.5e-3
                } else {
                    0.0
                },
            speed_m_s: f64::from(t.speed_um_s) * 1e-6,
            current_a: 0.0,
            end_stop: false,
        })
        .collect();
    let r = evaluate(&p, &data, &Limits::default());
    assert_eq!(r.findings.len(), 1, "{:?}", r.findings);
    assert!(r.findings[0].contains("move 6->1"), "{:?}", r.findings);
    assert!(
        r.findings[0].contains("plant truth differ"),
        "{:?}",
        r.findings
    );
    assert_eq!(r.verdict, Verdict::Pass, "{}", summary(&r));
}

/// Tilted with slot 1 up from power-up: 9 V cannot break the sledge away
/// uphill, so homing must push harder before it calls a standstill the end
/// stop. The plant's truth says whether it really was at the stop, and a
/// device that homed elsewhere fails `truth.homed_at_end_stop`.
#[test]
fn homing_is_judged_against_the_plant_and_finds_the_stop_uphill() {
    use sledge_judge::plan::SequenceKind;
    use sledge_judge::sequences::plan_for;
    let plan = plan_for(
        SequenceKind::FastTravel,
        sledge_protocol::ModeRequest::Fast,
        "pi-anti-windup",
        controller_preset("pi-anti-windup").unwrap(),
        1,
    )
    .unwrap();
    for angle_deg in [-30.0, -90.0] {
        let mut sim = sledge_virtual::SimConfig::default();
        sim.plant.layout_angle_deg = angle_deg;
        let ls = Lockstep::new(sim, false).with_truth();
        let (mut data, _) = ls.run(&plan);
        let r = evaluate(&plan, &data, &plan.limits);
        let ctx = format!("{angle_deg}°: {}", summary(&r));
        let homed = measurement(&r, "truth.homed_at_end_stop");
        assert_eq!(homed.len(), 1, "{ctx}");
        assert_eq!(homed[0].verdict, Verdict::Pass, "{ctx}");
        assert_eq!(measurement(&r, "device_faults")[0].value, 0.0, "{ctx}");
        // The same run, had the device homed 250 mm short of the stop.
        let tick = data
            .events
            .iter()
            .find(|e| e.kind == EventKind::Homed)
            .unwrap()
            .tick;
        for t in data.truth.iter_mut().filter(|t| t.tick <= tick + 5) {
            t.end_stop = false;
            t.position_m = 0.25;
        }
        let r = evaluate(&plan, &data, &plan.limits);
        let homed = measurement(&r, "truth.homed_at_end_stop");
        assert_eq!(homed[0].verdict, Verdict::Fail, "{}", summary(&r));
        assert!(
            homed[0].note.as_deref().unwrap().contains("250.00 mm"),
            "{homed:?}"
        );
        assert_eq!(r.verdict, Verdict::Fail);
    }
}
