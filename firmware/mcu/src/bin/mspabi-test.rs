//! Test image for the `__mspabi_*` helpers: applies every integer operation
//! LLVM lowers to a helper to the vectors in the mailbox; the host compares
//! each result with its own arithmetic (`fw-sim helpers`).
#![no_std]
#![no_main]

use core::hint::black_box;

use sledge_firmware::harness::harness_ready;
use sledge_firmware::reg;

/// Vectors per batch (RAM: 4 × (16 + 8 × 21) bytes; the stack needs the rest).
pub const BATCH: usize = 4;
/// Results per vector, in the order of `apply`; each stored as a u64.
pub const OPS: usize = 21;

#[repr(C)]
pub struct Mailbox {
    pub count: u16,
    pub inputs: [[u64; 2]; BATCH],
    pub results: [[u64; OPS]; BATCH],
}

#[no_mangle]
#[link_section = ".noinit"]
pub static mut MSPABI_MAILBOX: Mailbox = Mailbox {
    count: 0,
    inputs: [[0; 2]; BATCH],
    results: [[0; OPS]; BATCH],
};

/// Most cycles each operation took (Timer_A counting MCLK in the
/// simulator), less the cost of reading the timer; index OPS is that cost.
#[no_mangle]
pub static mut MSPABI_CYCLES: [u16; OPS + 1] = [0; OPS + 1];

#[inline(always)]
fn now() -> u16 {
    reg::TAR.read()
}

/// Runs `f` on black-boxed operands and records its cycles under `op`.
#[inline(always)]
fn timed<A: Copy, B: Copy, R>(
    cycles: &mut [u16; OPS + 1],
    op: usize,
    a: A,
    b: B,
    f: impl FnOnce(A, B) -> R,
) -> R {
    // The barriers sit between the timer reads, so the operation cannot be
    // hoisted out of the timed window.
    let t0 = now();
    let (a, b) = black_box((a, b));
    let r = black_box(f(a, b));
    let dt = now().wrapping_sub(t0);
    cycles[op] = cycles[op].max(dt);
    r
}

fn apply(a64: u64, b64: u64, c: &mut [u16; OPS + 1]) -> [u64; OPS] {
    let (a, b) = (a64 as u32, b64 as u32);
    let (a16, b16) = (a as u16, b as u16);
    let t0 = now();
    let r = black_box((a64, b64));
    let dt = now().wrapping_sub(t0);
    black_box(r);
    c[OPS] = c[OPS].max(dt);
    [
        timed(c, 0, a16, b16, |x, y| x.wrapping_mul(y)) as u64,
        timed(c, 1, a, b, |x, y| x.wrapping_mul(y)) as u64,
        timed(c, 2, a16, b16, |x, y| x.checked_div(y).unwrap_or(0)) as u64,
        timed(c, 3, a16, b16, |x, y| x.checked_rem(y).unwrap_or(0)) as u64,
        timed(c, 4, a16 as i16, b16 as i16, |x, y| {
            x.checked_div(y).unwrap_or(0)
        }) as u16 as u64,
        timed(c, 5, a16 as i16, b16 as i16, |x, y| {
            x.checked_rem(y).unwrap_or(0)
        }) as u16 as u64,
        timed(c, 6, a, b, |x, y| x.checked_div(y).unwrap_or(0)) as u64,
        timed(c, 7, a, b, |x, y| x.checked_rem(y).unwrap_or(0)) as u64,
        timed(c, 8, a as i32, b as i32, |x, y| {
            x.checked_div(y).unwrap_or(0)
        }) as u32 as u64,
        timed(c, 9, a as i32, b as i32, |x, y| {
            x.checked_rem(y).unwrap_or(0)
        }) as u32 as u64,
        timed(c, 10, a, b, |x, y| x.wrapping_shl(y)) as u64,
        timed(c, 11, a, b, |x, y| x.wrapping_shr(y)) as u64,
        timed(c, 12, a as i32, b, |x, y| x.wrapping_shr(y)) as u32 as u64,
        timed(c, 13, a16, b, |x, y| x.wrapping_shl(y)) as u64,
        timed(c, 14, a16, b, |x, y| x.wrapping_shr(y)) as u64,
        timed(c, 15, a16 as i16, b, |x, y| x.wrapping_shr(y)) as u16 as u64,
        timed(c, 16, a64, b64, |x, y| x.wrapping_mul(y)),
        timed(c, 17, a64, b64, |x, y| x.checked_div(y).unwrap_or(0)),
        timed(c, 18, a64, b64, |x, y| x.checked_rem(y).unwrap_or(0)),
        timed(c, 19, a64 as i64, b64 as i64, |x, y| {
            x.checked_div(y).unwrap_or(0)
        }) as u64,
        timed(c, 20, a64 as i64, b64 as i64, |x, y| {
            x.checked_rem(y).unwrap_or(0)
        }) as u64,
    ]
}

#[no_mangle]
pub extern "C" fn main() -> ! {
    // Timer_A free-running on SMCLK (= MCLK in the simulator).
    reg::TACTL.write(reg::TSSEL_SMCLK | reg::MC_CONTINUOUS);
    loop {
        harness_ready();
        // SAFETY: the simulator is stopped while the host writes the
        // mailbox; nothing else runs (no interrupts are enabled).
        let mb = unsafe { &mut *core::ptr::addr_of_mut!(MSPABI_MAILBOX) };
        // SAFETY: as above.
        let cycles = unsafe { &mut *core::ptr::addr_of_mut!(MSPABI_CYCLES) };
        let n = (mb.count as usize).min(BATCH);
        for i in 0..n {
            let [a, b] = mb.inputs[i];
            mb.results[i] = apply(a, b, cycles);
        }
    }
}
