//! ADC12 (SLAU049 chapter 17), the parts a triggered-sequence design uses:
//! single-channel, sequence, repeat-single and repeat-sequence modes with
//! the pulse sample mode (SHP = 1) started by ADC12SC or a Timer_B output
//! edge, the sample-and-hold time from SHT0/SHT1 on ADC12CLK, 13 clocks of
//! conversion, MEM0..15 with their interrupt flags, and the 1.5 V / 2.5 V
//! internal reference or AVCC as VR+. The analog inputs are set by the
//! board; the reference settles at once (the image waits for it anyway).

use crate::bus::BusError;

/// ADC12OSC, Hz (SLAS272: 3.7-6.3 MHz, typically 5 MHz).
pub const ADC12OSC_HZ: u64 = 5_000_000;
/// AVCC of the board, mV.
pub const AVCC_MV: u32 = 3_300;

pub const CTL0: u16 = 0x01A0;
pub const CTL1: u16 = 0x01A2;
pub const IFG: u16 = 0x01A4;
pub const IE: u16 = 0x01A6;
pub const IV: u16 = 0x01A8;
pub const MEM0: u16 = 0x0140;
pub const MCTL0: u16 = 0x0080;

const ENC: u16 = 0x0002;
const ADC12SC: u16 = 0x0001;
const ADC12ON: u16 = 0x0010;
const REFON: u16 = 0x0020;
const REF2_5V: u16 = 0x0040;
const MSC: u16 = 0x0080;
const SHP: u16 = 0x0200;

#[derive(Debug, Clone, Default)]
pub struct Adc12 {
    ctl0: u16,
    ctl1: u16,
    ifg: u16,
    ie: u16,
    mem: [u16; 16],
    mctl: [u8; 16],
    /// Next conversion memory.
    next: usize,
    /// Conversion in progress: (memory, completion time, input mV).
    busy: Option<(usize, u64)>,
    /// Analog input levels A0..A7, mV.
    pub input_mv: [u32; 8],
    /// Triggers that came while a conversion was running (ADC12TOV).
    pub trigger_overflows: u64,
    pub conversions: u64,
}

impl Adc12 {
    /// ADC12CLK period, ps (ADC12OSC / ADC12DIV; other sources are errors
    /// at configuration).
    fn clk_ps(&self) -> u64 {
        let div = u64::from((self.ctl1 >> 5) & 7) + 1;
        1_000_000_000_000 / ADC12OSC_HZ * div
    }

    fn sht_clocks(&self, mem: usize) -> u64 {
        let code = if mem < 8 {
            (self.ctl0 >> 8) & 15
        } else {
            self.ctl0 >> 12
        };
        match code {
            0 => 4,
            1 => 8,
            2 => 16,
            3 => 32,
            4 => 64,
            5 => 96,
            6 => 128,
            7 => 192,
            8 => 256,
            9 => 384,
            10 => 512,
            11 => 768,
            _ => 1024,
        }
    }

    /// Sample-and-hold source: 0 ADC12SC, 1 TA1, 2 TB0, 3 TB1.
    pub fn shs(&self) -> u16 {
        (self.ctl1 >> 10) & 3
    }

    fn ready(&self) -> bool {
        self.ctl0 & (ENC | ADC12ON) == ENC | ADC12ON
    }

    /// A rising edge of the sample-and-hold trigger at `t`.
    pub fn trigger(&mut self, t: u64) {
        if !self.ready() {
            return;
        }
        if self.busy.is_some() {
            self.trigger_overflows += 1;
            return;
        }
        let m = self.next;
        let done = t + (self.sht_clocks(m) + 13) * self.clk_ps();
        self.busy = Some((m, done));
    }

    pub fn next_event(&self) -> Option<u64> {
        self.busy.map(|(_, t)| t)
    }

