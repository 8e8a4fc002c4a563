//! The host's frames: receiving, the duplicate cache, and each command's
//! checks and effect. `SelectController` is split in two so the MCU can
//! build the controller with the tick interrupt enabled.

use sledge_protocol::{
    Command, ControllerConfig, DeviceKind, EventKind, FaultKind, FrameError, HostMessage, Nack,
    NackReason, SimCommand, SimFault, SledgeState, BURST_VOLTAGE_MV,
};

use super::outbox::Outgoing;
use super::{
    telemetry_divider_ok, watchdog_ticks, Device, HomingPhase, LastAnswer, Move,
    CLAMP_SPEED_LIMIT_Q4, COAST_STOPPED_Q4,
};
use crate::burst::{BurstState, Phase as BurstPhase};
use crate::controller::Controller;
use crate::fixed::speed_q4_to_um_s;
use crate::model;
use crate::profile::{self, Braking, Profile};

impl Device {
    // ----- the link -----

    /// UART RX bytes; every frame they complete is handled at once. The
    /// same path as the board's split [`Device::receive_until_select`], with
    /// the controller built in place.
    pub fn receive(&mut self, mut bytes: &[u8]) {
        loop {
            let (used, pending) = self.receive_until_select(bytes);
            let Some(select) = pending else { return };
            self.complete_select(select.prepare());
            bytes = &bytes[used..];
        }
    }

    /// [`Device::receive`] in two steps, so that the costly part of a
    /// `SelectController` (building the controller: 64-bit divides, ~23,000
    /// cycles) runs without holding the device, i.e. with the tick
    /// interrupt enabled. Handles the frames `bytes` completes until one is
    /// a `SelectController`, and returns how many bytes it used and that
    /// command. The caller then runs [`PendingSelect::prepare`] unlocked,
    /// hands the result to [`Device::complete_select`] and feeds the rest
    /// of `bytes` here again. Same answers, events and state as `receive`
    /// (the state checks run in `complete_select`, on the state then).
    #[inline(never)]
    pub fn receive_until_select(&mut self, bytes: &[u8]) -> (usize, Option<PendingSelect>) {
        self.flush_raised();
        for (i, &b) in bytes.iter().enumerate() {
            match self.rx.push::<HostMessage>(b) {
                None => {}
                Some(Err(e)) => {
                    self.stats.rx_errors = self.stats.rx_errors.wrapping_add(1);
                    self.reject(e);
                }
                Some(Ok(frame)) => {
                    self.silent_ticks = 0;
                    if let HostMessage::Command(Command::SelectController(cfg)) = frame.message {
                        let seq = frame.header.seq;
                        return (i + 1, Some(PendingSelect { seq, cfg }));
                    }
                    self.handle(frame.header.seq, frame.message, None);
                }
            }
        }
        (bytes.len(), None)
    }

    /// Second step of a `SelectController` from
    /// [`Device::receive_until_select`]: answers and applies it.
    #[inline(never)]
    pub fn complete_select(&mut self, p: PreparedSelect) {
        self.flush_raised();
        let (cfg, prepared) = match p.controller {
            Ok(c) => (c.config(), Ok(c)),
            Err(cfg) => (cfg, Err(NackReason::GainsOutOfRange)),
        };
        self.handle(
            p.seq,
            HostMessage::Command(Command::SelectController(cfg)),
            Some(Prepared(prepared)),
        );
    }

    /// Answers an intact frame that is no host message with a `Nack` for its
    /// seq (the CRC passed, so the header is the sender's), so the host sees
    /// a refusal instead of a timeout. Nothing is executed, the duplicate
    /// cache is neither consulted nor updated (the frame is not the command
    /// that seq may have carried before; a later good frame with that seq is
    /// handled normally) and the watchdog is not fed. Damaged frames (COBS,
    /// CRC, length) have no trustworthy seq and stay unanswered, as do
    /// version mismatches, whose sender would not read our Nack either.
    fn reject(&mut self, e: FrameError) {
        let (seq, reason) = match e {
            FrameError::Deserialize { seq, .. } => (seq, NackReason::Malformed),
            FrameError::UnknownKind { seq, .. } => (seq, NackReason::UnknownKind),
            _ => return,
        };
        self.stats.rx_nacked = self.stats.rx_nacked.wrapping_add(1);
        self.push(Outgoing::Nack(Nack { seq, reason }));
    }

