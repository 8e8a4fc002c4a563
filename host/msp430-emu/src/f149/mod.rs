//! The MSP430F149 (SLAS272 memory map and interrupt vectors, SLAU049
//! peripherals) as a [`Bus`]: 2 KB RAM, 60 KB flash and 256 B of info
//! flash, the special-function registers, watchdog, Basic Clock, Timer_A3,
//! Timer_B7, ADC12, USART0 (UART), ports P1..P6 and the multiplier.
//!
//! Time: the CPU counts MCLK cycles; the chip keeps a picosecond timeline
//! (MCLK's period changes when the clock switches) on which the
//! peripherals and the outside world (the board) meet. Any register this
//! model does not implement is an error with its address.

pub mod adc;
pub mod clock;
pub mod port;
pub mod timer;
pub mod uart;

use std::collections::VecDeque;

use crate::bus::{Bus, BusError, Irq, RESET_VECTOR};
use crate::elf::Image;
use crate::hwmult::HwMult;

use adc::Adc12;
use clock::Clocks;
use port::Port;
use timer::{Kind, Timer};
use uart::Usart0;

/// SFR bits (SLAS272 "special function registers").
pub mod sfr {
    pub const IE1: u16 = 0x0000;
    pub const IE2: u16 = 0x0001;
    pub const IFG1: u16 = 0x0002;
    pub const IFG2: u16 = 0x0003;
    pub const ME1: u16 = 0x0004;
    pub const ME2: u16 = 0x0005;
    pub const WDTIFG: u8 = 0x01;
    pub const OFIFG: u8 = 0x02;
    pub const NMIIFG: u8 = 0x10;
    pub const WDTIE: u8 = 0x01;
    pub const OFIE: u8 = 0x02;
    pub const NMIIE: u8 = 0x10;
    pub const ACCVIE: u8 = 0x20;
    pub const URXIFG0: u8 = 0x40;
    pub const UTXIFG0: u8 = 0x80;
    pub const URXE0: u8 = 0x40;
    pub const UTXE0: u8 = 0x80;
}
use sfr::*;

/// Vector numbers of the F149 (0xFFE0 + 2·n).
pub mod vector {
    pub const PORT2: u8 = 1;
    pub const PORT1: u8 = 4;
    pub const TIMERA1: u8 = 5;
    pub const TIMERA0: u8 = 6;
    pub const ADC12: u8 = 7;
    pub const USART0TX: u8 = 8;
    pub const USART0RX: u8 = 9;
    pub const WDT: u8 = 10;
    pub const TIMERB1: u8 = 12;
    pub const TIMERB0: u8 = 13;
    pub const NMI: u8 = 14;
}

pub const WDTCTL: u16 = 0x0120;
pub const RAM: std::ops::Range<u16> = 0x0200..0x0A00;
pub const INFO: std::ops::Range<u16> = 0x1000..0x1100;
pub const FLASH_START: u16 = 0x1100;

const PS_PER_S: u64 = 1_000_000_000_000;

/// Why the chip reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ResetCause {
    WatchdogTimeout,
    WatchdogPassword,
}

/// An external pin: port 1..=6, bit 0..=7.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pin {
    pub port: u8,
    pub bit: u8,
}

#[derive(Debug, Clone)]
struct Watchdog {
    ctl: u8,
    cleared_at: u64,
}

pub struct Chip {
    mem: Vec<u8>,
    ie1: u8,
    ifg1: u8,
    me1: u8,
    ie2: u8,
    ifg2: u8,
    me2: u8,
    wdt: Watchdog,
    pub clocks: Clocks,
    pub timer_a: Timer,
    pub timer_b: Timer,
    pub adc: Adc12,
    pub usart0: Usart0,
    /// P1..P6 at index 0..5.
    pub ports: [Port; 6],
    pub hwmult: HwMult,
    /// Pin changes the board scheduled, in time order.
    inputs: VecDeque<(u64, Pin, bool)>,
    reset: Option<ResetCause>,
    pub resets: Vec<(u64, ResetCause)>,
    /// MCLK cycle ↔ time: cycle `anchor_cycle` was at `anchor_ps`.
    anchor_cycle: u64,
    anchor_ps: u64,
    mclk_ps: u64,
    irq: Option<Irq>,
    /// The time `advance` last brought the chip to.
    now_ps: u64,
    /// The earliest event of every source but Timer_B, ps, as of the last
    /// full [`Chip::run_to`]; it holds until `dirty` (a register write, a
    /// PUC, a pin or byte from outside: reads and acceptances clear flags,
    /// which changes requests, not times).
    /// Timer_B's compares and wraps come four to a PWM period and change
    /// nothing elsewhere (but the ADC trigger): [`Chip::advance`] runs
    /// them without looking at the other sources.
    other_next: Option<u64>,
    dirty: bool,
    /// A register read or write since the last [`Chip::update_irq`] (the
    /// request may have changed).
    irq_stale: bool,
    /// Every advance through the full [`Chip::run_to`] (the reference).
    reference: bool,
}

