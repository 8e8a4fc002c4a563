//! Synthetic runs: what an ideal (or deliberately flawed) device would record
//! for a plan. Used by the evaluator's and the reports' tests and by the
//! `evaluate` benchmark; never by a real run.
//!
//! The speed profile is a trapezoid: accelerate at a constant rate to the
//! mode's cruise speed (`model::demands`), cruise, brake to an approach speed
//! so as to reach the slot at it. The "measured" speed is the reference times
//! `1 + oscillation · sin(2πt/T)` while cruising.

use sledge_core::model::{self, demands};
use sledge_protocol::{
    ControllerKind, Event, EventKind, FaultKind, Flags, Mode, ModeRequest, NackReason, SimCommand,
    SledgeState, Telemetry,
};

use super::{DuringOutcome, Reply, RunData, StepOutcome};
use crate::plan::{DuringAction, RunPlan, Step};

/// Knobs for flawed devices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthConfig {
    /// Peak oscillation around the cruise reference, fraction.
    pub oscillation_fraction: f64,
    pub oscillation_period_s: f64,
    /// Speed at which the slot is reached, m/s.
    pub arrival_speed_m_s: f64,
    /// Leave out `MoveFinished` events.
    pub drop_move_finished: bool,
    /// The device ignores the glass (keeps fast speed).
    pub ignore_glass: bool,
    /// The device engages the clamps whatever the speed.
    pub clamp_always: bool,
    /// Emit a stall fault at the start of the first judged move.
    pub stall_first_move: bool,
    /// Keep every n-th telemetry sample (1 = 250 Hz).
    pub telemetry_every: u32,
    /// After arriving, the sledge coasts this far past the slot (m, at the
    /// approach speed) and rests there; the end stops stop it.
    pub coast_past_m: f64,
    /// 4 mm before the slot the sledge backs off this far (m) and then goes on.
    pub back_off_m: f64,
    /// `MoveFinished` claims a travel time this much shorter than the move took, ms.
    pub claim_early_ms: u32,
    /// The first judged move comes to rest this far before its slot (m)
    /// and never finishes: its step times out and the runner stops.
    pub stop_short_first_m: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            oscillation_fraction: 0.0,
            oscillation_period_s: 0.1,
            arrival_speed_m_s: 0.1,
            drop_move_finished: false,
            ignore_glass: false,
            clamp_always: false,
            stall_first_move: false,
            telemetry_every: 1,
            coast_past_m: 0.0,
            back_off_m: 0.0,
            claim_early_ms: 0,
            stop_short_first_m: 0.0,
        }
    }
}

/// Still time before every move and at the end, as the runner waits for
/// rest, ms.
const REST_MS: u32 = 120;

/// Distance covered at the approach speed before the slot, m.
const APPROACH_M: f64 = 2e-3;

/// Acceleration of the synthetic profile per mode, m/s².
fn accel_m_s2(mode: Mode) -> f64 {
    match mode {
        Mode::Slow => 2.0,
        Mode::Fast => 16.0,
    }
}

/// What 14 V gives at `speed_m_s` (model, eq. 10 + 16): an ideal device
/// is fast, not faster than physics (`travel_time_bound`).
fn full_drive_accel_m_s2(speed_m_s: f64) -> f64 {
    use model::linear::{drag_n_per_m_s, force_per_volt_n};
    (force_per_volt_n() * model::SUPPLY_V - model::F_COULOMB_N - drag_n_per_m_s() * speed_m_s)
        / model::M_TOTAL_KG
}

fn cruise_m_s(mode: Mode) -> f64 {
    match mode {
        Mode::Slow => demands::SLOW_SPEED_M_S,
        Mode::Fast => demands::FAST_SPEED_M_S,
    }
}

fn um(m: f64) -> i32 {
    (m * 1e6).round() as i32
}

fn slot_position_m(slot: u8) -> f64 {
    f64::from(slot.saturating_sub(1)) * model::SLOT_PITCH_M
}