    /// Simulation commands accepted for the virtual plant (the board never
    /// calls this; on a `Board` device nothing is ever queued).
    pub fn take_sim_command(&mut self) -> Option<SimCommand> {
        self.sim.pop_front()
    }

    fn handle(&mut self, seq: u16, msg: HostMessage, prepared: Option<Prepared>) {
        if let Some(last) = self.last {
            if last.seq == seq {
                self.stats.duplicates = self.stats.duplicates.wrapping_add(1);
                self.push(last.answer);
                if last.with_hello {
                    self.push(Outgoing::Hello);
                }
                return;
            }
        }
        // The answer's place is taken first, right after what was queued
        // before this frame: the events the command causes follow it on
        // the wire (they are queued behind it as they happen), and it is
        // filled in once the command has run.
        let with_hello = matches!(msg, HostMessage::Command(Command::GetInfo));
        let before = self.tx.len();
        self.push(Outgoing::Ack(seq));
        let answer_at = (self.tx.len() > before).then_some(before);
        if with_hello {
            self.push(Outgoing::Hello);
        }
        self.deferring = true;
        let result = match msg {
            HostMessage::Command(c) => self.command(c, prepared),
            HostMessage::Sim(s) => self.sim_command(s),
        };
        self.deferring = false;
        let answer = match result {
            Ok(()) => Outgoing::Ack(seq),
            Err(reason) => Outgoing::Nack(Nack { seq, reason }),
        };
        let is_reset = matches!(msg, HostMessage::Command(Command::Reset));
        if let Some(slot) = answer_at.and_then(|i| self.tx.iter_mut().nth(i)) {
            // "restart the sequence counters": the Reset's Ack is device
            // frame 0, whatever was queued before it.
            *slot = if is_reset {
                Outgoing::RestartAck(seq)
            } else {
                answer
            };
        }
        self.last = Some(LastAnswer {
            seq,
            answer,
            with_hello,
        });
    }

    fn command(&mut self, c: Command, prepared: Option<Prepared>) -> Result<(), NackReason> {
        match c {
            Command::Ping { .. } => Ok(()),
            Command::GetInfo => Ok(()),
            Command::SetMode(req) => {
                self.mode_request = req;
                self.update_mode();
                Ok(())
            }
            Command::MoveTo { slot } => self.start_move(slot),
            Command::Stop => {
                if let Some(m) = self.mv.as_mut() {
                    m.stopping = true;
                }
                Ok(())
            }
            Command::EmergencyStop => {
                self.enter_fault(FaultKind::EmergencyStop);
                Ok(())
            }
            Command::SelectController(cfg) => {
                if self.is_moving() || self.state == SledgeState::Homing {
                    return Err(NackReason::Moving);
                }
                // Built outside the device lock by `PendingSelect::prepare`
                // on the MCU, here otherwise.
                let c = match prepared {
                    Some(Prepared(p)) => p,
                    None => Controller::new(cfg).map_err(|_| NackReason::GainsOutOfRange),
                }?;
                self.controller = c;
                self.config.controller = cfg;
                self.fast_end = profile::FAST.end;
                self.stop_rule_set = false;
                Ok(())
            }
            Command::SetStopRule(rule) => {
                if self.is_moving() || self.state == SledgeState::Homing {
                    return Err(NackReason::Moving);
                }
                if !rule.in_range() {
                    return Err(NackReason::GainsOutOfRange);
                }
                self.fast_end =
                    profile::Approach::from_rule(rule.fast_approach_mm_s, rule.fast_decel_mm_s2);
                self.stop_rule_set = true;
                Ok(())
            }
            Command::SetTelemetryRate { rate_hz } => {
                let div =
                    telemetry_divider_ok(rate_hz).ok_or(NackReason::InvalidRate { rate_hz })?;
                self.telemetry_divider = div;
                self.telemetry_phase = 0;
                self.config.telemetry_rate_hz = rate_hz;
                Ok(())
            }
            Command::SetWatchdog { timeout_ms } => {
                self.config.watchdog_ms = timeout_ms;
                self.watchdog_ticks = watchdog_ticks(timeout_ms);
                Ok(())
            }
            Command::Clamp => self.clamp(),
            Command::Release => {
                if self.clamps {
                    self.clamps = false;
                    if self.state == SledgeState::Clamped {
                        self.state = if self.slot_held != 0 {
                            SledgeState::Arrived
                        } else {
                            SledgeState::Idle
                        };
                    }
                    self.event(EventKind::ClampReleased);
                }
                Ok(())
            }
            Command::Reset => {
                self.reset();
                Ok(())
            }
            Command::CaptureBurst { voltage_mv } => self.capture_burst(voltage_mv),
            Command::Coast => {
                if let Some(kind) = self.fault {
                    return Err(NackReason::Faulted { kind });
                }
                if self.state == SledgeState::Homing {
                    return Err(NackReason::NotHomed);
                }
                if let Some(m) = self.mv.as_mut() {
                    m.coasting = true;
                }
                Ok(())
            }
        }
    }

