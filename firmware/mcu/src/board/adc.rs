//! ADC12: the armature current, one conversion per PWM period.

use sledge_core::BurstSource;

use super::clock::delay_loops;
use super::timer_b::DRIVE_FORWARD;
use super::IrqCell;
use crate::hwmult::mul_u16_hi;
use crate::reg::*;
use sledge_core::io::PWM_PERIOD_COUNTS;

/// Number of conversion memories used as a ring: one conversion per PWM
/// period, so the sum covers the last 16 periods (0.8 ms).
const ADC_SLOTS: usize = 16;
const _: () = assert!(ADC_SLOTS == ADC12MEM.len() && ADC_SLOTS == ADC12MCTL.len());

/// The reference needs ~17 ms to settle before the first valid sample
/// (SLAS272); 40,000 loop passes are longer than that at any DCO setting.
const REF_SETTLE_LOOPS: u16 = 40_000;

/// ADC12 in repeat-sequence mode over MEM0..MEM15, all on A0 against the
/// internal 2.5 V reference, one conversion per TB.OUT1 rising edge. No
/// interrupt: the tick reads the 16 memories directly.
/// ADC12CTL0 while converting (ENC added to start).
const CTL0_ON: u16 = SHT0_16 | REF2_5V | REFON | ADC12ON;

pub fn init_adc() {
    ADC12CTL0.write(0);
    for (i, mctl) in ADC12MCTL.iter().enumerate() {
        let eos = if i == ADC_SLOTS - 1 { MCTL_EOS } else { 0 };
        mctl.write(MCTL_SREF_VREF | MCTL_INCH_A0 | eos);
    }
    ADC12CTL1.write(SHS_TBOUT1 | SHP | CONSEQ_REPEAT_SEQUENCE);
    ADC12IE.write(0);
    ADC12CTL0.write(CTL0_ON);
    delay_loops(REF_SETTLE_LOOPS);
    ADC12CTL0.write(CTL0_ON | ENC);
}

/// A current burst in the conversion memories (`Command::CaptureBurst`):
/// Timer_B counts from the step to the first sample; `None` while the
/// memories are the running ring of [`current_ma`].
static BURST_COUNTS: IrqCell<Option<u16>> = IrqCell::new(None);

/// The tick that applied a burst's voltage step, right after [`super::apply`]
/// (interrupts masked): the running sequence stops at once (SLAU049
/// 17.2.7.6: CONSEQ = 0, then ENC reset) and one sequence MEM0..15 starts,
/// one conversion per TB1 edge (per PWM period) from now: the 16 samples
/// of the burst, kept there until [`burst_release`]. At full duty the step
/// is the bridge write itself; TB1's compare is latched at TBR = 0 (CLLD),
/// so the first edge is the next period's at the new TBCCR1 (from rest the
/// old one is at 1).
pub fn burst_arm() {
    let tbr = TBR.read();
    let ccr1 = TBCCR1.read();
    ADC12CTL1.write(SHS_TBOUT1 | SHP);
    ADC12CTL0.write(CTL0_ON);
    ADC12CTL1.write(SHS_TBOUT1 | SHP | CONSEQ_SEQUENCE);
    ADC12CTL0.write(CTL0_ON | ENC);
    let period = PWM_PERIOD_COUNTS.unsigned_abs();
    let counts = if tbr < 1 {
        1 - tbr
    } else {
        period.saturating_sub(tbr) + ccr1
    };
    BURST_COUNTS.set(Some(counts));
}

/// Back to the running ring once the burst's frames are out (main loop).
pub fn burst_release() {
    if BURST_COUNTS.get().is_none() {
        return;
    }
    BURST_COUNTS.set(None);
    ADC12CTL0.write(CTL0_ON);
    ADC12CTL1.write(SHS_TBOUT1 | SHP | CONSEQ_REPEAT_SEQUENCE);
    ADC12CTL0.write(CTL0_ON | ENC);
}

/// mA per ADC count, Q16: 0.7359 mA (see [`MA_PER_SUM_Q16`]).
const MA_PER_COUNT_Q16: u16 = 48_227;
/// ns per Timer_B count (SMCLK 8 MHz) and the sample-and-hold time after
/// the trigger (SHT0_16: 16 ADC12OSC clocks, ~3.2 µs).
const NS_PER_COUNT: i32 = 125;
const SAMPLE_HOLD_NS: i32 = 3_200;

/// The burst in the conversion memories, for `Device::poll_transmit_from`.
pub struct AdcBurst;

impl BurstSource for AdcBurst {
    fn timing(&self) -> Option<(i32, u32)> {
        let counts = BURST_COUNTS.get()?;
        let period_ns = NS_PER_COUNT as u32 * PWM_PERIOD_COUNTS.unsigned_abs() as u32;
        Some((i32::from(counts) * NS_PER_COUNT + SAMPLE_HOLD_NS, period_ns))
    }

    fn current_ma(&self, index: u8) -> i16 {
        let raw = ADC12MEM
            .get(usize::from(index))
            .map_or(0, |m| m.read() & 0x0FFF);
        let ma = mul_u16_hi(raw, MA_PER_COUNT_Q16) as i16;
        if DRIVE_FORWARD.get() {
            ma
        } else {
            -ma
        }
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
    // SAFETY: reads of ADC12MEM0..15, readable words whose bits 15-12 are
    // always 0 (SLAU049, ADC12MEMx), so 16 × 4095 < 2^16 needs no mask.
    // One `add &MEMi` per slot (3 cycles; the indexed loop with the mask
    // took ~9 per slot).
    unsafe {
        core::arch::asm!(
            "mov &{m0}, {sum}",
            "add &{m1}, {sum}",
            "add &{m2}, {sum}",
            "add &{m3}, {sum}",
            "add &{m4}, {sum}",
            "add &{m5}, {sum}",
            "add &{m6}, {sum}",
            "add &{m7}, {sum}",
            "add &{m8}, {sum}",
            "add &{m9}, {sum}",
            "add &{m10}, {sum}",
            "add &{m11}, {sum}",
            "add &{m12}, {sum}",
            "add &{m13}, {sum}",
            "add &{m14}, {sum}",
            "add &{m15}, {sum}",
            m0 = const ADC12MEM[0].addr(),
            m1 = const ADC12MEM[1].addr(),
            m2 = const ADC12MEM[2].addr(),
            m3 = const ADC12MEM[3].addr(),
            m4 = const ADC12MEM[4].addr(),
            m5 = const ADC12MEM[5].addr(),
            m6 = const ADC12MEM[6].addr(),
            m7 = const ADC12MEM[7].addr(),
            m8 = const ADC12MEM[8].addr(),
            m9 = const ADC12MEM[9].addr(),
            m10 = const ADC12MEM[10].addr(),
            m11 = const ADC12MEM[11].addr(),
            m12 = const ADC12MEM[12].addr(),
            m13 = const ADC12MEM[13].addr(),
            m14 = const ADC12MEM[14].addr(),
            m15 = const ADC12MEM[15].addr(),
            sum = out(reg) sum,
            options(nostack),
        );
    }
    let ma = mul_u16_hi(sum, MA_PER_SUM_Q16) as i16;
    if DRIVE_FORWARD.get() {
        ma
    } else {
        -ma
    }
}
