//! `sledge-bench identify`: the identification experiments as ordinary
//! run plans (open-loop moves, the PI preset to reposition, a soft PI for
//! the break-away ramp, the simulation command for the added mass), and
//! the cut of their telemetry into [`sledge_ident::identify::Segment`]s.
//!
//! Runs (each one recording):
//! 1. `identify-steps`: for each voltage, open loop from slot 1 to 5 and
//!    from 6 to 2 (0.4 m each way, 0.1 m left to brake before the stop),
//!    with a wait after each arrival to record the braking;
//! 2. `identify-added-mass`: the same at two voltages with the known mass
//!    on the sledge (virtual device: `SetAddedMass`; a board: the
//!    operator puts it on);
//! 3. `identify-break-away`: slow mode, a PI so soft that its output
//!    ramps ≈ 70 mV per period from rest, 1 → 3 and 6 → 4; then, at slot
//!    1, the current bursts (`Command::CaptureBurst`) for L_a, alternately
//!    ±[`BURST_VOLTAGE_MV`] so the sledge ends where it started (a device
//!    that refuses them leaves L_a at the base file's value).

use sledge_core::presets;
use sledge_ident::identify::{BurstRise, Experiment, Sample, Segment};
use sledge_protocol::{ControllerConfig, ModeRequest, SimCommand, SledgeState, BURST_SAMPLES};

use crate::eval::RunData;
use crate::plan::{self, RunPlan, SequenceKind, Step};

/// Open-loop voltages, mV: whole PWM counts (35 mV each at 14 V), all
/// above the break-away of the paper's plant with 30 % margin.
pub const STEP_VOLTAGES_MV: [i16; 4] = [9_800, 11_200, 12_600, 14_000];
/// The voltages repeated with the added mass.
pub const MASS_VOLTAGES_MV: [i16; 2] = [11_200, 14_000];
/// The bursts' step voltage, mV: the supply (full duty, no PWM ripple in
/// the sampled current; the fastest rise, still held by stiction until
/// ~0.7 ms on the paper's plant).
pub const BURST_VOLTAGE_MV: i16 = 14_000;
/// Bursts per identification, alternating in sign.
pub const BURSTS: usize = 8;

/// Wait after an open-loop arrival: the braking and the rest, ms.
const BRAKE_WAIT_MS: u32 = 600;
const MOVE_TIMEOUT_MS: u32 = 5_000;
/// The break-away ramp's controller: K_P = 1 V/(m/s), T_I = 9 ms, so the
/// output grows by K_P·Ts/T_I·e ≈ 70 mV per period at the slow cruise
/// error (0.04 N of motor force per period at the paper's plant), and
/// reaches 10 V within the 300 ms the stall detector allows above 6 V.
pub const BREAK_AWAY_PI: ControllerConfig = ControllerConfig::PiAntiWindup {
    kp_uv_per_mm_s: 1_000,
    ti_us: 9_000,
    ka_ppm: 10_000_000,
};

/// Which steps of a plan are which experiment (by step index).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tagged {
    pub step: usize,
    pub experiment: Experiment,
}

fn base_plan(name: &str) -> RunPlan {
    // A built-in plan for the shape of the record; the steps are replaced.
    let mut p = plan::plan_for(
        SequenceKind::SlotPair { from: 1, to: 5 },
        ModeRequest::Slow,
        "identify",
        presets::PI_ANTI_WINDUP,
        1,
    )
    .expect("slot pair 1-5 is valid");
    p.run_name = name.to_string();
    p.steps.clear();
    p.sim_setup.clear();
    p.requires_virtual = false;
    p
}

fn reposition(steps: &mut Vec<Step>, slot: u8) {
    steps.push(Step::SelectController(presets::PI_ANTI_WINDUP));
    steps.push(Step::MoveTo {
        slot,
        timeout_ms: MOVE_TIMEOUT_MS,
        judged: false,
        during: None,
    });
    steps.push(Step::Wait { ms: 300 });
}

