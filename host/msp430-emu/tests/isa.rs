//! Instruction-level tests: each opcode, addressing mode, constant
//! generator and flag rule, the SLAU049 cycle tables (3-14 to 3-16), the
//! interrupt entry and `reti`, the EINT latency, low-power modes and the
//! hardware multiplier, on hand-encoded programs.

use msp430_emu::cpu::{flag, PC, SP, SR};
use msp430_emu::flat::FlatBus;
use msp430_emu::{Bus, BusError, Cpu, EmuError, Event, Irq, Timing};

const ORG: u16 = 0x4000;

/// FlatBus plus one interrupt line the test raises.
struct TestBus {
    flat: FlatBus,
    irq: Option<Irq>,
}

impl Bus for TestBus {
    fn read8(&mut self, a: u16, n: u64) -> Result<u8, BusError> {
        self.flat.read8(a, n)
    }
    fn read16(&mut self, a: u16, n: u64) -> Result<u16, BusError> {
        self.flat.read16(a, n)
    }
    fn write8(&mut self, a: u16, v: u8, n: u64) -> Result<(), BusError> {
        self.flat.write8(a, v, n)
    }
    fn write16(&mut self, a: u16, v: u16, n: u64) -> Result<(), BusError> {
        self.flat.write16(a, v, n)
    }
    fn fetch(&mut self, a: u16) -> Result<u16, BusError> {
        self.flat.fetch(a)
    }
    fn pending(&self) -> Option<Irq> {
        self.irq
    }
    fn acknowledge(&mut self, _v: u8, _n: u64) {
        self.irq = None;
    }
}

fn machine(words: &[u16]) -> (Cpu, TestBus) {
    let mut flat = FlatBus::default();
    for (i, w) in words.iter().enumerate() {
        let a = usize::from(ORG) + 2 * i;
        flat.mem[a..a + 2].copy_from_slice(&w.to_le_bytes());
    }
    flat.mem[0xFFFE..].copy_from_slice(&ORG.to_le_bytes());
    let mut bus = TestBus { flat, irq: None };
    let mut cpu = Cpu::new(Timing::Slau049);
    cpu.reset(&mut bus).unwrap();
    cpu.regs[SP] = 0x0A00;
    (cpu, bus)
}

/// Runs one instruction; returns its cycles.
fn step(cpu: &mut Cpu, bus: &mut TestBus) -> u64 {
    let c = cpu.cycles;
    cpu.step(bus).unwrap();
    cpu.cycles - c
}

fn mem16(bus: &TestBus, a: u16) -> u16 {
    u16::from_le_bytes([bus.flat.mem[a as usize], bus.flat.mem[a as usize + 1]])
}

/// Format I word: op, source register, Ad, B/W, As, destination register.
fn f1(op: u16, s: u16, ad: u16, bw: u16, a_s: u16, d: u16) -> u16 {
    op << 12 | s << 8 | ad << 7 | bw << 6 | a_s << 4 | d
}

fn f2(op: u16, bw: u16, a_s: u16, r: u16) -> u16 {
    0x1000 | op << 7 | bw << 6 | a_s << 4 | r
}

fn flags(cpu: &Cpu) -> (bool, bool, bool, bool) {
    let s = cpu.regs[SR];
    (
        s & flag::N != 0,
        s & flag::Z != 0,
        s & flag::C != 0,
        s & flag::V != 0,
    )
}

