//! The MSP430 CPU (the original 16-bit core of the x1xx family, not the
//! CPUX): 27 instructions in three formats, seven addressing modes, the
//! constant generators R2/R3, the status flags, interrupts with their
//! acceptance and `reti` timing, the low-power modes, and the cycle count of
//! every instruction from SLAU049 ("MSP430x1xx Family User's Guide")
//! section 3.4.4, tables 3-14 to 3-16.

use thiserror::Error;

use crate::bus::{Bus, BusError, RESET_VECTOR};

mod decode;
pub(crate) mod handlers;
mod ops;

use decode::{lookup, Cache, Decoded, Mode, Operand};
use handlers::Table;
use ops::{alu, f1_cycles, f2_cycles, jump_taken, unary};

pub const PC: usize = 0;
pub const SP: usize = 1;
pub const SR: usize = 2;

/// Status register bits (SLAU049 figure 3-6).
pub mod flag {
    pub const C: u16 = 0x0001;
    pub const Z: u16 = 0x0002;
    pub const N: u16 = 0x0004;
    pub const GIE: u16 = 0x0008;
    pub const CPUOFF: u16 = 0x0010;
    pub const OSCOFF: u16 = 0x0020;
    pub const SCG0: u16 = 0x0040;
    pub const SCG1: u16 = 0x0080;
    pub const V: u16 = 0x0100;
}
use flag::*;

const ARITH: u16 = C | Z | N | V;

/// Whose cycle table and interrupt rules to follow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Timing {
    /// SLAU049: the chip. An interrupt is accepted only after the
    /// instruction following `eint` (and still right after `dint`), and
    /// acceptance clears the whole SR.
    Slau049,
    /// mspdebug 0.22's simulator, for the differential test: a constant
    /// generator costs what its encoded addressing mode would (`#1` is
    /// "indexed", 3 cycles into a register; `#2`, `#4`, `#8`, `#-1` are
    /// "indirect", 2) where table 3-16 counts it as a register (1); GIE
    /// takes effect at once, and acceptance clears only GIE and CPUOFF.
    Mspdebug,
}

/// An emulation stop: what went wrong and where.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum EmuError {
    #[error("at pc 0x{pc:04x}: {source}")]
    Bus {
        pc: u16,
        #[source]
        source: BusError,
    },
    #[error("invalid opcode 0x{word:04x} at pc 0x{pc:04x}")]
    InvalidOpcode { pc: u16, word: u16 },
}

/// What one [`Cpu::step`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Executed the instruction at `pc`.
    Executed { pc: u16 },
    /// Accepted the interrupt with this vector (entry sequence, 6 cycles).
    Interrupt { vector: u8 },
    /// Low-power mode: MCLK is off, time advanced to the next event.
    Idle,
    /// A reset (PUC) request: registers cleared, PC from 0xFFFE.
    Reset,
}

/// Timing of one interrupt vector over a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IsrStats {
    pub count: u64,
    /// Most cycles from acceptance to the end of `reti`, nested interrupts
    /// included.
    pub max_cycles: u64,
    /// Most cycles without the nested interrupts' time.
    pub max_own_cycles: u64,
}

/// Budget figures the CPU measures while it runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stats {
    pub instructions: u64,
    /// MCLK cycles spent with CPUOFF set (low-power modes).
    pub sleep_cycles: u64,
    /// Lowest SP seen after an instruction (the stack's high-water mark).
    pub sp_min: u16,
    /// The instruction after which SP was at its lowest (or the one an
    /// interrupt entry interrupted).
    pub sp_min_pc: u16,
    /// Longest time with GIE clear after interrupts were first enabled,
    /// cycles, and the PC of the instruction that opened that window.
    pub gie_off_max: u64,
    pub gie_off_max_pc: u16,
    pub isr: [IsrStats; 16],
}

impl Default for Stats {
    fn default() -> Self {
        Self {
            instructions: 0,
            sleep_cycles: 0,
            sp_min: u16::MAX,
            sp_min_pc: 0,
            gie_off_max: 0,
            gie_off_max_pc: 0,
            isr: [IsrStats::default(); 16],
        }
    }
}

