//! Timer_A3: the 250 Hz tick (CCR0) and the encoder's edge captures
//! (CCR1/CCR2).

use super::clock::SMCLK_HZ;
use super::IrqRefCell;
use crate::reg::*;

/// Timer_A counts at SMCLK / 8 = 1 MHz: one count per µs.
pub const TIMER_A_HZ: u32 = SMCLK_HZ / 8;
/// Timer_A counts per 4 ms control period.
pub const TICK_COUNTS: u16 = (TIMER_A_HZ / 250) as u16;

/// Encoder bookkeeping updated by the capture ISR.
///
/// The core's M/T estimator takes the sample instants to be exactly one
/// control period apart, so the sample is taken at the tick's nominal
/// instant (its compare value), not when the ISR gets to read TAR: the
/// main loop masks the tick for up to ~30 µs, and that jitter, taken as
/// part of the window, was a speed error of up to ~6 mm/s at 0.8 m/s. Edges
/// captured after the nominal instant while the tick waits belong to the
/// next period; they are kept in `late_*` and folded in after the sample.
struct Encoder {
    count: i32,
    /// Last levels, (A << 1) | B.
    levels: u8,
    /// Last count direction, ±1, used to bridge a skipped state.
    last_step: i8,
    last_capture: u16,
    interval_us: u16,
    /// Ticks since the last edge, saturating: the 16-bit capture difference
    /// is unambiguous while fewer than 16 periods (64 ms) have passed.
    age_ticks: u8,
    /// Both channels changed between two reads (a state was skipped).
    skipped: u16,
    /// Count change, last capture and interval of the edges after the
    /// pending tick's nominal instant (`late_delta == 0`: none).
    late_delta: i16,
    late_capture: u16,
    late_interval_us: u16,
}

impl Encoder {
    /// The late edges become this period's (after the sample, or when an
    /// edge comes with no tick pending).
    fn fold_late(&mut self) {
        if self.late_delta != 0 {
            self.count = self.count.wrapping_add(i32::from(self.late_delta));
            self.last_capture = self.late_capture;
            self.interval_us = self.late_interval_us;
            self.age_ticks = 0;
            self.late_delta = 0;
        }
    }
}

static ENCODER: IrqRefCell<Encoder> = IrqRefCell::new(Encoder {
    count: 0,
    levels: 0,
    last_step: 1,
    last_capture: 0,
    interval_us: u16::MAX,
    age_ticks: u8::MAX,
    skipped: 0,
    late_delta: 0,
    late_capture: 0,
    late_interval_us: u16::MAX,
});

/// Count change for (old levels << 2) | new levels; `SKIP` when both
/// channels changed. Forward order of (A, B): 00 → 01 → 11 → 10.
const SKIP: i8 = 2;
const QUADRATURE: [i8; 16] = [
    0, 1, -1, SKIP, // from 00
    -1, 0, SKIP, 1, // from 01
    1, SKIP, 0, -1, // from 10
    SKIP, -1, 1, 0, // from 11
];

fn encoder_levels() -> u8 {
    let a = (TACCTL1.read() & CCI != 0) as u8;
    let b = (TACCTL2.read() & CCI != 0) as u8;
    (a << 1) | b
}

/// Timer_A continuous at 1 MHz: CCR0 compare-and-advance is the 250 Hz
/// tick, CCR1/CCR2 capture both edges of encoder A/B.
pub fn init_timer_a() {
    let levels = encoder_levels();
    ENCODER.with(|e| e.levels = levels);
    TACTL.write(TSSEL_SMCLK | ID_DIV8 | TCLR);
    TACCR0.write(TICK_COUNTS);
    TACCTL0.write(CCIE);
    TACCTL1.write(CM_BOTH | SCS | CAP | CCIE);
    TACCTL2.write(CM_BOTH | SCS | CAP | CCIE);
    TACTL.write(TSSEL_SMCLK | ID_DIV8 | MC_CONTINUOUS);
}

/// Schedules the next tick 4 ms after the last one (no drift).
#[inline(always)]
pub fn advance_tick() {
    TACCR0.write(TACCR0.read().wrapping_add(TICK_COUNTS));
}

/// Masks or unmasks the tick interrupt (CCR0) alone: the main loop uses it
/// to exclude the tick ISR while the encoder and UART stay live.
#[inline(always)]
pub fn tick_interrupt(enabled: bool) {
    // One bis/bic instruction on TACCTL0, so a CCIFG the timer sets
    // meanwhile is not written back as 0 (the tick would be lost).
    if enabled {
        TACCTL0.set(CCIE);
    } else {
        TACCTL0.clear(CCIE);
    }
}

/// Whether the tick is pending (its compare matched, its ISR has not run)
/// and `capture_us` is after its nominal instant: the edge is next period's.
fn after_pending_tick(capture_us: u16) -> bool {
    // CCR0 still holds the nominal instant: the tick ISR advances it first
    // thing.
    TACCTL0.read() & CCIFG != 0 && (capture_us.wrapping_sub(TACCR0.read()) as i16) > 0
}

/// One encoder edge captured at `capture_us` (Timer_A time).
fn on_edge(capture_us: u16) {
    let levels = encoder_levels();
    let late = after_pending_tick(capture_us);
    ENCODER.with(|e| {
        let step = QUADRATURE[((e.levels << 2) | levels) as usize & 0x0F];
        e.levels = levels;
        let delta = match step {
            0 => return,
            SKIP => {
                e.skipped = e.skipped.wrapping_add(1);
                2 * e.last_step
            }
            s => {
                e.last_step = s;
                s
            }
        };
        if late {
            let prev = if e.late_delta != 0 {
                e.late_capture
            } else {
                e.last_capture
            };
            e.late_interval_us = if e.late_delta != 0 || e.age_ticks < 16 {
                capture_us.wrapping_sub(prev)
            } else {
                u16::MAX
            };
            e.late_capture = capture_us;
            // Cannot wrap: the tick is at most a few edges late.
            e.late_delta = e.late_delta.saturating_add(i16::from(delta));
            return;
        }
        e.fold_late();
        e.count = e.count.wrapping_add(delta as i32);
        e.interval_us = if e.age_ticks < 16 {
            capture_us.wrapping_sub(e.last_capture)
        } else {
            u16::MAX
        };
        e.last_capture = capture_us;
        e.age_ticks = 0;
    });
}

/// TIMERA1 body: encoder A/B capture (and TAIFG, unused). Reading TAIV
/// clears the flag.
pub fn on_timer_a1() {
    // Reading TAIV acknowledges one source.
    match TAIV.read() {
        TAIV_CCR1 => on_edge(TACCR1.read()),
        TAIV_CCR2 => on_edge(TACCR2.read()),
        _ => {}
    }
}

/// The encoder's (count, last edge interval µs, µs since the last edge)
/// as of the tick's nominal instant (see [`Encoder`]). Interrupts masked,
/// after [`advance_tick`].
#[inline(always)]
pub(super) fn sample_encoder() -> (i32, u16, u16) {
    // CCR0 was advanced by one period already.
    let now_us = TACCR0.read().wrapping_sub(TICK_COUNTS);
    ENCODER.with(|e| {
        let since = if e.age_ticks < 16 {
            now_us.wrapping_sub(e.last_capture)
        } else {
            u16::MAX
        };
        e.age_ticks = e.age_ticks.saturating_add(1);
        let sampled = (e.count, e.interval_us, since);
        e.fold_late();
        sampled
    })
}

/// Encoder states skipped so far (diagnostics).
pub fn encoder_skips() -> u16 {
    ENCODER.with(|e| e.skipped)
}