struct Device {
    cfg: SynthConfig,
    tick: u32,
    slot: u8,
    mode_request: ModeRequest,
    glass_open: bool,
    controller: ControllerKind,
    telemetry: Vec<Telemetry>,
    events: Vec<Event>,
    judged_moves: u32,
    /// Rest position relative to the slot held, m.
    offset_m: f64,
    /// The last move never finished (`stop_short_first_m`).
    stuck: bool,
}

impl Device {
    fn mode(&self) -> Mode {
        match self.mode_request {
            ModeRequest::Slow => Mode::Slow,
            ModeRequest::Fast => Mode::Fast,
            ModeRequest::Auto if self.glass_open && !self.cfg.ignore_glass => Mode::Slow,
            ModeRequest::Auto => Mode::Fast,
        }
    }

    fn event(&mut self, kind: EventKind) {
        self.events.push(Event {
            tick: self.tick,
            kind,
        });
    }

    #[allow(clippy::too_many_arguments)]
    fn sample(
        &mut self,
        position_m: f64,
        speed_m_s: f64,
        reference_m_s: f64,
        state: SledgeState,
        target: u8,
        clamped: bool,
    ) {
        if !self.tick.is_multiple_of(self.cfg.telemetry_every.max(1)) {
            return;
        }
        let mut flags = Flags(Flags::HOMED);
        flags.set(Flags::GLASS_OPEN, self.glass_open);
        flags.set(Flags::CLAMPS_ENGAGED, clamped);
        self.telemetry.push(Telemetry {
            tick: self.tick,
            position_um: um(position_m),
            speed_um_s: um(speed_m_s),
            speed_setpoint_um_s: um(reference_m_s),
            current_ma: 0,
            voltage_mv: 0,
            duty_permille: 0,
            mode: self.mode(),
            controller: self.controller,
            state,
            target_slot: target,
            flags,
        });
    }

    fn idle(&mut self, ms: u32, clamped: bool) {
        for _ in 0..(ms / 4).max(1) {
            let state = if clamped {
                SledgeState::Clamped
            } else {
                SledgeState::Idle
            };
            self.sample(
                slot_position_m(self.slot) + self.offset_m,
                0.0,
                0.0,
                state,
                self.slot,
                clamped,
            );
            self.tick += 1;
        }
    }

