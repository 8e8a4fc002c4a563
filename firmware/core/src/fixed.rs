//! Fixed-point helpers for a 16-bit CPU without FPU.
//!
//! The MSP430F149 multiplies 16×16→32 in hardware in a few cycles, while an
//! i32×i32 multiply costs ~67 cycles and any divide ~240-540 cycles. Every
//! multiply and divide in the control path goes through the functions here so
//! the MCU build can route them to the hardware multiplier in one place.
//!
//! Q formats used across the core (see each module for details):
//! * speed: `i16`, unit 1/16 mm/s ([`SPEED_Q4_PER_MM_S`]), ±2.05 m/s,
//! * voltage: `i16` mV, ±14,000,
//! * current: `i16` mA,
//! * controller accumulators: `i32` mV in Q12 (1/4096 mV).

/// The F1xx hardware multiplier's registers (SLAU049 7.3), for the
/// sequences below (the firmware crate's `hwmult` module has the board's;
/// the core cannot depend on it).
#[cfg(target_arch = "msp430")]
mod hwmult {
    pub const MPY: u16 = 0x0130;
    pub const MPYS: u16 = 0x0132;
    pub const MACS: u16 = 0x0136;
    pub const OP2: u16 = 0x0138;
    pub const RESLO: u16 = 0x013A;
    pub const RESHI: u16 = 0x013C;
}

/// Internal speed units per mm/s (Q4): 0.8 m/s = 12,800, 0.16 m/s = 2,560.
pub const SPEED_Q4_PER_MM_S: i32 = 16;

/// Signed 16×16→32 multiply: the one multiply of the control path.
///
/// On the host: widening casts. On the MSP430 (F1xx multiplier at
/// 0x0130): one MPYS/OP2/RESLO/RESHI sequence with interrupts held off, ~12
/// cycles, instead of LLVM's 32×32 `__mspabi_mpyl_hw` call (four partial
/// products, ~45 cycles with the call). Interrupts are masked around the
/// sequence (SR pushed and restored), so it is safe from any context, like
/// the firmware's `__mspabi_*_hw` helpers that also mask them.
#[cfg(not(target_arch = "msp430"))]
#[inline(always)]
pub fn mul_i16_i16(a: i16, b: i16) -> i32 {
    (a as i32) * (b as i32)
}

/// Signed 16×16→32 multiply on the MSP430 hardware multiplier (see the
/// host version for the contract).
#[cfg(target_arch = "msp430")]
#[allow(unsafe_code)]
#[inline(always)]
pub fn mul_i16_i16(a: i16, b: i16) -> i32 {
    let lo: u16;
    let hi: u16;
    // SAFETY: MPYS (0x0132), OP2 (0x0138), RESLO (0x013A), RESHI (0x013C)
    // are the F1xx multiplier's registers; interrupts are masked so no ISR
    // can use the multiplier between the operand writes and the reads, and
    // SR is restored afterwards. Absolute-mode reads right after the OP2
    // write are valid on the F1xx multiplier.
    unsafe {
        core::arch::asm!(
            "push r2",
            "dint",
            "nop",
            "mov {a}, &{mpys}",
            "mov {b}, &{op2}",
            "mov &{reslo}, {lo}",
            "mov &{reshi}, {hi}",
            "pop r2",
            a = in(reg) a,
            b = in(reg) b,
            lo = lateout(reg) lo,
            hi = lateout(reg) hi,
            mpys = const hwmult::MPYS,
            op2 = const hwmult::OP2,
            reslo = const hwmult::RESLO,
            reshi = const hwmult::RESHI,
        );
    }
    (((hi as u32) << 16) | lo as u32) as i32
}

/// `(a · b) >> shift` with the product of two Q numbers, rounding to nearest.
#[inline(always)]
pub fn mul_shr(a: i16, b: i16, shift: u32) -> i32 {
    let p = mul_i16_i16(a, b);
    if shift == 0 {
        p
    } else {
        (p + (1 << (shift - 1))) >> shift
    }
}

/// Unsigned 32/16 divide with a 16-bit quotient, saturating to
/// `u16::MAX` on overflow or a zero divisor. The only divide of the 250 Hz
/// path (speed estimator). A restoring shift-subtract loop of 16 steps:
/// knowing the quotient fits 16 bits keeps every operation 16-bit, against
/// the generic 32/32 `__mspabi_divul` (~540-770 cycles). Kept in one place
/// (and out of line: two call sites); the MCU build uses the assembly
/// version below (same results: the PIL test compares them bit for bit).
/// On the host the quotient is the native divide's, saturated: exactly
/// what the loop computes (`divide_matches_exact_division`), at a fraction
/// of its cost in the sweeps.
#[cfg(not(target_arch = "msp430"))]
#[inline]
pub fn div_u32_u16(num: u32, den: u16) -> u32 {
    if den == 0 {
        return u16::MAX as u32;
    }
    (num / den as u32).min(u16::MAX as u32)
}