impl Chip {
    /// A chip with `image` programmed (flash, info flash, vectors).
    pub fn new(image: &Image) -> Result<Self, BusError> {
        let mut mem = vec![0xFFu8; 0x1_0000];
        for c in &image.chunks {
            let a = c.addr;
            let end = u32::from(a) + c.bytes.len() as u32;
            if a < INFO.start || end > 0x1_0000 {
                return Err(BusError::Peripheral {
                    addr: a,
                    why: "image segment outside flash".into(),
                });
            }
            mem[usize::from(a)..end as usize].copy_from_slice(&c.bytes);
        }
        let clocks = Clocks::new();
        let mclk_ps = clocks.mclk_ps(0);
        let mut chip = Self {
            mem,
            ie1: 0,
            ifg1: 0,
            me1: 0,
            ie2: 0,
            ifg2: 0,
            me2: 0,
            wdt: Watchdog {
                ctl: 0,
                cleared_at: 0,
            },
            clocks,
            timer_a: Timer::new(Kind::A),
            timer_b: Timer::new(Kind::B),
            adc: Adc12::default(),
            usart0: Usart0::new(),
            ports: [Port::default(); 6],
            hwmult: HwMult::default(),
            inputs: VecDeque::new(),
            reset: None,
            resets: Vec::new(),
            anchor_cycle: 0,
            anchor_ps: 0,
            mclk_ps,
            irq: None,
            now_ps: 0,
            other_next: None,
            dirty: true,
            irq_stale: true,
            reference: false,
        };
        chip.puc(0);
        Ok(chip)
    }

    /// Starts the chip's clock at `t` (a board powered up mid-run).
    pub fn start_at(&mut self, t: u64) {
        self.dirty = true;
        self.anchor_ps = t;
        self.anchor_cycle = 0;
        self.now_ps = t;
        self.puc(t);
    }

    /// Writes info flash (what a programmer would have put there).
    pub fn set_info_flash(&mut self, addr: u16, bytes: &[u8]) {
        for (i, &b) in bytes.iter().enumerate() {
            let a = usize::from(addr) + i;
            if (usize::from(INFO.start)..usize::from(INFO.end)).contains(&a) {
                self.mem[a] = b;
            }
        }
    }

    /// The power-up clear: peripherals to their reset state (RAM and the
    /// ports' output latches keep their contents).
    fn puc(&mut self, t: u64) {
        self.dirty = true;
        self.irq_stale = true;
        self.ie1 = 0;
        self.ie2 = 0;
        self.me1 = 0;
        self.me2 = 0;
        self.ifg1 = OFIFG | UTXIFG0 | (self.ifg1 & WDTIFG);
        self.ifg2 = 0;
        self.wdt = Watchdog {
            ctl: 0x00,
            cleared_at: t,
        };
        self.clocks.puc();
        self.timer_a = Timer::new(Kind::A);
        self.timer_b = Timer::new(Kind::B);
        let inputs = self.adc.input_mv;
        self.adc = Adc12::default();
        self.adc.input_mv = inputs;
        let sent = std::mem::take(&mut self.usart0.sent);
        self.usart0 = Usart0::new();
        self.usart0.sent = sent;
        for p in &mut self.ports {
            *p = Port {
                pins: p.pins,
                out: p.out,
                ..Port::default()
            };
        }
        self.clocks_changed(t);
    }

    /// Time of MCLK cycle `c`, ps.
    pub fn ps_at(&self, c: u64) -> u64 {
        self.anchor_ps + (c.saturating_sub(self.anchor_cycle)) * self.mclk_ps
    }

