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

use core::cell::UnsafeCell;
use core::mem::MaybeUninit;

use sledge_core::io::{ActuatorOutputs, SensorInputs, PWM_PERIOD_COUNTS};

use crate::reg::*;
use crate::rt;

/// SMCLK (and MCLK) from the 8 MHz XT2 crystal.
pub const SMCLK_HZ: u32 = 8_000_000;
/// Timer_A counts at SMCLK / 8 = 1 MHz: one count per µs.
pub const TIMER_A_HZ: u32 = SMCLK_HZ / 8;
/// Timer_A counts per 4 ms control period.
pub const TICK_COUNTS: u16 = (TIMER_A_HZ / 250) as u16;

const P1_LED: u8 = 1 << 0;
const P1_ENC_A: u8 = 1 << 2;
const P1_ENC_B: u8 = 1 << 3;
const P4_STROBE: u8 = 1 << 1;
const P4_PWM: u8 = 1 << 2;
const P4_DIR: u8 = 1 << 3;
const P4_BRAKE: u8 = 1 << 4;
const P2_GLASS: u8 = 1 << 0;
const P2_CLAMPS: u8 = 1 << 1;
const P3_UTXD0: u8 = 1 << 4;
const P3_URXD0: u8 = 1 << 5;

/// State shared between ISRs and the main loop, touched only with
/// interrupts masked (inside an ISR, or under [`rt::interrupt_disable`]).
pub struct IrqCell<T>(UnsafeCell<T>);

// SAFETY: single core; every access goes through `with`, which masks
// interrupts, so no two contexts hold the reference at once.
unsafe impl<T> Sync for IrqCell<T> {}

impl<T> IrqCell<T> {
    pub const fn new(value: T) -> Self {
        Self(UnsafeCell::new(value))
    }

    /// Runs `f` with interrupts masked (they stay masked inside an ISR).
    #[inline(always)]
    pub fn with<R>(&self, f: impl FnOnce(&mut T) -> R) -> R {
        let sr = rt::interrupt_disable();
        // SAFETY: interrupts are masked, so this is the only live reference.
        let r = f(unsafe { &mut *self.0.get() });
        if sr & 0x0008 != 0 {
            // SAFETY: restores the caller's GIE state.
            unsafe { rt::interrupt_enable() };
        }
        r
    }
}

// ---------------------------------------------------------------- clocks

/// Whether the clock fell back to the DCO (XT2 did not start, or failed
/// later: see the NMI handler).
pub static CLOCK_FALLBACK: IrqCell<bool> = IrqCell::new(false);

/// Start XT2 and run MCLK and SMCLK from it. If the oscillator-fault flag
/// does not stay clear within ~50 ms, stay on the DCO at its fastest setting
/// (timing degraded, roughly 4-5 MHz) and return `false`.
pub fn init_clock() -> bool {
    // SAFETY: Basic Clock and SFR registers of this chip.
    unsafe {
        clr8(BCSCTL1, XT2OFF);
        for _ in 0..50u8 {
            clr8(IFG1, OFIFG);
            // ≥ 50 µs with the flag clear (SLAU049 4.2.6); ~1 ms at the
            // ~800 kHz reset DCO.
            delay_loops(256);
            if r8(IFG1) & OFIFG == 0 {
                w8(BCSCTL2, SELM_XT2 | SELS_XT2);
                // A later fault raises the NMI, which falls back then.
                set8(IE1, OFIFG);
                return true;
            }
        }
        fall_back_to_dco();
    }
    CLOCK_FALLBACK.with(|f| *f = true);
    false
}

/// MCLK and SMCLK from the DCO at RSEL = 7, DCO = 7.
///
/// # Safety
/// Changes the clock of every timer.
unsafe fn fall_back_to_dco() {
    w8(BCSCTL2, 0);
    w8(BCSCTL1, XT2OFF | 0x07);
    w8(DCOCTL, 0xE0);
}

fn delay_loops(n: u16) {
    for i in 0..n {
        core::hint::black_box(i);
    }
}

