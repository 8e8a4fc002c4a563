//! The `__mspabi_*` run-time helpers LLVM calls for multiplies, divides and
//! shifts the MSP430 has no instruction for. msp430-elf-gcc's libgcc would
//! normally provide them; it is not available here, so they live in this
//! file, each in its own section so `--gc-sections` keeps only the ones the
//! image references.
//!
//! Calling convention (MSP430 EABI as LLVM uses it): 16-bit arguments in
//! R12, R13; 32-bit arguments in R12:R13 and R14:R15 (low word first);
//! results in R12 (R12:R13). R11..R15 are scratch, R4..R10 callee-saved.
//! The multiplies (`__mspabi_mpy*_hw`) are in [`crate::hwmult`], with the
//! rest of the hardware multiplier's code. Division is shift-and-subtract:
//! 16 iterations for 16 bits, 32 for 32 bits.

use core::arch::global_asm;

// ---- Unsigned and signed division.
global_asm!(
    r#"
    .section .text.__mspabi_udiv16,"ax",@progbits
    .type .Ludiv16,@function
; Core of the 16-bit division: r15 / r13 -> quotient r15, remainder r14.
; Clobbers r11.
.Ludiv16:
    clr r14
    mov #16, r11
.Ludiv16_loop:
    rla r15
    rlc r14
    jc .Ludiv16_sub
    cmp r13, r14
    jlo .Ludiv16_next
.Ludiv16_sub:
    sub r13, r14
    bis #1, r15
.Ludiv16_next:
    dec r11
    jnz .Ludiv16_loop
    ret

    .global __mspabi_divu
    .type __mspabi_divu,@function
__mspabi_divu:
    mov r12, r15
    call #.Ludiv16
    mov r15, r12
    ret
    .size __mspabi_divu, .-__mspabi_divu

    .global __mspabi_remu
    .type __mspabi_remu,@function
__mspabi_remu:
    mov r12, r15
    call #.Ludiv16
    mov r14, r12
    ret
    .size __mspabi_remu, .-__mspabi_remu

; Signed: divide magnitudes; the quotient is negative when the signs differ,
; the remainder takes the dividend's sign (C / Rust truncating division).
    .global __mspabi_divi
    .type __mspabi_divi,@function
__mspabi_divi:
    push r10
    mov r12, r10
    xor r13, r10
    tst r12
    jge .Ldivi_a
    inv r12
    inc r12
.Ldivi_a:
    tst r13
    jge .Ldivi_b
    inv r13
    inc r13
.Ldivi_b:
    mov r12, r15
    call #.Ludiv16
    mov r15, r12
    tst r10
    jge .Ldivi_done
    inv r12
    inc r12
.Ldivi_done:
    pop r10
    ret
    .size __mspabi_divi, .-__mspabi_divi

    .global __mspabi_remi
    .type __mspabi_remi,@function
__mspabi_remi:
    push r10
    mov r12, r10
    tst r12
    jge .Lremi_a
    inv r12
    inc r12
.Lremi_a:
    tst r13
    jge .Lremi_b
    inv r13
    inc r13
.Lremi_b:
    mov r12, r15
    call #.Ludiv16
    mov r14, r12
    tst r10
    jge .Lremi_done
    inv r12
    inc r12
.Lremi_done:
    pop r10
    ret
    .size __mspabi_remi, .-__mspabi_remi
"#
);

