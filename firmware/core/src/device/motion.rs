//! The control period: homing, the move along its profile, the coast, and
//! the one-period voltage step of a current burst.

use sledge_protocol::{FaultKind, Mode, SledgeState};

use super::outbox::Raised;
use super::{
    Device, HomingMode, HomingPhase, COAST_STOPPED_Q4, HOME_STOP_COUNTS, HOMING_MOVED_COUNTS,
    HOMING_SPEED_Q4, HOMING_STILL_TICKS, HOMING_VOLTAGE_MV, PROBE_OUT_COUNTS, PROBE_SETTLE_TICKS,
    PROBE_STOP_MARGIN_COUNTS, PWM_PER_MV_Q15, SLOT_WINDOW_COUNTS, STALL_VOLTAGE_MV,
    TRACK_MARGIN_COUNTS,
};
use crate::burst::Phase as BurstPhase;
use crate::controller::U_MAX_MV;
use crate::fixed::{clamp_sym_i32, mul_i16_i16, shr15_to_i16, speed_q4_to_um_s};
use crate::io::{ActuatorOutputs, SensorInputs, CONTROL_PERIOD_US, PWM_PERIOD_COUNTS};
use crate::load::LoadProbe;
use crate::profile::{self, Phase};

impl Device {
    // ----- the control period -----

    /// One 4 ms control period (the Timer_A ISR on the MCU).
    pub fn tick(&mut self, inputs: &SensorInputs) -> ActuatorOutputs {
        self.tick = self.tick.wrapping_add(1);
        self.silent_ticks = self.silent_ticks.saturating_add(1);
        let (speed, delta) = self.estimator.update(inputs);
        self.speed_q4 = speed;
        self.current_ma = inputs.current_ma;
        self.position_counts = inputs.encoder_count.wrapping_sub(self.origin_count);

        self.track_glass(inputs.glass_open);
        self.check_safety(inputs);

        let (voltage_mv, brake) = match self.state {
            SledgeState::Homing => self.step_homing(delta),
            SledgeState::Accelerating
            | SledgeState::Cruising
            | SledgeState::Decelerating
            | SledgeState::Approaching => self.step_move(),
            SledgeState::Arrived if !self.clamps && self.burst.phase == BurstPhase::Off => {
                // On the slot until the clamps engage: gravity cancelled
                // (0 V, brake, on a level player).
                self.reference_q4 = 0;
                self.coast_output()
            }
            SledgeState::Idle | SledgeState::Arrived | SledgeState::Clamped => {
                self.reference_q4 = 0;
                self.step_burst()
            }
            SledgeState::Fault => {
                self.reference_q4 = 0;
                (0, true)
            }
        };
        // Stall: voltage but no count, while the motor is meant to move.
        if self.is_moving() && voltage_mv.unsigned_abs() >= STALL_VOLTAGE_MV as u16 && delta == 0 {
            self.stall_ticks = self.stall_ticks.saturating_add(1);
        } else {
            self.stall_ticks = 0;
        }
        let voltage_mv = if self.state == SledgeState::Fault {
            0
        } else {
            voltage_mv
        };
        self.last_voltage_mv = voltage_mv;
        // |x| < 2^25: `shr15_to_i16` is exact (no 15-step shift chain).
        let pwm = shr15_to_i16(mul_i16_i16(voltage_mv, PWM_PER_MV_Q15) + (1 << 14));
        let out = ActuatorOutputs {
            pwm_counts: pwm.clamp(-PWM_PERIOD_COUNTS, PWM_PERIOD_COUNTS),
            brake: brake && pwm == 0,
            clamps_engaged: self.clamps,
        };
        self.last_out = out;
        self.emit_telemetry();
        out
    }

    /// At rest: braked, or the one period of a burst's voltage step.
    fn step_burst(&mut self) -> (i16, bool) {
        match self.burst.phase {
            // Holding the slot against gravity, current flows: one braked
            // period first, so the step rises from zero current (L_a/R_a
            // is 0.9 ms).
            BurstPhase::Requested if self.last_voltage_mv != 0 => (0, true),
            BurstPhase::Requested => {
                self.burst.phase = BurstPhase::Stepping;
                self.burst.tick = self.tick;
                (self.burst.voltage_mv, false)
            }
            BurstPhase::Stepping => {
                self.burst.phase = BurstPhase::Sending(0);
                (0, true)
            }
            _ => (0, true),
        }
    }

    /// The outputs the last tick returned are a burst's voltage step: the
    /// board samples the current from their start (the tick ISR asks
    /// right after applying them).
    pub fn burst_stepping(&self) -> bool {
        self.burst.phase == BurstPhase::Stepping
    }

    /// A burst is requested, stepping or not yet sent: the board keeps its
    /// samples until this is false.
    pub fn burst_pending(&self) -> bool {
        self.burst.phase != BurstPhase::Off
    }

