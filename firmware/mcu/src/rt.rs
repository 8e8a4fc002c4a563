//! Reset handler, vector table, panic handler and the single-core critical
//! section. Our own startup: msp430-rt's prebuilt object uses relocations
//! lld rejects.

use core::arch::{asm, global_asm};

use crate::reg::{self, WDTCTL, WDTHOLD, WDTPW};

/// Status-register bits (SLAU049 3.2.3).
pub const GIE: u16 = 0x0008;
/// CPU off: with GIE, low-power mode 0 (the clocks keep running).
pub const CPUOFF: u16 = 0x0010;

/// Word the reset handler paints over the free RAM so the simulator harness
/// can measure the deepest stack use (`cargo xtask firmware` reports it).
pub const STACK_PAINT: u16 = 0xA55A;

// Reset: stop the watchdog, zero .bss, copy .data, paint the free RAM
// (between .noinit and the stack top), then call `main`.
global_asm!(
    r#"
    .section .text.Reset,"ax",@progbits
    .global Reset
    .type Reset,@function
Reset:
    mov #_stack_start, r1
    mov #{wdt_stop}, &{wdtctl}
    mov #_sbss, r12
    jmp .Lbss_test
.Lbss_loop:
    mov.b #0, 0(r12)
    inc r12
.Lbss_test:
    cmp #_ebss, r12
    jlo .Lbss_loop
    mov #_sidata, r13
    mov #_sdata, r12
    jmp .Ldata_test
.Ldata_loop:
    mov.b @r13+, r14
    mov.b r14, 0(r12)
    inc r12
.Ldata_test:
    cmp #_edata, r12
    jlo .Ldata_loop
    mov #_enoinit, r12
    jmp .Lpaint_test
.Lpaint_loop:
    mov #{paint}, 0(r12)
    incd r12
.Lpaint_test:
    cmp #_stack_start, r12
    jlo .Lpaint_loop
    call #main
.Lhalt:
    jmp .Lhalt
    .size Reset, .-Reset
"#,
    wdt_stop = const WDTPW | WDTHOLD,
    wdtctl = const WDTCTL.addr(),
    paint = const STACK_PAINT,
);

extern "C" {
    fn Reset();
    fn PORT2();
    fn USART1TX();
    fn USART1RX();
    fn PORT1();
    fn TIMERA1();
    fn TIMERA0();
    fn ADC12();
    fn USART0TX();
    fn USART0RX();
    fn WDT();
    fn COMPARATORA();
    fn TIMERB1();
    fn TIMERB0();
    fn NMI();
}

/// Interrupt vectors 0xFFE0..0xFFFF (SLAS272 table "interrupt vector
/// addresses"); a binary overrides an entry by defining a `#[no_mangle]`
/// handler with that name, the rest point at [`DefaultHandler`].
#[link_section = ".vector_table"]
#[no_mangle]
#[used]
pub static VECTOR_TABLE: [unsafe extern "C" fn(); 16] = [
    DefaultHandlerC, // 0xFFE0 unused on the F14x
    PORT2,           // 0xFFE2
    USART1TX,        // 0xFFE4
    USART1RX,        // 0xFFE6
    PORT1,           // 0xFFE8
    TIMERA1,         // 0xFFEA TACCR1/2, TAIFG
    TIMERA0,         // 0xFFEC TACCR0
    ADC12,           // 0xFFEE
    USART0TX,        // 0xFFF0
    USART0RX,        // 0xFFF2
    WDT,             // 0xFFF4
    COMPARATORA,     // 0xFFF6
    TIMERB1,         // 0xFFF8 TBCCR1-6, TBIFG
    TIMERB0,         // 0xFFFA TBCCR0
    NMI,             // 0xFFFC NMI, oscillator fault, flash access violation
    Reset,           // 0xFFFE
];

extern "C" {
    #[link_name = "DefaultHandler"]
    fn DefaultHandlerC();
}

/// Unexpected interrupt: return. Every source we enable has its own handler.
#[no_mangle]
pub extern "msp430-interrupt" fn DefaultHandler() {}

/// Put the motor in a safe state and force a PUC. Reachable only through a
/// bug (the loop and ISRs use no panicking paths on purpose).
#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    crate::board::safe_state();
    reset()
}

