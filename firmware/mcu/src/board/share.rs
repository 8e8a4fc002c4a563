//! Sharing between the interrupts and the main loop on one core.

use core::cell::UnsafeCell;
use core::mem::MaybeUninit;

use super::timer_a::tick_interrupt;
use crate::rt;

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