    /// Runs one move tick by tick; returns the outcome of the `during`
    /// command if there is one.
    fn move_to(
        &mut self,
        target: u8,
        during: Option<crate::plan::During>,
        judged: bool,
    ) -> Option<DuringOutcome> {
        let tick_s = model::TS_S;
        let start_tick = self.tick;
        let from = self.slot;
        if from == target {
            return None;
        }
        if judged {
            self.judged_moves += 1;
            if self.cfg.stall_first_move && self.judged_moves == 1 {
                self.event(EventKind::Fault {
                    kind: FaultKind::Stall,
                });
                return None;
            }
        }
        let dir = if target > from { 1.0 } else { -1.0 };
        let short = judged && self.judged_moves == 1 && self.cfg.stop_short_first_m > 0.0;
        let goal = slot_position_m(target)
            - if short {
                dir * self.cfg.stop_short_first_m
            } else {
                0.0
            };
        let mut pos = slot_position_m(from);
        let mut speed = 0.0_f64; // reference magnitude
        let approach = self.cfg.arrival_speed_m_s;
        let mut outcome = None;
        let mut during_sent = false;
        let mut cruise_started: Option<u32> = None;
        self.event(EventKind::MoveStarted {
            from_slot: from,
            to_slot: target,
            mode: self.mode(),
        });
        loop {
            if let Some(d) = during {
                let elapsed_ms = (self.tick - start_tick) * 4;
                if !during_sent && elapsed_ms >= d.after_ms {
                    during_sent = true;
                    let sent_tick = self.tick.saturating_sub(1);
                    match d.action {
                        DuringAction::Sim(SimCommand::SetGlass { open }) => {
                            self.glass_open = open;
                            self.event(if open {
                                EventKind::GlassOpened
                            } else {
                                EventKind::GlassClosed
                            });
                            if self.mode_request == ModeRequest::Auto && !self.cfg.ignore_glass {
                                let mode = self.mode();
                                self.event(EventKind::ModeChanged { mode });
                            }
                            outcome = Some(DuringOutcome {
                                reply: Reply::Ack,
                                tick: Some(sent_tick),
                            });
                        }
                        DuringAction::Sim(_) | DuringAction::Coast => {
                            outcome = Some(DuringOutcome {
                                reply: Reply::Ack,
                                tick: Some(sent_tick),
                            })
                        }
                        DuringAction::Clamp => {
                            let v = um(speed);
                            let reply = if self.cfg.clamp_always {
                                self.event(EventKind::ClampEngaged { speed_um_s: v });
                                Reply::Ack
                            } else {
                                self.event(EventKind::ClampRefused { speed_um_s: v });
                                Reply::Nack(NackReason::SpeedTooHigh { speed_um_s: v })
                            };
                            outcome = Some(DuringOutcome {
                                reply,
                                tick: Some(sent_tick),
                            });
                        }
                    }
                }
            }
            let mode = self.mode();
            let cruise = cruise_m_s(mode);
            let a = accel_m_s2(mode);
            let remaining = (goal - pos) * dir;
            let brake_m = (speed * speed - approach * approach).max(0.0) / (2.0 * a);
            // Like the firmware's profile: at the approach speed for the
            // last `APPROACH_M`.
            let (state, next) = if remaining <= brake_m + APPROACH_M {
                let v = (speed - a * tick_s).max(approach);
                let st = if v <= approach + 1e-9 {
                    SledgeState::Approaching
                } else {
                    SledgeState::Decelerating
                };
                (st, v)
            } else if speed < cruise - 1e-9 {
                let rise = a.min(0.9 * full_drive_accel_m_s2(speed));
                (
                    SledgeState::Accelerating,
                    (speed + rise * tick_s).min(cruise),
                )
            } else if speed > cruise + 1e-9 {
                // Dropping to a slower mode brakes at the fast rate.
                let brake = accel_m_s2(Mode::Fast);
                (
                    SledgeState::Decelerating,
                    (speed - brake * tick_s).max(cruise),
                )
            } else {
                (SledgeState::Cruising, cruise)
            };
            speed = next;
            let measured = if state == SledgeState::Cruising {
                let start = *cruise_started.get_or_insert(self.tick);
                let t = f64::from(self.tick - start) * tick_s;
                speed
                    * (1.0
                        + self.cfg.oscillation_fraction
                            * (2.0 * std::f64::consts::PI * t / self.cfg.oscillation_period_s)
                                .sin())
            } else {
                cruise_started = None;
                speed
            };
            let before = (goal - pos) * dir;
            pos += dir * speed * tick_s;
            self.tick += 1;
            if self.cfg.back_off_m > 0.0 && before > 4e-3 && (goal - pos) * dir <= 4e-3 {
                // Stop, back off, come back (the stop-and-reverse of a loop
                // that brakes too hard).
                let back = self.cfg.back_off_m;
                for k in [0.5, 1.0, 0.5, 0.0] {
                    self.sample(
                        pos - dir * back * k,
                        -dir * 0.02,
                        dir * approach,
                        state,
                        target,
                        false,
                    );
                    self.tick += 1;
                }
            }
            if (goal - pos) * dir <= 0.0 {
                self.sample(
                    goal,
                    dir * approach,
                    dir * approach,
                    SledgeState::Arrived,
                    target,
                    false,
                );
                break;
            }
            self.sample(pos, dir * measured, dir * speed, state, target, false);
            if self.tick - start_tick > 100_000 {
                break;
            }
        }
        if short {
            // At rest short of the slot, no claim: the step times out.
            self.offset_m = goal - slot_position_m(from);
            self.stuck = true;
            return outcome;
        }
        // Coasting past the slot, at most to the end stop.
        let stop_m = (slot_position_m(model::SLOT_COUNT) + model::END_STOP_OVERTRAVEL_M)
            .min(slot_position_m(target) + self.cfg.coast_past_m * dir)
            .max(-model::END_STOP_OVERTRAVEL_M);
        let finish_tick = self.tick;
        let mut x = goal;
        while (stop_m - x) * dir > 1e-9 {
            x += dir * (approach * tick_s).min((stop_m - x).abs());
            self.sample(x, dir * approach, 0.0, SledgeState::Arrived, target, false);
            self.tick += 1;
        }
        self.offset_m = stop_m - slot_position_m(target);
        self.slot = target;
        if !self.cfg.drop_move_finished {
            self.events.push(Event {
                tick: finish_tick,
                kind: EventKind::MoveFinished {
                    slot: target,
                    travel_time_ms: ((finish_tick - start_tick) * 4)
                        .saturating_sub(self.cfg.claim_early_ms),
                    arrival_speed_um_s: um(dir * approach),
                },
            });
        }
        outcome
    }
}