    /// First MCLK cycle at or after `t`.
    pub fn cycle_at(&self, t: u64) -> u64 {
        if t <= self.anchor_ps {
            return self.anchor_cycle;
        }
        self.anchor_cycle + (t - self.anchor_ps).div_ceil(self.mclk_ps)
    }

    /// The current MCLK frequency, Hz.
    pub fn mclk_hz(&self) -> u64 {
        PS_PER_S / self.mclk_ps
    }

    /// Re-derives MCLK, SMCLK and ACLK at `t` and hands them to the
    /// peripherals.
    fn clocks_changed(&mut self, t: u64) {
        let mclk = self.clocks.mclk_ps(t);
        if mclk != self.mclk_ps {
            let c = self.cycle_at(t);
            self.anchor_ps = self.ps_at(c);
            self.anchor_cycle = c;
            self.mclk_ps = mclk;
        }
        let smclk = self.clocks.smclk_ps(t);
        let aclk = Some(self.clocks.aclk_ps());
        // TASSEL: TACLK, ACLK, SMCLK, INCLK (external pins: not wired).
        self.timer_a.set_sources(t, [None, aclk, smclk, None]);
        self.timer_b.set_sources(t, [None, aclk, smclk, None]);
        if self.clocks.fault(t) {
            self.ifg1 |= OFIFG;
        }
    }

    /// Schedules the board driving `pin` to `level` at `t` (not before the
    /// chip's present).
    pub fn drive(&mut self, t: u64, pin: Pin, level: bool) {
        self.dirty = true;
        let t = t.max(self.now_ps);
        let at = self.inputs.partition_point(|&(x, _, _)| x <= t);
        self.inputs.insert(at, (t, pin, level));
    }

    /// A byte from the host whose start bit begins at `t`.
    pub fn uart_receive(&mut self, t: u64, byte: u8, bit_ps: u64) {
        self.dirty = true;
        self.usart0.receive(t.max(self.now_ps), byte, bit_ps);
    }

    /// Bytes the UART sent (with the time their stop bit ended), taken.
    pub fn uart_take_sent(&mut self) -> Vec<(u64, u8)> {
        std::mem::take(&mut self.usart0.sent)
    }

    /// Level of a pin as the outside sees it.
    pub fn pin(&self, pin: Pin) -> bool {
        self.ports[usize::from(pin.port - 1)].level(pin.bit)
    }

    /// A RAM or flash byte, without side effects (for inspection).
    pub fn peek(&self, addr: u16) -> u8 {
        self.mem[usize::from(addr)]
    }

    /// Where `advance` brought the chip, ps.
    pub fn now_ps(&self) -> u64 {
        self.now_ps
    }

    fn apply_input(&mut self, t: u64, pin: Pin, level: bool) {
        let p = &mut self.ports[usize::from(pin.port - 1)];
        p.drive(pin.bit, level);
        if pin.port != 1 && pin.port != 2 {
            p.ifg = 0;
        }
        // Timer_A capture inputs CCI0A..CCI2A are P1.1..P1.3 (SLAS272).
        if pin.port == 1 && (1..=3).contains(&pin.bit) {
            let lvl = self.ports[0].level(pin.bit);
            self.timer_a.input(usize::from(pin.bit - 1), lvl, t);
        }
    }

    fn wdt_period_ps(&self) -> Option<u64> {
        if self.wdt.ctl & 0x80 != 0 {
            return None;
        }
        let div = [32_768u64, 8_192, 512, 64][usize::from(self.wdt.ctl & 3)];
        let src = if self.wdt.ctl & 0x04 != 0 {
            Some(self.clocks.aclk_ps())
        } else {
            self.clocks.smclk_ps(self.now_ps)
        };
        src.map(|p| p * div)
    }

    fn wdt_expiry(&self) -> Option<u64> {
        self.wdt_period_ps().map(|p| self.wdt.cleared_at + p)
    }

    /// Earliest thing that happens by itself but Timer_B's events, ps.
    /// Written out source by source: this runs at every full advance.
    #[inline]
    fn next_other_ps(&self) -> Option<u64> {
        let aclk = self.clocks.aclk_ps();
        let mut next = self.inputs.front().map(|x| x.0);
        let mut take = |t: Option<u64>| {
            if let Some(t) = t {
                next = Some(next.map_or(t, |n| n.min(t)));
            }
        };
        take(self.timer_a.next_event());
        take(self.adc.next_event());
        take(self.usart0.next_event(aclk, None));
        take(self.wdt_expiry());
        take(self.clocks.xt2_ready_at().filter(|&r| r > self.now_ps));
        next
    }

