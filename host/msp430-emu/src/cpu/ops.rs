//! The instruction set's arithmetic and timing as free functions: flags,
//! the ALU, unary operations, jump conditions and the SLAU049 cycle tables.
//! One source for the general decoder and the predecoded path.

use super::flag::*;
use super::{src_class, SrcClass, Timing, ARITH, PC};

fn nz(r: u16, byte: bool) -> u16 {
    let (mask, msb) = if byte { (0xFF, 0x80) } else { (0xFFFF, 0x8000) };
    let mut f = 0;
    if r & mask == 0 {
        f |= Z;
    }
    if r & msb != 0 {
        f |= N;
    }
    f
}

/// DADD: decimal add with carry. Digits above 9 are corrected the way
/// mspdebug's simulator does (SLAU049 leaves invalid BCD undefined, and V).
fn dadd(s: u32, d: u32, cin: u32, byte: bool, sr: u16) -> (u16, u16) {
    let (mask, msb, digits) = if byte {
        (0xFFu32, 0x80u32, 2)
    } else {
        (0xFFFF, 0x8000, 4)
    };
    let mut r = cin;
    let mut nib = 0x000Fu32;
    for i in 0..digits {
        r += (s & nib) + (d & nib);
        if (r & (0x1F << (i * 4))) > (9 << (i * 4)) {
            r += 6 << (i * 4);
            r |= 0x10 << (i * 4);
            r &= !(0x20 << (i * 4));
        }
        nib <<= 4;
    }
    let mut f = sr & !ARITH;
    if r & mask == 0 {
        f |= Z;
    }
    if r & msb != 0 {
        f |= N;
    }
    if r & (msb << 1) != 0 {
        f |= C;
    }
    ((r & mask) as u16, f)
}

/// Cycles of format-I instruction `ins` (SLAU049 table 3-16, or mspdebug's).
pub(crate) fn f1_cycles(timing: Timing, ins: u16) -> u64 {
    let sreg = ((ins >> 8) & 15) as usize;
    let ad = (ins >> 7) & 1;
    let a_s = (ins >> 4) & 3;
    let dreg = (ins & 15) as usize;
    let dst_pc = ad == 0 && dreg == PC;
    if timing == Timing::Mspdebug {
        if dst_pc {
            if a_s == 0 || a_s == 2 {
                2
            } else {
                3
            }
        } else {
            let s = match a_s {
                0 => 1,
                1 => 3,
                _ => 2,
            };
            s + 3 * ad as u64
        }
    } else {
        let col = if ad == 1 {
            2
        } else if dst_pc {
            1
        } else {
            0
        };
        let row: [u64; 3] = match src_class(a_s, sreg) {
            SrcClass::Reg => [1, 2, 4],
            SrcClass::Ind => [2, 2, 5],
            SrcClass::IndInc | SrcClass::Imm => [2, 3, 5],
            SrcClass::Idx => [3, 3, 6],
        };
        row[col]
    }
}

/// Cycles of format-II instruction `ins` other than RETI (table 3-15).
pub(crate) fn f2_cycles(timing: Timing, ins: u16) -> u64 {
    let op = (ins >> 7) & 7;
    let a_s = (ins >> 4) & 3;
    let reg = (ins & 15) as usize;
    let class = src_class(a_s, reg);
    let md = timing == Timing::Mspdebug;
    match op {
        4 if md => match a_s {
            0 => 3,
            2 => 4,
            3 if reg == PC => 4,
            _ => 5,
        },
        4 => match class {
            SrcClass::Reg => 3,
            SrcClass::Ind | SrcClass::Imm => 4,
            SrcClass::IndInc | SrcClass::Idx => 5,
        },
        5 if md => match a_s {
            0 | 2 => 4,
            _ => 5,
        },
        5 => match class {
            SrcClass::Reg | SrcClass::Ind => 4,
            _ => 5,
        },
        _ if md => match a_s {
            0 => 1,
            1 => 4,
            _ => 3,
        },
        _ => match class {
            SrcClass::Reg => 1,
            SrcClass::Idx => 4,
            _ => 3,
        },
    }
}