global_asm!(
    r#"
    .section .text.__mspabi_udiv32,"ax",@progbits
    .type .Ludiv32,@function
; Core of the 32-bit division: r12:r13 / r14:r15 -> quotient r12:r13,
; remainder r10:r11. Clobbers r9 (callers save r9, r10).
.Ludiv32:
    clr r10
    clr r11
    mov #32, r9
.Ludiv32_loop:
    rla r12
    rlc r13
    rlc r10
    rlc r11
    jc .Ludiv32_sub
    cmp r15, r11
    jlo .Ludiv32_next
    jne .Ludiv32_sub
    cmp r14, r10
    jlo .Ludiv32_next
.Ludiv32_sub:
    sub r14, r10
    subc r15, r11
    bis #1, r12
.Ludiv32_next:
    dec r9
    jnz .Ludiv32_loop
    ret

    .global __mspabi_divul
    .type __mspabi_divul,@function
__mspabi_divul:
    push r9
    push r10
    call #.Ludiv32
    pop r10
    pop r9
    ret
    .size __mspabi_divul, .-__mspabi_divul

    .global __mspabi_remul
    .type __mspabi_remul,@function
__mspabi_remul:
    push r9
    push r10
    call #.Ludiv32
    mov r10, r12
    mov r11, r13
    pop r10
    pop r9
    ret
    .size __mspabi_remul, .-__mspabi_remul

; Signed 32-bit: r8 keeps the sign of the result.
    .global __mspabi_divli
    .type __mspabi_divli,@function
__mspabi_divli:
    push r8
    push r9
    push r10
    mov r13, r8
    xor r15, r8
    call #.Labs32_both
    call #.Ludiv32
    tst r8
    jge .Ldivli_done
    inv r12
    inv r13
    inc r12
    adc r13
.Ldivli_done:
    pop r10
    pop r9
    pop r8
    ret
    .size __mspabi_divli, .-__mspabi_divli

    .global __mspabi_remli
    .type __mspabi_remli,@function
__mspabi_remli:
    push r8
    push r9
    push r10
    mov r13, r8
    call #.Labs32_both
    call #.Ludiv32
    mov r10, r12
    mov r11, r13
    tst r8
    jge .Lremli_done
    inv r12
    inv r13
    inc r12
    adc r13
.Lremli_done:
    pop r10
    pop r9
    pop r8
    ret
    .size __mspabi_remli, .-__mspabi_remli

; |r12:r13| and |r14:r15| in place.
.Labs32_both:
    tst r13
    jge .Labs32_b
    inv r12
    inv r13
    inc r12
    adc r13
.Labs32_b:
    tst r15
    jge .Labs32_done
    inv r14
    inv r15
    inc r14
    adc r15
.Labs32_done:
    ret
"#
);

// ---- Shifts by a variable count (count in r13 for 16 bit, r14 for 32 bit;
// ---- counts are taken modulo the width, as Rust's wrapping shifts are).
global_asm!(
    r#"
    .section .text.__mspabi_slli,"ax",@progbits
    .global __mspabi_slli
    .type __mspabi_slli,@function
__mspabi_slli:
    and #15, r13
    jz .Lslli_done
.Lslli_loop:
    rla r12
    dec r13
    jnz .Lslli_loop
.Lslli_done:
    ret
    .size __mspabi_slli, .-__mspabi_slli

    .section .text.__mspabi_srli,"ax",@progbits
    .global __mspabi_srli
    .type __mspabi_srli,@function
__mspabi_srli:
    and #15, r13
    jz .Lsrli_done
.Lsrli_loop:
    clrc
    rrc r12
    dec r13
    jnz .Lsrli_loop
.Lsrli_done:
    ret
    .size __mspabi_srli, .-__mspabi_srli

    .section .text.__mspabi_srai,"ax",@progbits
    .global __mspabi_srai
    .type __mspabi_srai,@function
__mspabi_srai:
    and #15, r13
    jz .Lsrai_done
.Lsrai_loop:
    rra r12
    dec r13
    jnz .Lsrai_loop
.Lsrai_done:
    ret
    .size __mspabi_srai, .-__mspabi_srai

    .section .text.__mspabi_slll,"ax",@progbits
    .global __mspabi_slll
    .type __mspabi_slll,@function
; Counts of 16 and more move a whole word first.
__mspabi_slll:
    and #31, r14
    cmp #16, r14
    jlo .Lslll_test
    mov r12, r13
    clr r12
    sub #16, r14
    jmp .Lslll_test
.Lslll_loop:
    rla r12
    rlc r13
    dec r14
.Lslll_test:
    tst r14
    jnz .Lslll_loop
    ret
    .size __mspabi_slll, .-__mspabi_slll

    .section .text.__mspabi_srll,"ax",@progbits
    .global __mspabi_srll
    .type __mspabi_srll,@function
__mspabi_srll:
    and #31, r14
    cmp #16, r14
    jlo .Lsrll_test
    mov r13, r12
    clr r13
    sub #16, r14
    jmp .Lsrll_test
.Lsrll_loop:
    clrc
    rrc r13
    rrc r12
    dec r14
.Lsrll_test:
    tst r14
    jnz .Lsrll_loop
    ret
    .size __mspabi_srll, .-__mspabi_srll

    .section .text.__mspabi_sral,"ax",@progbits
    .global __mspabi_sral
    .type __mspabi_sral,@function
__mspabi_sral:
    and #31, r14
    cmp #16, r14
    jlo .Lsral_test
    mov r13, r12
    swpb r13
    sxt r13
    swpb r13
    sxt r13
    sub #16, r14
    jmp .Lsral_test
.Lsral_loop:
    rra r13
    rrc r12
    dec r14
.Lsral_test:
    tst r14
    jnz .Lsral_loop
    ret
    .size __mspabi_sral, .-__mspabi_sral
"#
);