    /// Processes every event up to `t`; returns the next one after it.
    fn run_to(&mut self, t: u64) -> Option<u64> {
        loop {
            let other = self.next_other_ps();
            let next = min_some(other, self.timer_b.next_event());
            let Some(at) = next.filter(|&at| at <= t) else {
                self.now_ps = self.now_ps.max(t);
                if self.clocks.fault(t) {
                    self.ifg1 |= OFIFG;
                }
                self.other_next = other;
                self.dirty = false;
                return next;
            };
            self.now_ps = self.now_ps.max(at);
            if self.clocks.xt2_ready_at() == Some(at) {
                self.clocks_changed(at);
            }
            while let Some(&(x, pin, level)) = self.inputs.front() {
                if x > at {
                    break;
                }
                self.inputs.pop_front();
                self.apply_input(x, pin, level);
            }
            self.timer_a.advance(at);
            let fired = self.timer_b.advance(at);
            // ADC12 SHS = 3: TB.OUT1's rising edge starts a sample.
            if fired.rose & 0x02 != 0 && self.adc.shs() == 3 {
                self.adc.trigger(at);
            }
            self.adc.advance(at);
            // The USART only when one of its frames ends now (otherwise its
            // advance changes nothing).
            let aclk = self.clocks.aclk_ps();
            if self.usart0.next_event(aclk, None).is_some_and(|u| u <= at) {
                let smclk = self.clocks.smclk_ps(at);
                let f = self.usart0.advance(
                    at,
                    self.me1 & URXE0 != 0,
                    self.me1 & UTXE0 != 0,
                    self.ifg1 & URXIFG0 != 0,
                    aclk,
                    smclk,
                );
                self.uart_flags(f);
            }
            if self.wdt_expiry() == Some(at) {
                if self.wdt.ctl & 0x10 != 0 {
                    self.ifg1 |= WDTIFG;
                    self.wdt.cleared_at = at;
                } else {
                    self.ifg1 |= WDTIFG;
                    self.reset = Some(ResetCause::WatchdogTimeout);
                    self.wdt.cleared_at = at;
                }
            }
        }
    }

    /// [`Chip::run_to`] while no source but Timer_B has an event by `t`
    /// (`other_next` is after it and still holds): the same steps in the
    /// same order, without asking the other sources at every instant. A
    /// conversion the ADC then ends by `t` hands over to `run_to`.
    #[inline]
    fn run_timer_b_to(&mut self, t: u64) -> Option<u64> {
        while let Some(at) = self.timer_b.next_event().filter(|&at| at <= t) {
            self.now_ps = self.now_ps.max(at);
            let fired = self.timer_b.advance(at);
            if fired.rose & 0x02 != 0 && self.adc.shs() == 3 {
                self.adc.trigger(at);
                // Its conversion ends after `at` (sample and 13 clocks).
                self.other_next = min_some(self.other_next, self.adc.next_event());
                if self.other_next.is_some_and(|o| o <= t) {
                    self.irq_stale = true;
                    return self.run_to(t);
                }
            }
        }
        self.now_ps = self.now_ps.max(t);
        if self.clocks.fault(t) {
            self.ifg1 |= OFIFG;
        }
        min_some(self.other_next, self.timer_b.next_event())
    }

    fn uart_flags(&mut self, f: uart::Flags) {
        match f.rx {
            Some(true) => self.ifg1 |= URXIFG0,
            Some(false) => self.ifg1 &= !URXIFG0,
            None => {}
        }
        match f.tx {
            Some(true) => self.ifg1 |= UTXIFG0,
            Some(false) => self.ifg1 &= !UTXIFG0,
            None => {}
        }
    }

    fn update_irq(&mut self) {
        self.irq = self.compute_irq();
        self.irq_stale = false;
    }

