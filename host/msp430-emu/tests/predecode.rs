//! The predecoded path (instructions in immutable memory, run back to back
//! by `Cpu::run_until`) against the general decoder, one `Cpu::step` at a
//! time: random programs of every format, addressing mode and register
//! from random register and memory states, with an interrupt request at a
//! random cycle and the low-power modes, give the same registers, cycles,
//! measurements, memory and errors.

use msp430_emu::cpu::{PC, SP, SR};
use msp430_emu::flat::FlatBus;
use msp430_emu::{Bus, BusError, Cpu, Irq, Timing};
use proptest::prelude::*;

const ORG: u16 = 0x4000;

/// FlatBus whose memory from `ORG` up is flash: writes there fail, and with
/// `rom` the CPU is told it never changes (so it caches decodings).
struct RomBus {
    flat: FlatBus,
    rom: bool,
    /// Interrupt request (vector 5) from this cycle until accepted.
    irq_at: u64,
    raised: bool,
    taken: bool,
}

impl Bus for RomBus {
    fn read8(&mut self, a: u16, n: u64) -> Result<u8, BusError> {
        self.flat.read8(a, n)
    }
    fn read16(&mut self, a: u16, n: u64) -> Result<u16, BusError> {
        self.flat.read16(a, n)
    }
    fn write8(&mut self, a: u16, v: u8, n: u64) -> Result<(), BusError> {
        if a >= ORG {
            return Err(BusError::FlashWrite { addr: a });
        }
        self.flat.write8(a, v, n)
    }
    fn write16(&mut self, a: u16, v: u16, n: u64) -> Result<(), BusError> {
        if a >= ORG - 1 {
            return Err(BusError::FlashWrite { addr: a });
        }
        self.flat.write16(a, v, n)
    }
    fn fetch(&mut self, a: u16) -> Result<u16, BusError> {
        self.flat.fetch(a)
    }
    fn pending(&self) -> Option<Irq> {
        self.raised.then_some(Irq {
            vector: 5,
            non_maskable: false,
        })
    }
    fn acknowledge(&mut self, _v: u8, _n: u64) {
        self.raised = false;
        self.taken = true;
    }
    fn advance(&mut self, now: u64) -> u64 {
        if now >= self.irq_at && !self.taken {
            self.raised = true;
        }
        if now < self.irq_at {
            self.irq_at
        } else {
            u64::MAX
        }
    }
    fn immutable(&self, a: u16) -> bool {
        self.rom && a >= ORG
    }
}

/// An instruction word of any format, biased to valid encodings.
fn word() -> impl Strategy<Value = u16> {
    prop_oneof![
        // Format I: op 4..F, any registers and modes.
        (4u16..16, 0u16..16, 0u16..2, 0u16..2, 0u16..4, 0u16..16).prop_map(
            |(op, s, ad, bw, a_s, d)| op << 12 | s << 8 | ad << 7 | bw << 6 | a_s << 4 | d
        ),
        // Format II: RRC .. CALL, RETI.
        (0u16..7, 0u16..2, 0u16..4, 0u16..16).prop_map(|(op, bw, a_s, r)| 0x1000
            | op << 7
            | bw << 6
            | a_s << 4
            | r),
        // Jumps, short ones mostly.
        (0u16..8, -8i16..8).prop_map(|(c, off)| 0x2000 | c << 10 | (off as u16 & 0x03FF)),
        // RETI, EINT, DINT, and BIS #GIE|CPUOFF, SR (sleep).
        prop_oneof![Just(0x1300u16), Just(0xD232), Just(0xC232), Just(0xD032)],
        any::<u16>(),
    ]
}

fn state() -> impl Strategy<Value = (Vec<u16>, [u16; 16], Vec<u8>, u64)> {
    (
        proptest::collection::vec(word(), 24),
        proptest::array::uniform16(any::<u16>()),
        // RAM-like contents of 0x0200..0x0600 (pointers land here often).
        proptest::collection::vec(any::<u8>(), 0x400),
        0u64..80,
    )
}

fn machine(code: &[u16], regs: [u16; 16], ram: &[u8], irq_at: u64, rom: bool) -> (Cpu, RomBus) {
    let mut flat = FlatBus::default();
    for (i, w) in code.iter().enumerate() {
        let a = usize::from(ORG) + 2 * i;
        flat.mem[a..a + 2].copy_from_slice(&w.to_le_bytes());
    }
    flat.mem[0x0200..0x0600].copy_from_slice(ram);
    flat.mem[0xFFFE..].copy_from_slice(&ORG.to_le_bytes());
    // Vector 5 into the program.
    flat.mem[0xFFEA..0xFFEC].copy_from_slice(&(ORG + 16).to_le_bytes());
    let mut bus = RomBus {
        flat,
        rom,
        irq_at,
        raised: false,
        taken: false,
    };
    let mut cpu = Cpu::new(Timing::Slau049);
    cpu.reset(&mut bus).unwrap();
    cpu.regs = regs;
    // Registers that point into RAM half the time, PC at the program,
    // SP in RAM, SR with GIE and CPUOFF but not the other low-power bits.
    for (reg, &r) in cpu.regs.iter_mut().zip(&regs).skip(4) {
        if r & 1 == 0 {
            *reg = 0x0200 + r % 0x0400;
        }
    }
    cpu.regs[PC] = ORG;
    cpu.regs[SP] = 0x0300 + ((regs[SP] % 0x0200) & !1);
    cpu.regs[SR] = regs[SR] & 0x011F;
    (cpu, bus)
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]

    #[test]
    fn predecoded_runs_match_the_general_decoder((code, regs, ram, irq_at) in state(), timing in 0..2u8) {
        let timing = if timing == 0 { Timing::Slau049 } else { Timing::Mspdebug };
        let (mut fast, mut fast_bus) = machine(&code, regs, &ram, irq_at, true);
        let (mut slow, mut slow_bus) = machine(&code, regs, &ram, irq_at, false);
        fast.timing = timing;
        slow.timing = timing;
        let limit = 100;
        let a = fast.run_until(&mut fast_bus, limit);
        let mut b = Ok(());
        while slow.cycles < limit {
            if let Err(e) = slow.step_bounded(&mut slow_bus, limit) {
                b = Err(e);
                break;
            }
        }
        prop_assert_eq!(&a, &b);
        prop_assert_eq!(fast.regs, slow.regs);
        prop_assert_eq!(fast.cycles, slow.cycles);
        prop_assert_eq!(&fast.stats, &slow.stats);
        prop_assert_eq!(fast.stats.isr, slow.stats.isr);
        prop_assert!(fast_bus.flat.mem == slow_bus.flat.mem, "memory differs");
    }
}