/// Where the cycles of one interrupt vector's worst invocation went: the
/// cycles of each instruction it executed itself (nested interrupts
/// excluded), in order. For finding what to make cheaper in a budget; off
/// unless [`Cpu::profile_isr`] asked for it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct IsrProfile {
    pub vector: u8,
    /// (pc, cycles) of each instruction of the worst invocation so far.
    pub worst: Vec<(u16, u32)>,
    /// Its own cycles without the 6-cycle entry.
    pub worst_cycles: u64,
    current: Vec<(u16, u32)>,
}

impl IsrProfile {
    fn finish(&mut self) {
        let cycles: u64 = self.current.iter().map(|&(_, c)| u64::from(c)).sum();
        if cycles > self.worst_cycles {
            self.worst_cycles = cycles;
            std::mem::swap(&mut self.worst, &mut self.current);
        }
        self.current.clear();
    }
}

/// An interrupt being serviced (for the entry-to-`reti` timing).
#[derive(Debug, Clone, Copy)]
struct Frame {
    vector: u8,
    entry: u64,
    nested: u64,
}

/// Where an operand lives.
#[derive(Debug, Clone, Copy)]
enum Loc {
    Reg(usize),
    Mem(u16),
    /// A constant generator or immediate: writes go nowhere.
    None,
}

/// Addressing-mode class of a source operand, for the cycle tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SrcClass {
    /// Rn, or a constant generator (R2 modes 2-3, R3 any mode).
    Reg,
    /// @Rn
    Ind,
    /// @Rn+
    IndInc,
    /// #N (@PC+)
    Imm,
    /// X(Rn), EDE (symbolic), &EDE (absolute)
    Idx,
}

/// The CPU's registers, cycle counter and measurements.
#[derive(Debug, Clone)]
pub struct Cpu {
    pub regs: [u16; 16],
    /// MCLK cycles since power-up (also counted in low-power modes, where
    /// they are the time the CPU would have used).
    pub cycles: u64,
    pub timing: Timing,
    pub stats: Stats,
    /// GIE before the last instruction (the one-instruction EINT latency).
    prev_gie: bool,
    next_event: u64,
    frames: Vec<Frame>,
    gie_armed: bool,
    gie_off_since: Option<(u64, u16)>,
    profile: Option<Box<IsrProfile>>,
    /// Calls and interrupt entries nested now, and at the deepest SP.
    call_trace: Option<Box<CallTrace>>,
    sp_min_moved: bool,
    /// Decodings of the instructions in the bus's immutable memory.
    decoded: Cache,
    /// GIE as `track_gie` last saw it.
    tracked_gie: bool,
    /// Every instruction through [`Cpu::step_bounded`] and the general
    /// decoder: the straightforward path the fast one is checked against.
    reference: bool,
}

/// A shadow call stack: (entry address, SP after the call or entry) of each
/// call and accepted interrupt still open, and a copy at the deepest SP.
#[derive(Debug, Clone, Default)]
struct CallTrace {
    open: Vec<(u16, u16)>,
    deepest: Vec<(u16, u16)>,
}

impl Cpu {
    pub fn new(timing: Timing) -> Self {
        Self {
            regs: [0; 16],
            cycles: 0,
            timing,
            stats: Stats::default(),
            prev_gie: false,
            next_event: 0,
            frames: Vec::new(),
            gie_armed: false,
            gie_off_since: None,
            profile: None,
            call_trace: None,
            sp_min_moved: false,
            decoded: Cache::default(),
            tracked_gie: false,
            reference: false,
        }
    }

    /// Runs every instruction one [`Cpu::step`] at a time through the
    /// general decoder (no predecoded cache, no inline run loop): slow, for
    /// checking that the fast path gives the same cycles and results.
    pub fn set_reference(&mut self, on: bool) {
        self.reference = on;
    }