    fn compute_irq(&self) -> Option<Irq> {
        if self.reset.is_some() {
            return Some(Irq {
                vector: RESET_VECTOR,
                non_maskable: true,
            });
        }
        let masked = |vector| {
            Some(Irq {
                vector,
                non_maskable: false,
            })
        };
        if self.ifg1 & self.ie1 & (OFIFG | NMIIFG) != 0 {
            return Some(Irq {
                vector: vector::NMI,
                non_maskable: true,
            });
        }
        let (b0, b1) = self.timer_b.irq();
        if b0 {
            return masked(vector::TIMERB0);
        }
        if b1 {
            return masked(vector::TIMERB1);
        }
        if self.wdt.ctl & 0x10 != 0 && self.ifg1 & self.ie1 & WDTIFG != 0 {
            return masked(vector::WDT);
        }
        if self.ifg1 & self.ie1 & URXIFG0 != 0 {
            return masked(vector::USART0RX);
        }
        if self.ifg1 & self.ie1 & UTXIFG0 != 0 {
            return masked(vector::USART0TX);
        }
        if self.adc.irq() {
            return masked(vector::ADC12);
        }
        let (a0, a1) = self.timer_a.irq();
        if a0 {
            return masked(vector::TIMERA0);
        }
        if a1 {
            return masked(vector::TIMERA1);
        }
        if self.ports[0].irq() {
            return masked(vector::PORT1);
        }
        if self.ports[1].irq() {
            return masked(vector::PORT2);
        }
        None
    }

    fn port_reg(&mut self, addr: u16) -> Option<(usize, u16)> {
        // (port index, register: 0 IN, 1 OUT, 2 DIR, 3 IFG, 4 IES, 5 IE, 6 SEL)
        match addr {
            0x20..=0x26 => Some((0, addr - 0x20)),
            0x28..=0x2E => Some((1, addr - 0x28)),
            0x18..=0x1B => Some((2, [0, 1, 2, 6][usize::from(addr - 0x18)])),
            0x1C..=0x1F => Some((3, [0, 1, 2, 6][usize::from(addr - 0x1C)])),
            0x30..=0x33 => Some((4, [0, 1, 2, 6][usize::from(addr - 0x30)])),
            0x34..=0x37 => Some((5, [0, 1, 2, 6][usize::from(addr - 0x34)])),
            _ => None,
        }
    }

    fn io_read8(&mut self, addr: u16, t: u64) -> Result<u8, BusError> {
        if let Some((p, r)) = self.port_reg(addr) {
            let port = &self.ports[p];
            return Ok(match r {
                0 => port.input(),
                1 => port.out,
                2 => port.dir,
                3 => port.ifg,
                4 => port.ies,
                5 => port.ie,
                _ => port.sel,
            });
        }
        Ok(match addr {
            IE1 => self.ie1,
            IE2 => self.ie2,
            IFG1 => {
                if self.clocks.fault(t) {
                    self.ifg1 |= OFIFG;
                }
                self.ifg1
            }
            IFG2 => self.ifg2,
            ME1 => self.me1,
            ME2 => self.me2,
            0x56 => self.clocks.dcoctl,
            0x57 => self.clocks.bcsctl1,
            0x58 => self.clocks.bcsctl2,
            0x70..=0x77 => {
                let (v, rx) = self.usart0.read8(addr)?;
                if rx == Some(false) {
                    self.ifg1 &= !URXIFG0;
                }
                v
            }
            0x80..=0x8F => self.adc.read_mctl(usize::from(addr - 0x80)),
            _ => return Err(BusError::Unimplemented { addr, write: false }),
        })
    }