fn open_loop_pair(steps: &mut Vec<Step>, tags: &mut Vec<Tagged>, mv: i16, added_mass_kg: f64) {
    for (home, to) in [(1, 5), (6, 2)] {
        reposition(steps, home);
        steps.push(Step::SelectController(ControllerConfig::OpenLoop {
            voltage_mv: mv,
        }));
        tags.push(Tagged {
            step: steps.len(),
            experiment: Experiment::Step { added_mass_kg },
        });
        steps.push(Step::MoveTo {
            slot: to,
            timeout_ms: MOVE_TIMEOUT_MS,
            judged: false,
            during: None,
        });
        tags.push(Tagged {
            step: steps.len(),
            experiment: Experiment::Brake { added_mass_kg },
        });
        steps.push(Step::Wait { ms: BRAKE_WAIT_MS });
    }
}

/// The three runs with their experiment tags. `virtual_mass` puts the mass
/// on by simulation command (else the operator does, before run 2).
pub fn plans(added_mass_g: u16, virtual_mass: bool) -> Vec<(RunPlan, Vec<Tagged>)> {
    let mut out = Vec::new();

    let mut p = base_plan("identify-steps");
    let mut tags = Vec::new();
    for mv in STEP_VOLTAGES_MV {
        open_loop_pair(&mut p.steps, &mut tags, mv, 0.0);
    }
    reposition(&mut p.steps, 1);
    out.push((p, tags));

    let m = f64::from(added_mass_g) * 1e-3;
    let mut p = base_plan("identify-added-mass");
    let mut tags = Vec::new();
    if virtual_mass {
        p.sim_setup.push(SimCommand::SetAddedMass {
            mass_g: added_mass_g,
        });
        p.requires_virtual = true;
    }
    for mv in MASS_VOLTAGES_MV {
        open_loop_pair(&mut p.steps, &mut tags, mv, m);
    }
    reposition(&mut p.steps, 1);
    if virtual_mass {
        p.steps
            .push(Step::Sim(SimCommand::SetAddedMass { mass_g: 0 }));
    }
    out.push((p, tags));

    let mut p = base_plan("identify-break-away");
    let mut tags = Vec::new();
    p.steps.push(Step::SetMode(ModeRequest::Slow));
    for (home, to) in [(1, 3), (6, 4)] {
        reposition(&mut p.steps, home);
        p.steps.push(Step::SelectController(BREAK_AWAY_PI));
        tags.push(Tagged {
            step: p.steps.len(),
            experiment: Experiment::BreakAway,
        });
        p.steps.push(Step::MoveTo {
            slot: to,
            timeout_ms: 8_000,
            judged: false,
            during: None,
        });
    }
    reposition(&mut p.steps, 1);
    p.steps
        .push(Step::SelectController(presets::PI_ANTI_WINDUP));
    for k in 0..BURSTS {
        let sign = if k % 2 == 0 { 1 } else { -1 };
        p.steps.push(Step::CaptureBurst {
            voltage_mv: sign * BURST_VOLTAGE_MV,
        });
    }
    out.push((p, tags));
    out
}

/// The complete bursts of a run (both chunks of each), in SI units.
pub fn bursts(run: &str, data: &RunData) -> Vec<BurstRise> {
    /// (step tick, voltage V, samples (index, t s, i A)).
    type Gathered = (u32, f64, Vec<(u8, f64, f64)>);
    let mut by_tick: Vec<Gathered> = Vec::new();
    for b in &data.bursts {
        let at = match by_tick.iter().position(|e| e.0 == b.tick) {
            Some(i) => i,
            None => {
                by_tick.push((b.tick, f64::from(b.voltage_mv) * 1e-3, Vec::new()));
                by_tick.len() - 1
            }
        };
        for (k, &ma) in (0u8..).zip(b.current_ma.iter()) {
            let index = b.first_index.saturating_add(k);
            let t_ns = i64::from(b.first_sample_ns) + i64::from(index) * i64::from(b.interval_ns);
            by_tick[at]
                .2
                .push((index, t_ns as f64 * 1e-9, f64::from(ma) * 1e-3));
        }
    }
    by_tick
        .into_iter()
        .filter_map(|(_, voltage_v, mut s)| {
            s.sort_by_key(|x| x.0);
            s.dedup_by_key(|x| x.0);
            (s.len() == usize::from(BURST_SAMPLES)).then(|| BurstRise {
                run: run.to_string(),
                voltage_v,
                samples: s.into_iter().map(|(_, t, i)| (t, i)).collect(),
            })
        })
        .collect()
}

