//! Drivers for the sledge board. Pin map (also the wiring table in the
//! README):
//!
//! | pin  | function | connects to |
//! |------|----------|-------------|
//! | P1.2 | TA1 capture (CCI1A) | encoder channel A |
//! | P1.3 | TA2 capture (CCI2A) | encoder channel B |
//! | P1.0 | GPIO out | heartbeat LED (toggles at 1 Hz while the tick runs) |
//! | P4.1 | TB1 out | ADC sample strobe (test point; mid PWM on-time) |
//! | P4.2 | TB2 out | H-bridge PWM input (LMD18200 pin 5) |
//! | P4.3 | GPIO out | H-bridge DIRECTION (LMD18200 pin 3), high = towards slot 6 |
//! | P4.4 | GPIO out | H-bridge BRAKE (LMD18200 pin 4) |
//! | P6.0 | A0 | current sense (LMD18200 pin 8, 2.2 kΩ to ground) |
//! | P3.4 | UTXD0 | host RX (3.3 V UART) |
//! | P3.5 | URXD0 | host TX |
//! | P2.0 | GPIO in | glass touch sensor, high = cover open |
//! | P2.1 | GPIO out | clamp solenoid driver, high = engaged |

//!
//! One module per peripheral (SLAU049's chapters); [`sample`] gathers the
//! core's inputs from several of them.

mod adc;
mod clock;
mod gpio;
mod share;
mod timer_a;
mod timer_b;
mod uart;
mod watchdog;

use sledge_core::io::SensorInputs;

pub use adc::{burst_arm, burst_release, init_adc, AdcBurst};
pub use clock::{init_clock, on_nmi, CLOCK_FALLBACK, SMCLK_HZ};
pub use gpio::{glass_open, init_pins, toggle_led};
pub use share::{IrqCell, IrqRefCell, MainContext, NmiFlag, TickShared};
pub use timer_a::{
    advance_tick, encoder_skips, init_timer_a, on_timer_a1, tick_interrupt, TICK_COUNTS, TIMER_A_HZ,
};
pub use timer_b::{apply, init_pwm, safe_state};
pub use uart::{
    init_uart, on_usart0_rx, on_usart0_tx, uart_read, uart_tx_free, uart_write, Ring, Rx, RX_RING,
    TX_RING, TX_WAKE_FREE, UART_RX, UART_TX,
};
pub use watchdog::{watchdog_kick, watchdog_start};

/// Samples everything the core needs at the start of a control period,
/// as of the tick's nominal instant. Call with interrupts masked, after
/// [`advance_tick`] (the tick ISR's prologue).
pub fn sample() -> SensorInputs {
    let (encoder_count, edge_interval_us, since_edge_us) = timer_a::sample_encoder();
    SensorInputs {
        encoder_count,
        edge_interval_us,
        since_edge_us,
        current_ma: adc::current_ma(),
        glass_open: glass_open(),
    }
}
