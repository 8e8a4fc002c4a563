//! The safety rules: faults the board reports, the ones the tick detects
//! (over-current, stall, watchdog, out of track), and the glass, which
//! forces slow mode whatever the host asked.

use sledge_protocol::{FaultKind, Mode, ModeRequest, SledgeState};

use super::outbox::Raised;
use super::{Device, OVER_CURRENT_MA, OVER_CURRENT_TICKS, STALL_TICKS, TRACK_MARGIN_COUNTS};
use crate::burst::BurstState;
use crate::io::SensorInputs;

impl Device {
    // ----- faults the board detects -----

    /// A fault the board detected outside the core's inputs. What it means:
    ///
    /// * `FaultKind::Encoder` (impossible quadrature transition: counts were
    ///   lost, position and speed are no longer trustworthy): the motor
    ///   stops at once, `Fault(Encoder)` (brake, move dropped). Reported
    ///   every time, but a device already in `Fault` stays in its first
    ///   fault. `Reset` clears it and re-homes, which re-references the
    ///   position.
    /// * `FaultKind::ClockFallback` (XT2 failed, MCLK/SMCLK on the DCO): the
    ///   control period and the 1 µs capture timer run off by the DCO's
    ///   error (tens of %), so speeds, the clamp-speed check and travel
    ///   times are wrong by as much. The device stops moving:
    ///   `Fault(ClockFallback)`, once, also over an earlier fault (the condition is sticky until
    ///   reboot, [`Device::clock_fallback`] stays `true`). A `Reset` clears
    ///   the fault and the device then runs on at degraded timing: the host
    ///   decided so knowingly.
    /// * any other kind: taken as a fault of that kind (motor off), unless
    ///   already in `Fault`.
    pub fn board_fault(&mut self, kind: FaultKind) {
        if kind == FaultKind::ClockFallback {
            if self.clock_fallback {
                return;
            }
            self.clock_fallback = true;
            // Reported even over an earlier fault, so the host learns it.
            self.enter_fault(kind);
        } else if self.state != SledgeState::Fault {
            self.enter_fault(kind);
        }
    }

    pub(super) fn track_glass(&mut self, open: bool) {
        match self.glass_open {
            Some(prev) if prev == open => {}
            Some(_) => {
                self.glass_open = Some(open);
                self.raise(if open {
                    Raised::GlassOpened
                } else {
                    Raised::GlassClosed
                });
                self.update_mode();
            }
            None => {
                self.glass_open = Some(open);
                self.update_mode();
            }
        }
        // Glass unchanged: the mode is too (requests update it themselves).
    }

    /// Effective mode from request and glass; emits `ModeChanged`.
    pub(super) fn update_mode(&mut self) {
        let glass_open = self.glass_open.unwrap_or(false);
        let mode = if glass_open {
            Mode::Slow
        } else {
            match self.mode_request {
                ModeRequest::Slow => Mode::Slow,
                ModeRequest::Fast | ModeRequest::Auto => Mode::Fast,
            }
        };
        if mode != self.mode {
            self.mode = mode;
            self.raise(Raised::ModeChanged(mode));
            if mode == Mode::Slow {
                if let Some(m) = self.mv.as_mut() {
                    m.mode = Mode::Slow;
                }
            }
        }
    }

    pub(super) fn check_safety(&mut self, inputs: &SensorInputs) {
        if self.state == SledgeState::Fault {
            return;
        }
        if inputs.current_ma.unsigned_abs() > OVER_CURRENT_MA as u16 {
            self.over_current_ticks = self.over_current_ticks.saturating_add(1);
            if self.over_current_ticks >= OVER_CURRENT_TICKS {
                self.enter_fault(FaultKind::OverCurrent);
                return;
            }
        } else {
            self.over_current_ticks = 0;
        }
        if self.stall_ticks >= STALL_TICKS {
            self.enter_fault(FaultKind::Stall);
            return;
        }
        if self.is_moving() && self.watchdog_ticks != 0 && self.silent_ticks > self.watchdog_ticks {
            self.enter_fault(FaultKind::Watchdog);
            return;
        }
        if self.homed {
            let last = self.slot_counts[self.slot_counts.len() - 1];
            let p = self.position_counts;
            if p < -TRACK_MARGIN_COUNTS || p > last + TRACK_MARGIN_COUNTS {
                self.enter_fault(FaultKind::OutOfTrack);
            }
        }
    }

    pub(super) fn enter_fault(&mut self, kind: FaultKind) {
        self.state = SledgeState::Fault;
        self.fault = Some(kind);
        self.mv = None;
        self.burst = BurstState::OFF;
        self.reference_q4 = 0;
        self.stall_ticks = 0;
        if kind == FaultKind::EmergencyStop {
            self.clamps = false;
        }
        self.raise(Raised::Fault(kind));
    }
}
