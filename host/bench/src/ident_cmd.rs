//! `sledge-bench identify`: the identification experiments as ordinary
//! run plans (open-loop moves, the PI preset to reposition, a soft PI for
//! the break-away ramp, the simulation command for the added mass), and
//! the cut of their telemetry into [`sledge_ident::identify::Segment`]s.
//!
//! Runs (each one recording):
//! 0. `identify-probe`: the PI preset in slow mode 1 → 6 → 1; its cruise
//!    current both ways tells the friction and the gravity force of a
//!    tilted bench before any open-loop step ([`probe`]), so the steps'
//!    voltages can be chosen per direction ([`StepDesign::for_probe`]):
//!    uphill they must break the sledge away, downhill it must still stop
//!    in the room left before the end;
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
//!    that refuses them leaves L_a at the base file's value);
//! 4. `identify-coast-down` (level benches only: downhill a steep bench's
//!    sledge would not stop): open loop at 14 V from slot 1 towards 5 and
//!    from 6 towards 2, four times each, the bridge switched off
//!    (`Command::Coast`) [`COAST_AFTER_MS`] into the move: the sledge
//!    coasts to rest between the slots (§4.3.1's free coast-down). A
//!    `Coast` that comes too late only lets the move end as the steps do,
//!    braked at its slot with 0.1 m left before the end stop.

use sledge_core::presets;
use sledge_ident::identify::{BurstRise, Experiment, Sample, Segment};
use sledge_ident::ParamFile;
use sledge_protocol::{ControllerConfig, ModeRequest, SimCommand, SledgeState, BURST_SAMPLES};

use sledge_judge::eval::RunData;
use sledge_judge::plan::{During, DuringAction, RunPlan, SequenceKind, Step};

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