    /// From now on, record where the cycles of `vector`'s worst invocation
    /// go ([`Cpu::isr_profile`]).
    pub fn profile_isr(&mut self, vector: u8) {
        self.profile = Some(Box::new(IsrProfile {
            vector,
            ..IsrProfile::default()
        }));
    }

    pub fn isr_profile(&self) -> Option<&IsrProfile> {
        self.profile.as_deref()
    }

    /// From now on, follow calls and interrupt entries (a shadow call
    /// stack), to say which were nested at the deepest SP
    /// ([`Cpu::deepest_calls`]).
    pub fn trace_calls(&mut self) {
        self.call_trace = Some(Box::default());
    }

    /// (entry address, SP) of each call and interrupt open at the deepest
    /// SP so far, outermost first (with [`Cpu::trace_calls`]).
    pub fn deepest_calls(&self) -> Option<&[(u16, u16)]> {
        self.call_trace.as_deref().map(|t| t.deepest.as_slice())
    }

    /// After an instruction or an interrupt entry: calls opened (`call`,
    /// `entered`) and returned from (SP above their frame).
    fn trace_step(&mut self, opcode: Option<u16>, entered: bool) {
        let (pc, sp) = (self.regs[PC], self.regs[SP]);
        let Some(t) = self.call_trace.as_deref_mut() else {
            return;
        };
        while t.open.last().is_some_and(|&(_, at)| at < sp) {
            t.open.pop();
        }
        if entered || opcode.is_some_and(|w| w & 0xFF80 == 0x1280) {
            t.open.push((pc, sp));
        }
        if self.sp_min_moved {
            self.sp_min_moved = false;
            t.deepest.clone_from(&t.open);
        }
    }

    /// Power-up or PUC: registers cleared, PC from the reset vector.
    pub fn reset<B: Bus>(&mut self, bus: &mut B) -> Result<(), EmuError> {
        self.regs = [0; 16];
        self.prev_gie = false;
        self.frames.clear();
        self.gie_off_since = None;
        self.gie_armed = false;
        self.tracked_gie = false;
        self.next_event = 0;
        self.regs[PC] = bus
            .fetch(0xFFFE)
            .map_err(|source| EmuError::Bus { pc: 0xFFFE, source })?;
        Ok(())
    }

    pub fn pc(&self) -> u16 {
        self.regs[PC]
    }

    /// Forces the next [`Cpu::step`] to call [`Bus::advance`] (after the
    /// caller changed a peripheral from outside).
    pub fn poke_events(&mut self) {
        self.next_event = 0;
    }

    /// Runs until `cycles >= limit`; returns the last event.
    pub fn run_until<B: Bus>(&mut self, bus: &mut B, limit: u64) -> Result<(), EmuError> {
        let plain = self.profile.is_none() && self.call_trace.is_none() && !self.reference;
        while self.cycles < limit {
            if plain {
                self.run_fast(bus, limit)?;
                if self.cycles >= limit {
                    break;
                }
            }
            self.step_bounded(bus, limit)?;
        }
        Ok(())
    }