/// [`div_u32_u16`] on the MSP430: the same restoring shift-subtract loop
/// in 9 instructions per step (~180 cycles for all 16, against ~1,000 for
/// the compiled loop, which expands the bit tests into shift chains). The
/// dividend's low word shifts out through the carry into the remainder
/// while the quotient bits shift in behind it.
#[cfg(target_arch = "msp430")]
#[allow(unsafe_code)]
#[inline(never)]
pub fn div_u32_u16(num: u32, den: u16) -> u32 {
    if den == 0 || (num >> 16) >= den as u32 {
        return u16::MAX as u32;
    }
    let mut lo = num as u16;
    let mut rem = (num >> 16) as u16;
    // SAFETY: register-only arithmetic; no memory, no stack, flags are
    // clobbered (asm! assumes that unless `preserves_flags`).
    unsafe {
        core::arch::asm!(
            "mov #16, {n}",
            "2:",
            // lo <<= 1 (top bit to C); rem = rem << 1 | C (old top to C).
            "add {lo}, {lo}",
            "addc {rem}, {rem}",
            // A 17-bit remainder is ≥ den whatever den is.
            "jhs 3f",
            "cmp {den}, {rem}",
            "jlo 4f",
            "3:",
            "sub {den}, {rem}",
            "bis #1, {lo}",
            "4:",
            "sub #1, {n}",
            "jne 2b",
            lo = inout(reg) lo,
            rem = inout(reg) rem,
            den = in(reg) den,
            n = out(reg) _,
            options(pure, nomem, nostack),
        );
    }
    let _ = rem;
    lo as u32
}

/// Unsigned 16×16→32 multiply (host: widening casts).
#[cfg(not(target_arch = "msp430"))]
#[inline(always)]
pub fn mul_u16_u16(a: u16, b: u16) -> u32 {
    (a as u32) * (b as u32)
}

/// Unsigned 16×16→32 multiply on the F1xx hardware multiplier (MPY at
/// 0x0130), interrupts masked as in [`mul_i16_i16`].
#[cfg(target_arch = "msp430")]
#[allow(unsafe_code)]
#[inline(always)]
pub fn mul_u16_u16(a: u16, b: u16) -> u32 {
    let lo: u16;
    let hi: u16;
    // SAFETY: MPY (0x0130), OP2 (0x0138), RESLO (0x013A), RESHI (0x013C);
    // see `mul_i16_i16`.
    unsafe {
        core::arch::asm!(
            "push r2",
            "dint",
            "nop",
            "mov {a}, &{mpy}",
            "mov {b}, &{op2}",
            "mov &{reslo}, {lo}",
            "mov &{reshi}, {hi}",
            "pop r2",
            a = in(reg) a,
            b = in(reg) b,
            lo = lateout(reg) lo,
            hi = lateout(reg) hi,
            mpy = const hwmult::MPY,
            op2 = const hwmult::OP2,
            reslo = const hwmult::RESLO,
            reshi = const hwmult::RESHI,
        );
    }
    ((hi as u32) << 16) | lo as u32
}

/// `a · b` for a 16-bit `a` and a 32-bit constant-like `b`, wrapping: two
/// 16×16 hardware multiplies instead of the 32×32 helper call.
#[inline(always)]
pub fn mul_u16_u32(a: u16, b: u32) -> u32 {
    mul_u16_u16(a, b as u16).wrapping_add(mul_u16_u16(a, (b >> 16) as u16) << 16)
}

/// `x >> 15` as an `i16`, for |x| < 2^30 (a Q15 product of two `i16`s
/// with one of them below 2^15 in magnitude): the high word doubled plus
/// the low word's top bit. LLVM expands the plain shift into a chain of
/// single-bit shifts on the MSP430.
#[inline(always)]
pub fn shr15_to_i16(x: i32) -> i16 {
    let hi = (x >> 16) as i16;
    let top = ((x as u16 as i16) < 0) as i16;
    (hi << 1) | top
}

/// Saturates an `i32` into `i16`.
#[inline(always)]
pub const fn sat_i16(x: i32) -> i16 {
    if x > i16::MAX as i32 {
        i16::MAX
    } else if x < i16::MIN as i32 {
        i16::MIN
    } else {
        x as i16
    }
}