    fn io_write8(&mut self, addr: u16, v: u8, t: u64) -> Result<(), BusError> {
        if let Some((p, r)) = self.port_reg(addr) {
            let port = &mut self.ports[p];
            match r {
                0 => {
                    return Err(BusError::Peripheral {
                        addr,
                        why: "PxIN is read-only".into(),
                    })
                }
                1 => port.out = v,
                2 => port.dir = v,
                3 => port.ifg = v,
                4 => port.ies = v,
                5 => port.ie = v,
                _ => port.sel = v,
            }
            return Ok(());
        }
        match addr {
            IE1 => self.ie1 = v,
            IE2 => self.ie2 = v,
            IFG1 => {
                self.ifg1 = v;
                if self.clocks.fault(t) {
                    self.ifg1 |= OFIFG;
                }
            }
            IFG2 => self.ifg2 = v,
            ME1 => self.me1 = v,
            ME2 => self.me2 = v,
            0x56 => {
                self.clocks.dcoctl = v;
                self.clocks_changed(t);
            }
            0x57 => {
                self.clocks.write_bcsctl1(v, t);
                self.clocks_changed(t);
            }
            0x58 => {
                if v & 0x01 != 0 {
                    return Err(BusError::Peripheral {
                        addr,
                        why: "DCOR (external DCO resistor) is not fitted on this board".into(),
                    });
                }
                self.clocks.bcsctl2 = v;
                self.clocks_changed(t);
            }
            0x70..=0x77 => {
                let aclk = self.clocks.aclk_ps();
                let smclk = self.clocks.smclk_ps(t);
                let f = self
                    .usart0
                    .write8(addr, v, t, self.me1 & UTXE0 != 0, aclk, smclk)?;
                self.uart_flags(f);
            }
            0x80..=0x8F => self.adc.write_mctl(usize::from(addr - 0x80), v)?,
            _ => return Err(BusError::Unimplemented { addr, write: true }),
        }
        Ok(())
    }

    fn io_read16(&mut self, addr: u16, t: u64) -> Result<u16, BusError> {
        match addr {
            0x012E => Ok(self.timer_a.iv(true)),
            WDTCTL => Ok(0x6900 | u16::from(self.wdt.ctl & !0x08)),
            _ if HwMult::contains(addr) => Ok(self.hwmult.read(addr)),
            0x0140..=0x015E | 0x01A0..=0x01A8 => self.adc.read16(addr),
            0x0160..=0x017E => self.timer_a.read(addr - 0x0160, t),
            0x0180..=0x019E => self.timer_b.read(addr - 0x0180, t),
            _ => Err(BusError::Unimplemented { addr, write: false }),
        }
    }

    fn io_write16(&mut self, addr: u16, v: u16, t: u64) -> Result<(), BusError> {
        match addr {
            WDTCTL => {
                if v >> 8 != 0x5A {
                    self.reset = Some(ResetCause::WatchdogPassword);
                    self.ifg1 |= WDTIFG;
                    return Ok(());
                }
                if v & 0x60 != 0 {
                    return Err(BusError::Peripheral {
                        addr,
                        why: "the RST/NMI pin function (WDTNMI, WDTNMIES) is not modelled".into(),
                    });
                }
                let ctl = (v & 0xFF) as u8;
                if ctl & 0x08 != 0 || self.wdt.ctl & 0x80 != 0 && ctl & 0x80 == 0 {
                    self.wdt.cleared_at = t;
                }
                self.wdt.ctl = ctl & !0x08;
                Ok(())
            }
            _ if HwMult::contains(addr) => {
                self.hwmult.write(addr, v);
                Ok(())
            }
            0x0140..=0x015E | 0x01A0..=0x01A8 => self.adc.write16(addr, v, t),
            0x0160..=0x017E => self.timer_a.write(addr - 0x0160, v, t),
            0x0180..=0x019E => self.timer_b.write(addr - 0x0180, v, t),
            _ => Err(BusError::Unimplemented { addr, write: true }),
        }
    }

    #[inline(always)]
    fn mem_check(addr: u16, write: bool) -> Result<(), BusError> {
        let ok = RAM.contains(&addr) || (!write && addr >= INFO.start);
        if ok {
            return Ok(());
        }
        Self::mem_error(addr, write)
    }

    #[cold]
    #[inline(never)]
    fn mem_error(addr: u16, write: bool) -> Result<(), BusError> {
        if write && addr >= INFO.start {
            return Err(BusError::FlashWrite { addr });
        }
        Err(BusError::Unmapped { addr, write })
    }
}

impl Chip {
    // The peripheral halves of the bus accesses, out of line: the CPU's
    // handlers inline only the memory halves.

    #[inline(never)]
    fn periph_read8(&mut self, addr: u16, now: u64) -> Result<u8, BusError> {
        self.irq_stale = true;
        let t = self.ps_at(now);
        if addr >= 0x0100 {
            if addr & 1 != 0 {
                return Err(BusError::Width {
                    addr,
                    width: 8,
                    write: false,
                    why: "byte read at an odd address of a word peripheral",
                });
            }
            // SLAU049 1.4.?: a byte read of a word module gives the low byte.
            return Ok(self.io_read16(addr, t)? as u8);
        }
        self.io_read8(addr, t)
    }