/// NMI body. XT2 failed at run time: MCLK switches to the DCO by itself,
/// SMCLK (the timers) does not, so move it too and record the fallback.
/// (The binaries own the vectors, so test images link no driver state.)
pub fn on_nmi() {
    // SAFETY: SFR / clock registers; we are the only NMI context.
    unsafe {
        if r8(IFG1) & OFIFG != 0 {
            fall_back_to_dco();
            clr8(IFG1, OFIFG);
            CLOCK_FALLBACK.with(|f| *f = true);
        }
    }
}

// -------------------------------------------------------------- watchdog

/// Watchdog from ACLK (32.768 kHz crystal on XIN/XOUT) / 8192 = 250 ms:
/// independent of XT2, so a dead crystal cannot stop it.
pub fn watchdog_start() {
    // WDTSSEL (ACLK) | WDTCNTCL | WDTIS0 (/8192).
    // SAFETY: WDTCTL with the right password.
    unsafe { w16(WDTCTL, WDTPW | WDTCNTCL | 0x0004 | 0x0001) };
}

/// Restart the watchdog interval; the main loop calls this every pass.
#[inline(always)]
pub fn watchdog_kick() {
    // SAFETY: as watchdog_start.
    unsafe { w16(WDTCTL, WDTPW | WDTCNTCL | 0x0004 | 0x0001) };
}

// ------------------------------------------------------------ GPIO, PWM

/// Pins to outputs in the safe state, peripherals routed to their pins.
pub fn init_pins() {
    // SAFETY: port registers of this chip.
    unsafe {
        w8(P1OUT, 0);
        w8(P1DIR, P1_LED);
        w8(P1SEL, P1_ENC_A | P1_ENC_B);
        // BRAKE high with PWM low = all bridge switches off.
        w8(P4OUT, P4_BRAKE);
        w8(P4DIR, P4_STROBE | P4_PWM | P4_DIR | P4_BRAKE);
        w8(P4SEL, P4_STROBE | P4_PWM);
        w8(P2OUT, 0);
        w8(P2DIR, P2_CLAMPS);
        w8(P2SEL, 0);
        w8(P3SEL, P3_UTXD0 | P3_URXD0);
        w8(P3DIR, P3_UTXD0);
        w8(P6SEL, 0x01);
    }
}

/// Motor off (bridge switches open), clamps released. Safe from any
/// context, including the panic handler.
pub fn safe_state() {
    // SAFETY: port and Timer_B registers of this chip.
    unsafe {
        w16(TBCCTL2, OUTMOD_OUT);
        w8(P4OUT, (r8(P4OUT) & !(P4_DIR)) | P4_BRAKE);
        clr8(P2OUT, P2_CLAMPS);
    }
}

/// Timer_B in up mode at SMCLK: period `PWM_PERIOD_COUNTS` = 20 kHz. TB2 is
/// the PWM (reset/set: high from 0 to TBCCR2), TB1 (set/reset) rises at
/// TBCCR1 and triggers the ADC in the middle of the on-time, where the
/// armature current equals its period average.
pub fn init_pwm() {
    // SAFETY: Timer_B registers of this chip.
    unsafe {
        w16(TBCTL, TCLR);
        w16(TBCCR0, (PWM_PERIOD_COUNTS - 1) as u16);
        w16(TBCCR1, 1);
        w16(TBCCTL1, OUTMOD_SET_RESET | CLLD_ZERO);
        w16(TBCCR2, 0);
        w16(TBCCTL2, OUTMOD_OUT);
        w16(TBCTL, TSSEL_SMCLK | MC_UP);
    }
}

/// Direction of the last drive, for the sign of the (unsigned) current.
static DRIVE_FORWARD: IrqCell<bool> = IrqCell::new(true);