    /// [`Cpu::step_bounded`] over and over in one loop, with predecoded
    /// instructions, the peripheral events and the low-power idling
    /// inline: the same decisions in the same order, each with the
    /// effects, cycles and measurements of a step. Hands back to
    /// `step_bounded` for what it does not do itself (a reset request, an
    /// instruction the cache does not hold) and at `limit`.
    #[inline]
    fn run_fast<B: Bus>(&mut self, bus: &mut B, limit: u64) -> Result<(), EmuError> {
        let timing = self.timing;
        let mut cache = std::mem::take(&mut self.decoded);
        let slots = cache.slots(timing);
        let mut done = 0;
        // `prev_gie` and GIE as `track_gie` last saw it, in registers (only
        // an instruction that changes GIE, RETI among them, changes them).
        let mut prev_gie = self.prev_gie;
        let mut tracked = self.tracked_gie;
        let r = 'run: loop {
            if self.cycles >= self.next_event.min(limit) {
                if self.cycles >= limit {
                    break Ok(());
                }
                self.next_event = bus.advance(self.cycles);
            }
            if let Some(irq) = bus.pending() {
                if irq.vector == RESET_VECTOR {
                    break Ok(());
                }
                let gie = match timing {
                    Timing::Slau049 => prev_gie && self.regs[SR] & GIE != 0,
                    Timing::Mspdebug => self.regs[SR] & GIE != 0,
                };
                if irq.non_maskable || gie {
                    if let Err(e) = self.enter_interrupt(bus, irq.vector) {
                        break Err(e);
                    }
                    prev_gie = self.prev_gie;
                    tracked = self.tracked_gie;
                    continue;
                }
            }
            let sr = self.regs[SR];
            if sr & CPUOFF != 0 {
                self.idle(bus, limit);
                prev_gie = self.prev_gie;
                continue;
            }
            let pc = self.regs[PC];
            let d = lookup(slots, bus, timing, pc);
            if d.is_slow() {
                break Ok(());
            }
            prev_gie = sr & GIE != 0;
            self.prev_gie = prev_gie;
            if let Err(e) = self.run_decoded(bus, d) {
                break Err(e.at(pc));
            }
            done += 1;
            if self.regs[SP] < self.stats.sp_min {
                self.stats.sp_min = self.regs[SP];
                self.stats.sp_min_pc = pc;
                self.sp_min_moved = true;
            }
            // `track_gie` does nothing while GIE stays what it last saw.
            if (self.regs[SR] & GIE != 0) != tracked {
                self.track_gie(pc);
                tracked = self.tracked_gie;
                prev_gie = self.prev_gie;
            }
            // Until the next event or an instruction that writes SR, GIE
            // and CPUOFF stay as they are and the request (if any) stays
            // what it is: when no request would be accepted at the next
            // boundary, none is at any before then, and the CPU stays on.
            // Those instructions then run back to back with only the
            // checks that can change between them.
            if d.writes_sr() {
                continue;
            }
            if let Some(irq) = bus.pending() {
                if irq.non_maskable || self.regs[SR] & GIE != 0 {
                    continue;
                }
            }
            // The decoding of the instruction after this one is loaded
            // before it runs: straight-line code then does not wait for the
            // handler's PC to find its next handler.
            let mut pc = self.regs[PC];
            let mut d = lookup(slots, bus, timing, pc);
            loop {
                if self.cycles >= self.next_event.min(limit) || d.is_slow() || d.writes_sr() {
                    break;
                }
                let next_pc = d.next(pc);
                let next = slots[usize::from(next_pc >> 1)];
                if let Err(e) = self.run_decoded(bus, d) {
                    break 'run Err(e.at(pc));
                }
                done += 1;
                if self.regs[SP] < self.stats.sp_min {
                    self.stats.sp_min = self.regs[SP];
                    self.stats.sp_min_pc = pc;
                    self.sp_min_moved = true;
                }
                let at = self.regs[PC];
                d = if at == next_pc && !next.is_unknown() {
                    next
                } else {
                    lookup(slots, bus, timing, at)
                };
                pc = at;
            }
        };
        self.prev_gie = prev_gie;
        self.stats.instructions += done;
        self.decoded = cache;
        r
    }

    /// The CPU is off: MCLK's cycles pass until the next peripheral event
    /// (or `limit`).
    #[inline]
    fn idle<B: Bus>(&mut self, bus: &mut B, limit: u64) {
        // An interrupt already requested (masked only by the EINT
        // latency of the `bis #GIE|CPUOFF` that slept) wakes the CPU
        // at once: no skipping ahead to the next peripheral event.
        let wake_now = bus
            .pending()
            .is_some_and(|i| i.non_maskable || self.regs[SR] & GIE != 0);
        let target = if wake_now {
            self.cycles + 1
        } else {
            self.next_event.min(limit).max(self.cycles + 1)
        };
        self.stats.sleep_cycles += target - self.cycles;
        self.cycles = target;
        self.prev_gie = self.regs[SR] & GIE != 0;
    }

    /// One instruction, interrupt acceptance or idle period.
    pub fn step<B: Bus>(&mut self, bus: &mut B) -> Result<Event, EmuError> {
        self.step_bounded(bus, u64::MAX)
    }

    /// As [`Cpu::step`]; an idle CPU does not advance past `limit`.
    #[inline]
    pub fn step_bounded<B: Bus>(&mut self, bus: &mut B, limit: u64) -> Result<Event, EmuError> {
        if self.cycles >= self.next_event {
            self.next_event = bus.advance(self.cycles);
        }
        if let Some(irq) = bus.pending() {
            if irq.vector == RESET_VECTOR {
                bus.acknowledge(RESET_VECTOR, self.cycles);
                self.reset(bus)?;
                return Ok(Event::Reset);
            }
            let gie = match self.timing {
                Timing::Slau049 => self.prev_gie && self.regs[SR] & GIE != 0,
                Timing::Mspdebug => self.regs[SR] & GIE != 0,
            };
            if irq.non_maskable || gie {
                self.enter_interrupt(bus, irq.vector)?;
                if self.call_trace.is_some() {
                    self.trace_step(None, true);
                }
                return Ok(Event::Interrupt { vector: irq.vector });
            }
        }
        if self.regs[SR] & CPUOFF != 0 {
            self.idle(bus, limit);
            return Ok(Event::Idle);
        }
        let pc = self.regs[PC];
        self.prev_gie = self.regs[SR] & GIE != 0;
        let profiled = self
            .profile
            .as_ref()
            .is_some_and(|p| self.frames.last().is_some_and(|f| f.vector == p.vector));
        let (before, depth) = (self.cycles, self.frames.len());
        let opcode = match self.call_trace {
            Some(_) => bus.fetch(pc).ok(),
            None => None,
        };
        let d = if self.reference {
            decode::Decoded::SLOW
        } else {
            lookup(self.decoded.slots(self.timing), bus, self.timing, pc)
        };
        if d.is_slow() {
            self.execute(bus)
        } else {
            self.run_decoded(bus, d)
        }
        .map_err(|e| e.at(pc))?;
        if profiled {
            if let Some(p) = self.profile.as_deref_mut() {
                p.current.push((pc, (self.cycles - before) as u32));
                if self.frames.len() < depth {
                    p.finish();
                }
            }
        }
        self.stats.instructions += 1;
        self.after_instruction(pc);
        if self.call_trace.is_some() {
            self.trace_step(opcode, false);
        }
        Ok(Event::Executed { pc })
    }

    #[inline]
    fn after_instruction(&mut self, pc: u16) {
        if self.regs[SP] < self.stats.sp_min {
            self.stats.sp_min = self.regs[SP];
            self.stats.sp_min_pc = pc;
            self.sp_min_moved = true;
        }
        self.track_gie(pc);
    }

    #[inline]
    fn track_gie(&mut self, pc: u16) {
        let gie = self.regs[SR] & GIE != 0;
        self.tracked_gie = gie;
        if gie {
            self.gie_armed = true;
            if let Some((since, at)) = self.gie_off_since.take() {
                let len = self.cycles - since;
                if len > self.stats.gie_off_max {
                    self.stats.gie_off_max = len;
                    self.stats.gie_off_max_pc = at;
                }
            }
        } else if self.gie_armed && self.gie_off_since.is_none() {
            self.gie_off_since = Some((self.cycles, pc));
        }
    }

    fn enter_interrupt<B: Bus>(&mut self, bus: &mut B, vector: u8) -> Result<(), EmuError> {
        let pc = self.regs[PC];
        let err = |source| EmuError::Bus { pc, source };
        let now = self.cycles;
        let sp = self.regs[SP].wrapping_sub(2);
        bus.write16(sp & !1, pc, now).map_err(err)?;
        let sp = sp.wrapping_sub(2);
        bus.write16(sp & !1, self.regs[SR], now).map_err(err)?;
        self.regs[SP] = sp;
        self.regs[SR] = match self.timing {
            Timing::Slau049 => 0,
            Timing::Mspdebug => self.regs[SR] & !(GIE | CPUOFF),
        };
        self.regs[PC] = bus.fetch(0xFFE0 + 2 * u16::from(vector)).map_err(err)?;
        bus.acknowledge(vector, now);
        self.next_event = 0;
        self.frames.push(Frame {
            vector,
            entry: now,
            nested: 0,
        });
        self.cycles += 6;
        self.prev_gie = false;
        self.after_instruction(pc);
        Ok(())
    }

    fn leave_interrupt(&mut self) {
        let Some(f) = self.frames.pop() else {
            return;
        };
        let total = self.cycles - f.entry;
        let own = total - f.nested;
        let s = &mut self.stats.isr[f.vector as usize & 15];
        s.count += 1;
        s.max_cycles = s.max_cycles.max(total);
        s.max_own_cycles = s.max_own_cycles.max(own);
        if let Some(parent) = self.frames.last_mut() {
            parent.nested += total;
        }
    }

    // ------------------------------------------------------------ memory

    /// Plain memory inline (no frame: [`Bus::mem_read`] answers in
    /// registers), everything else out of line.
    #[inline(always)]
    fn read<B: Bus>(&mut self, bus: &mut B, addr: u16, byte: bool) -> Result<u16, Fault> {
        match bus.mem_read(addr, byte) {
            Some(v) => Ok(v),
            None => self.read_slow(bus, addr, byte),
        }
    }

    /// A peripheral read or one [`Bus::mem_read`] left to the full access.
    #[inline(never)]
    fn read_slow<B: Bus>(&mut self, bus: &mut B, addr: u16, byte: bool) -> Result<u16, Fault> {
        if addr < 0x0200 && bus.timed(addr, false) {
            self.next_event = 0;
        }
        Ok(if byte {
            u16::from(bus.read8(addr, self.cycles)?)
        } else {
            bus.read16(addr & !1, self.cycles)?
        })
    }

    #[inline(always)]
    fn write<B: Bus>(&mut self, bus: &mut B, addr: u16, v: u16, byte: bool) -> Result<(), Fault> {
        if bus.mem_write(addr, v, byte) {
            return Ok(());
        }
        self.write_slow(bus, addr, v, byte)
    }

    /// A peripheral write or one [`Bus::mem_write`] left to the full
    /// access.
    #[inline(never)]
    fn write_slow<B: Bus>(
        &mut self,
        bus: &mut B,
        addr: u16,
        v: u16,
        byte: bool,
    ) -> Result<(), Fault> {
        if addr < 0x0200 && bus.timed(addr, true) {
            self.next_event = 0;
        }
        if byte {
            bus.write8(addr, v as u8, self.cycles)?;
        } else {
            bus.write16(addr & !1, v, self.cycles)?;
        }
        Ok(())
    }

    #[inline]
    fn fetch_pc<B: Bus>(&mut self, bus: &mut B) -> Result<u16, Fault> {
        let w = bus.fetch(self.regs[PC])?;
        self.regs[PC] = self.regs[PC].wrapping_add(2);
        Ok(w)
    }

    #[inline(always)]
    fn set_reg(&mut self, r: usize, v: u16) {
        match r {
            PC | SP => self.regs[r] = v & !1,
            3 => {}
            _ => self.regs[r] = v,
        }
    }

    // ---------------------------------------------------------- operands

    /// Decodes a source (or format-II) operand: where it is and its value.
    #[inline]
    fn operand<B: Bus>(
        &mut self,
        bus: &mut B,
        a_s: u16,
        reg: usize,
        byte: bool,
        want_value: bool,
    ) -> Result<(Loc, u16), Fault> {
        let mask = if byte { 0xFF } else { 0xFFFF };
        // Constant generators (SLAU049 table 3-2).
        if reg == 3 {
            let v = [0, 1, 2, 0xFFFF][a_s as usize] & mask;
            return Ok((Loc::None, v));
        }
        if reg == SR && a_s >= 2 {
            return Ok((Loc::None, if a_s == 2 { 4 } else { 8 }));
        }
        let addr = match a_s {
            0 => return Ok((Loc::Reg(reg), self.regs[reg] & mask)),
            1 => {
                let base = if reg == SR { 0 } else { self.regs[reg] };
                let x = self.fetch_pc(bus)?;
                x.wrapping_add(base)
            }
            2 => self.regs[reg],
            _ => {
                let a = self.regs[reg];
                let inc = if byte && reg != SP && reg != PC { 1 } else { 2 };
                self.regs[reg] = a.wrapping_add(inc);
                a
            }
        };
        let v = if want_value {
            self.read(bus, addr, byte)?
        } else {
            0
        };
        Ok((Loc::Mem(addr), v))
    }

    #[inline(always)]
    fn store<B: Bus>(&mut self, bus: &mut B, loc: Loc, v: u16, byte: bool) -> Result<(), Fault> {
        match loc {
            Loc::Reg(r) => {
                self.set_reg(r, if byte { v & 0xFF } else { v });
                Ok(())
            }
            Loc::Mem(a) => self.write(bus, a, v, byte),
            Loc::None => Ok(()),
        }
    }

    // --------------------------------------------------------- execution

    #[inline]
    fn execute<B: Bus>(&mut self, bus: &mut B) -> Result<(), Fault> {
        let ins = self.fetch_pc(bus)?;
        match ins >> 12 {
            0x1 => self.format2(bus, ins),
            0x2 | 0x3 => {
                self.jump(ins);
                Ok(())
            }
            0x4..=0xF => self.format1(bus, ins),
            _ => Err(Fault::opcode(ins)),
        }
    }

    fn jump(&mut self, ins: u16) {
        if jump_taken(ins >> 10, self.regs[SR]) {
            let off = (((ins & 0x03FF) << 6) as i16 >> 5) as u16;
            self.regs[PC] = self.regs[PC].wrapping_add(off);
        }
        self.cycles += 2;
    }

    fn format2<B: Bus>(&mut self, bus: &mut B, ins: u16) -> Result<(), Fault> {
        let op = (ins >> 7) & 7;
        let byte = ins & 0x0040 != 0;
        let a_s = (ins >> 4) & 3;
        let reg = (ins & 15) as usize;
        if op == 7 || ins & 0xFC00 != 0x1000 {
            return Err(Fault::opcode(ins));
        }
        if op == 6 {
            // RETI
            if ins != 0x1300 {
                return Err(Fault::opcode(ins));
            }
            return self.reti(bus);
        }
        let cycles = f2_cycles(self.timing, ins);
        // SWPB, SXT and CALL are word-only; their byte forms are invalid.
        if byte && matches!(op, 1 | 3 | 5) {
            return Err(Fault::opcode(ins));
        }
        let (loc, val) = self.operand(bus, a_s, reg, byte, true)?;
        match op {
            0..=3 => {
                let (r, f) = unary(op, val, byte, self.regs[SR]);
                self.regs[SR] = f;
                self.store(bus, loc, r, byte && op != 1 && op != 3)?;
            }
            4 => {
                let sp = self.regs[SP].wrapping_sub(2);
                self.regs[SP] = sp;
                self.write(bus, sp, val, byte)?;
            }
            _ => {
                // CALL
                let sp = self.regs[SP].wrapping_sub(2);
                self.regs[SP] = sp;
                let ret = self.regs[PC];
                self.write(bus, sp, ret, false)?;
                self.regs[PC] = val & !1;
            }
        }
        self.cycles += cycles;
        Ok(())
    }

    fn reti<B: Bus>(&mut self, bus: &mut B) -> Result<(), Fault> {
        let sp = self.regs[SP];
        let sr = self.read(bus, sp, false)?;
        let pc = self.read(bus, sp.wrapping_add(2), false)?;
        self.regs[SR] = sr;
        self.regs[PC] = pc & !1;
        self.regs[SP] = sp.wrapping_add(4);
        self.cycles += 5;
        self.prev_gie = sr & GIE != 0;
        self.leave_interrupt();
        Ok(())
    }

    // ------------------------------------------------------ predecoded

    /// The value of a predecoded source operand, with its side effect
    /// (`@Rn+` increments), and where it is (for format II).
    #[inline(always)]
    fn locate<B: Bus>(&mut self, bus: &mut B, o: Operand, byte: bool) -> Result<(Loc, u16), Fault> {
        let r = usize::from(o.reg);
        let addr = match o.mode {
            Mode::Reg => {
                let mask = if byte { 0xFF } else { 0xFFFF };
                return Ok((Loc::Reg(r), self.regs[r] & mask));
            }
            Mode::Imm => return Ok((Loc::None, o.val)),
            Mode::Abs => o.val,
            Mode::Ind => self.regs[r],
            Mode::IndInc => {
                let a = self.regs[r];
                self.regs[r] = a.wrapping_add(o.val);
                a
            }
            Mode::Idx => self.regs[r].wrapping_add(o.val),
        };
        Ok((Loc::Mem(addr), self.read(bus, addr, byte)?))
    }

    /// Runs a predecoded instruction through the handler of its shape.
    #[inline(always)]
    fn run_decoded<B: Bus>(&mut self, bus: &mut B, d: Decoded) -> Result<(), Fault> {
        let h = d.handler();
        Table::<B>::ALL[h >> 5][h & 31](self, bus, d)
    }

    fn format1<B: Bus>(&mut self, bus: &mut B, ins: u16) -> Result<(), Fault> {
        let op = ins >> 12;
        let sreg = ((ins >> 8) & 15) as usize;
        let ad = (ins >> 7) & 1;
        let byte = ins & 0x0040 != 0;
        let a_s = (ins >> 4) & 3;
        let dreg = (ins & 15) as usize;
        let cycles = f1_cycles(self.timing, ins);
        let (_, src) = self.operand(bus, a_s, sreg, byte, true)?;
        let (dloc, dst) = if ad == 0 {
            let mask = if byte { 0xFF } else { 0xFFFF };
            let v = if dreg == 3 { 0 } else { self.regs[dreg] & mask };
            (Loc::Reg(dreg), v)
        } else {
            let base = if dreg == SR || dreg == 3 {
                0
            } else {
                self.regs[dreg]
            };
            let x = self.fetch_pc(bus)?;
            let addr = x.wrapping_add(base);
            let v = if op == 0x4 {
                0
            } else {
                self.read(bus, addr, byte)?
            };
            (Loc::Mem(addr), v)
        };
        let (result, flags, write) = alu(op, src, dst, byte, self.regs[SR]);
        self.regs[SR] = flags;
        if write {
            self.store(bus, dloc, result, byte)?;
        }
        self.cycles += cycles;
        Ok(())
    }
}