/// The coast-down's drive before the bridge goes off, mV (the paper's 14 V).
pub const COAST_VOLTAGE_MV: i16 = 14_000;
/// Time at [`COAST_VOLTAGE_MV`] before `Command::Coast` is sent, ms. The
/// device applies it after the link's latency: a few ms over a serial
/// line (the coast then starts at ≈ 0.8 m/s, 0.07 m from the start on the
/// paper's plant), 50 periods later in the built-in device's lock step
/// (≈ 0.95 m/s, 0.25 m). Either way the coast (≈ 0.1 m from 1 m/s, 0.13 m
/// downhill on a 20° bench) ends before slot 5/2 is passed by more than
/// the room before the end stop.
pub const COAST_AFTER_MS: u32 = 150;
/// Coasts per direction.
pub const COASTS: usize = 4;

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
    let mut p = sledge_judge::sequences::plan_for(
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

/// `mv[0]` towards the last slot (1 → 5), `mv[1]` back (6 → 2).
fn open_loop_pair(steps: &mut Vec<Step>, tags: &mut Vec<Tagged>, mv: [i16; 2], added_mass_kg: f64) {
    for ((home, to), mv) in [(1, 5), (6, 2)].into_iter().zip(mv) {
        reposition(steps, home);
        open_loop_move(steps, tags, to, mv, added_mass_kg);
    }
}

/// One open-loop step to `to` at `mv` and the braking after it, tagged.
fn open_loop_move(
    steps: &mut Vec<Step>,
    tags: &mut Vec<Tagged>,
    to: u8,
    mv: i16,
    added_mass_kg: f64,
) {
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

/// The open-loop voltages and break-away ramps of the identification runs,
/// per direction: index 0 towards the last slot, 1 towards slot 1.
#[derive(Debug, Clone, PartialEq)]
pub struct StepDesign {
    pub steps_mv: [[i16; 4]; 2],
    /// The added mass the steps below are made with, g.
    pub mass_g: u16,
    /// The added-mass steps in order: (direction, mV).
    pub mass_mv: Vec<(usize, i16)>,
    /// The mass is put on for each move only (by simulation command): the
    /// sledge cannot carry it back up.
    pub mass_per_move: bool,
    pub break_away: [ControllerConfig; 2],
    /// Run the free coast-down (a level bench: a tilted one's sledge would
    /// coast downhill into the end).
    pub coast_down: bool,
    /// How they were chosen, for the report.
    pub note: String,
}

/// Up to this gravity force along the track (|F_g|, N; 24° of the paper's
/// 0.25 kg sledge) the fixed voltages serve both ways (a 20° bench is
/// identified with them); beyond, they are chosen per direction.
pub const TILT_ADAPT_N: f64 = 1.0;
/// Margin of an open-loop step's stall force over the break-away force:
/// wanted, and the least taken when the supply allows no more (uphill).
const BREAK_MARGIN: f64 = 1.3;
const BREAK_MARGIN_MIN: f64 = 1.1;
/// Room a braking sledge may use after an open-loop arrival, m: half the
/// 0.1 m left before the last slot (what 14 V uses on a level bench).
const BRAKE_ROOM_M: f64 = 0.05;
/// The break-away ramp must reach its voltage within this many periods
/// above 6 V (the stall detector allows 75).
const BREAK_RAMP_PERIODS: f64 = 55.0;

impl StepDesign {
    /// The voltages for a level bench: the same both ways.
    pub fn fixed(mass_g: u16) -> Self {
        let list = |v: &[i16]| {
            v.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        StepDesign {
            steps_mv: [STEP_VOLTAGES_MV, STEP_VOLTAGES_MV],
            mass_g,
            mass_mv: MASS_VOLTAGES_MV
                .iter()
                .flat_map(|&mv| [(0, mv), (1, mv)])
                .collect(),
            mass_per_move: false,
            break_away: [BREAK_AWAY_PI, BREAK_AWAY_PI],
            coast_down: true,
            note: format!(
                "open-loop steps at {} mV both ways (with the mass {})",
                list(&STEP_VOLTAGES_MV),
                list(&MASS_VOLTAGES_MV)
            ),
        }
    }

    /// The voltages for the bench the probe saw, from the base file's motor
    /// and masses: per direction, from [`BREAK_MARGIN`] over the break-away
    /// force (the base file's F_s/F_c ratio times the probe's friction, plus
    /// or minus gravity) up to the speed from which the shorted motor stops
    /// the sledge in [`BRAKE_ROOM_M`]; the added-mass steps with the mass's
    /// weight and inertia too.
    ///
    /// With a mass the bench cannot carry both ways the virtual device puts
    /// it on for the moves that can (`mass_per_move`) and, if even those
    /// cannot, takes the heaviest that can (a multiple of 10 g); a board's
    /// operator cannot, so there it is an error naming the mass to use.
    pub fn for_probe(
        p: &Probe,
        base: &ParamFile,
        added_mass_g: u16,
        virtual_mass: bool,
    ) -> Result<Self, String> {
        if p.f_grav_n.abs() < TILT_ADAPT_N {
            let mut d = Self::fixed(added_mass_g);
            d.note = format!(
                "gravity along the track {:+.2} N from the probe (< {TILT_ADAPT_N} N): {}",
                -p.f_grav_n, d.note
            );
            return Ok(d);
        }
        let ratio = (base.f_static.value / base.f_coulomb.value).max(1.0);
        let mut steps_mv = [[0i16; 4]; 2];
        let mut break_away = [BREAK_AWAY_PI; 2];
        let mut note = format!(
            "gravity along the track {:+.2} N, friction {:.2} N from the probe: open-loop steps",
            -p.f_grav_n, p.f_coulomb_n
        );
        for (k, (sign, towards)) in DIRECTIONS.into_iter().enumerate() {
            let (lo, hi) = volt_range(base, p, sign * p.f_grav_n, ratio, 0.0)
                .map_err(|e| format!("towards {towards}: {e}"))?;
            steps_mv[k] = spread(lo, hi);
            note += &format!(
                " towards {towards} {}..{} mV;",
                steps_mv[k][0], steps_mv[k][3]
            );
            // The soft PI's ramp (~70 mV a period) is made steeper (a larger
            // K_P) when it would not reach the break-away in time.
            let u_break = BREAK_MARGIN_MIN * (ratio * p.f_coulomb_n + sign * p.f_grav_n)
                / force_per_volt(base);
            let rate_v = (u_break - 6.0) / BREAK_RAMP_PERIODS;
            if rate_v > 0.07 {
                if let ControllerConfig::PiAntiWindup {
                    kp_uv_per_mm_s,
                    ti_us,
                    ka_ppm,
                } = BREAK_AWAY_PI
                {
                    break_away[k] = ControllerConfig::PiAntiWindup {
                        kp_uv_per_mm_s: (f64::from(kp_uv_per_mm_s) * rate_v / 0.07).ceil() as i32,
                        ti_us,
                        ka_ppm,
                    };
                }
            }
        }
        // The added mass: the requested one if the bench carries it both
        // ways; else (virtual device) per move, or lighter. Its steps go
        // uphill where they can: at high voltage, where the time constant
        // is clean (downhill steps at 3-6 V come out ~2 % slower).
        let up = usize::from(p.f_grav_n < 0.0);
        let both = mass_steps(p, base, ratio, added_mass_g);
        let (mass_g, mass_mv, mass_per_move) = if both.iter().all(Option::is_some) {
            (added_mass_g, both, false)
        } else if !virtual_mass {
            return Err(format!(
                "at this tilt the motor cannot move the sledge both ways with the {added_mass_g} g mass \
                 (an operator cannot put it on for single moves): use --added-mass-g {} or less",
                liftable_mass_g(p, base, added_mass_g)
            ));
        } else {
            // Lighter, for the moves that can take it: uphill first (its
            // steps are at high voltage, where the time constant is clean),
            // if a mass of at least UPHILL_MASS_MIN_G can go up.
            let masses = || {
                std::iter::once(added_mass_g).chain((1..=added_mass_g / 10).rev().map(|k| k * 10))
            };
            masses()
                .map(|g| (g, mass_steps(p, base, ratio, g)))
                .find(|(g, m)| *g >= UPHILL_MASS_MIN_G && m[up].is_some())
                .or_else(|| {
                    masses()
                        .map(|g| (g, mass_steps(p, base, ratio, g)))
                        .find(|(_, m)| m.iter().any(Option::is_some))
                })
                .map(|(g, m)| (g, m, true))
                .ok_or_else(|| "no added mass can be moved either way at this tilt".to_string())?
        };
        let k = if mass_mv[up].is_some() { up } else { 1 - up };
        let steps: Vec<(usize, i16)> = mass_mv[k]
            .map(|s| s.map(|mv| (k, mv)).to_vec())
            .unwrap_or_default();
        note += &format!(
            " with {mass_g} g{}: {}",
            if mass_per_move {
                " (on for each move only)"
            } else {
                ""
            },
            steps
                .iter()
                .map(|(k, mv)| format!("{mv} mV towards {}", DIRECTIONS[*k].1))
                .collect::<Vec<_>>()
                .join(", ")
        );
        if mass_g != added_mass_g {
            note +=
                &format!(" (the {added_mass_g} g asked for cannot be held or lifted at this tilt)");
        }
        note += "; no free coast-down (the sledge would coast downhill into the end)";
        Ok(StepDesign {
            steps_mv,
            mass_g,
            mass_mv: steps,
            mass_per_move,
            break_away,
            coast_down: false,
            note,
        })
    }
}

/// The lightest added mass worth taking uphill only (eq. 14 needs the
/// time constants apart: +100 g is +18 % on the paper's sledge).
const UPHILL_MASS_MIN_G: u16 = 100;

/// The two directions: sign of the gravity force against the move, name.
const DIRECTIONS: [(f64, &str); 2] = [(1.0, "the last slot"), (-1.0, "slot 1")];

/// Per direction, the added-mass voltages with `mass_g` on, if any.
fn mass_steps(p: &Probe, base: &ParamFile, ratio: f64, mass_g: u16) -> [Option<[i16; 4]>; 2] {
    let m = f64::from(mass_g) * 1e-3;
    let scale = (base.m_sledge.value + m) / base.m_sledge.value;
    DIRECTIONS.map(|(sign, _)| {
        volt_range(base, p, sign * p.f_grav_n * scale, ratio, m)
            .ok()
            .map(|(lo, hi)| spread(lo, hi))
    })
}

/// The heaviest added mass (a multiple of 10 g, up to `limit_g`) the motor
/// still moves both ways on the bench the probe saw: what a board's operator
/// can use when the mass cannot be put on for the downhill moves only.
pub fn liftable_mass_g(p: &Probe, base: &ParamFile, limit_g: u16) -> u16 {
    let ratio = (base.f_static.value / base.f_coulomb.value).max(1.0);
    (0..=limit_g / 10)
        .rev()
        .map(|k| k * 10)
        .find(|&g| mass_steps(p, base, ratio, g).iter().all(Option::is_some))
        .unwrap_or(0)
}

/// Motor force per armature volt at standstill, N/V: K_t/(r_M R_a).
fn force_per_volt(b: &ParamFile) -> f64 {
    b.k_t.value / (b.r_m.value * b.r_a.value)
}

/// `(lowest, highest)` open-loop voltage, V, for a move against the
/// gravity force `f_against_n` (negative: gravity helps it).
fn volt_range(
    b: &ParamFile,
    p: &Probe,
    f_against_n: f64,
    ratio: f64,
    m_added_kg: f64,
) -> Result<(f64, f64), String> {
    let g = force_per_volt(b);
    let damping =
        b.k_viscous.value + b.k_t.value * b.k_e.value / (b.r_m.value.powi(2) * b.r_a.value);
    let u_break = (ratio * p.f_coulomb_n + f_against_n) / g;
    // Braking: m v' = -(damping v + F_c + f_against), from v0 to rest.
    let hold = p.f_coulomb_n + f_against_n;
    if hold <= 0.0 {
        return Err(format!(
            "gravity ({:.2} N) exceeds the friction ({:.2} N): the sledge slides down by itself",
            -f_against_n, p.f_coulomb_n
        ));
    }
    let m = b.m_total.value + m_added_kg;
    let room = |v0: f64| m / damping * (v0 - hold / damping * (1.0 + damping * v0 / hold).ln());
    let (mut a, mut z) = (0.0, 5.0);
    for _ in 0..60 {
        let mid = 0.5 * (a + z);
        if room(mid) > BRAKE_ROOM_M {
            z = mid;
        } else {
            a = mid;
        }
    }
    let hi = ((hold + damping * a) / g).min(b.supply.value);
    let lo = (BREAK_MARGIN * u_break)
        .min(0.5 * (u_break + hi))
        .max(BREAK_MARGIN_MIN * u_break);
    if lo > hi {
        return Err(format!(
            "no open-loop voltage both breaks the sledge away ({lo:.2} V with a {BREAK_MARGIN_MIN}× margin) \
             and lets it stop within {:.0} mm ({hi:.2} V)",
            BRAKE_ROOM_M * 1e3
        ));
    }
    Ok((lo, hi))
}

/// Four voltages from `lo` to `hi`, V, each a whole number of PWM counts
/// (35 mV at 14 V), the first rounded up, the others down.
fn spread(lo: f64, hi: f64) -> [i16; 4] {
    let count_mv = 14_000.0 / f64::from(sledge_core::io::PWM_PERIOD_COUNTS.unsigned_abs());
    let up = |v: f64| ((v * 1e3 / count_mv).ceil() * count_mv) as i16;
    let down = |v: f64| ((v * 1e3 / count_mv).floor() * count_mv) as i16;
    let mut out = [0i16; 4];
    for k in 0..4 {
        let v = lo + (hi - lo) * k as f64 / 3.0;
        out[k] = if k == 0 {
            up(v)
        } else {
            down(v).max(out[k - 1])
        };
    }
    out
}

/// The probe run (slow mode, the PI preset, 1 → 6 → 1) and the step
/// indices of its two moves (towards the last slot, back).
pub fn probe_plan() -> (RunPlan, [usize; 2]) {
    let mut p = base_plan("identify-probe");
    p.steps.push(Step::SetMode(ModeRequest::Slow));
    reposition(&mut p.steps, 1);
    let mut moves = [0; 2];
    for (k, slot) in [6, 1].into_iter().enumerate() {
        reposition(&mut p.steps, slot);
        moves[k] = p.steps.len() - 2;
    }
    (p, moves)
}

/// What the probe's cruise says: forces from the measured current through
/// the base file's K_t/r_M.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Probe {
    /// Gravity force against a move towards the last slot, N (positive:
    /// the last slot is up).
    pub f_grav_n: f64,
    /// Coulomb friction (the cruise force less the base file's viscous
    /// share), N.
    pub f_coulomb_n: f64,
}

/// Reads the probe run's two cruises (`moves` from [`probe_plan`]).
pub fn probe(data: &RunData, moves: [usize; 2], base: &ParamFile) -> Result<Probe, String> {
    let n_per_a = base.k_t.value / base.r_m.value;
    let mut force = [0.0; 2];
    for (k, step) in moves.into_iter().enumerate() {
        let towards = if k == 0 { "the last slot" } else { "slot 1" };
        let o = data
            .step_outcomes
            .iter()
            .find(|o| o.step as usize == step)
            .and_then(|o| Some((o.start_tick?, o.end_tick?)))
            .ok_or_else(|| format!("the probe's move towards {towards} did not run"))?;
        let cruise: Vec<(f64, f64)> = data
            .telemetry
            .iter()
            .filter(|x| x.tick > o.0 && x.tick <= o.1 && x.state == SledgeState::Cruising)
            .map(|x| {
                (
                    f64::from(x.current_ma) * 1e-3,
                    f64::from(x.speed_um_s) * 1e-6,
                )
            })
            .collect();
        let fault = data.events.iter().find_map(|e| match e.kind {
            sledge_protocol::EventKind::Fault { kind } => Some(kind),
            _ => None,
        });
        if let Some(kind) = fault {
            return Err(format!(
                "the device faulted ({kind:?}) before the probe's move towards {towards} could cruise \
                 (on a tilted bench: can homing and the slow PI preset move the sledge uphill?)"
            ));
        }
        if cruise.len() < 25 {
            return Err(format!(
                "the probe's move towards {towards} cruised for {} periods (the PI preset could not \
                 drive the sledge there in slow mode: is it free to move?)",
                cruise.len()
            ));
        }
        let n = cruise.len() as f64;
        let (i, v) = cruise
            .iter()
            .fold((0.0, 0.0), |(a, b), (i, v)| (a + i / n, b + v.abs() / n));
        force[k] = (i * n_per_a).abs() - base.k_viscous.value * v;
    }
    Ok(Probe {
        f_grav_n: 0.5 * (force[0] - force[1]),
        f_coulomb_n: 0.5 * (force[0] + force[1]),
    })
}

/// The three runs with their experiment tags. `virtual_mass` puts the mass
/// on by simulation command (else the operator does, before run 2).
/// `identify`'s runs at most: the probe, then [`plans`] (steps, added mass,
/// break-away, coast-down).
pub const MAX_PHASES: usize = 5;

pub fn plans(virtual_mass: bool, d: &StepDesign) -> Vec<(RunPlan, Vec<Tagged>)> {
    let mut out = Vec::new();

    let mut p = base_plan("identify-steps");
    let mut tags = Vec::new();
    for k in 0..4 {
        open_loop_pair(
            &mut p.steps,
            &mut tags,
            [d.steps_mv[0][k], d.steps_mv[1][k]],
            0.0,
        );
    }
    reposition(&mut p.steps, 1);
    out.push((p, tags));

    let added_mass_g = d.mass_g;
    let m = f64::from(added_mass_g) * 1e-3;
    let mut p = base_plan("identify-added-mass");
    let mut tags = Vec::new();
    p.requires_virtual = virtual_mass;
    if d.mass_per_move && virtual_mass {
        for &(k, mv) in &d.mass_mv {
            let (home, to) = [(1, 5), (6, 2)][k];
            reposition(&mut p.steps, home);
            p.steps.push(Step::Sim(SimCommand::SetAddedMass {
                mass_g: added_mass_g,
            }));
            open_loop_move(&mut p.steps, &mut tags, to, mv, m);
            p.steps
                .push(Step::Sim(SimCommand::SetAddedMass { mass_g: 0 }));
        }
        reposition(&mut p.steps, 1);
    } else {
        if virtual_mass {
            p.sim_setup.push(SimCommand::SetAddedMass {
                mass_g: added_mass_g,
            });
        }
        for &(k, mv) in &d.mass_mv {
            let (home, to) = [(1, 5), (6, 2)][k];
            reposition(&mut p.steps, home);
            open_loop_move(&mut p.steps, &mut tags, to, mv, m);
        }
        reposition(&mut p.steps, 1);
        if virtual_mass {
            p.steps
                .push(Step::Sim(SimCommand::SetAddedMass { mass_g: 0 }));
        }
    }
    out.push((p, tags));

    let mut p = base_plan("identify-break-away");
    let mut tags = Vec::new();
    p.steps.push(Step::SetMode(ModeRequest::Slow));
    for ((home, to), pi) in [(1, 3), (6, 4)].into_iter().zip(d.break_away) {
        reposition(&mut p.steps, home);
        p.steps.push(Step::SelectController(pi));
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

    if d.coast_down {
        let mut p = base_plan("identify-coast-down");
        let mut tags = Vec::new();
        for _ in 0..COASTS {
            for (home, to) in [(1, 5), (6, 2)] {
                reposition(&mut p.steps, home);
                p.steps
                    .push(Step::SelectController(ControllerConfig::OpenLoop {
                        voltage_mv: COAST_VOLTAGE_MV,
                    }));
                tags.push(Tagged {
                    step: p.steps.len(),
                    experiment: Experiment::CoastDown,
                });
                p.steps.push(Step::MoveTo {
                    slot: to,
                    timeout_ms: MOVE_TIMEOUT_MS,
                    judged: false,
                    during: Some(During {
                        after_ms: COAST_AFTER_MS,
                        action: DuringAction::Coast,
                    }),
                });
            }
        }
        reposition(&mut p.steps, 1);
        out.push((p, tags));
    }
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
        // Coasting: after the acknowledged `Coast`, reported as
        // `Decelerating` with no voltage (a move that reached its slot
        // first was braked, not coasting: `Approaching`/`Arrived`).
        let coast_from = match (t.experiment, o.during) {
            (Experiment::CoastDown, Some(d)) if d.reply == sledge_judge::eval::Reply::Ack => d.tick,
            _ => None,
        };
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
                coasting: coast_from.is_some_and(|c| {
                    x.tick > c && x.state == SledgeState::Decelerating && x.voltage_mv == 0
                }),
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
        let p = plans(true, &StepDesign::fixed(200));
        assert_eq!(p.len(), 4);
        assert_eq!(p[3].1.len(), 2 * COASTS);
        for (plan, tags) in &p {
            assert!(!tags.is_empty());
            for t in tags {
                let step = &plan.steps[t.step];
                match t.experiment {
                    Experiment::Step { .. } | Experiment::BreakAway => {
                        assert!(matches!(step, Step::MoveTo { .. }), "{step:?}")
                    }
                    Experiment::Brake { .. } => assert!(matches!(step, Step::Wait { .. })),
                    Experiment::CoastDown => assert!(
                        matches!(
                            step,
                            Step::MoveTo {
                                during: Some(During {
                                    action: DuringAction::Coast,
                                    ..
                                }),
                                ..
                            }
                        ),
                        "{step:?}"
                    ),
                }
            }
        }
        assert!(p[1].0.requires_virtual);
        assert!(!plans(false, &StepDesign::fixed(200))[1].0.requires_virtual);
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

    fn vertical() -> Probe {
        // The paper's sledge at +90° (slot 6 up): 2.45 N against moves up.
        Probe {
            f_grav_n: 0.25 * 9.806_65,
            f_coulomb_n: 2.98,
        }
    }

    /// The progress counts the probe and every plan: never more than
    /// `MAX_PHASES`, and all of them when the coast-down runs.
    #[test]
    fn identify_has_at_most_max_phases() {
        for virtual_mass in [false, true] {
            let mut d = StepDesign::fixed(200);
            d.coast_down = true;
            assert_eq!(1 + plans(virtual_mass, &d).len(), MAX_PHASES);
            d.coast_down = false;
            assert_eq!(1 + plans(virtual_mass, &d).len(), MAX_PHASES - 1);
        }
    }

    #[test]
    fn a_level_bench_keeps_the_fixed_steps() {
        let base = ParamFile::nominal();
        let level = Probe {
            f_grav_n: 0.3,
            f_coulomb_n: 2.98,
        };
        let d = StepDesign::for_probe(&level, &base, 200, false).unwrap();
        assert_eq!(d.steps_mv, StepDesign::fixed(200).steps_mv);
        assert_eq!(d.mass_mv, StepDesign::fixed(200).mass_mv);
        assert!(!d.mass_per_move);
        assert!(d.coast_down);
    }

    #[test]
    fn a_vertical_bench_gets_steps_per_direction() {
        let base = ParamFile::nominal();
        let p = vertical();
        let d = StepDesign::for_probe(&p, &base, 200, true).unwrap();
        let n_per_v = force_per_volt(&base);
        let f_up = base.f_static.value / base.f_coulomb.value * p.f_coulomb_n + p.f_grav_n;
        // Uphill: every step breaks the sledge away with margin, within the supply.
        for mv in d.steps_mv[0] {
            let u = f64::from(mv) * 1e-3;
            assert!(u * n_per_v >= BREAK_MARGIN_MIN * f_up - 0.05, "{mv} mV up");
            assert!(u <= 14.0);
            assert_eq!(mv % 35, 0);
        }
        // Downhill: the voltages that let the sledge stop in the room left
        // are far below the level bench's 9.8 V.
        assert!(d.steps_mv[1][3] < 8_000, "{:?}", d.steps_mv[1]);
        assert!(d.steps_mv[1].windows(2).all(|w| w[0] <= w[1]));
        // 200 g cannot be held downhill (F_c < weight): lighter, per move.
        assert!(d.mass_g < 200 && d.mass_g > 0, "{}", d.mass_g);
        assert!(d.mass_per_move);
        // No coast-down: downhill the sledge would not stop in the room.
        assert!(!d.coast_down);
        let plans = plans(true, &d);
        assert_eq!(plans.len(), 3);
        let mass_run = &plans[1].0;
        assert!(mass_run.sim_setup.is_empty(), "the mass goes on per move");
        let ons = mass_run
            .steps
            .iter()
            .filter(|s| matches!(s, Step::Sim(SimCommand::SetAddedMass { mass_g }) if *mass_g == d.mass_g))
            .count();
        assert_eq!(ons, d.mass_mv.len());
        // The steeper break-away ramp uphill is a valid controller.
        for c in d.break_away {
            assert!(sledge_core::controller::Controller::new(c).is_ok(), "{c:?}");
        }
        assert_ne!(d.break_away[0], BREAK_AWAY_PI);
        // A board's operator cannot put the mass on per move: an error
        // naming the mass that works both ways.
        let e = StepDesign::for_probe(&p, &base, 200, false).unwrap_err();
        let g = liftable_mass_g(&p, &base, 200);
        assert!(e.contains(&format!("--added-mass-g {g}")), "{e}");
        assert!(g < 60, "{g}");
    }

    #[test]
    fn a_bench_that_slides_by_itself_is_refused() {
        let base = ParamFile::nominal();
        // Slot 1 up, gravity above the Coulomb friction: downhill (towards
        // the last slot, checked first) the sledge would not stop.
        let p = Probe {
            f_grav_n: -3.5,
            f_coulomb_n: 2.98,
        };
        let e = StepDesign::for_probe(&p, &base, 200, true).unwrap_err();
        assert!(
            e.contains("towards the last slot") && e.contains("slides down by itself"),
            "{e}"
        );
        // Uphill beyond the motor: no voltage breaks it away.
        let e = StepDesign::for_probe(&Probe { f_grav_n: 3.5, ..p }, &base, 200, true).unwrap_err();
        assert!(
            e.contains("no open-loop voltage both breaks the sledge away"),
            "{e}"
        );
    }
}