fn moving(s: SledgeState) -> bool {
    matches!(
        s,
        SledgeState::Accelerating
            | SledgeState::Cruising
            | SledgeState::Decelerating
            | SledgeState::Approaching
    )
}

/// The telemetry of each tagged step, in SI units.
pub fn segments(run: &str, data: &RunData, tags: &[Tagged]) -> Vec<Segment> {
    let mut out = Vec::new();
    for t in tags {
        let Some(o) = data
            .step_outcomes
            .iter()
            .find(|o| o.step as usize == t.step)
        else {
            continue;
        };
        let (Some(a), Some(b)) = (o.start_tick, o.end_tick) else {
            continue;
        };
        if o.timed_out && t.experiment != Experiment::BreakAway {
            continue;
        }
        let samples: Vec<Sample> = data
            .telemetry
            .iter()
            .filter(|x| x.tick > a && x.tick <= b)
            .map(|x| Sample {
                tick: x.tick,
                speed_m_s: f64::from(x.speed_um_s) * 1e-6,
                current_a: f64::from(x.current_ma) * 1e-3,
                voltage_v: f64::from(x.voltage_mv) * 1e-3,
                moving: moving(x.state),
                position_m: f64::from(x.position_um) * 1e-6,
            })
            .collect();
        out.push(Segment {
            experiment: t.experiment,
            run: run.to_string(),
            samples,
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plans_are_tagged_at_their_moves_and_waits() {
        let p = plans(200, true);
        assert_eq!(p.len(), 3);
        for (plan, tags) in &p {
            assert!(!tags.is_empty());
            for t in tags {
                let step = &plan.steps[t.step];
                match t.experiment {
                    Experiment::Step { .. } | Experiment::BreakAway => {
                        assert!(matches!(step, Step::MoveTo { .. }), "{step:?}")
                    }
                    Experiment::Brake { .. } => assert!(matches!(step, Step::Wait { .. })),
                }
            }
        }
        assert!(p[1].0.requires_virtual);
        assert!(!plans(200, false)[1].0.requires_virtual);
        // Every open-loop voltage is a whole number of PWM counts.
        for mv in STEP_VOLTAGES_MV.iter().chain(&MASS_VOLTAGES_MV) {
            assert_eq!(mv % 35, 0);
        }
        assert!(sledge_core::controller::Controller::new(BREAK_AWAY_PI).is_ok());
        // The bursts alternate, so the sledge ends where it started.
        let volts: Vec<i16> = p[2]
            .0
            .steps
            .iter()
            .filter_map(|s| match s {
                Step::CaptureBurst { voltage_mv } => Some(*voltage_mv),
                _ => None,
            })
            .collect();
        assert_eq!(volts.len(), BURSTS);
        assert_eq!(volts.iter().map(|&v| i32::from(v)).sum::<i32>(), 0);
    }

    fn chunk(tick: u32, first_index: u8) -> sledge_protocol::Burst {
        sledge_protocol::Burst {
            tick,
            voltage_mv: -14_000,
            first_sample_ns: 25_000,
            interval_ns: 50_000,
            first_index,
            current_ma: [-100; 8],
        }
    }

    #[test]
    fn bursts_are_whole_or_not_used() {
        // Chunks out of order and a duplicate; a burst missing its second
        // chunk (a frame lost on the line).
        let data = RunData {
            bursts: vec![chunk(10, 8), chunk(10, 0), chunk(10, 8), chunk(20, 0)],
            ..RunData::default()
        };
        let b = bursts("r", &data);
        assert_eq!(b.len(), 1);
        assert_eq!(b[0].voltage_v, -14.0);
        assert_eq!(b[0].samples.len(), 16);
        assert!((b[0].samples[0].0 - 25e-6).abs() < 1e-12);
        assert!((b[0].samples[15].0 - 775e-6).abs() < 1e-12);
        assert_eq!(b[0].samples[15].1, -0.1);
    }
}