    #[inline(never)]
    fn periph_read16(&mut self, addr: u16, now: u64) -> Result<u16, BusError> {
        self.irq_stale = true;
        if addr < 0x0100 {
            return Err(BusError::Width {
                addr,
                width: 16,
                write: false,
                why: "word read of a byte peripheral (the high byte is undefined)",
            });
        }
        let t = self.ps_at(now);
        self.io_read16(addr, t)
    }

    #[inline(never)]
    fn periph_write8(&mut self, addr: u16, value: u8, now: u64) -> Result<(), BusError> {
        self.dirty = true;
        self.irq_stale = true;
        if addr >= 0x0100 {
            return Err(BusError::Width {
                addr,
                width: 8,
                write: true,
                why: "byte write to a word peripheral",
            });
        }
        let t = self.ps_at(now);
        self.io_write8(addr, value, t)
    }

    #[inline(never)]
    fn periph_write16(&mut self, addr: u16, value: u16, now: u64) -> Result<(), BusError> {
        self.dirty = true;
        self.irq_stale = true;
        if addr < 0x0100 {
            return Err(BusError::Width {
                addr,
                width: 16,
                write: true,
                why: "word write to a byte peripheral",
            });
        }
        let t = self.ps_at(now);
        self.io_write16(addr, value, t)
    }
}

impl Bus for Chip {
    #[inline]
    fn read8(&mut self, addr: u16, now: u64) -> Result<u8, BusError> {
        if addr >= 0x0200 {
            Self::mem_check(addr, false)?;
            return Ok(self.mem[usize::from(addr)]);
        }
        self.periph_read8(addr, now)
    }

    #[inline]
    fn read16(&mut self, addr: u16, now: u64) -> Result<u16, BusError> {
        if addr >= 0x0200 {
            Self::mem_check(addr, false)?;
            let a = usize::from(addr);
            return Ok(u16::from_le_bytes([self.mem[a], self.mem[a + 1]]));
        }
        self.periph_read16(addr, now)
    }

    #[inline]
    fn write8(&mut self, addr: u16, value: u8, now: u64) -> Result<(), BusError> {
        if addr >= 0x0200 {
            Self::mem_check(addr, true)?;
            self.mem[usize::from(addr)] = value;
            return Ok(());
        }
        self.periph_write8(addr, value, now)
    }

    #[inline]
    fn write16(&mut self, addr: u16, value: u16, now: u64) -> Result<(), BusError> {
        if addr >= 0x0200 {
            Self::mem_check(addr, true)?;
            let a = usize::from(addr);
            self.mem[a..a + 2].copy_from_slice(&value.to_le_bytes());
            return Ok(());
        }
        self.periph_write16(addr, value, now)
    }

    #[inline]
    fn fetch(&mut self, addr: u16) -> Result<u16, BusError> {
        if !(RAM.contains(&addr) || addr >= INFO.start) {
            return Err(BusError::Execute { addr });
        }
        let a = usize::from(addr);
        Ok(u16::from_le_bytes([self.mem[a], self.mem[a + 1]]))
    }

    /// RAM and flash (info and main): what [`Chip::mem_check`] lets read.
    #[inline(always)]
    fn mem_read(&self, addr: u16, byte: bool) -> Option<u16> {
        if addr < RAM.start || (RAM.end..INFO.start).contains(&addr) {
            return None;
        }
        let a = usize::from(addr);
        Some(if byte {
            u16::from(self.mem[a])
        } else {
            let a = a & !1;
            u16::from_le_bytes([self.mem[a], self.mem[a | 1]])
        })
    }

    /// RAM: what [`Chip::mem_check`] lets write.
    #[inline(always)]
    fn mem_write(&mut self, addr: u16, value: u16, byte: bool) -> bool {
        if !RAM.contains(&addr) {
            return false;
        }
        let a = usize::from(addr);
        if byte {
            self.mem[a] = value as u8;
        } else {
            let a = a & !1;
            self.mem[a..a + 2].copy_from_slice(&value.to_le_bytes());
        }
        true
    }

    #[inline]
    fn pending(&self) -> Option<Irq> {
        self.irq
    }