#[test]
fn add_sub_flags_word_and_byte() {
    // add r4, r5 with 0x7FFF + 1: N, V; no C, no Z.
    let (mut cpu, mut bus) = machine(&[f1(0x5, 4, 0, 0, 0, 5)]);
    cpu.regs[4] = 1;
    cpu.regs[5] = 0x7FFF;
    assert_eq!(step(&mut cpu, &mut bus), 1);
    assert_eq!(cpu.regs[5], 0x8000);
    assert_eq!(flags(&cpu), (true, false, false, true));
    // add.b: 0xFF + 1 = 0 with carry; the high byte of the register clears.
    let (mut cpu, mut bus) = machine(&[f1(0x5, 4, 0, 1, 0, 5)]);
    cpu.regs[4] = 0x1201;
    cpu.regs[5] = 0x34FF;
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[5], 0);
    assert_eq!(flags(&cpu), (false, true, true, false));
    // sub r4, r5: 0 - 1 = 0xFFFF, borrow (C clear), N.
    let (mut cpu, mut bus) = machine(&[f1(0x8, 4, 0, 0, 0, 5)]);
    cpu.regs[4] = 1;
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[5], 0xFFFF);
    assert_eq!(flags(&cpu), (true, false, false, false));
    // cmp r4, r5 equal: Z and C, no write.
    let (mut cpu, mut bus) = machine(&[f1(0x9, 4, 0, 0, 0, 5)]);
    cpu.regs[4] = 0x1234;
    cpu.regs[5] = 0x1234;
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[5], 0x1234);
    assert_eq!(flags(&cpu), (false, true, true, false));
    // sub overflow: 0x8000 - 1 = 0x7FFF, V.
    let (mut cpu, mut bus) = machine(&[f1(0x8, 4, 0, 0, 0, 5)]);
    cpu.regs[4] = 1;
    cpu.regs[5] = 0x8000;
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[5], 0x7FFF);
    assert_eq!(flags(&cpu), (false, false, true, true));
}

#[test]
fn carry_chains_addc_subc() {
    // addc r4, r5 with C set: 1 + 2 + 1.
    let (mut cpu, mut bus) = machine(&[f1(0x6, 4, 0, 0, 0, 5), f1(0x7, 4, 0, 0, 0, 6)]);
    cpu.regs[SR] = flag::C;
    cpu.regs[4] = 1;
    cpu.regs[5] = 2;
    cpu.regs[6] = 10;
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[5], 4);
    assert!(!flags(&cpu).2);
    // subc r4, r6 with C clear: 10 - 1 - 1.
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[6], 8);
}

#[test]
fn logic_ops_and_their_flags() {
    // and, bit, bic, bis, xor.
    let prog = [
        f1(0xF, 4, 0, 0, 0, 5),
        f1(0xB, 4, 0, 0, 0, 6),
        f1(0xC, 4, 0, 0, 0, 7),
        f1(0xD, 4, 0, 0, 0, 8),
        f1(0xE, 4, 0, 0, 0, 9),
    ];
    let (mut cpu, mut bus) = machine(&prog);
    cpu.regs[4] = 0x8001;
    for r in 5..=9 {
        cpu.regs[r] = 0x8003;
    }
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[5], 0x8001);
    assert_eq!(flags(&cpu), (true, false, true, false));
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[6], 0x8003, "bit does not write");
    cpu.regs[SR] = 0;
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[7], 0x0002);
    assert_eq!(cpu.regs[SR], 0, "bic leaves the flags");
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[8], 0x8003);
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[9], 0x0002);
    // Both operands negative: V.
    assert_eq!(flags(&cpu), (false, false, true, true));
}

#[test]
fn dadd_is_decimal() {
    let (mut cpu, mut bus) = machine(&[f1(0xA, 4, 0, 0, 0, 5)]);
    cpu.regs[4] = 0x0999;
    cpu.regs[5] = 0x9001;
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[5], 0x0000);
    assert!(flags(&cpu).2, "carry out of 9999");
}

#[test]
fn single_operand_ops() {
    let prog = [
        f2(2, 0, 0, 4), // rra r4
        f2(0, 0, 0, 5), // rrc r5
        f2(1, 0, 0, 6), // swpb r6
        f2(3, 0, 0, 7), // sxt r7
        f2(2, 1, 0, 8), // rra.b r8
    ];
    let (mut cpu, mut bus) = machine(&prog);
    cpu.regs[4] = 0x8001;
    cpu.regs[5] = 0x0002;
    cpu.regs[6] = 0x1234;
    cpu.regs[7] = 0x0080;
    cpu.regs[8] = 0x1281;
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[4], 0xC000);
    assert_eq!(flags(&cpu), (true, false, true, false));
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[5], 0x8001, "rrc shifts the carry in");
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[6], 0x3412);
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[7], 0xFF80);
    assert_eq!(flags(&cpu), (true, false, true, false));
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[8], 0x00C0);
}

