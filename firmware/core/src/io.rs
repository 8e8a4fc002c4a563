//! The boundary between the control core and a board (real or simulated).
//! Both sides of the boundary are sampled / applied once per control period.

/// Control period: 4 ms (250 Hz), the paper's Ts.
pub const CONTROL_PERIOD_US: u32 = 4_000;

/// From the sample at the start of a period to the new outputs on the
/// H-bridge, µs, as the MSP430 image does it: the tick interrupt's board
/// share (≤ 404 cycles) and `Device::tick` (mean 1,731 cycles with the PI,
/// 2,114 the PID, 2,248 state feedback: `cargo xtask firmware cycles`) are
/// 265-330 µs at 8 MHz, and Timer_B's compare latches load the new duty at
/// the next 50 µs PWM boundary. 300 µs is what fits the emulated image's
/// runs: `sweep --board --compare` of the shipped sweep put the host
/// core's speed oscillation 0.62 points below the image's at 200 µs (the
/// old value) and 0.09 at 300 µs. The virtual device holds the old outputs
/// this long; the designs' sampled model assumes it.
pub const OUTPUT_DELAY_US: u32 = 300;

/// Timer_B PWM period in SMCLK counts: 8 MHz / 400 = 20 kHz, above hearing.
pub const PWM_PERIOD_COUNTS: i16 = 400;

/// What the board samples at the start of each control period.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SensorInputs {
    /// Cumulative quadrature count since boot, positive towards slot 6
    /// (wrapping; the core works on differences).
    pub encoder_count: i32,
    /// Time between the two most recent encoder edges, µs, saturating at
    /// `u16::MAX` (the 1 MHz capture timer is 16 bits wide).
    pub edge_interval_us: u16,
    /// Time from the most recent edge to this sample, µs, saturating.
    pub since_edge_us: u16,
    /// Armature current from the shunt, mA (signed by direction).
    pub current_ma: i16,
    /// Glass touch sensor: true when the cover is open.
    pub glass_open: bool,
}

/// What the board applies right after the control step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ActuatorOutputs {
    /// H-bridge PWM compare value, ±`PWM_PERIOD_COUNTS`; the sign is the
    /// direction (positive drives towards slot 6).
    pub pwm_counts: i16,
    /// Short the motor terminals (both low-side switches on).
    pub brake: bool,
    /// Clamp solenoids energised.
    pub clamps_engaged: bool,
}
