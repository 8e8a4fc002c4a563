//! Predecoded instructions, cached by address: the opcode fields, the
//! extension words, the cycle count and every PC-relative address worked
//! out once, so that the CPU's hot loop only looks them up. Only words the
//! bus promises never change ([`Bus::immutable`], flash without a
//! controller) are cached, so nothing needs invalidating; everything else
//! (code in RAM, invalid opcodes, rare operand forms) is marked
//! [`Op::Slow`] and runs through the CPU's general decoder.

use super::ops::{f1_cycles, f2_cycles};
use super::{Timing, PC, SR};
use crate::bus::Bus;

/// Handler index of a shape: bits 8..5 the class (4..15 a format-I
/// opcode; 0 RRC/SWPB/RRA/SXT, 1 PUSH/CALL, 2 jump, 3 RETI), bits 4..2
/// the source mode, bits 1..0 the destination mode (format I), the
/// format-II operation, or (class 2) bits 2..0 the jump condition.
pub(crate) const fn index(class: u16, src: Mode, low: u16) -> u16 {
    class << 5 | (src as u16) << 2 | low
}

/// Destination modes of format I, as the low bits of the index.
pub(crate) const DST_REG: u16 = 0;
pub(crate) const DST_ABS: u16 = 1;
pub(crate) const DST_IDX: u16 = 2;

/// What a cache slot holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub(crate) enum Op {
    /// Not looked at yet.
    #[default]
    Unknown,
    /// Run by the general decoder.
    Slow,
    /// Format I: MOV .. AND, the opcode nibble in [`Decoded::code`].
    Dual,
    /// RRC, SWPB, RRA, SXT (format II codes 0..3) on `src` as a location.
    Unary,
    Push,
    Call,
    Reti,
    /// Conditional or unconditional jump: condition in `code`, target in
    /// `src.val`.
    Jump,
}

/// Where an operand is, with the PC-relative forms already resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(u8)]
pub(crate) enum Mode {
    /// A register (`reg`).
    #[default]
    Reg,
    /// A value known at decode time (constant generator, `#N`, or PC as a
    /// source): `val`.
    Imm,
    /// Memory at a fixed address `val` (`&EDE`, `EDE`, `@PC`).
    Abs,
    /// `@Rn`
    Ind,
    /// `@Rn+`, incrementing by `val`.
    IndInc,
    /// `X(Rn)` with X = `val`.
    Idx,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Operand {
    pub mode: Mode,
    pub reg: u8,
    pub val: u16,
}

/// One instruction as the decoder works it out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Wide {
    pub op: Op,
    /// Format-I opcode nibble, format-II opcode, or jump condition.
    pub code: u8,
    pub byte: bool,
    pub cycles: u8,
    /// Address of the next instruction (PC after the fetch).
    pub next: u16,
    /// Index of its handler in the CPU's table (its shape).
    pub handler: u16,
    pub src: Operand,
    pub dst: Operand,
}

/// One instruction, ready to run, in one 64-bit word (the cache's working
/// set is what the hot loop waits for, and a word travels in a register):
/// bits 0..8 the [`Op`], 8..12 the source and 12..16 the destination
/// register, 16..25 the handler index, 25 the byte flag, 26 whether it
/// writes SR as a whole (SR as destination, RETI: GIE and CPUOFF may
/// change), 27..29 the length in words less one, 29..32 the cycles, 32..48 the
/// source value, address, index or jump target, 48..64 the destination
/// address or index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[repr(transparent)]
pub(crate) struct Decoded(u64);

impl Decoded {
    pub(crate) const SLOW: Self = Self(Op::Slow as u64);

    fn pack(pc: u16, w: &Wide) -> Self {
        let words = u64::from(w.next.wrapping_sub(pc) / 2);
        Self(
            w.op as u64
                | u64::from(w.src.reg) << 8
                | u64::from(w.dst.reg) << 12
                | u64::from(w.handler) << 16
                | u64::from(w.byte) << 25
                | u64::from(w.writes_sr()) << 26
                | (words - 1) << 27
                | u64::from(w.cycles) << 29
                | u64::from(w.src.val) << 32
                | u64::from(w.dst.val) << 48,
        )
    }

    #[inline(always)]
    pub fn is_unknown(self) -> bool {
        self.0 as u8 == Op::Unknown as u8
    }

    #[inline(always)]
    pub fn is_slow(self) -> bool {
        self.0 as u8 == Op::Slow as u8
    }

    #[inline(always)]
    pub fn handler(self) -> usize {
        (self.0 >> 16) as usize & 0x01FF
    }

    /// Whether it writes SR as a whole (may change GIE or CPUOFF).
    #[inline(always)]
    pub fn writes_sr(self) -> bool {
        self.0 & 1 << 26 != 0
    }

    #[inline(always)]
    pub fn byte(self) -> bool {
        self.0 & 1 << 25 != 0
    }

    /// Address of the next instruction, for this one at `pc`.
    #[inline(always)]
    pub fn next(self, pc: u16) -> u16 {
        pc.wrapping_add(2 + 2 * ((self.0 >> 27) as u16 & 3))
    }