    /// Completes a conversion due by `t`.
    pub fn advance(&mut self, t: u64) {
        let Some((m, done)) = self.busy else { return };
        if done > t {
            return;
        }
        self.busy = None;
        let mctl = self.mctl[m];
        let ch = usize::from(mctl & 0x0F);
        let vin = if ch < 8 { self.input_mv[ch] } else { 0 };
        let vref = if (mctl >> 4) & 7 == 0 {
            AVCC_MV
        } else if self.ctl0 & REF2_5V != 0 {
            2_500
        } else {
            1_500
        };
        let code = if self.ctl0 & REFON == 0 && (mctl >> 4) & 7 != 0 {
            0
        } else {
            (u64::from(vin) * 4096 / u64::from(vref)).min(4095) as u16
        };
        self.mem[m] = code;
        self.ifg |= 1 << m;
        self.conversions += 1;
        let conseq = (self.ctl1 >> 1) & 3;
        let start = usize::from(self.ctl1 >> 12);
        let eos = mctl & 0x80 != 0;
        self.next = match conseq {
            // Single channel: done; the repeat mode stays on it.
            0 | 2 => m,
            _ if eos => start,
            _ => (m + 1) & 15,
        };
        if conseq == 1 && eos {
            // A sequence ends at EOS until ENC is toggled.
            self.ctl0 &= !ENC;
        }
        if conseq == 0 {
            self.ctl0 &= !ENC;
        }
    }

    pub fn irq(&self) -> bool {
        self.ifg & self.ie != 0
    }

    pub fn read16(&mut self, addr: u16) -> Result<u16, BusError> {
        Ok(match addr {
            CTL0 => self.ctl0,
            CTL1 => self.ctl1 | if self.busy.is_some() { 1 } else { 0 },
            IFG => self.ifg,
            IE => self.ie,
            IV => {
                let x = self.ifg & self.ie;
                if x == 0 {
                    0
                } else {
                    let i = x.trailing_zeros() as u16;
                    self.ifg &= !(1 << i);
                    6 + 2 * i
                }
            }
            _ if (MEM0..MEM0 + 32).contains(&addr) => {
                let i = usize::from((addr - MEM0) / 2);
                self.ifg &= !(1 << i);
                self.mem[i]
            }
            _ => return Err(BusError::Unimplemented { addr, write: false }),
        })
    }

    pub fn write16(&mut self, addr: u16, v: u16, t: u64) -> Result<(), BusError> {
        match addr {
            CTL0 => {
                if v & MSC != 0 {
                    return Err(BusError::Peripheral {
                        addr,
                        why: "multiple sample-and-conversion (MSC) is not modelled".into(),
                    });
                }
                let start = v & ADC12SC != 0 && self.shs() == 0;
                self.ctl0 = v & !ADC12SC;
                if !self.ready() {
                    self.busy = None;
                }
                if start {
                    self.trigger(t);
                }
            }
            CTL1 => {
                // CONSEQx may change with ENC set (SLAU049 17.2.7.6: CONSEQ
                // = 0 and then ENC reset stop any mode at once); the other
                // bits only with ENC reset.
                const CONSEQ: u16 = 0x0006;
                if self.ctl0 & ENC != 0 && (v ^ self.ctl1) & !CONSEQ & !1 == 0 {
                    self.ctl1 = (self.ctl1 & !CONSEQ) | (v & CONSEQ);
                    return Ok(());
                }
                if self.ctl0 & ENC != 0 {
                    return Err(BusError::Peripheral {
                        addr,
                        why: "ADC12CTL1 written with ENC set (SLAU049: ignored by the chip)".into(),
                    });
                }
                if v & SHP == 0 || (v >> 3) & 3 != 0 {
                    return Err(BusError::Peripheral {
                        addr,
                        why: "only the pulse sample mode (SHP = 1) on ADC12OSC is modelled".into(),
                    });
                }
                self.ctl1 = v & !1;
                self.next = usize::from(v >> 12);
            }
            IFG => self.ifg = v,
            IE => self.ie = v,
            _ if (MEM0..MEM0 + 32).contains(&addr) => {
                self.mem[usize::from((addr - MEM0) / 2)] = v & 0x0FFF
            }
            _ => return Err(BusError::Unimplemented { addr, write: true }),
        }
        Ok(())
    }

    pub fn read_mctl(&self, i: usize) -> u8 {
        self.mctl[i]
    }

    pub fn write_mctl(&mut self, i: usize, v: u8) -> Result<(), BusError> {
        if self.ctl0 & ENC != 0 {
            return Err(BusError::Peripheral {
                addr: MCTL0 + i as u16,
                why: "ADC12MCTLx written with ENC set (ignored by the chip)".into(),
            });
        }
        self.mctl[i] = v;
        Ok(())
    }
}
