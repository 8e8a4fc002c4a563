//! The F1xx hardware multiplier (SLAU049 chapter 7) at 0x0130: its
//! registers and every piece of the image's code that drives it, the
//! `__mspabi_mpy*_hw` helpers LLVM calls included. (`sledge-core`'s
//! `fixed` module has the core's own inline sequences; the core cannot
//! depend on this crate.)
//!
//! A multiply is a sequence of register accesses (operand 1, operand 2,
//! result): an interrupt that multiplies in between would corrupt it, so
//! every sequence here runs with interrupts masked and restores the
//! caller's GIE.

use core::arch::global_asm;

use crate::cpu;
use crate::reg::Reg16;

macro_rules! regs {
    ($($(#[$m:meta])* $name:ident = $addr:literal;)*) => {
        $(
            $(#[$m])*
            // SAFETY: the address is this multiplier register (SLAU049 7.3).
            pub const $name: Reg16 = unsafe { Reg16::at($addr) };
        )*
    };
}

regs! {
    /// Operand 1, unsigned multiply.
    MPY = 0x0130;
    /// Operand 1, signed multiply.
    MPYS = 0x0132;
    /// Operand 1, unsigned multiply-accumulate.
    MAC = 0x0134;
    /// Operand 1, signed multiply-accumulate.
    MACS = 0x0136;
    /// Operand 2: writing it starts the multiply.
    OP2 = 0x0138;
    RESLO = 0x013A;
    RESHI = 0x013C;
    SUMEXT = 0x013E;
}

/// High word of a 16 × 16 → 32 unsigned product (LLVM would call the
/// 32 × 32 helper).
#[inline(always)]
pub fn mul_u16_hi(a: u16, b: u16) -> u16 {
    let sr = cpu::interrupt_disable();
    MPY.write(a);
    OP2.write(b);
    let hi = RESHI.read();
    cpu::interrupt_restore(sr);
    hi
}

// ---- `__mspabi_*` multiplies (LLVM's helpers with -mhwmult=16bit), C
// ---- convention (see `crate::mspabi`).
global_asm!(
    r#"
    .section .text.__mspabi_mpyi_hw,"ax",@progbits
    .global __mspabi_mpyi_hw
    .type __mspabi_mpyi_hw,@function
; r12 = low 16 bits of r12 * r13 (same for signed and unsigned).
__mspabi_mpyi_hw:
    push r2
    dint
    nop
    mov r12, &{mpy}
    mov r13, &{op2}
    mov &{reslo}, r12
    pop r2
    ret
    .size __mspabi_mpyi_hw, .-__mspabi_mpyi_hw

    .section .text.__mspabi_mpyl_hw,"ax",@progbits
    .global __mspabi_mpyl_hw
    .type __mspabi_mpyl_hw,@function
; r12:r13 = low 32 bits of (r12:r13) * (r14:r15):
; al*bl + ((al*bh + ah*bl) << 16).
__mspabi_mpyl_hw:
    push r2
    dint
    nop
    mov r12, &{mpy}
    mov r15, &{op2}
    mov &{reslo}, r15
    mov r13, &{mpy}
    mov r14, &{op2}
    add &{reslo}, r15
    mov r12, &{mpy}
    mov r14, &{op2}
    mov &{reslo}, r12
    mov &{reshi}, r13
    add r15, r13
    pop r2
    ret
    .size __mspabi_mpyl_hw, .-__mspabi_mpyl_hw
"#,
    mpy = const MPY.addr(),
    op2 = const OP2.addr(),
    reslo = const RESLO.addr(),
    reshi = const RESHI.addr(),
);

// ---- 64-bit multiply, C convention: a in R12..R15, b on the stack (at
// ---- 2(SP)..8(SP) on entry), result in R12..R15. Column-wise on the
// ---- hardware multiplier: the 10 partial products of the low 64 bits.
global_asm!(
    r#"
    .section .text.__mspabi_mpyll_hw,"ax",@progbits
    .global __mspabi_mpyll_hw
    .type __mspabi_mpyll_hw,@function
__mspabi_mpyll_hw:
    push r2
    dint
    nop
    push r9
    push r8
    push r7
    push r6
; stack: r6 0, r7 2, r8 4, r9 6, sr 8, ret 10, b0 12, b1 14, b2 16, b3 18.
; result words w0..w3 in r6..r9.
    mov r12, &{mpy}
    mov 12(r1), &{op2}
    mov &{reslo}, r6
    mov &{reshi}, r7
    clr r8
    clr r9
; column 1: a0*b1 + a1*b0 (low into w1, high into w2, carry into w3)
    mov r12, &{mpy}
    mov 14(r1), &{op2}
    add &{reslo}, r7
    addc &{reshi}, r8
    adc r9
    mov r13, &{mpy}
    mov 12(r1), &{op2}
    add &{reslo}, r7
    addc &{reshi}, r8
    adc r9
; column 2: a0*b2 + a1*b1 + a2*b0
    mov r12, &{mpy}
    mov 16(r1), &{op2}
    add &{reslo}, r8
    addc &{reshi}, r9
    mov r13, &{mpy}
    mov 14(r1), &{op2}
    add &{reslo}, r8
    addc &{reshi}, r9
    mov r14, &{mpy}
    mov 12(r1), &{op2}
    add &{reslo}, r8
    addc &{reshi}, r9
; column 3: low words of a0*b3 + a1*b2 + a2*b1 + a3*b0
    mov r12, &{mpy}
    mov 18(r1), &{op2}
    add &{reslo}, r9
    mov r13, &{mpy}
    mov 16(r1), &{op2}
    add &{reslo}, r9
    mov r14, &{mpy}
    mov 14(r1), &{op2}
    add &{reslo}, r9
    mov r15, &{mpy}
    mov 12(r1), &{op2}
    add &{reslo}, r9
    mov r6, r12
    mov r7, r13
    mov r8, r14
    mov r9, r15
    pop r6
    pop r7
    pop r8
    pop r9
    pop r2
    ret
    .size __mspabi_mpyll_hw, .-__mspabi_mpyll_hw
"#,
    mpy = const MPY.addr(),
    op2 = const OP2.addr(),
    reslo = const RESLO.addr(),
    reshi = const RESHI.addr(),
);