#[test]
fn addressing_modes_and_constant_generators() {
    let prog = [
        f1(0x4, 4, 0, 0, 1, 5),
        0x0010, // mov 0x10(r4), r5
        f1(0x4, 0, 0, 0, 1, 6),
        0x0FFE, // mov EDE, r6 (X(PC): ext word at 0x4006 + 0x0FFE = 0x5004)
        f1(0x4, 2, 0, 0, 1, 7),
        0x0300,                  // mov &0x0300, r7
        f1(0x4, 4, 0, 0, 2, 8),  // mov @r4, r8
        f1(0x4, 4, 0, 0, 3, 9),  // mov @r4+, r9
        f1(0x4, 4, 0, 1, 3, 10), // mov.b @r4+, r10 (increments by 1)
        f1(0x4, 0, 0, 0, 3, 11),
        0xBEEF,                  // mov #0xBEEF, r11
        f1(0x4, 3, 0, 0, 0, 12), // #0
        f1(0x4, 3, 0, 0, 1, 13), // #1
        f1(0x4, 3, 0, 0, 2, 14), // #2
        f1(0x4, 2, 0, 0, 2, 15), // #4
        f1(0x4, 3, 0, 0, 3, 12), // #-1
        f1(0x4, 2, 0, 0, 3, 13), // #8
        f1(0x4, 3, 0, 1, 3, 14), // mov.b #-1 = 0xFF
        f1(0x4, 5, 1, 0, 0, 4),
        0x0020, // mov r5, 0x20(r4)
        f1(0x4, 5, 1, 0, 0, 2),
        0x0302, // mov r5, &0x0302
    ];
    let (mut cpu, mut bus) = machine(&prog);
    cpu.regs[4] = 0x0200;
    bus.flat.mem[0x210..0x212].copy_from_slice(&0x1111u16.to_le_bytes());
    bus.flat.mem[0x5004..0x5006].copy_from_slice(&0x2222u16.to_le_bytes());
    bus.flat.mem[0x300..0x302].copy_from_slice(&0x3333u16.to_le_bytes());
    bus.flat.mem[0x200..0x204].copy_from_slice(&[0x44, 0x55, 0x66, 0x77]);
    let want_cycles = [3, 3, 3, 2, 2, 2, 2, 1, 1, 1, 1, 1, 1, 1, 4, 4];
    let mut got = Vec::new();
    for _ in 0..16 {
        got.push(step(&mut cpu, &mut bus));
    }
    assert_eq!(
        got, want_cycles,
        "SLAU049 table 3-16, constant generators as registers"
    );
    assert_eq!(cpu.regs[5], 0x1111);
    assert_eq!(cpu.regs[6], 0x2222);
    assert_eq!(cpu.regs[7], 0x3333);
    assert_eq!(cpu.regs[8], 0x5544);
    assert_eq!(cpu.regs[9], 0x5544);
    assert_eq!(cpu.regs[10], 0x0066);
    assert_eq!(cpu.regs[4], 0x0203);
    assert_eq!(cpu.regs[11], 0xBEEF);
    assert_eq!(
        [cpu.regs[12], cpu.regs[13], cpu.regs[14], cpu.regs[15]],
        [0xFFFF, 8, 0xFF, 4]
    );
    // 0x20(r4) with r4 = 0x0203: the word write ignores address bit 0.
    assert_eq!(mem16(&bus, 0x0222), 0x1111);
    assert_eq!(mem16(&bus, 0x0302), 0x1111);
}

#[test]
fn format_one_cycle_table() {
    // (source As, source reg, Ad, destination reg) -> cycles, table 3-16.
    let cases: [(u16, u16, u16, u16, u64); 15] = [
        (0, 5, 0, 6, 1),
        (0, 5, 0, 0, 2),
        (0, 5, 1, 6, 4),
        (2, 5, 0, 6, 2),
        (2, 5, 0, 0, 2),
        (2, 5, 1, 6, 5),
        (3, 5, 0, 6, 2),
        (3, 5, 0, 0, 3),
        (3, 5, 1, 6, 5),
        (3, 0, 0, 6, 2),
        (3, 0, 0, 0, 3),
        (3, 0, 1, 6, 5),
        (1, 5, 0, 6, 3),
        (1, 5, 0, 0, 3),
        (1, 2, 1, 6, 6),
    ];
    for (a_s, s, ad, d, want) in cases {
        // Extension words of 0x0300 keep every operand inside RAM.
        let (mut cpu, mut bus) = machine(&[f1(0x4, s, ad, 0, a_s, d), 0x0300, 0x0300]);
        cpu.regs[5] = 0x0300;
        cpu.regs[6] = 0x0200;
        bus.flat.mem[0x300..0x302].copy_from_slice(&0x4000u16.to_le_bytes());
        bus.flat.mem[0x600..0x602].copy_from_slice(&0x4000u16.to_le_bytes());
        assert_eq!(
            step(&mut cpu, &mut bus),
            want,
            "mov As={a_s} R{s} Ad={ad} R{d}"
        );
    }
}