    #[inline(always)]
    pub fn cycles(self) -> u64 {
        (self.0 >> 29) & 7
    }

    #[inline(always)]
    pub fn sreg(self) -> usize {
        (self.0 >> 8) as usize & 15
    }

    #[inline(always)]
    pub fn dreg(self) -> usize {
        (self.0 >> 12) as usize & 15
    }

    #[inline(always)]
    pub fn sval(self) -> u16 {
        (self.0 >> 32) as u16
    }

    #[inline(always)]
    pub fn dval(self) -> u16 {
        (self.0 >> 48) as u16
    }
}

impl Wide {
    /// SR as the destination register (format I) or RETI: the one way an
    /// instruction the cache holds changes GIE or CPUOFF (format II on SR
    /// runs through the general decoder).
    fn writes_sr(&self) -> bool {
        match self.op {
            Op::Reti => true,
            Op::Dual => self.dst.mode == Mode::Reg && usize::from(self.dst.reg) == SR,
            _ => false,
        }
    }
}

const SLOW: Wide = Wide {
    op: Op::Slow,
    code: 0,
    byte: false,
    cycles: 0,
    next: 0,
    handler: 0,
    src: Operand {
        mode: Mode::Reg,
        reg: 0,
        val: 0,
    },
    dst: Operand {
        mode: Mode::Reg,
        reg: 0,
        val: 0,
    },
};

/// The cache: one slot per word address, allocated on first use.
#[derive(Clone, Default)]
pub(crate) struct Cache {
    /// One slot per word address (indexed by a `u16` shifted right: no
    /// bounds check).
    slots: Option<Box<[Decoded; 0x8000]>>,
    /// Whose cycle table the decodings carry.
    timing: Option<Timing>,
}

impl std::fmt::Debug for Cache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let n = self
            .slots
            .as_ref()
            .map_or(0, |s| s.iter().filter(|d| !d.is_unknown()).count());
        write!(f, "Cache({n} decoded)")
    }
}

impl Cache {
    /// The slots, for decodings under `timing` (emptied if they carry
    /// another table).
    #[inline]
    pub fn slots(&mut self, timing: Timing) -> &mut [Decoded; 0x8000] {
        if self.timing != Some(timing) {
            self.slots = None;
            self.timing = Some(timing);
        }
        self.slots.get_or_insert_with(|| {
            vec![Decoded::default(); 0x8000]
                .into_boxed_slice()
                .try_into()
                .expect("0x8000 slots")
        })
    }
}

/// The decoding of the instruction at `pc` (even) from `slots`, decoding
/// it first if needed.
#[inline(always)]
pub(crate) fn lookup<B: Bus>(
    slots: &mut [Decoded; 0x8000],
    bus: &mut B,
    timing: Timing,
    pc: u16,
) -> Decoded {
    let i = usize::from(pc >> 1);
    let d = slots[i];
    if !d.is_unknown() {
        return d;
    }
    let d = decode_slot(bus, timing, pc);
    slots[i] = d;
    d
}

#[inline(never)]
fn decode_slot<B: Bus>(bus: &mut B, timing: Timing, pc: u16) -> Decoded {
    match decode(bus, timing, pc) {
        w if w.op == Op::Slow => Decoded::SLOW,
        w => Decoded::pack(pc, &w),
    }
}

/// Decodes the instruction at `pc`, or [`Op::Slow`].
pub(crate) fn decode<B: Bus>(bus: &mut B, timing: Timing, pc: u16) -> Wide {
    // Up to three words, all of them unchangeable and inside the address
    // space.
    if pc > 0xFFFA || !(0..3).all(|k| bus.immutable(pc + 2 * k)) {
        return SLOW;
    }
    let Ok(ins) = bus.fetch(pc) else {
        return SLOW;
    };
    let mut at = pc.wrapping_add(2);
    let mut word = |bus: &mut B| -> Option<u16> {
        let w = bus.fetch(at).ok()?;
        at += 2;
        Some(w)
    };
    let d = match ins >> 12 {
        0x1 => format2(bus, timing, ins, pc, &mut word),
        0x2 | 0x3 => {
            let off = (((ins & 0x03FF) << 6) as i16 >> 5) as u16;
            Some(Wide {
                op: Op::Jump,
                code: ((ins >> 10) & 7) as u8,
                handler: index(2, Mode::Reg, (ins >> 10) & 7),
                cycles: 2,
                src: Operand {
                    mode: Mode::Imm,
                    reg: 0,
                    val: pc.wrapping_add(2).wrapping_add(off),
                },
                ..SLOW
            })
        }
        0x4..=0xF => format1(bus, timing, ins, pc, &mut word),
        _ => None,
    };
    match d {
        Some(mut d) => {
            d.next = at;
            d
        }
        None => SLOW,
    }
}