/// Records what a device with `cfg`'s behaviour would send for `plan`,
/// starting homed at slot 1 at tick `start_tick`.
pub fn run_data_from(plan: &RunPlan, cfg: SynthConfig, start_tick: u32) -> RunData {
    let mut dev = Device {
        cfg,
        tick: start_tick,
        slot: 1,
        mode_request: ModeRequest::Slow,
        glass_open: false,
        controller: ControllerKind::PiAntiWindup,
        telemetry: Vec::new(),
        events: Vec::new(),
        judged_moves: 0,
        offset_m: 0.0,
        stuck: false,
    };
    for cmd in &plan.sim_setup {
        if let SimCommand::SetGlass { open } = cmd {
            dev.glass_open = *open;
        }
    }
    let mut outcomes = Vec::with_capacity(plan.steps.len());
    let mut clamped = false;
    for (index, step) in plan.steps.iter().enumerate() {
        if matches!(step, Step::MoveTo { .. }) {
            // The runner starts a move only from rest.
            dev.idle(REST_MS, clamped);
        }
        dev.idle(8, clamped);
        let start = dev.tick - 1;
        let mut during = None;
        match *step {
            Step::SetMode(m) => dev.mode_request = m,
            Step::SelectController(c) => dev.controller = c.kind(),
            Step::Sim(SimCommand::SetGlass { open }) => dev.glass_open = open,
            Step::Sim(_) | Step::SetStopRule(_) | Step::CaptureBurst { .. } => {}
            Step::MoveTo {
                slot,
                during: d,
                judged,
                ..
            } => during = dev.move_to(slot, d, judged),
            Step::Clamp { .. } => {
                dev.event(EventKind::ClampEngaged { speed_um_s: 0 });
                clamped = true;
            }
            Step::Release => {
                dev.event(EventKind::ClampReleased);
                clamped = false;
            }
            Step::Wait { ms } => dev.idle(ms, clamped),
            Step::WaitAtRest | Step::Pause { .. } => {}
        }
        dev.idle(8, clamped);
        outcomes.push(StepOutcome {
            step: index as u32,
            reply: Reply::Ack,
            start_tick: Some(start),
            end_tick: Some(dev.tick - 1),
            timed_out: dev.stuck,
            during,
        });
        if dev.stuck {
            // The runner stops after a timed-out step.
            for later in index + 1..plan.steps.len() {
                outcomes.push(StepOutcome {
                    step: later as u32,
                    reply: Reply::NotSent,
                    start_tick: None,
                    end_tick: None,
                    timed_out: false,
                    during: None,
                });
            }
            break;
        }
    }
    dev.idle(REST_MS, clamped);
    RunData {
        telemetry: dev.telemetry,
        events: dev.events,
        step_outcomes: outcomes,
        bench_error: None,
        hello: None,
        truth: Vec::new(),
        bursts: Vec::new(),
    }
}

/// [`run_data_from`] at tick 1,000.
pub fn run_data(plan: &RunPlan, cfg: SynthConfig) -> RunData {
    run_data_from(plan, cfg, 1_000)
}
