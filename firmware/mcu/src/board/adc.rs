//! ADC12: the armature current, one conversion per PWM period.

use super::clock::delay_loops;
use super::timer_b::DRIVE_FORWARD;
use crate::reg::*;
use crate::rt;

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
pub(super) fn current_ma() -> i16 {
    let sum: u16;
    // SAFETY: ADC12MEM0..15 (0x0140..0x015E, `ADC12MEM0` + 2·i) are
    // readable words; their bits 15-12 are always 0 (SLAU049, ADC12MEMx), so
    // 16 × 4095 < 2^16 needs no mask. One `add &MEMi` per slot (3 cycles;
    // the indexed loop with the mask took ~9 per slot).
    unsafe {
        core::arch::asm!(
            "mov &0x0140, {sum}",
            "add &0x0142, {sum}",
            "add &0x0144, {sum}",
            "add &0x0146, {sum}",
            "add &0x0148, {sum}",
            "add &0x014a, {sum}",
            "add &0x014c, {sum}",
            "add &0x014e, {sum}",
            "add &0x0150, {sum}",
            "add &0x0152, {sum}",
            "add &0x0154, {sum}",
            "add &0x0156, {sum}",
            "add &0x0158, {sum}",
            "add &0x015a, {sum}",
            "add &0x015c, {sum}",
            "add &0x015e, {sum}",
            sum = out(reg) sum,
            options(nostack),
        );
    }
    const _: () = assert!(ADC12MEM0 == 0x0140 && ADC_SLOTS == 16);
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
