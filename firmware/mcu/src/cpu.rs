//! The CPU's own primitives: the interrupt mask, low-power sleep, the wake
//! flag and the critical section. Below the runtime, the board and the
//! multiplier, which all mask interrupts, so that none of them has to
//! import another for it.

use core::arch::asm;

/// Status-register bits (SLAU049 3.2.3).
pub const GIE: u16 = 0x0008;
/// CPU off: with GIE, low-power mode 0 (the clocks keep running).
pub const CPUOFF: u16 = 0x0010;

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
        ), cpuoff = const $crate::cpu::CPUOFF);
    };
}

/// Enable interrupts.
///
/// # Safety
/// The caller must not be inside a section that relies on interrupts being
/// off.
#[inline(always)]
pub unsafe fn interrupt_enable() {
    // SAFETY: only sets GIE; the caller vouches that nothing relies on it
    // being clear. The NOPs cover the EINT latency.
    unsafe { asm!("nop", "eint", "nop") };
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