/// Clamps `x` into `[-limit, limit]` (`limit` ≥ 0).
#[inline(always)]
pub const fn clamp_sym_i32(x: i32, limit: i32) -> i32 {
    if x > limit {
        limit
    } else if x < -limit {
        -limit
    } else {
        x
    }
}

/// `acc + a[0]·b[0] + a[1]·b[1] + a[2]·b[2] + a[3]·b[3]` of signed 16×16
/// products (host: widening casts). The caller guarantees that the sum and
/// every partial sum fit `i32` (the observer's rows: [`crate::observer`]
/// bounds its gains for that).
#[cfg(not(target_arch = "msp430"))]
#[inline(always)]
pub fn dot4_plus(acc: i32, a: [i16; 4], b: [i16; 4]) -> i32 {
    acc + mul_i16_i16(a[0], b[0])
        + mul_i16_i16(a[1], b[1])
        + mul_i16_i16(a[2], b[2])
        + mul_i16_i16(a[3], b[3])
}

/// [`dot4_plus`] on the F1xx hardware multiplier: `acc` preset into
/// RESHI:RESLO, four MACS (0x0136) / OP2 pairs accumulating into it, one
/// read: ~55 cycles against ~110 for four [`mul_i16_i16`] and the 32-bit
/// adds. Interrupts are masked around the whole sequence, as there.
#[cfg(target_arch = "msp430")]
#[allow(unsafe_code)]
#[inline(always)]
pub fn dot4_plus(acc: i32, a: [i16; 4], b: [i16; 4]) -> i32 {
    let mut lo = acc as u16;
    let mut hi = (acc >> 16) as u16;
    // SAFETY: MACS (0x0136), OP2 (0x0138), RESLO (0x013A), RESHI (0x013C)
    // are the F1xx multiplier's registers; RESLO/RESHI are writable and
    // are the accumulator MACS adds to (SLAU049 7.2). Interrupts masked and
    // SR restored as in `mul_i16_i16`; absolute-mode accesses only.
    unsafe {
        core::arch::asm!(
            "push r2",
            "dint",
            "nop",
            "mov {lo}, &{reslo}",
            "mov {hi}, &{reshi}",
            "mov {a0}, &{macs}",
            "mov {b0}, &{op2}",
            "mov {a1}, &{macs}",
            "mov {b1}, &{op2}",
            "mov {a2}, &{macs}",
            "mov {b2}, &{op2}",
            "mov {a3}, &{macs}",
            "mov {b3}, &{op2}",
            "mov &{reslo}, {lo}",
            "mov &{reshi}, {hi}",
            "pop r2",
            lo = inout(reg) lo,
            hi = inout(reg) hi,
            a0 = in(reg) a[0],
            b0 = in(reg) b[0],
            a1 = in(reg) a[1],
            b1 = in(reg) b[1],
            a2 = in(reg) a[2],
            b2 = in(reg) b[2],
            a3 = in(reg) a[3],
            b3 = in(reg) b[3],
            macs = const hwmult::MACS,
            op2 = const hwmult::OP2,
            reslo = const hwmult::RESLO,
            reshi = const hwmult::RESHI,
        );
    }
    (((hi as u32) << 16) | lo as u32) as i32
}

/// `sat_i16(x >> 15)` (host: the shift and the clamp).
#[cfg(not(target_arch = "msp430"))]
#[inline(always)]
pub fn sat_shr15(x: i32) -> i16 {
    sat_i16(x >> 15)
}

/// `sat_i16(x >> 15)` on the MSP430: the range test on the high word and
/// [`shr15_to_i16`], all 16-bit (LLVM turns the 32-bit `>> 15` and the
/// 32-bit compares into shift chains).
#[cfg(target_arch = "msp430")]
#[inline(always)]
pub fn sat_shr15(x: i32) -> i16 {
    sat_shr15_16bit(x)
}

/// The MSP430 form of [`sat_shr15`], compiled on both sides so the host
/// tests can compare it with the plain one: `x >> 15` overflows `i16`
/// exactly when `x ≥ 2^30` (high word ≥ 0x4000) or `x < −2^30` (high word
/// < −0x4000).
#[inline(always)]
pub fn sat_shr15_16bit(x: i32) -> i16 {
    let hi = (x >> 16) as i16;
    if hi >= 0x4000 {
        i16::MAX
    } else if hi < -0x4000 {
        i16::MIN
    } else {
        shr15_to_i16(x)
    }
}

