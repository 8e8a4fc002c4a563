//! One handler per shape of predecoded instruction (operation class,
//! source and destination addressing mode), selected by a table index the
//! decoder stores: the hot loop makes one indirect call per instruction,
//! and inside it the operand matches fold away because the shape is a
//! constant. Same operations in the same order as `Cpu::run_decoded`.

use std::marker::PhantomData;

use super::decode::{Decoded, Mode, Operand, DST_IDX, DST_REG};
use super::ops::{alu, jump_taken, unary};
use super::{Cpu, Fault, Loc, SP, SR};
use crate::bus::Bus;

pub(super) type Handler<B> = fn(&mut Cpu, &mut B, Decoded) -> Result<(), Fault>;

const fn mode(m: u16) -> Mode {
    match m {
        0 => Mode::Reg,
        1 => Mode::Imm,
        2 => Mode::Abs,
        3 => Mode::Ind,
        4 => Mode::IndInc,
        _ => Mode::Idx,
    }
}

macro_rules! row {
    ($c:literal) => {
        [
            run::<B, { $c * 32 + 0 }>,
            run::<B, { $c * 32 + 1 }>,
            run::<B, { $c * 32 + 2 }>,
            run::<B, { $c * 32 + 3 }>,
            run::<B, { $c * 32 + 4 }>,
            run::<B, { $c * 32 + 5 }>,
            run::<B, { $c * 32 + 6 }>,
            run::<B, { $c * 32 + 7 }>,
            run::<B, { $c * 32 + 8 }>,
            run::<B, { $c * 32 + 9 }>,
            run::<B, { $c * 32 + 10 }>,
            run::<B, { $c * 32 + 11 }>,
            run::<B, { $c * 32 + 12 }>,
            run::<B, { $c * 32 + 13 }>,
            run::<B, { $c * 32 + 14 }>,
            run::<B, { $c * 32 + 15 }>,
            run::<B, { $c * 32 + 16 }>,
            run::<B, { $c * 32 + 17 }>,
            run::<B, { $c * 32 + 18 }>,
            run::<B, { $c * 32 + 19 }>,
            run::<B, { $c * 32 + 20 }>,
            run::<B, { $c * 32 + 21 }>,
            run::<B, { $c * 32 + 22 }>,
            run::<B, { $c * 32 + 23 }>,
            run::<B, { $c * 32 + 24 }>,
            run::<B, { $c * 32 + 25 }>,
            run::<B, { $c * 32 + 26 }>,
            run::<B, { $c * 32 + 27 }>,
            run::<B, { $c * 32 + 28 }>,
            run::<B, { $c * 32 + 29 }>,
            run::<B, { $c * 32 + 30 }>,
            run::<B, { $c * 32 + 31 }>,
        ]
    };
}

pub(super) struct Table<B>(PhantomData<B>);

impl<B: Bus> Table<B> {
    pub(super) const ALL: [[Handler<B>; 32]; 16] = [
        row!(0),
        row!(1),
        row!(2),
        row!(3),
        row!(4),
        row!(5),
        row!(6),
        row!(7),
        row!(8),
        row!(9),
        row!(10),
        row!(11),
        row!(12),
        row!(13),
        row!(14),
        row!(15),
    ];
}

#[inline(always)]
fn run<B: Bus, const H: u16>(cpu: &mut Cpu, bus: &mut B, d: Decoded) -> Result<(), Fault> {
    let class = H >> 5;
    let low = H & 3;
    let src = Operand {
        mode: mode((H >> 2) & 7),
        reg: d.sreg() as u8,
        val: d.sval(),
    };
    let byte = d.byte();
    cpu.regs[0] = d.next(cpu.regs[0]);
    match class {
        0 => {
            let (loc, val) = cpu.locate(bus, src, byte)?;
            let (r, f) = unary(low, val, byte, cpu.regs[SR]);
            cpu.regs[SR] = f;
            cpu.store(bus, loc, r, byte)?;
        }
        1 => {
            let push = low == 0;
            let (_, val) = cpu.locate(bus, src, byte && push)?;
            let sp = cpu.regs[SP].wrapping_sub(2);
            cpu.regs[SP] = sp;
            if push {
                cpu.write(bus, sp, val, byte)?;
            } else {
                let ret = cpu.regs[0];
                cpu.write(bus, sp, ret, false)?;
                cpu.regs[0] = val & !1;
            }
        }
        2 => {
            if jump_taken(H & 7, cpu.regs[SR]) {
                cpu.regs[0] = d.sval();
            }
        }
        3 => return cpu.reti(bus),
        _ => {
            let (_, s) = cpu.locate(bus, src, byte)?;
            let (dloc, dst) = if low == DST_REG {
                let r = d.dreg();
                let mask = if byte { 0xFF } else { 0xFFFF };
                let v = if r == 3 { 0 } else { cpu.regs[r] & mask };
                (Loc::Reg(r), v)
            } else {
                let addr = if low == DST_IDX {
                    cpu.regs[d.dreg()].wrapping_add(d.dval())
                } else {
                    d.dval()
                };
                let v = if class == 0x4 {
                    0
                } else {
                    cpu.read(bus, addr, byte)?
                };
                (Loc::Mem(addr), v)
            };
            let (result, flags, write) = alu(class, s, dst, byte, cpu.regs[SR]);
            cpu.regs[SR] = flags;
            if write {
                cpu.store(bus, dloc, result, byte)?;
            }
        }
    }
    cpu.cycles += d.cycles();
    Ok(())
}
