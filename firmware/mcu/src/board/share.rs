//! Sharing between the interrupts and the main loop on one core, sound by
//! construction:
//! - [`IrqCell`] holds a `Copy` value: `get`, `set` and `update` (on a
//!   copy) with interrupts masked; no reference to the cell ever escapes,
//!   so nesting cannot alias.
//! - [`IrqRefCell`] holds a value too big to copy (the UART rings): `with`
//!   lends `&mut` with interrupts masked and a borrow flag, so a nested
//!   `with` on the same cell stops the board (panic: safe state, reset)
//!   instead of handing out a second `&mut`.
//! - [`TickShared`] holds the device: the main loop's `lock` needs the
//!   [`MainContext`] (one exists, taken by `main`) by `&mut`, so locks do not
//!   nest either; the tick ISR's `in_tick` is `unsafe` (only from that ISR).
//! - [`NmiFlag`] is the one value the non-maskable interrupt writes: a byte
//!   read and written by single instructions.
//!
//! `Sync` is only implemented for `T: Send`: the value moves between
//! contexts.

use core::cell::UnsafeCell;
use core::marker::PhantomData;
use core::mem::MaybeUninit;

use super::timer_a::tick_interrupt;
use crate::cpu;

/// A `Copy` value shared between ISRs and the main loop.
pub struct IrqCell<T>(UnsafeCell<T>);

// SAFETY: single core; every access copies the value in or out with
// interrupts masked (the NMI touches none of these), so accesses never
// overlap and no reference to the contents outlives one access.
unsafe impl<T: Send> Sync for IrqCell<T> {}

impl<T: Copy> IrqCell<T> {
    pub const fn new(value: T) -> Self {
        Self(UnsafeCell::new(value))
    }

    #[inline(always)]
    pub fn get(&self) -> T {
        let sr = cpu::interrupt_disable();
        // SAFETY: interrupts masked: no other access runs meanwhile.
        let v = unsafe { *self.0.get() };
        cpu::interrupt_restore(sr);
        v
    }

    #[inline(always)]
    pub fn set(&self, value: T) {
        let sr = cpu::interrupt_disable();
        // SAFETY: as `get`.
        unsafe { *self.0.get() = value };
        cpu::interrupt_restore(sr);
    }

    /// Runs `f` on a copy of the value with interrupts masked and stores
    /// the copy back. `f` gets a local, not the cell: an access to the same
    /// cell inside `f` sees the old value and is overwritten, never aliased.
    #[inline(always)]
    pub fn update<R>(&self, f: impl FnOnce(&mut T) -> R) -> R {
        let sr = cpu::interrupt_disable();
        // SAFETY: as `get`; the pointer is not held across `f`.
        let mut v = unsafe { *self.0.get() };
        let r = f(&mut v);
        // SAFETY: as `get`.
        unsafe { *self.0.get() = v };
        cpu::interrupt_restore(sr);
        r
    }
}

/// A value shared between ISRs and the main loop, lent out by `&mut`.
pub struct IrqRefCell<T> {
    value: UnsafeCell<T>,
    borrowed: UnsafeCell<bool>,
}

// SAFETY: single core; `with` masks interrupts (the NMI touches none of
// these) and refuses a second borrow, so one `&mut` at most exists.
unsafe impl<T: Send> Sync for IrqRefCell<T> {}

impl<T> IrqRefCell<T> {
    pub const fn new(value: T) -> Self {
        Self {
            value: UnsafeCell::new(value),
            borrowed: UnsafeCell::new(false),
        }
    }

    /// Runs `f` with interrupts masked (they stay masked inside an ISR).
    /// A `with` on the same cell inside `f` is a bug: it panics (the panic
    /// handler puts the motor in its safe state and resets).
    #[inline(always)]
    pub fn with<R>(&self, f: impl FnOnce(&mut T) -> R) -> R {
        let sr = cpu::interrupt_disable();
        // SAFETY: interrupts masked; the flag is only touched here.
        unsafe {
            if *self.borrowed.get() {
                already_borrowed();
            }
            *self.borrowed.get() = true;
        }
        // SAFETY: the flag was clear, so no other `&mut` is live; it is set
        // until `f` returns.
        let r = f(unsafe { &mut *self.value.get() });
        // SAFETY: as above.
        unsafe { *self.borrowed.get() = false };
        cpu::interrupt_restore(sr);
        r
    }
}

#[cold]
#[inline(never)]
fn already_borrowed() -> ! {
    panic!("IrqRefCell borrowed twice")
}

/// A flag the NMI sets and the main loop reads: one byte, accessed with
/// single-instruction volatile reads and writes, which the NMI cannot
/// split.
pub struct NmiFlag(UnsafeCell<u8>);

// SAFETY: byte accesses are single instructions on this core and go
// through volatile reads/writes only; no reference to the byte escapes.
unsafe impl Sync for NmiFlag {}

impl NmiFlag {
    pub const fn new() -> Self {
        Self(UnsafeCell::new(0))
    }

    #[inline(always)]
    pub fn get(&self) -> bool {
        // SAFETY: see the `Sync` impl.
        unsafe { core::ptr::read_volatile(self.0.get()) != 0 }
    }

    #[inline(always)]
    pub fn raise(&self) {
        // SAFETY: see the `Sync` impl.
        unsafe { core::ptr::write_volatile(self.0.get(), 1) }
    }
}

impl Default for NmiFlag {
    fn default() -> Self {
        Self::new()
    }
}

/// The main loop's right to lock a [`TickShared`]. One exists: `main`
/// takes it first thing, before it enables interrupts (which takes an
/// `unsafe` call), so no ISR can hold it; it is neither `Send` nor `Sync`,
/// so it cannot be handed to one through a static either.
pub struct MainContext {
    _not_send: PhantomData<*mut ()>,
}

static MAIN_TAKEN: IrqCell<bool> = IrqCell::new(false);

impl MainContext {
    /// The context, the first time; `None` afterwards.
    pub fn take() -> Option<Self> {
        MAIN_TAKEN.update(|taken| {
            if *taken {
                None
            } else {
                *taken = true;
                Some(Self {
                    _not_send: PhantomData,
                })
            }
        })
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

// SAFETY: the main loop's `lock` (one `MainContext`, borrowed mutably, so
// never nested) masks the tick, and `in_tick` runs only in the tick ISR,
// which guards its own re-entry: the two never overlap.
unsafe impl<T: Send> Sync for TickShared<T> {}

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
    pub fn init(&self, _main: &mut MainContext, make: impl FnOnce() -> T) {
        if self.ready.get() {
            return;
        }
        tick_interrupt(false);
        // SAFETY: the tick is masked and `ready` is false, so nothing reads
        // the slot meanwhile; the main context is borrowed, so no `lock`.
        unsafe { (*self.value.get()).as_mut_ptr().write(make()) };
        self.ready.set(true);
        tick_interrupt(true);
    }

    /// Main-loop access with the tick interrupt masked. A tick that falls
    /// due meanwhile stays pending and runs right after.
    pub fn lock<R>(&self, _main: &mut MainContext, f: impl FnOnce(&mut T) -> R) -> Option<R> {
        tick_interrupt(false);
        let r = if self.ready.get() {
            // SAFETY: initialised (ready); the tick ISR, the only other
            // user, is masked; `_main` is borrowed for the call, so `f`
            // cannot lock again.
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
        if self.ready.get() {
            // SAFETY: initialised (ready); the caller is the tick ISR, not
            // re-entered, and the main loop is outside `lock`.
            Some(f(unsafe { (*self.value.get()).assume_init_mut() }))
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
