//! The F1xx 16 × 16 hardware multiplier at 0x0130 (SLAU049 chapter 7):
//! MPY, MPYS, MAC, MACS select the operation by the address operand 1 is
//! written to; writing OP2 starts it, and the result is ready for the next
//! instruction (no wait states on the x1xx).

/// Register offsets from 0x0130.
pub const BASE: u16 = 0x0130;

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HwMult {
    op1: u16,
    op2: u16,
    /// 0 = MPY, 2 = MPYS, 4 = MAC, 6 = MACS (the register offset).
    mode: u16,
    res: u32,
    sumext: u16,
}

impl HwMult {
    pub fn contains(addr: u16) -> bool {
        (BASE..BASE + 0x10).contains(&addr)
    }

    pub fn read(&self, addr: u16) -> u16 {
        match addr - BASE {
            0..=6 => self.op1,
            8 => self.op2,
            0xA => self.res as u16,
            0xC => (self.res >> 16) as u16,
            _ => self.sumext,
        }
    }

    pub fn write(&mut self, addr: u16, v: u16) {
        match addr - BASE {
            off @ (0 | 2 | 4 | 6) => {
                self.op1 = v;
                self.mode = off;
            }
            8 => {
                self.op2 = v;
                self.multiply();
            }
            0xA => self.res = (self.res & 0xFFFF_0000) | u32::from(v),
            0xC => self.res = (self.res & 0xFFFF) | (u32::from(v) << 16),
            // SUMEXT is read-only; the write is ignored, as on the chip.
            _ => {}
        }
    }

    fn multiply(&mut self) {
        let signed = self.mode & 2 != 0;
        let product = if signed {
            (i32::from(self.op1 as i16) * i32::from(self.op2 as i16)) as u32
        } else {
            u32::from(self.op1) * u32::from(self.op2)
        };
        match self.mode {
            0 => {
                self.res = product;
                self.sumext = 0;
            }
            2 => {
                self.res = product;
                self.sumext = if product & 0x8000_0000 != 0 {
                    0xFFFF
                } else {
                    0
                };
            }
            4 => {
                let (r, carry) = self.res.overflowing_add(product);
                self.res = r;
                self.sumext = u16::from(carry);
            }
            _ => {
                self.res = self.res.wrapping_add(product);
                self.sumext = if self.res & 0x8000_0000 != 0 {
                    0xFFFF
                } else {
                    0
                };
            }
        }
    }
}