    fn step_homing(&mut self, delta: i32) -> (i16, bool) {
        if self.config.homing == HomingMode::AssumeSlot1 {
            self.finish_homing();
            return (0, true);
        }
        if delta == 0 {
            self.still_ticks = self.still_ticks.saturating_add(1);
        } else {
            self.still_ticks = 0;
            if delta < 0 {
                self.homing_moved_counts = self
                    .homing_moved_counts
                    .saturating_add(delta.unsigned_abs().min(u16::MAX as u32) as u16)
                    .min(HOMING_MOVED_COUNTS);
            }
        }
        // Direction of the creep and its voltage limit; one PI call below
        // for all phases (each inlined copy of the law is ~500 B of flash).
        let (dir, limit_mv) = if self.homing_phase == HomingPhase::Seek {
            if self.still_ticks >= HOMING_STILL_TICKS {
                if !self.homing_push && self.homing_moved_counts < HOMING_MOVED_COUNTS {
                    self.homing_push = true;
                    self.still_ticks = 0;
                } else if self.config.load.is_some() {
                    // The host knows the stand: no probe.
                    self.finish_homing();
                    return (0, true);
                } else {
                    // At the stop: reference here, then the load probe.
                    self.reference_at_stop();
                    self.probe = LoadProbe::EMPTY;
                    self.begin_probe(HomingPhase::Out);
                    return (0, true);
                }
            }
            let limit = if self.homing_push {
                U_MAX_MV
            } else {
                HOMING_VOLTAGE_MV
            };
            (-1, limit)
        } else {
            match self.step_probe(delta) {
                Some(dir) => (dir, U_MAX_MV),
                None => return (0, true),
            }
        };
        // Travelled more than the track without meeting the stop.
        let track = self.slot_counts[self.slot_counts.len() - 1] + 2 * TRACK_MARGIN_COUNTS;
        if self.position_counts < -track {
            self.enter_fault(FaultKind::OutOfTrack);
            return (0, true);
        }
        let r = if dir < 0 {
            -HOMING_SPEED_Q4
        } else {
            HOMING_SPEED_Q4
        };
        self.reference_q4 = r;
        let out = self.homing_controller.step(r, self.speed_q4);
        let v = clamp_sym_i32(out.voltage_mv as i32, limit_mv as i32) as i16;
        self.saturated = out.saturated || v != out.voltage_mv;
        (v, false)
    }

    fn begin_probe(&mut self, phase: HomingPhase) {
        self.homing_phase = phase;
        self.probe_ticks = 0;
        self.still_ticks = 0;
        self.homing_controller.reset();
    }

    /// The load probe ([`crate::load`]): from the stop out towards slot 6
    /// and back at the homing speed, summing the steady periods (the last
    /// period's voltage with this period's counts, which it moved). Ends
    /// back at the stop, so homing reports `Homed` there as ever. A
    /// blocked creep (no count for `HOMING_STILL_TICKS`) turns back or
    /// ends homing; the estimate then falls back to the model. Returns
    /// the creep's direction, `None` in the period a phase ends.
    fn step_probe(&mut self, delta: i32) -> Option<i8> {
        self.probe_ticks = self.probe_ticks.saturating_add(1);
        let from_stop = self.position_counts + HOME_STOP_COUNTS;
        let steady = self.probe_ticks > PROBE_SETTLE_TICKS;
        let out = self.homing_phase == HomingPhase::Out;
        if self.still_ticks >= HOMING_STILL_TICKS || (out && from_stop >= PROBE_OUT_COUNTS) {
            if out {
                self.begin_probe(HomingPhase::Back);
            } else {
                // On the reference taken at the stop: a creep back that
                // stalls short of it (stiction and gravity above what 14 V
                // lifts) is where the encoder says, not at the stop.
                self.homed_here(0);
            }
            return None;
        }
        if steady && (out || from_stop > PROBE_STOP_MARGIN_COUNTS) {
            let creep = if out {
                &mut self.probe.out
            } else {
                &mut self.probe.back
            };
            creep.add(self.last_voltage_mv, delta);
        }
        Some(if out { 1 } else { -1 })
    }

    /// The position is `-HOME_STOP_COUNTS` here (at the slot-1 end stop).
    fn reference_at_stop(&mut self) {
        let at = -HOME_STOP_COUNTS;
        self.origin_count = self
            .origin_count
            .wrapping_add(self.position_counts)
            .wrapping_sub(at);
        self.position_counts = at;
    }

    fn finish_homing(&mut self) {
        // The end stop sits `END_STOP_OVERTRAVEL_M` before slot 1.
        let at = if self.config.homing == HomingMode::EndStop {
            -HOME_STOP_COUNTS
        } else {
            0
        };
        self.origin_count = self
            .origin_count
            .wrapping_add(self.position_counts)
            .wrapping_sub(at);
        self.position_counts = at;
        self.homed_here(if at == 0 { 1 } else { 0 });
    }