#[test]
fn push_call_ret_reti_and_their_cycles() {
    let prog = [
        f2(4, 0, 0, 4), // push r4: 3
        f2(4, 0, 3, 0),
        0x1234,         // push #0x1234: 4
        f2(4, 0, 2, 5), // push @r5: 4
        f2(4, 1, 0, 4), // push.b r4: 3
        f2(5, 0, 3, 0),
        0x4020, // call #0x4020: 5
    ];
    let (mut cpu, mut bus) = machine(&prog);
    cpu.regs[4] = 0xABCD;
    cpu.regs[5] = 0x0300;
    bus.flat.mem[0x300..0x302].copy_from_slice(&0x5678u16.to_le_bytes());
    // At 0x4020: ret (mov @sp+, pc): 3.
    bus.flat.mem[0x4020..0x4022].copy_from_slice(&f1(0x4, 1, 0, 0, 3, 0).to_le_bytes());
    let c: Vec<u64> = (0..6).map(|_| step(&mut cpu, &mut bus)).collect();
    assert_eq!(c, [3, 4, 4, 3, 5, 3]);
    assert_eq!(cpu.regs[PC], 0x400E);
    assert_eq!(cpu.regs[SP], 0x0A00 - 8);
    assert_eq!(mem16(&bus, 0x09FE), 0xABCD);
    assert_eq!(mem16(&bus, 0x09FC), 0x1234);
    assert_eq!(mem16(&bus, 0x09FA), 0x5678);
    assert_eq!(bus.flat.mem[0x09F8], 0xCD, "push.b writes the low byte");
}

#[test]
fn jumps_take_two_cycles_and_test_their_condition() {
    // (condition, SR, taken)
    let cases = [
        (0, 0, true),
        (0, flag::Z, false),
        (1, flag::Z, true),
        (2, 0, true),
        (3, flag::C, true),
        (3, 0, false),
        (4, flag::N, true),
        (5, flag::N | flag::V, true),
        (5, flag::N, false),
        (6, flag::N, true),
        (6, 0, false),
        (7, 0, true),
    ];
    for (cond, sr, taken) in cases {
        // Offset -2 words: back to the jump itself.
        let (mut cpu, mut bus) = machine(&[0x2000 | cond << 10 | 0x3FE]);
        cpu.regs[SR] = sr;
        assert_eq!(step(&mut cpu, &mut bus), 2);
        let want = if taken { ORG - 2 } else { ORG + 2 };
        assert_eq!(cpu.regs[PC], want, "condition {cond}, SR {sr:#x}");
    }
}

#[test]
fn interrupt_entry_reti_and_eint_latency() {
    let eint = f1(0xD, 2, 0, 0, 3, 2); // bis #8, sr
    let nop = f1(0x4, 3, 0, 0, 0, 3); // mov #0, r3
    let (mut cpu, mut bus) = machine(&[eint, nop, nop]);
    // Vector 6 (TIMERA0) -> 0x4100: reti.
    bus.flat.mem[0xFFEC..0xFFEE].copy_from_slice(&0x4100u16.to_le_bytes());
    bus.flat.mem[0x4100..0x4102].copy_from_slice(&0x1300u16.to_le_bytes());
    bus.irq = Some(Irq {
        vector: 6,
        non_maskable: false,
    });
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[SR] & flag::GIE, flag::GIE);
    // The instruction after EINT runs before the pending interrupt.
    assert_eq!(cpu.step(&mut bus).unwrap(), Event::Executed { pc: ORG + 2 });
    let c0 = cpu.cycles;
    assert_eq!(cpu.step(&mut bus).unwrap(), Event::Interrupt { vector: 6 });
    assert_eq!(cpu.cycles - c0, 6);
    assert_eq!(cpu.regs[PC], 0x4100);
    assert_eq!(cpu.regs[SR], 0, "acceptance clears SR");
    assert_eq!(mem16(&bus, 0x09FE), ORG + 4);
    assert_eq!(mem16(&bus, 0x09FC), flag::GIE);
    assert_eq!(step(&mut cpu, &mut bus), 5, "reti");
    assert_eq!(cpu.regs[PC], ORG + 4);
    assert_eq!(cpu.regs[SR], flag::GIE);
    assert_eq!(cpu.stats.isr[6].count, 1);
    assert_eq!(cpu.stats.isr[6].max_cycles, 11);
}