    /// The hardware multiplier has no timing and no interrupt; reads have
    /// no side effect except those that clear a flag (TAIV, IFG1's
    /// oscillator fault, RXBUF, ADC12IV and the ADC12MEMx results). Every
    /// state a read returns is brought up to date at the events
    /// themselves, and between two events nothing changes by itself (the
    /// counters are computed from the access time).
    #[inline]
    fn timed(&self, addr: u16, write: bool) -> bool {
        if HwMult::contains(addr) {
            return false;
        }
        write || matches!(addr, IFG1 | 0x0076 | 0x012E | 0x0140..=0x015F | 0x01A8)
    }

    /// Main flash: nothing on this chip writes it (no flash controller).
    #[inline]
    fn immutable(&self, addr: u16) -> bool {
        addr >= FLASH_START
    }

    /// Acceptance clears flags (the request changes, no event moves): only
    /// a reset's PUC makes `other_next` stale.
    fn acknowledge(&mut self, vector: u8, now: u64) {
        match vector {
            RESET_VECTOR => {
                if let Some(cause) = self.reset.take() {
                    let t = self.ps_at(now);
                    self.resets.push((t, cause));
                    self.puc(t);
                }
            }
            vector::NMI => self.ie1 &= !(OFIE | NMIIE | ACCVIE),
            vector::TIMERA0 => {
                let t = self.ps_at(now);
                self.timer_a.ack_ccr0(t)
            }
            vector::USART0TX => self.ifg1 &= !UTXIFG0,
            vector::USART0RX => self.ifg1 &= !URXIFG0,
            vector::WDT => self.ifg1 &= !WDTIFG,
            _ => {}
        }
        self.update_irq();
    }

    fn advance(&mut self, now: u64) -> u64 {
        let t = self.ps_at(now);
        let full = self.dirty || self.reference || self.other_next.is_some_and(|o| o <= t);
        let ifg1 = self.ifg1;
        let next = if full {
            self.run_to(t)
        } else {
            self.run_timer_b_to(t)
        };
        // Timer_B's events alone change no request unless it enables one
        // (the ADC trigger changes none, a fault's OFIFG shows in IFG1).
        if full || self.irq_stale || self.ifg1 != ifg1 || self.timer_b.may_request() {
            self.update_irq();
        }
        next.map_or(u64::MAX, |e| self.cycle_at(e).max(now + 1))
    }
}

/// The CPU on the F149, as one non-generic machine: its run loop is
/// compiled (and optimised) in this crate, whatever the caller's profile.
pub struct Mcu {
    pub cpu: crate::Cpu,
    pub chip: Chip,
}

impl Mcu {
    /// Powers up `image` (SLAU049 timing).
    pub fn new(image: &Image) -> Result<Self, crate::EmuError> {
        let mut chip = Chip::new(image).map_err(|source| crate::EmuError::Bus { pc: 0, source })?;
        let mut cpu = crate::Cpu::new(crate::Timing::Slau049);
        cpu.reset(&mut chip)?;
        Ok(Self { cpu, chip })
    }

    /// The straightforward path for every step ([`crate::Cpu::set_reference`]),
    /// to check the fast one against.
    pub fn set_reference(&mut self, on: bool) {
        self.cpu.set_reference(on);
        self.chip.reference = on;
    }

    /// Runs until MCLK cycle `limit`.
    #[inline(never)]
    pub fn run_until(&mut self, limit: u64) -> Result<(), crate::EmuError> {
        self.cpu.run_until(&mut self.chip, limit)
    }

    /// Runs until the CPU is about to execute the instruction at `pc` (a
    /// breakpoint, after at least one step) or MCLK cycle `limit`; true
    /// when it stopped at `pc`.
    #[inline(never)]
    pub fn run_to_pc(&mut self, pc: u16, limit: u64) -> Result<bool, crate::EmuError> {
        loop {
            self.cpu.step_bounded(&mut self.chip, limit)?;
            if self.cpu.pc() == pc {
                return Ok(true);
            }
            if self.cpu.cycles >= limit {
                return Ok(false);
            }
        }
    }

    /// Runs until the chip's time `t_ps`.
    pub fn run_to_ps(&mut self, t_ps: u64) -> Result<(), crate::EmuError> {
        let limit = self.chip.cycle_at(t_ps);
        self.run_until(limit)
    }
}

/// The earlier of two optional times.
#[inline]
fn min_some(a: Option<u64>, b: Option<u64>) -> Option<u64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, b) => a.or(b),
    }
}