/// Applies the core's outputs to the bridge and the clamps. The compare
/// registers are double-buffered (CLLD), so a new duty starts with the next
/// PWM period.
pub fn apply(out: &ActuatorOutputs) {
    let duty = out.pwm_counts.unsigned_abs().min(PWM_PERIOD_COUNTS as u16);
    // SAFETY: port and Timer_B registers of this chip.
    unsafe {
        if out.brake {
            // LMD18200: BRAKE high with PWM high shorts the motor.
            w16(TBCCTL2, OUTMOD_OUT | OUT);
            set8(P4OUT, P4_BRAKE);
        } else {
            if out.pwm_counts > 0 {
                set8(P4OUT, P4_DIR);
            } else if out.pwm_counts < 0 {
                clr8(P4OUT, P4_DIR);
            }
            if duty == 0 {
                w16(TBCCTL2, OUTMOD_OUT);
            } else if duty >= PWM_PERIOD_COUNTS as u16 {
                w16(TBCCTL2, OUTMOD_OUT | OUT);
            } else {
                w16(TBCCR2, duty);
                w16(TBCCTL2, OUTMOD_RESET_SET | CLLD_ZERO);
            }
            clr8(P4OUT, P4_BRAKE);
        }
        w16(TBCCR1, (duty / 2).clamp(1, PWM_PERIOD_COUNTS as u16 - 2));
        if out.clamps_engaged {
            set8(P2OUT, P2_CLAMPS);
        } else {
            clr8(P2OUT, P2_CLAMPS);
        }
    }
    if out.pwm_counts != 0 {
        DRIVE_FORWARD.with(|f| *f = out.pwm_counts > 0);
    }
}

/// Glass touch sensor level.
pub fn glass_open() -> bool {
    // SAFETY: port register.
    unsafe { r8(P2IN) & P2_GLASS != 0 }
}

/// Toggles the heartbeat LED.
pub fn toggle_led() {
    // SAFETY: port register.
    unsafe { w8(P1OUT, r8(P1OUT) ^ P1_LED) };
}

// ------------------------------------------------------------------- ADC

/// Number of conversion memories used as a ring: one conversion per PWM
/// period, so the sum covers the last 16 periods (0.8 ms).
const ADC_SLOTS: u16 = 16;

/// ADC12 in repeat-sequence mode over MEM0..MEM15, all on A0 against the
/// internal 2.5 V reference, one conversion per TB.OUT1 rising edge. No
/// interrupt: the tick reads the 16 memories directly.
pub fn init_adc() {
    // SAFETY: ADC12 registers of this chip.
    unsafe {
        w16(ADC12CTL0, 0);
        for i in 0..ADC_SLOTS {
            let eos = if i == ADC_SLOTS - 1 { MCTL_EOS } else { 0 };
            w8(ADC12MCTL0 + i, MCTL_SREF_VREF | eos);
        }
        w16(ADC12CTL1, SHS_TBOUT1 | SHP | CONSEQ_REPEAT_SEQUENCE);
        w16(ADC12IE, 0);
        w16(ADC12CTL0, SHT0_16 | REF2_5V | REFON | ADC12ON);
        // The reference needs ~17 ms to settle before the first valid sample.
        delay_loops(40_000);
        w16(ADC12CTL0, SHT0_16 | REF2_5V | REFON | ADC12ON | ENC);
    }
}

/// mA per unit of the 16-sample sum, as a Q16 fraction: 2.5 V / 4096 per
/// count over 377 µA/A × 2.2 kΩ = 0.7359 mA per count, / 16 samples
/// = 0.04599 = 3014 / 65536.
const MA_PER_SUM_Q16: u16 = 3014;

/// Armature current, mA, signed by the drive direction (the LMD18200 sense
/// output is unsigned).
fn current_ma() -> i16 {
    let mut sum: u16 = 0;
    for i in 0..ADC_SLOTS {
        // SAFETY: ADC12MEM0..15 are consecutive words; 16 × 4095 < 2^16.
        sum = sum.wrapping_add(unsafe { r16(ADC12MEM0 + 2 * i) } & 0x0FFF);
    }
    let ma = mul_u16_hi(sum, MA_PER_SUM_Q16) as i16;
    if DRIVE_FORWARD.with(|f| *f) {
        ma
    } else {
        -ma
    }
}