/// Source operand `a_s`/`reg` whose extension word (if any) is the next
/// one `word` gives; `ext_at` is that word's address.
fn source<B: Bus>(
    bus: &mut B,
    a_s: u16,
    reg: usize,
    byte: bool,
    ext_at: u16,
    word: &mut impl FnMut(&mut B) -> Option<u16>,
) -> Option<Operand> {
    let mask = if byte { 0xFF } else { 0xFFFF };
    let op = |mode, val| Operand {
        mode,
        reg: reg as u8,
        val,
    };
    if reg == 3 {
        return Some(op(Mode::Imm, [0, 1, 2, 0xFFFF][a_s as usize] & mask));
    }
    if reg == SR && a_s >= 2 {
        return Some(op(Mode::Imm, if a_s == 2 { 4 } else { 8 }));
    }
    Some(match (a_s, reg) {
        // PC as a source reads the address of the word after the opcode.
        (0, PC) => op(Mode::Imm, ext_at & mask),
        (0, _) => op(Mode::Reg, 0),
        (1, PC) => op(Mode::Abs, word(bus)?.wrapping_add(ext_at)),
        (1, SR) => op(Mode::Abs, word(bus)?),
        (1, _) => op(Mode::Idx, word(bus)?),
        (2, PC) => op(Mode::Abs, ext_at),
        (2, _) => op(Mode::Ind, 0),
        (_, PC) => {
            // #N: the extension word read as a byte or a word (flash: no
            // side effect, never changes).
            let w = word(bus)?;
            op(Mode::Imm, w & mask)
        }
        (_, _) => op(Mode::IndInc, if byte && reg != 1 { 1 } else { 2 }),
    })
}

fn format1<B: Bus>(
    bus: &mut B,
    timing: Timing,
    ins: u16,
    pc: u16,
    word: &mut impl FnMut(&mut B) -> Option<u16>,
) -> Option<Wide> {
    let sreg = ((ins >> 8) & 15) as usize;
    let ad = (ins >> 7) & 1;
    let byte = ins & 0x0040 != 0;
    let a_s = (ins >> 4) & 3;
    let dreg = (ins & 15) as usize;
    let src_ext = u16::from(a_s == 1 && sreg != 3 || a_s == 3 && sreg == PC);
    let src = source(bus, a_s, sreg, byte, pc.wrapping_add(2), word)?;
    let dst = if ad == 0 {
        Operand {
            mode: Mode::Reg,
            reg: dreg as u8,
            val: 0,
        }
    } else {
        let ext_at = pc.wrapping_add(2 + 2 * src_ext);
        let x = word(bus)?;
        match dreg {
            PC => Operand {
                mode: Mode::Abs,
                reg: 0,
                val: x.wrapping_add(ext_at),
            },
            SR | 3 => Operand {
                mode: Mode::Abs,
                reg: 0,
                val: x,
            },
            _ => Operand {
                mode: Mode::Idx,
                reg: dreg as u8,
                val: x,
            },
        }
    };
    let low = match dst.mode {
        Mode::Reg => DST_REG,
        Mode::Abs => DST_ABS,
        _ => DST_IDX,
    };
    Some(Wide {
        op: Op::Dual,
        code: (ins >> 12) as u8,
        handler: index(ins >> 12, src.mode, low),
        byte,
        cycles: f1_cycles(timing, ins) as u8,
        src,
        dst,
        ..SLOW
    })
}

fn format2<B: Bus>(
    bus: &mut B,
    timing: Timing,
    ins: u16,
    pc: u16,
    word: &mut impl FnMut(&mut B) -> Option<u16>,
) -> Option<Wide> {
    let op = (ins >> 7) & 7;
    let byte = ins & 0x0040 != 0;
    let a_s = (ins >> 4) & 3;
    let reg = (ins & 15) as usize;
    if op == 7 || ins & 0xFC00 != 0x1000 {
        return None;
    }
    if op == 6 {
        return (ins == 0x1300).then_some(Wide {
            op: Op::Reti,
            handler: index(3, Mode::Reg, 0),
            cycles: 5,
            ..SLOW
        });
    }
    if byte && matches!(op, 1 | 3 | 5) {
        return None;
    }
    let src = source(bus, a_s, reg, byte, pc.wrapping_add(2), word)?;
    let (kind, handler) = match op {
        4 => (Op::Push, index(1, src.mode, 0)),
        5 => (Op::Call, index(1, src.mode, 1)),
        _ => {
            // The operand is also the destination: registers other than
            // PC, SR and the constant generator, or memory at an address
            // the decoder can state (not @PC, not #N).
            let ok = match (src.mode, a_s) {
                (Mode::Reg, _) => !matches!(reg, PC | SR | 3),
                (Mode::Abs, 1) | (Mode::Ind | Mode::IndInc | Mode::Idx, _) => true,
                _ => false,
            };
            if !ok {
                return None;
            }
            (Op::Unary, index(0, src.mode, op))
        }
    };
    Some(Wide {
        op: kind,
        handler,
        code: op as u8,
        byte,
        cycles: f2_cycles(timing, ins) as u8,
        src,
        ..SLOW
    })
}