    fn capture_burst(&mut self, voltage_mv: i16) -> Result<(), NackReason> {
        if !self.config.burst_capture {
            return Err(NackReason::NotSupported);
        }
        if let Some(kind) = self.fault {
            return Err(NackReason::Faulted { kind });
        }
        match self.state {
            SledgeState::Homing => return Err(NackReason::NotHomed),
            SledgeState::Clamped => return Err(NackReason::Clamped),
            SledgeState::Idle | SledgeState::Arrived if !self.burst_pending() => {}
            // Moving, or an earlier burst not yet sent.
            _ => return Err(NackReason::Moving),
        }
        // From rest: a sledge still coasting after a move would add its
        // EMF to the rise (the firmware's own "stopped": 20 mm/s).
        if self.speed_q4.unsigned_abs() > COAST_STOPPED_Q4 as u16 {
            return Err(NackReason::Moving);
        }
        if !BURST_VOLTAGE_MV.contains(&voltage_mv.unsigned_abs()) {
            return Err(NackReason::GainsOutOfRange);
        }
        self.burst = BurstState {
            phase: BurstPhase::Requested,
            voltage_mv,
            tick: 0,
        };
        Ok(())
    }

    /// What homing learned (or the host set), for a move in `direction`:
    /// its braking and stop rules, gravity's voltage to start from (the
    /// integral part of the law then need not build it up), to coast and
    /// to hold with. Apart from `handle` (never inlined): its frame would
    /// otherwise sit under every command's deepest call.
    #[inline(never)]
    fn prepare_for_load(&mut self, direction: i8) {
        let a = self.load().along(direction);
        let (push, coast) = (a.resistance_mn, a.coast_resistance_mn);
        // Downhill the coast is long (only the friction stops it, and the
        // mass is the model's): approach slower, so it is short whatever
        // the mass. A host's stop rule is kept as set.
        self.move_fast_end = if a.coast_mv != 0 && !self.stop_rule_set {
            profile::Approach::from_rule(profile::DOWNHILL_APPROACH_MM_S, 0)
        } else {
            self.fast_end
        };
        self.braking[0] = Braking::for_load(&profile::SLOW, &profile::SLOW.end, push, coast, false);
        self.braking[1] = Braking::for_load(
            &profile::FAST,
            &self.move_fast_end,
            push,
            coast,
            self.stop_rule_set,
        );
        self.hold_mv = a.hold_mv;
        self.coast_mv = a.coast_mv;
    }