/// Internal fault, given its PC by [`Cpu::step`]. One box: a handler's
/// `Result<(), Fault>` is a nullable pointer, returned in a register.
struct Fault(Box<FaultKind>);

enum FaultKind {
    Bus(BusError),
    Opcode(u16),
}

impl Fault {
    #[cold]
    fn opcode(word: u16) -> Self {
        Fault(Box::new(FaultKind::Opcode(word)))
    }

    fn at(self, pc: u16) -> EmuError {
        match *self.0 {
            FaultKind::Bus(source) => EmuError::Bus { pc, source },
            FaultKind::Opcode(word) => EmuError::InvalidOpcode { pc, word },
        }
    }
}

impl From<BusError> for Fault {
    #[cold]
    fn from(e: BusError) -> Self {
        Fault(Box::new(FaultKind::Bus(e)))
    }
}

#[inline]
/// Addressing-mode class of source operand `a_s`/`reg`, for the cycle tables.
fn src_class(a_s: u16, reg: usize) -> SrcClass {
    if reg == 3 || (reg == SR && a_s >= 2) {
        return SrcClass::Reg;
    }
    match a_s {
        0 => SrcClass::Reg,
        1 => SrcClass::Idx,
        2 => SrcClass::Ind,
        _ if reg == PC => SrcClass::Imm,
        _ => SrcClass::IndInc,
    }
}