/// The profiler records the instructions of the vector's worst invocation
/// with their cycles (entry excluded), and keeps it over a shorter one.
#[test]
fn isr_profile_keeps_the_worst_invocation() {
    let eint = f1(0xD, 2, 0, 0, 3, 2); // bis #8, sr
    let nop = f1(0x4, 3, 0, 0, 0, 3); // mov #0, r3
    let (mut cpu, mut bus) = machine(&[eint, nop, nop, nop, nop]);
    cpu.profile_isr(6);
    bus.flat.mem[0xFFEC..0xFFEE].copy_from_slice(&0x4100u16.to_le_bytes());
    // ISR: tst r5; jz +1 (skip the nop when r5 = 0); nop; reti.
    let isr = [f1(0x9, 3, 0, 0, 0, 5), 0x2401, nop, 0x1300];
    for (i, w) in isr.iter().enumerate() {
        let a = 0x4100 + 2 * i;
        bus.flat.mem[a..a + 2].copy_from_slice(&w.to_le_bytes());
    }
    let irq = Some(Irq {
        vector: 6,
        non_maskable: false,
    });
    step(&mut cpu, &mut bus);
    cpu.regs[5] = 1;
    bus.irq = irq;
    step(&mut cpu, &mut bus);
    for _ in 0..5 {
        step(&mut cpu, &mut bus);
    }
    assert_eq!(cpu.regs[PC], ORG + 4, "back from the first interrupt");
    let p = cpu.isr_profile().unwrap();
    let long = vec![(0x4100, 1), (0x4102, 2), (0x4104, 1), (0x4106, 5)];
    assert_eq!((p.worst.clone(), p.worst_cycles), (long.clone(), 9));
    cpu.regs[5] = 0;
    bus.irq = irq;
    for _ in 0..4 {
        step(&mut cpu, &mut bus);
    }
    assert_eq!(cpu.stats.isr[6].count, 2);
    let p = cpu.isr_profile().unwrap();
    assert_eq!(
        (p.worst.clone(), p.worst_cycles),
        (long, 9),
        "kept the longer one"
    );
}

#[test]
fn low_power_mode_idles_until_an_interrupt() {
    // bis #0x18, sr (GIE | CPUOFF), encoded with an immediate.
    let (mut cpu, mut bus) = machine(&[f1(0xD, 0, 0, 0, 3, 2), 0x0018, 0x4303]);
    bus.flat.mem[0xFFEC..0xFFEE].copy_from_slice(&0x4100u16.to_le_bytes());
    // ISR: bic #0x10, 0(sp) (wake on return), reti.
    let isr = [f1(0xC, 0, 1, 0, 3, 1), 0x0010, 0x0000, 0x1300];
    for (i, w) in isr.iter().enumerate() {
        let a = 0x4100 + 2 * i;
        bus.flat.mem[a..a + 2].copy_from_slice(&w.to_le_bytes());
    }
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.step_bounded(&mut bus, 100).unwrap(), Event::Idle);
    assert_eq!(cpu.cycles, 100, "idle time runs to the limit");
    bus.irq = Some(Irq {
        vector: 6,
        non_maskable: false,
    });
    assert_eq!(cpu.step(&mut bus).unwrap(), Event::Interrupt { vector: 6 });
    step(&mut cpu, &mut bus);
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[SR] & flag::CPUOFF, 0, "woken by the ISR");
    assert_eq!(cpu.step(&mut bus).unwrap(), Event::Executed { pc: ORG + 4 });
}

