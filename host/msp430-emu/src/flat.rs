//! The bus mspdebug 0.22's simulator offers: 64 KB of plain memory erased
//! to 0xFF (peripheral addresses no model claims behave as RAM) with the
//! hardware multiplier at 0x0130. The differential test runs the same
//! image on this and on mspdebug.

use crate::bus::{Bus, BusError, Irq};
use crate::elf::Image;
use crate::hwmult::HwMult;

pub struct FlatBus {
    pub mem: Vec<u8>,
    pub hwmult: HwMult,
}

impl Default for FlatBus {
    fn default() -> Self {
        Self {
            mem: vec![0xFF; 0x1_0000],
            hwmult: HwMult::default(),
        }
    }
}

impl FlatBus {
    pub fn with_image(image: &Image) -> Self {
        let mut bus = Self::default();
        for c in &image.chunks {
            let a = usize::from(c.addr);
            bus.mem[a..a + c.bytes.len()].copy_from_slice(&c.bytes);
        }
        bus
    }

    fn word(&self, addr: u16) -> u16 {
        let a = usize::from(addr);
        u16::from_le_bytes([self.mem[a], self.mem[(a + 1) & 0xFFFF]])
    }
}

impl Bus for FlatBus {
    fn read8(&mut self, addr: u16, _now: u64) -> Result<u8, BusError> {
        if HwMult::contains(addr) {
            let w = self.hwmult.read(addr & !1);
            return Ok(if addr & 1 == 0 {
                w as u8
            } else {
                (w >> 8) as u8
            });
        }
        Ok(self.mem[usize::from(addr)])
    }
    fn read16(&mut self, addr: u16, _now: u64) -> Result<u16, BusError> {
        if HwMult::contains(addr) {
            return Ok(self.hwmult.read(addr));
        }
        Ok(self.word(addr))
    }
    fn write8(&mut self, addr: u16, value: u8, _now: u64) -> Result<(), BusError> {
        self.mem[usize::from(addr)] = value;
        if HwMult::contains(addr) {
            self.hwmult.write(addr & !1, u16::from(value));
        }
        Ok(())
    }
    fn write16(&mut self, addr: u16, value: u16, _now: u64) -> Result<(), BusError> {
        let a = usize::from(addr);
        self.mem[a] = value as u8;
        self.mem[(a + 1) & 0xFFFF] = (value >> 8) as u8;
        if HwMult::contains(addr) {
            self.hwmult.write(addr, value);
        }
        Ok(())
    }
    fn fetch(&mut self, addr: u16) -> Result<u16, BusError> {
        if addr < 0x0200 {
            return Err(BusError::Execute { addr });
        }
        Ok(self.word(addr))
    }
    fn pending(&self) -> Option<Irq> {
        None
    }
    fn acknowledge(&mut self, _vector: u8, _now: u64) {}
}