/// `x << N`, saturated: exact for `x` in [−2^(31−N), 2^(31−N)), else
/// `(i32::MAX >> N) << N` (= 2^31 − 2^N) or `i32::MIN`, with the sign of
/// `x` (a plain `<<` would drop the high bits silently). The range test
/// looks at the high word only: two 16-bit compares and the constant shift.
#[inline(always)]
pub const fn shl_sat<const N: u32>(x: i32) -> i32 {
    let hi = (x >> 16) as i16;
    let max_hi = i16::MAX >> N;
    if hi > max_hi {
        (i32::MAX >> N) << N
    } else if hi < !max_hi {
        i32::MIN
    } else {
        x << N
    }
}

/// `a + b` saturated at the `i32` limits (`i32::saturating_add`).
#[cfg(not(target_arch = "msp430"))]
#[inline(always)]
pub fn add_sat(a: i32, b: i32) -> i32 {
    a.saturating_add(b)
}

/// `a + b` saturated at the `i32` limits, on the MSP430: `add`/`addc` and
/// a test of the overflow flag (V, SR bit 8), ~6 cycles without overflow,
/// against ~25 for LLVM's expansion of `saturating_add` (which computes
/// the carry and overflow with compares and a 15-bit shift chain).
#[cfg(target_arch = "msp430")]
#[allow(unsafe_code)]
#[inline(always)]
pub fn add_sat(a: i32, b: i32) -> i32 {
    let mut lo = a as u16;
    let mut hi = (a >> 16) as u16;
    // SAFETY: register-only arithmetic; on overflow the wrapped sign is the
    // opposite of the true one, so a negative wrapped high word means the
    // true sum is above i32::MAX.
    unsafe {
        core::arch::asm!(
            "add {bl}, {lo}",
            "addc {bh}, {hi}",
            "bit #256, r2",
            "jz 3f",
            "tst {hi}",
            "jn 4f",
            "clr {lo}",
            "mov #0x8000, {hi}",
            "jmp 3f",
            "4:",
            "mov #-1, {lo}",
            "mov #0x7fff, {hi}",
            "3:",
            lo = inout(reg) lo,
            hi = inout(reg) hi,
            bl = in(reg) b as u16,
            bh = in(reg) (b >> 16) as u16,
            options(pure, nomem, nostack),
        );
    }
    (((hi as u32) << 16) | lo as u32) as i32
}

/// Rounds an `f64` to the nearest integer at compile time (`f64::round` is
/// not usable in `const` on the MSRV).
pub const fn round_f64(x: f64) -> i64 {
    if x >= 0.0 {
        (x + 0.5) as i64
    } else {
        -((-x + 0.5) as i64)
    }
}

/// Compile-time conversion of an `f64` into a saturating `i16` constant.
pub const fn const_i16(x: f64) -> i16 {
    let r = round_f64(x);
    if r > i16::MAX as i64 {
        i16::MAX
    } else if r < i16::MIN as i64 {
        i16::MIN
    } else {
        r as i16
    }
}

/// Compile-time conversion of an `f64` into a saturating `i32` constant.
pub const fn const_i32(x: f64) -> i32 {
    let r = round_f64(x);
    if r > i32::MAX as i64 {
        i32::MAX
    } else if r < i32::MIN as i64 {
        i32::MIN
    } else {
        r as i32
    }
}

/// Speed from internal Q4 units to µm/s (wire unit): ×62.5.
#[inline(always)]
pub fn speed_q4_to_um_s(v: i16) -> i32 {
    mul_i16_i16(v, 125) >> 1
}