/// A watchdog write with a wrong password triggers a PUC at once.
pub fn reset() -> ! {
    // Any value without WDTPW in the high byte.
    reg::WDTCTL.write(0x0000);
    // Not reached: the PUC comes with the write.
    loop {
        core::hint::spin_loop();
    }
}

/// Disable interrupts, returning the previous status register.
#[inline(always)]
pub fn interrupt_disable() -> u16 {
    let sr: u16;
    // SAFETY: reads SR and clears GIE; the NOP covers the DINT latency.
    unsafe { asm!("mov r2, {0}", "dint", "nop", out(reg) sr) };
    sr
}

/// Set by the interrupts that bring the main loop work ([`waking_isr!`]),
/// cleared by the main loop when it wakes ([`sleep_until_woken`]).
#[no_mangle]
pub static mut SLEDGE_WAKE: u8 = 0;

/// Sleeps in LPM0 until an interrupt brings the main loop work, unless one
/// did since the last call. The check and the `bis #GIE|CPUOFF` that
/// sleeps run with interrupts masked, so a request in between is taken
/// right after the `bis` (with CPUOFF in the SR it stacks, which its
/// [`waking_isr!`] clears): never slept through. Between two wakes the
/// CPU does nothing (and the emulator skips to the next event).
#[inline(always)]
pub fn sleep_until_woken() {
    // SAFETY: SLEDGE_WAKE is a byte, written by ISRs and here only; byte
    // accesses are single instructions. GIE is on again on every path.
    unsafe {
        asm!("dint", "nop");
        if core::ptr::read_volatile(core::ptr::addr_of!(SLEDGE_WAKE)) == 0 {
            // LPM0 until an interrupt clears CPUOFF on exit.
            asm!("bis #{lpm0}, r2", "nop", lpm0 = const GIE | CPUOFF);
        } else {
            asm!("eint");
        }
        core::ptr::write_volatile(core::ptr::addr_of_mut!(SLEDGE_WAKE), 0);
    }
}

/// Interrupt vector `$name` running the Rust function `$body`
/// (`extern "C" fn() -> bool`); when it returns true, the main loop is
/// woken: `SLEDGE_WAKE` is set and CPUOFF cleared in the SR the interrupt
/// stacked, so the main loop runs after `reti`. (The msp430-interrupt ABI
/// gives Rust no handle on the stacked SR, so the entry is assembly; it
/// saves the registers the C ABI lets `$body` clobber, R11-R15.)
#[rustfmt::skip]
#[macro_export]
macro_rules! waking_isr {
    ($name:literal, $body:literal) => {
        core::arch::global_asm!(concat!(
            ".section .text.", $name, ",\"ax\",@progbits\n",
            ".global ", $name, "\n",
            ".type ", $name, ",@function\n",
            $name, ":\n",
            "push r15\npush r14\npush r13\npush r12\npush r11\n",
            "call #", $body, "\n",
            "tst.b r12\n",
            "jz 1f\n",
            "mov.b #1, &SLEDGE_WAKE\n",
            // CPUOFF in the stacked SR, above the five saved registers.
            "bic #{cpuoff}, 10(r1)\n",
            "1:\n",
            "pop r11\npop r12\npop r13\npop r14\npop r15\n",
            "reti\n",
            ".size ", $name, ", .-", $name, "\n",
        ), cpuoff = const $crate::rt::CPUOFF);
    };
}

/// Enable interrupts.
///
/// # Safety
/// The caller must not be inside a section that relies on interrupts being
/// off.
#[inline(always)]
pub unsafe fn interrupt_enable() {
    asm!("nop", "eint", "nop");
}

/// Enables interrupts again if `sr` (from [`interrupt_disable`]) had
/// them enabled.
#[inline(always)]
pub fn interrupt_restore(sr: u16) {
    if sr & GIE != 0 {
        // SAFETY: restores the state the section was entered with.
        unsafe { interrupt_enable() };
    }
}

struct SingleCore;
critical_section::set_impl!(SingleCore);

// SAFETY: single core; masking interrupts excludes every other context.
unsafe impl critical_section::Impl for SingleCore {
    unsafe fn acquire() -> u16 {
        interrupt_disable()
    }
    unsafe fn release(sr: u16) {
        interrupt_restore(sr);
    }
}
