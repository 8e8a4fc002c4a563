//! The current burst (`Command::CaptureBurst`): from rest, one control
//! period at a fixed armature voltage while the board samples the current
//! at its ADC/PWM rate, then the samples in `Burst` frames. The current's
//! rise after the step is the electrical time constant L_a/R_a (0.87 ms on
//! the paper's motor: four times shorter than the control period, so the
//! 250 Hz telemetry cannot show it).
//!
//! The core holds no samples (RAM): the board keeps them where it took
//! them (the MSP430's ADC12 conversion memories; the virtual device's
//! plant samples on the host) and hands them over through
//! [`BurstSource`] while the frames are encoded. The core's share is 8 B
//! of state.

use sledge_protocol::{BURST_CHUNK, BURST_SAMPLES};

/// Where a board keeps the samples of the last burst.
pub trait BurstSource {
    /// `(first_sample_ns, interval_ns)`: sample `k` was taken
    /// `first_sample_ns + k·interval_ns` after the step reached the motor;
    /// `None` when this board took no burst (then the core drops it).
    fn timing(&self) -> Option<(i32, u32)>;
    /// Sample `index` (`0..BURST_SAMPLES`), mA, signed by the drive direction.
    fn current_ma(&self, index: u8) -> i16;
}

/// A board without a burst capture (`DeviceConfig::burst_capture` false):
/// the core refuses the command, so this is never asked for samples.
pub struct NoBurst;

impl BurstSource for NoBurst {
    fn timing(&self) -> Option<(i32, u32)> {
        None
    }
    fn current_ma(&self, _index: u8) -> i16 {
        0
    }
}

/// Where a burst is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Phase {
    Off,
    /// Accepted; the next tick applies the step.
    Requested,
    /// The outputs of this tick are the step: the board samples after it.
    Stepping,
    /// Sampled; the chunk starting at this sample index goes out next.
    Sending(u8),
}

/// The core's burst state (8 B).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct BurstState {
    pub phase: Phase,
    pub voltage_mv: i16,
    /// The tick whose outputs applied the step.
    pub tick: u32,
}

impl BurstState {
    pub const OFF: BurstState = BurstState {
        phase: Phase::Off,
        voltage_mv: 0,
        tick: 0,
    };

    /// The chunk after `index`, or `Off` after the last one.
    pub fn after(index: u8) -> Phase {
        let next = index + BURST_CHUNK;
        if next >= BURST_SAMPLES {
            Phase::Off
        } else {
            Phase::Sending(next)
        }
    }
}