/// High word of a 16 × 16 → 32 unsigned product on the hardware multiplier
/// (LLVM would call the 32 × 32 helper).
#[inline(always)]
pub fn mul_u16_hi(a: u16, b: u16) -> u16 {
    let sr = rt::interrupt_disable();
    // SAFETY: multiplier registers; interrupts masked so no ISR interleaves.
    let hi = unsafe {
        w16(MPY, a);
        w16(OP2, b);
        r16(RESHI)
    };
    if sr & 0x0008 != 0 {
        // SAFETY: restores the caller's GIE.
        unsafe { rt::interrupt_enable() };
    }
    hi
}

// --------------------------------------------------- Timer_A and encoder

/// Encoder bookkeeping updated by the capture ISR.
///
/// The core's M/T estimator takes the sample instants to be exactly one
/// control period apart, so the sample is taken at the tick's nominal
/// instant (its compare value), not when the ISR gets to read TAR: the
/// main loop masks the tick for up to ~30 µs, and that jitter, taken as
/// part of the window, was a speed error of up to ~6 mm/s at 0.8 m/s. Edges
/// captured after the nominal instant while the tick waits belong to the
/// next period; they are kept in `late_*` and folded in after the sample.
#[derive(Clone, Copy)]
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

static ENCODER: IrqCell<Encoder> = IrqCell::new(Encoder {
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
    // SAFETY: Timer_A capture/compare control registers.
    unsafe {
        let a = (r16(TACCTL1) & CCI != 0) as u8;
        let b = (r16(TACCTL2) & CCI != 0) as u8;
        (a << 1) | b
    }
}

/// Timer_A continuous at 1 MHz: CCR0 compare-and-advance is the 250 Hz
/// tick, CCR1/CCR2 capture both edges of encoder A/B.
pub fn init_timer_a() {
    let levels = encoder_levels();
    ENCODER.with(|e| e.levels = levels);
    // SAFETY: Timer_A registers of this chip.
    unsafe {
        w16(TACTL, TSSEL_SMCLK | ID_DIV8 | TCLR);
        w16(TACCR0, TICK_COUNTS);
        w16(TACCTL0, CCIE);
        w16(TACCTL1, CM_BOTH | SCS | CAP | CCIE);
        w16(TACCTL2, CM_BOTH | SCS | CAP | CCIE);
        w16(TACTL, TSSEL_SMCLK | ID_DIV8 | MC_CONTINUOUS);
    }
}

/// Schedules the next tick 4 ms after the last one (no drift).
#[inline(always)]
pub fn advance_tick() {
    // SAFETY: Timer_A register.
    unsafe { w16(TACCR0, r16(TACCR0).wrapping_add(TICK_COUNTS)) };
}

/// Masks or unmasks the tick interrupt (CCR0) alone: the main loop uses it
/// to exclude the tick ISR while the encoder and UART stay live.
#[inline(always)]
pub fn tick_interrupt(enabled: bool) {
    // SAFETY: one bis/bic instruction on TACCTL0, so a CCIFG the timer
    // sets meanwhile is not written back as 0 (the tick would be lost).
    unsafe {
        if enabled {
            set16(TACCTL0, CCIE);
        } else {
            clr16(TACCTL0, CCIE);
        }
    }
}

/// Whether the tick is pending (its compare matched, its ISR has not run)
/// and `capture_us` is after its nominal instant: the edge is next period's.
fn after_pending_tick(capture_us: u16) -> bool {
    // SAFETY: Timer_A registers. CCR0 still holds the nominal instant: the
    // tick ISR advances it first thing.
    unsafe { r16(TACCTL0) & CCIFG != 0 && (capture_us.wrapping_sub(r16(TACCR0)) as i16) > 0 }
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
    // SAFETY: Timer_A registers; reading TAIV acknowledges one source.
    unsafe {
        match r16(TAIV) {
            2 => on_edge(r16(TACCR1)),
            4 => on_edge(r16(TACCR2)),
            _ => {}
        }
    }
}

/// Samples everything the core needs at the start of a control period,
/// as of the tick's nominal instant. Call with interrupts masked, after
/// [`advance_tick`] (the tick ISR's prologue).
pub fn sample() -> SensorInputs {
    // SAFETY: Timer_A register; CCR0 was advanced by one period already.
    let now_us = unsafe { r16(TACCR0) }.wrapping_sub(TICK_COUNTS);
    let (encoder_count, edge_interval_us, since_edge_us) = ENCODER.with(|e| {
        let since = if e.age_ticks < 16 {
            now_us.wrapping_sub(e.last_capture)
        } else {
            u16::MAX
        };
        e.age_ticks = e.age_ticks.saturating_add(1);
        let sampled = (e.count, e.interval_us, since);
        e.fold_late();
        sampled
    });
    SensorInputs {
        encoder_count,
        edge_interval_us,
        since_edge_us,
        current_ma: current_ma(),
        glass_open: glass_open(),
    }
}

/// Encoder states skipped so far (diagnostics).
pub fn encoder_skips() -> u16 {
    ENCODER.with(|e| e.skipped)
}

// ------------------------------------------------------------------ UART

/// Power-of-two ring of bytes; indices wrap on `u8`.
pub struct Ring<const N: usize> {
    buf: [u8; N],
    head: u8,
    tail: u8,
}

impl<const N: usize> Ring<N> {
    const MASK: u8 = (N - 1) as u8;
    pub const fn new() -> Self {
        assert!(N.is_power_of_two() && N <= 128);
        Self {
            buf: [0; N],
            head: 0,
            tail: 0,
        }
    }
    pub fn len(&self) -> usize {
        self.head.wrapping_sub(self.tail) as usize
    }
    pub fn is_empty(&self) -> bool {
        self.head == self.tail
    }
    pub fn free(&self) -> usize {
        N - self.len()
    }
    pub fn push(&mut self, byte: u8) -> bool {
        if self.len() >= N {
            return false;
        }
        self.buf[(self.head & Self::MASK) as usize] = byte;
        self.head = self.head.wrapping_add(1);
        true
    }
    pub fn pop(&mut self) -> Option<u8> {
        if self.is_empty() {
            return None;
        }
        let b = self.buf[(self.tail & Self::MASK) as usize];
        self.tail = self.tail.wrapping_add(1);
        Some(b)
    }
}

impl<const N: usize> Default for Ring<N> {
    fn default() -> Self {
        Self::new()
    }
}

pub const RX_RING: usize = 64;
pub const TX_RING: usize = 128;

/// UART receive side: ring plus error counters.
pub struct Rx {
    pub ring: Ring<RX_RING>,
    pub overruns: u16,
    pub line_errors: u16,
}

pub static UART_RX: IrqCell<Rx> = IrqCell::new(Rx {
    ring: Ring::new(),
    overruns: 0,
    line_errors: 0,
});
pub static UART_TX: IrqCell<Ring<TX_RING>> = IrqCell::new(Ring::new());

/// USART0 as UART, 115200 8N1 from the 8 MHz SMCLK: UBR = 69, modulation
/// 0xAA (69.5 average against 69.44; worst bit error 0.8 %, computed over
/// the 10-bit frame).
pub fn init_uart() {
    // SAFETY: USART0 and SFR registers of this chip.
    unsafe {
        w8(U0CTL, SWRST | CHAR);
        w8(U0TCTL, SSEL_SMCLK);
        w8(U0BR0, 69);
        w8(U0BR1, 0);
        w8(U0MCTL, 0xAA);
        w8(U0RCTL, 0);
        set8(ME1, UTXE0 | URXE0);
        clr8(U0CTL, SWRST);
        set8(IE1, URXIE0);
    }
}

/// USART0RX body.
pub fn on_usart0_rx() {
    // SAFETY: USART0 registers; reading RXBUF clears URXIFG0.
    let (status, byte) = unsafe { (r8(U0RCTL), r8(U0RXBUF)) };
    UART_RX.with(|rx| {
        if status & URX_ERRORS != 0 {
            rx.line_errors = rx.line_errors.wrapping_add(1);
            // SAFETY: clears the sticky error flags.
            unsafe { w8(U0RCTL, 0) };
        }
        if !rx.ring.push(byte) {
            rx.overruns = rx.overruns.wrapping_add(1);
        }
    });
}

/// USART0TX body; returns the free space in the ring afterwards.
pub fn on_usart0_tx() -> usize {
    UART_TX.with(|tx| match tx.pop() {
        // SAFETY: USART0 TX buffer.
        Some(b) => {
            unsafe { w8(U0TXBUF, b) };
            tx.free()
        }
        None => {
            // Servicing cleared UTXIFG0 although TXBUF is empty: set it
            // again so the next enable starts sending at once.
            // SAFETY: SFR registers.
            unsafe {
                clr8(IE1, UTXIE0);
                set8(IFG1, UTXIFG0);
            }
            TX_RING
        }
    })
}

/// Copies received bytes into `out`; returns how many.
pub fn uart_read(out: &mut [u8]) -> usize {
    let mut n = 0;
    for slot in out.iter_mut() {
        match UART_RX.with(|rx| rx.ring.pop()) {
            Some(b) => {
                *slot = b;
                n += 1;
            }
            None => break,
        }
    }
    n
}

/// Free space in the transmit ring.
pub fn uart_tx_free() -> usize {
    UART_TX.with(|tx| tx.free())
}

/// Queues `bytes` for sending (the caller checked [`uart_tx_free`]);
/// returns how many fitted.
pub fn uart_write(bytes: &[u8]) -> usize {
    let mut n = 0;
    for &b in bytes {
        if !UART_TX.with(|tx| tx.push(b)) {
            break;
        }
        n += 1;
    }
    // SAFETY: SFR register; the TX ISR drains the ring.
    unsafe { set8(IE1, UTXIE0) };
    n
}

// ------------------------------------------------- sharing with the tick

/// The device, shared by the main loop and the tick ISR. The main loop
/// excludes the tick by masking its interrupt (CCR0) alone, not all of
/// them: a frame decode takes thousands of cycles, and the encoder edges
/// (every ~70 µs at 0.8 m/s) and the UART must keep being served meanwhile.
/// That is the critical-section mutex with a narrower mask.
pub struct TickShared<T> {
    // MaybeUninit rather than Option: a `None` with a niche would put the
    // whole ~800-byte device into .data (flash and RAM).
    value: UnsafeCell<MaybeUninit<T>>,
    ready: IrqCell<bool>,
}

// SAFETY: see `lock` and `in_tick`: the two contexts never overlap.
unsafe impl<T> Sync for TickShared<T> {}

impl<T> TickShared<T> {
    pub const fn new() -> Self {
        Self {
            value: UnsafeCell::new(MaybeUninit::uninit()),
            ready: IrqCell::new(false),
        }
    }

    /// Stores the value (once; later calls are ignored). `make` runs with
    /// the tick masked. Not inlined: the value is built in this frame, which
    /// is gone again before the main loop's buffers are allocated.
    #[inline(never)]
    pub fn init(&self, make: impl FnOnce() -> T) {
        if self.ready.with(|r| *r) {
            return;
        }
        tick_interrupt(false);
        // SAFETY: the tick is masked and `ready` is false, so nothing reads
        // the slot meanwhile.
        unsafe { (*self.value.get()).as_mut_ptr().write(make()) };
        self.ready.with(|r| *r = true);
        tick_interrupt(true);
    }

    /// Main-loop access with the tick interrupt masked. A tick that falls
    /// due meanwhile stays pending and runs right after.
    pub fn lock<R>(&self, f: impl FnOnce(&mut T) -> R) -> Option<R> {
        tick_interrupt(false);
        let r = if self.ready.with(|r| *r) {
            // SAFETY: initialised (ready); the only other user is the tick
            // ISR, now masked, and the main loop never runs inside an ISR.
            Some(f(unsafe { (*self.value.get()).assume_init_mut() }))
        } else {
            None
        };
        tick_interrupt(true);
        r
    }

    /// Tick-ISR access.
    ///
    /// # Safety
    /// Only from the tick ISR, which must guard against its own re-entry;
    /// the main loop cannot be inside `lock` (the tick was masked there).
    pub unsafe fn in_tick<R>(&self, f: impl FnOnce(&mut T) -> R) -> Option<R> {
        if self.ready.with(|r| *r) {
            Some(f((*self.value.get()).assume_init_mut()))
        } else {
            None
        }
    }
}

impl<T> Default for TickShared<T> {
    fn default() -> Self {
        Self::new()
    }
}