    /// `Homed` on the reference the device has, holding `slot_held`.
    fn homed_here(&mut self, slot_held: u8) {
        self.homed = true;
        self.slot_held = slot_held;
        self.still_ticks = 0;
        self.homing_moved_counts = 0;
        self.homing_push = false;
        self.homing_phase = HomingPhase::Seek;
        self.state = SledgeState::Idle;
        self.reference_q4 = 0;
        self.raise(Raised::Homed);
    }

    fn step_move(&mut self) -> (i16, bool) {
        let Some(m) = self.mv else {
            self.state = SledgeState::Idle;
            return (0, true);
        };
        if m.coasting {
            return self.step_coast(m.stopping);
        }
        let params = profile::for_mode(m.mode);
        let remaining = if m.direction > 0 {
            m.target_counts - self.position_counts
        } else {
            self.position_counts - m.target_counts
        };
        let braking = &self.braking[(m.mode == Mode::Fast) as usize];
        let magnitude = if m.stopping {
            self.state = SledgeState::Decelerating;
            self.profile.brake(braking)
        } else {
            let along = if m.direction > 0 {
                self.speed_q4
            } else {
                self.speed_q4.saturating_neg()
            };
            let end = match m.mode {
                Mode::Slow => &profile::SLOW.end,
                Mode::Fast => &self.move_fast_end,
            };
            self.profile.step(params, end, braking, remaining, along)
        };
        if m.stopping && magnitude == 0 {
            self.mv = None;
            self.state = SledgeState::Idle;
            self.slot_held = self.slot_at_position();
            self.reference_q4 = 0;
            return (0, true);
        }
        if !m.stopping && self.profile.phase() == Phase::Arrived {
            // The profile has braked (motor shorted) for the sledge to coast
            // onto the slot. It has arrived once it is within the slot
            // window (or past the slot): not before, so `MoveFinished` and
            // the clamps' permission say where it is. Stopped short of the
            // window, it approaches again (a sledge that cannot is a stall).
            if remaining > SLOT_WINDOW_COUNTS {
                if self.speed_q4.unsigned_abs() <= COAST_STOPPED_Q4 as u16 {
                    self.profile.resume_approach();
                    self.controller.reset_to(self.hold_mv);
                }
                self.state = SledgeState::Approaching;
                self.reference_q4 = 0;
                return self.coast_output();
            }
            self.mv = None;
            self.state = SledgeState::Arrived;
            self.slot_held = m.to_slot;
            self.reference_q4 = 0;
            let ticks = self.tick.wrapping_sub(m.start_tick);
            self.finished = (
                m.to_slot,
                ticks.saturating_mul(CONTROL_PERIOD_US / 1_000),
                speed_q4_to_um_s(self.speed_q4),
            );
            self.raise(Raised::MoveFinished);
            return self.coast_output();
        }
        if !m.stopping {
            self.state = match self.profile.phase() {
                Phase::Accelerating => SledgeState::Accelerating,
                Phase::Cruising => SledgeState::Cruising,
                Phase::Decelerating => SledgeState::Decelerating,
                Phase::Approaching | Phase::Arrived => SledgeState::Approaching,
            };
        }
        let reference = if m.direction > 0 {
            magnitude
        } else {
            -magnitude
        };
        self.reference_q4 = reference;
        let out = self.controller.step(reference, self.speed_q4, m.direction);
        self.saturated = out.saturated;
        (out.voltage_mv, false)
    }

    /// Coasting onto a slot and resting on it: while it moves, the move's
    /// coast voltage (downhill gravity cancelled, so it stops as the stop
    /// rule assumed; uphill the motor shorted), at rest the voltage that
    /// cancels gravity (a shorted motor would let it creep downhill); on a
    /// level player 0 V with the motor shorted (brake), as ever.
    fn coast_output(&self) -> (i16, bool) {
        let mv = if self.speed_q4.unsigned_abs() > COAST_STOPPED_Q4 as u16 {
            self.coast_mv
        } else {
            self.hold_mv
        };
        (mv, mv == 0)
    }

    /// A move after `Command::Coast`: bridge off (pwm 0, not braked) until
    /// the sledge has stopped (the firmware's 20 mm/s), then at rest where
    /// it is; after a `Stop` the motor is shorted the rest of the way.
    #[inline(never)]
    fn step_coast(&mut self, stopping: bool) -> (i16, bool) {
        self.reference_q4 = 0;
        self.saturated = false;
        if self.speed_q4.unsigned_abs() <= COAST_STOPPED_Q4 as u16 {
            self.mv = None;
            self.state = SledgeState::Idle;
            self.slot_held = self.slot_at_position();
            return (0, true);
        }
        self.state = SledgeState::Decelerating;
        (0, stopping)
    }

    /// Nearest slot if within the slot window, else 0.
    pub(super) fn slot_at_position(&self) -> u8 {
        let tol = SLOT_WINDOW_COUNTS;
        for (i, &c) in self.slot_counts.iter().enumerate() {
            if (self.position_counts - c).abs() <= tol {
                return i as u8 + 1;
            }
        }
        0
    }
}