    fn start_move(&mut self, slot: u8) -> Result<(), NackReason> {
        if slot == 0 || slot > model::SLOT_COUNT {
            return Err(NackReason::SlotOutOfRange { slot });
        }
        if let Some(kind) = self.fault {
            return Err(NackReason::Faulted { kind });
        }
        match self.state {
            SledgeState::Homing => return Err(NackReason::NotHomed),
            SledgeState::Clamped => return Err(NackReason::Clamped),
            SledgeState::Accelerating
            | SledgeState::Cruising
            | SledgeState::Decelerating
            | SledgeState::Approaching => return Err(NackReason::Moving),
            _ if self.burst_pending() => return Err(NackReason::Moving),
            _ => {}
        }
        let target = self.slot_counts[slot as usize - 1];
        let direction = if target >= self.position_counts {
            1
        } else {
            -1
        };
        self.prepare_for_load(direction);
        let m = Move {
            from_slot: self.slot_held,
            to_slot: slot,
            target_counts: target,
            direction,
            mode: self.mode,
            start_tick: self.tick,
            stopping: false,
            coasting: false,
        };
        self.mv = Some(m);
        self.profile = Profile::new();
        self.controller.reset_to(self.hold_mv);
        self.stall_ticks = 0;
        self.state = SledgeState::Accelerating;
        self.slot_held = 0;
        self.event(EventKind::MoveStarted {
            from_slot: m.from_slot,
            to_slot: m.to_slot,
            mode: m.mode,
        });
        Ok(())
    }

    fn clamp(&mut self) -> Result<(), NackReason> {
        if let Some(kind) = self.fault {
            return Err(NackReason::Faulted { kind });
        }
        if self.is_moving() || self.state == SledgeState::Homing || self.burst_pending() {
            return Err(NackReason::Moving);
        }
        if self.clamps {
            return Ok(());
        }
        let speed = self.speed_q4;
        if speed.unsigned_abs() >= CLAMP_SPEED_LIMIT_Q4 as u16 {
            let speed_um_s = speed_q4_to_um_s(speed);
            self.event(EventKind::ClampRefused { speed_um_s });
            return Err(NackReason::SpeedTooHigh { speed_um_s });
        }
        self.clamps = true;
        self.state = SledgeState::Clamped;
        let speed_um_s = speed_q4_to_um_s(speed);
        self.event(EventKind::ClampEngaged { speed_um_s });
        Ok(())
    }

    fn reset(&mut self) {
        if self.fault.take().is_some() {
            self.event(EventKind::FaultCleared);
        }
        self.mv = None;
        self.burst = BurstState::OFF;
        self.clamps = false;
        self.homed = false;
        self.slot_held = 0;
        self.state = SledgeState::Homing;
        self.stall_ticks = 0;
        self.still_ticks = 0;
        self.over_current_ticks = 0;
        self.homing_moved_counts = 0;
        self.homing_push = false;
        self.homing_phase = HomingPhase::Seek;
        self.probe_ticks = 0;
        self.hold_mv = 0;
        self.coast_mv = 0;
        self.homing_controller.reset();
        self.controller.reset();
    }

    fn sim_command(&mut self, s: SimCommand) -> Result<(), NackReason> {
        if self.identity.device_kind == DeviceKind::Board {
            return Err(NackReason::NotSupported);
        }
        let valid = match s {
            SimCommand::SetLayoutAngle { angle_mdeg } => angle_mdeg.unsigned_abs() <= 90_000,
            SimCommand::InjectFault(SimFault::FrictionPatch { from_um, to_um, .. }) => {
                from_um < to_um
            }
            _ => true,
        };
        if !valid {
            return Err(NackReason::GainsOutOfRange);
        }
        self.sim.push_back(s).map_err(|_| NackReason::NotSupported)
    }
}

/// A received `SelectController` whose controller is still to be built
/// (see [`Device::receive_until_select`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PendingSelect {
    seq: u16,
    cfg: ControllerConfig,
}

/// A `SelectController` with its controller built, or its configuration
/// back when the gains were refused (the controller holds it otherwise: one
/// copy, not two, on the MCU's deepest stack path).
#[derive(Debug, Clone)]
pub struct PreparedSelect {
    seq: u16,
    controller: Result<Controller, ControllerConfig>,
}

impl PendingSelect {
    /// Builds the controller: the expensive part, no device needed. Inlined
    /// into its caller (the firmware's out-of-line `select`), so the
    /// controller is built straight into the result (a call of its own kept
    /// a second copy on the MCU's stack, on its deepest path).
    #[inline]
    pub fn prepare(self) -> PreparedSelect {
        PreparedSelect {
            seq: self.seq,
            controller: Controller::new(self.cfg).map_err(|_| self.cfg),
        }
    }
}

/// The controller built outside, passed down to the command.
struct Prepared(Result<Controller, NackReason>);