/// Speed from µm/s to internal Q4 units, saturating (configuration path).
pub fn speed_um_s_to_q4(v_um_s: i32) -> i16 {
    sat_i16(((v_um_s as i64 * 2) / 125) as i32)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn multiply_covers_the_full_i16_range() {
        assert_eq!(mul_i16_i16(i16::MIN, i16::MIN), 1 << 30);
        assert_eq!(mul_i16_i16(-300, 200), -60_000);
        assert_eq!(mul_shr(3, 3, 1), 5); // 4.5 rounds up
        assert_eq!(mul_shr(-3, 3, 1), -4); // -4.5 rounds towards +inf
    }

    #[test]
    fn divide_by_zero_or_overflow_saturates() {
        assert_eq!(div_u32_u16(10, 0), 65_535);
        assert_eq!(div_u32_u16(1_000_000, 4_000), 250);
        assert_eq!(div_u32_u16(u32::MAX, 65_535), 65_535);
        assert_eq!(div_u32_u16(65_536 * 7, 7), 65_535);
        assert_eq!(div_u32_u16(65_536 * 7 - 1, 7), 65_535);
        assert_eq!(div_u32_u16(65_536 * 7 - 8, 7), 65_534);
    }

    proptest::proptest! {
        #[test]
        fn divide_matches_exact_division(num: u32, den in 1u16..) {
            let exact = (num / den as u32).min(u16::MAX as u32);
            proptest::prop_assert_eq!(div_u32_u16(num, den), exact);
        }
    }

    #[test]
    fn sat_shr15_at_the_edges() {
        for x in [
            0,
            1,
            -1,
            (1 << 30) - 1,
            1 << 30,
            -(1 << 30),
            -(1 << 30) - 1,
            i32::MAX,
            i32::MIN,
            0x3FFF_8000,
            -0x4000_0001,
        ] {
            assert_eq!(sat_shr15_16bit(x), sat_i16(x >> 15), "{x:#x}");
            assert_eq!(sat_shr15(x), sat_i16(x >> 15), "{x:#x}");
        }
    }

    #[test]
    fn dot4_plus_by_hand() {
        assert_eq!(
            dot4_plus(1 << 14, [2, -3, 4, 5], [10, 20, -30, 40]),
            16_384 + 20 - 60 - 120 + 200
        );
        assert_eq!(
            dot4_plus(0, [i16::MIN, 0, 0, 0], [i16::MIN, 0, 0, 0]),
            1 << 30
        );
    }

    proptest::proptest! {
        #[test]
        fn sat_shr15_matches_the_shift(x: i32) {
            proptest::prop_assert_eq!(sat_shr15_16bit(x), sat_i16(x >> 15));
        }
    }

    #[test]
    fn shr15_matches_the_shift() {
        for x in [
            0,
            1,
            -1,
            32_767,
            32_768,
            -32_768,
            -32_769,
            (1 << 30) - 1,
            -(1 << 30),
            12_345_678,
            -7_654_321,
        ] {
            assert_eq!(shr15_to_i16(x) as i32, x >> 15, "{x}");
        }
    }

    #[test]
    fn split_multiply_matches_the_32_bit_one() {
        for (a, b) in [
            (0u16, 7u32),
            (2_000, 914_832),
            (65_535, u32::MAX),
            (3, 0x1_0001),
        ] {
            assert_eq!(mul_u16_u32(a, b), (a as u32).wrapping_mul(b));
        }
    }

    #[test]
    fn saturating_shift_is_exact_until_it_clamps() {
        assert_eq!(shl_sat::<4>(-5), -80);
        assert_eq!(shl_sat::<4>((1 << 27) - 1), i32::MAX - 15);
        assert_eq!(shl_sat::<4>(1 << 27), i32::MAX - 15);
        assert_eq!(shl_sat::<4>(-(1 << 27)), i32::MIN);
        assert_eq!(shl_sat::<4>(-(1 << 27) - 1), i32::MIN);
        assert_eq!(shl_sat::<4>(i32::MIN), i32::MIN);
        assert_eq!(shl_sat::<2>(i32::MAX), i32::MAX - 3);
        assert_eq!(shl_sat::<2>((1 << 29) - 1), i32::MAX - 3);
        assert_eq!(shl_sat::<2>(-(1 << 29)), i32::MIN);
        assert_eq!(add_sat(i32::MAX, 1), i32::MAX);
        assert_eq!(add_sat(i32::MIN, -1), i32::MIN);
        assert_eq!(add_sat(-7, 3), -4);
    }

    proptest::proptest! {
        #[test]
        fn saturating_shift_matches_wide_arithmetic(x: i32) {
            let wide = ((x as i64) << 4).clamp(i32::MIN as i64, (i32::MAX >> 4 << 4) as i64);
            proptest::prop_assert_eq!(shl_sat::<4>(x) as i64, wide);
            let wide = ((x as i64) << 2).clamp(i32::MIN as i64, (i32::MAX >> 2 << 2) as i64);
            proptest::prop_assert_eq!(shl_sat::<2>(x) as i64, wide);
        }
    }

    #[test]
    fn const_rounding_and_saturation() {
        assert_eq!(round_f64(2.5), 3);
        assert_eq!(round_f64(-2.5), -3);
        assert_eq!(const_i16(1e9), i16::MAX);
        assert_eq!(const_i16(-1e9), i16::MIN);
        assert_eq!(sat_i16(70_000), i16::MAX);
    }

    #[test]
    fn speed_conversions_round_trip() {
        assert_eq!(speed_q4_to_um_s(12_800), 800_000);
        assert_eq!(speed_um_s_to_q4(160_000), 2_560);
        assert_eq!(speed_um_s_to_q4(i32::MAX), i16::MAX);
    }
}
