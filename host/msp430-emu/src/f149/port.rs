//! Digital I/O ports P1..P6 (SLAU049 chapter 9): PxIN from the pins the
//! board drives, PxOUT/PxDIR/PxSEL, and for P1/P2 the edge-select,
//! interrupt-flag and interrupt-enable registers.

#[derive(Debug, Clone, Copy, Default)]
pub struct Port {
    /// Levels the outside world drives on the pins.
    pub pins: u8,
    pub out: u8,
    pub dir: u8,
    pub sel: u8,
    pub ifg: u8,
    pub ies: u8,
    pub ie: u8,
}

impl Port {
    /// What PxIN reads: the driven level on inputs, the output latch on
    /// outputs (the pin follows the latch).
    pub fn input(&self) -> u8 {
        (self.pins & !self.dir) | (self.out & self.dir)
    }

    /// Level on the pin seen from outside: the output latch where the pin
    /// is an output, else what the board drives.
    pub fn level(&self, bit: u8) -> bool {
        self.input() & (1 << bit) != 0
    }

    /// The board drives `bit` to `level`; sets PxIFG on the selected edge
    /// (P1/P2 only: the caller ignores `ifg` elsewhere).
    pub fn drive(&mut self, bit: u8, level: bool) {
        let m = 1 << bit;
        let before = self.input() & m != 0;
        if level {
            self.pins |= m;
        } else {
            self.pins &= !m;
        }
        let after = self.input() & m != 0;
        if before != after && self.sel & m == 0 {
            let falling = self.ies & m != 0;
            if after != falling {
                self.ifg |= m;
            }
        }
    }

    pub fn irq(&self) -> bool {
        self.ifg & self.ie != 0
    }
}