/// The firmware's sleep: `dint`, check, `bis #GIE|CPUOFF, sr`. An
/// interrupt requested while GIE was off is taken right after the `bis`
/// (one instruction of EINT latency, then a cycle to wake), never slept
/// through to the next event.
#[test]
fn sleeping_with_an_interrupt_pending_wakes_at_once() {
    let (mut cpu, mut bus) = machine(&[f1(0xD, 0, 0, 0, 3, 2), 0x0018, 0x4303]);
    bus.flat.mem[0xFFEC..0xFFEE].copy_from_slice(&0x4100u16.to_le_bytes());
    bus.flat.mem[0x4100..0x4102].copy_from_slice(&0x1300u16.to_le_bytes());
    bus.irq = Some(Irq {
        vector: 6,
        non_maskable: false,
    });
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.regs[SR] & (flag::GIE | flag::CPUOFF), 0x18);
    let c0 = cpu.cycles;
    assert_eq!(cpu.step_bounded(&mut bus, 10_000).unwrap(), Event::Idle);
    assert_eq!(cpu.cycles - c0, 1, "one cycle asleep, not up to the limit");
    assert_eq!(
        cpu.step_bounded(&mut bus, 10_000).unwrap(),
        Event::Interrupt { vector: 6 }
    );
    assert_eq!(cpu.stats.sleep_cycles, 1);
    // Without the request the CPU sleeps to the limit.
    let (mut cpu, mut bus) = machine(&[f1(0xD, 0, 0, 0, 3, 2), 0x0018, 0x4303]);
    step(&mut cpu, &mut bus);
    assert_eq!(cpu.step_bounded(&mut bus, 10_000).unwrap(), Event::Idle);
    assert_eq!(cpu.cycles, 10_000);
}

#[test]
fn hardware_multiplier_modes() {
    let mut bus = FlatBus::default();
    let w = |bus: &mut FlatBus, a: u16, v: u16| bus.write16(a, v, 0).unwrap();
    let r = |bus: &mut FlatBus, a: u16| bus.read16(a, 0).unwrap();
    w(&mut bus, 0x0130, 0xFFFF); // MPY
    w(&mut bus, 0x0138, 0xFFFF);
    assert_eq!((r(&mut bus, 0x013A), r(&mut bus, 0x013C)), (0x0001, 0xFFFE));
    assert_eq!(r(&mut bus, 0x013E), 0);
    w(&mut bus, 0x0132, 0xFFFF); // MPYS -1 * 3
    w(&mut bus, 0x0138, 3);
    assert_eq!((r(&mut bus, 0x013A), r(&mut bus, 0x013C)), (0xFFFD, 0xFFFF));
    assert_eq!(r(&mut bus, 0x013E), 0xFFFF);
    w(&mut bus, 0x013A, 0xFFFF); // MAC with a carry out
    w(&mut bus, 0x013C, 0xFFFF);
    w(&mut bus, 0x0134, 1);
    w(&mut bus, 0x0138, 1);
    assert_eq!((r(&mut bus, 0x013A), r(&mut bus, 0x013C)), (0, 0));
    assert_eq!(r(&mut bus, 0x013E), 1);
    w(&mut bus, 0x0136, 0xFFFE); // MACS 0 + -2 * 1
    w(&mut bus, 0x0138, 1);
    assert_eq!(r(&mut bus, 0x013A), 0xFFFE);
    assert_eq!(r(&mut bus, 0x013E), 0xFFFF);
}

#[test]
fn invalid_opcodes_and_bad_fetches_are_errors_with_their_address() {
    let (mut cpu, mut bus) = machine(&[0x0123]);
    assert_eq!(
        cpu.step(&mut bus),
        Err(EmuError::InvalidOpcode {
            pc: ORG,
            word: 0x0123
        })
    );
    let (mut cpu, mut bus) = machine(&[f1(0x4, 4, 0, 0, 0, 0)]); // mov r4, pc
    cpu.regs[4] = 0x0100;
    step(&mut cpu, &mut bus);
    let e = cpu.step(&mut bus).unwrap_err();
    assert!(e.to_string().contains("0x0100"), "{e}");
}
