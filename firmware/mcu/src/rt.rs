//! Reset handler, vector table and panic handler. Our own startup:
//! msp430-rt's prebuilt object uses relocations lld rejects. The interrupt
//! mask, sleep and the critical section are in [`crate::cpu`].

use core::arch::global_asm;

use crate::reg::{self, WDTCTL, WDTHOLD, WDTPW};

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