// ---- 64-bit division, LLVM's helper convention: dividend in R8..R11,
// ---- divisor in R12..R15, result in R12..R15. R4..R11 are preserved
// ---- (the caller's argument registers included, to be safe).
global_asm!(
    r#"
    .section .text.__mspabi_udiv64,"ax",@progbits
    .type .Ludiv64,@function
; r8..r11 / r12..r15 -> quotient r8..r11, remainder r4..r7.
.Ludiv64:
    clr r4
    clr r5
    clr r6
    clr r7
    push #64
.Ludiv64_loop:
    rla r8
    rlc r9
    rlc r10
    rlc r11
    rlc r4
    rlc r5
    rlc r6
    rlc r7
    jc .Ludiv64_sub
    cmp r15, r7
    jlo .Ludiv64_next
    jne .Ludiv64_sub
    cmp r14, r6
    jlo .Ludiv64_next
    jne .Ludiv64_sub
    cmp r13, r5
    jlo .Ludiv64_next
    jne .Ludiv64_sub
    cmp r12, r4
    jlo .Ludiv64_next
.Ludiv64_sub:
    sub r12, r4
    subc r13, r5
    subc r14, r6
    subc r15, r7
    bis #1, r8
.Ludiv64_next:
    dec 0(r1)
    jnz .Ludiv64_loop
    incd r1
    ret

    .global __mspabi_divull
    .type __mspabi_divull,@function
__mspabi_divull:
    push r4
    push r5
    push r6
    push r7
    push r8
    push r9
    push r10
    push r11
    call #.Ludiv64
    mov r8, r12
    mov r9, r13
    mov r10, r14
    mov r11, r15
    jmp .Ldiv64_return
    .size __mspabi_divull, .-__mspabi_divull

    .global __mspabi_remull
    .type __mspabi_remull,@function
__mspabi_remull:
    push r4
    push r5
    push r6
    push r7
    push r8
    push r9
    push r10
    push r11
    call #.Ludiv64
    mov r4, r12
    mov r5, r13
    mov r6, r14
    mov r7, r15
    jmp .Ldiv64_return
    .size __mspabi_remull, .-__mspabi_remull

; Signed: the sign word (pushed last) decides the negation of the result.
    .global __mspabi_divlli
    .type __mspabi_divlli,@function
__mspabi_divlli:
    push r4
    push r5
    push r6
    push r7
    push r8
    push r9
    push r10
    push r11
    push r11
    xor r15, 0(r1)
    call #.Labs64_both
    call #.Ludiv64
    mov r8, r12
    mov r9, r13
    mov r10, r14
    mov r11, r15
    jmp .Ldiv64_signed_return
    .size __mspabi_divlli, .-__mspabi_divlli

    .global __mspabi_remlli
    .type __mspabi_remlli,@function
__mspabi_remlli:
    push r4
    push r5
    push r6
    push r7
    push r8
    push r9
    push r10
    push r11
    push r11
    call #.Labs64_both
    call #.Ludiv64
    mov r4, r12
    mov r5, r13
    mov r6, r14
    mov r7, r15
.Ldiv64_signed_return:
    pop r11
    tst r11
    jge .Ldiv64_return
    inv r12
    inv r13
    inv r14
    inv r15
    inc r12
    adc r13
    adc r14
    adc r15
.Ldiv64_return:
    pop r11
    pop r10
    pop r9
    pop r8
    pop r7
    pop r6
    pop r5
    pop r4
    ret

; |r8..r11| and |r12..r15| in place.
.Labs64_both:
    tst r11
    jge .Labs64_b
    inv r8
    inv r9
    inv r10
    inv r11
    inc r8
    adc r9
    adc r10
    adc r11
.Labs64_b:
    tst r15
    jge .Labs64_done
    inv r12
    inv r13
    inv r14
    inv r15
    inc r12
    adc r13
    adc r14
    adc r15
.Labs64_done:
    ret
"#
);
