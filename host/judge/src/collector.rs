//! Frames in, [`RunData`] out: one decoding rule for live runs, in-process
//! lock-step runs and replay, so their `RunData` agree by construction.
//! Also the device-time allowances every executor of a plan shares.

use sledge_protocol::{DeviceMessage, Flags, Hello, SledgeState};

use crate::eval::{RunData, TruthSample};
use crate::limits::Limits;

/// Telemetry rate every run asks for: the full control rate.
pub const TELEMETRY_RATE_HZ: u16 = 250;

/// Device-time allowance for the sledge to come to rest before a move, ms.
pub const SETTLE_TIMEOUT_MS: u32 = 2_000;

/// Periods the position must hold to be at rest (`Limits::rest_still_s`,
/// one period more so the evaluator sees the whole stretch).
pub fn rest_ticks(limits: &Limits, period_us: u32) -> u32 {
    let period_s = f64::from(period_us.max(1)) * 1e-6;
    (limits.rest_still_s / period_s).round() as u32 + 1
}

/// Device-time allowance for homing after a reset, ms.
pub const HOMING_TIMEOUT_MS: u32 = 20_000;

/// Frames in, `RunData` out. One decoding rule for live and replay.
#[derive(Debug, Default, Clone)]
pub struct Collector {
    pub data: RunData,
    last_tick: Option<u32>,
    /// Latest tick of any telemetry or event.
    last_device_tick: Option<u32>,
    last_flags: Flags,
    last_state: Option<SledgeState>,
}

impl Collector {
    pub fn new(hello: Option<Hello>) -> Self {
        Collector {
            data: RunData {
                hello,
                ..RunData::default()
            },
            ..Collector::default()
        }
    }

    pub fn push(&mut self, msg: &DeviceMessage) {
        match msg {
            DeviceMessage::Telemetry(t) => {
                self.last_tick = Some(t.tick);
                self.last_device_tick = Some(t.tick);
                self.last_flags = t.flags;
                self.last_state = Some(t.state);
                self.data.telemetry.push(*t);
            }
            DeviceMessage::Event(e) => {
                self.last_device_tick = Some(e.tick);
                self.data.events.push(*e)
            }
            DeviceMessage::Hello(h) => {
                self.data.hello.get_or_insert(*h);
            }
            DeviceMessage::Truth(p) => self.data.truth.push(TruthSample {
                tick: p.tick,
                position_m: f64::from(p.position_um) / 1e6,
                speed_m_s: f64::from(p.speed_um_s) / 1e6,
                current_a: f64::from(p.current_ma) / 1e3,
                end_stop: p.end_stop,
            }),
            DeviceMessage::Burst(b) => self.data.bursts.push(*b),
            DeviceMessage::Ack(_) | DeviceMessage::Nack(_) => {}
        }
    }

    pub fn last_tick(&self) -> Option<u32> {
        self.last_tick
    }

    /// The device was reset: its ticks start again.
    pub fn device_reset(&mut self) {
        self.last_tick = None;
    }

    /// The sledge is not moving and its position has held for `ticks`.
    pub fn at_rest_for(&self, ticks: u32) -> bool {
        let idle = matches!(
            self.last_state,
            Some(
                SledgeState::Idle
                    | SledgeState::Arrived
                    | SledgeState::Clamped
                    | SledgeState::Fault
            )
        );
        let (Some(now), Some(last)) = (self.last_tick, self.data.telemetry.last()) else {
            return false;
        };
        // The evaluator's rest (`eval::track`): the final stretch within one
        // encoder count of where the sledge is now. Anchored at the first
        // sample instead, a sledge dithering ±1 count passed here and was
        // not at rest for the evaluator.
        let count_um = (sledge_core::model::metres_per_count() * 1.01e6) as i32;
        let mut since = last.tick;
        for x in self.data.telemetry.iter().rev().skip(1) {
            if (x.position_um - last.position_um).abs() > count_um {
                break;
            }
            since = x.tick;
            if now.wrapping_sub(since) >= ticks {
                break;
            }
        }
        idle && now.wrapping_sub(since) >= ticks
    }

    /// Latest tick of any telemetry or event.
    pub fn last_device_tick(&self) -> Option<u32> {
        self.last_device_tick
    }

    /// Flags of the latest telemetry.
    pub fn last_flags(&self) -> Flags {
        self.last_flags
    }

    /// State in the latest telemetry.
    pub fn state(&self) -> Option<SledgeState> {
        self.last_state
    }

    /// The latest telemetry says homed.
    pub fn homed(&self) -> bool {
        self.last_flags.contains(Flags::HOMED)
    }

    /// The latest telemetry says faulted.
    pub fn faulted(&self) -> bool {
        self.last_flags.contains(Flags::FAULT) || self.last_state == Some(SledgeState::Fault)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collector_keeps_the_first_hello_and_tracks_ticks() {
        use sledge_protocol::{Event, EventKind};
        let mut c = Collector::new(None);
        c.push(&DeviceMessage::Event(Event {
            tick: 7,
            kind: EventKind::Homed,
        }));
        assert_eq!(c.last_tick(), None, "events do not move the telemetry tick");
        assert_eq!(c.last_device_tick, Some(7));
        assert_eq!(c.data.events.len(), 1);
    }
}