/// RRC (0), SWPB (1), RRA (2), SXT (3) of `val`: (result, new SR).
#[inline(always)]
pub(crate) fn unary(op: u16, val: u16, byte: bool, sr: u16) -> (u16, u16) {
    let msb = if byte { 0x80 } else { 0x8000 };
    match op {
        0 | 2 => {
            let top = if op == 0 {
                if sr & C != 0 {
                    msb
                } else {
                    0
                }
            } else {
                val & msb
            };
            let r = (val >> 1) & !msb | top;
            let mut f = sr & !ARITH;
            if val & 1 != 0 {
                f |= C;
            }
            f |= nz(r, byte);
            (r, f)
        }
        1 => (val.rotate_left(8), sr),
        _ => {
            let r = val as u8 as i8 as i16 as u16;
            let mut f = sr & !ARITH;
            f |= nz(r, false);
            if r != 0 {
                f |= C;
            }
            (r, f)
        }
    }
}

/// Format-I operation `op` (0x4 MOV .. 0xF AND) of source `src` and
/// destination `dst`: (result, new SR, whether the result is stored).
#[inline(always)]
pub(crate) fn alu(op: u16, src: u16, dst: u16, byte: bool, sr: u16) -> (u16, u16, bool) {
    let mask: u32 = if byte { 0xFF } else { 0xFFFF };
    let msb: u32 = if byte { 0x80 } else { 0x8000 };
    let carry = u32::from(sr & C != 0);
    let (s, d) = (u32::from(src), u32::from(dst));
    let arith = |s: u32, cin: u32| -> (u16, u16) {
        let r = s + d + cin;
        let mut f = sr & !ARITH;
        if r & mask == 0 {
            f |= Z;
        }
        if r & msb != 0 {
            f |= N;
        }
        if r > mask {
            f |= C;
        }
        if (s ^ r) & (d ^ r) & msb != 0 {
            f |= V;
        }
        ((r & mask) as u16, f)
    };
    let logic = |r: u32, v: bool| -> u16 {
        let mut f = sr & !ARITH;
        if r & mask == 0 {
            f |= Z;
        } else {
            f |= C;
        }
        if r & msb != 0 {
            f |= N;
        }
        if v {
            f |= V;
        }
        f
    };
    match op {
        0x4 => (src, sr, true),
        0x5 => {
            let (r, f) = arith(s, 0);
            (r, f, true)
        }
        0x6 => {
            let (r, f) = arith(s, carry);
            (r, f, true)
        }
        0x7 => {
            let (r, f) = arith(!s & mask, carry);
            (r, f, true)
        }
        0x8 => {
            let (r, f) = arith(!s & mask, 1);
            (r, f, true)
        }
        0x9 => {
            let (r, f) = arith(!s & mask, 1);
            (r, f, false)
        }
        0xA => {
            let (r, f) = dadd(s, d, carry, byte, sr);
            (r, f, true)
        }
        0xB => {
            let r = s & d;
            (r as u16, logic(r, false), false)
        }
        0xC => ((d & !s) as u16, sr, true),
        0xD => ((d | s) as u16, sr, true),
        0xE => {
            let r = s ^ d;
            (r as u16, logic(r, s & d & msb != 0), true)
        }
        _ => {
            let r = s & d;
            (r as u16, logic(r, false), true)
        }
    }
}

/// Whether jump condition `cond` (bits 12..10 of the word) holds under `sr`.
#[inline(always)]
pub(crate) fn jump_taken(cond: u16, sr: u16) -> bool {
    let n = sr & N != 0;
    let v = sr & V != 0;
    match cond & 7 {
        0 => sr & Z == 0,
        1 => sr & Z != 0,
        2 => sr & C == 0,
        3 => sr & C != 0,
        4 => n,
        5 => n == v,
        6 => n != v,
        _ => true,
    }
}
