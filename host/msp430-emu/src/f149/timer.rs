//! Timer_A3 and Timer_B7 (SLAU049 chapters 11 and 12): the counter in
//! stop, up, continuous and up/down-less modes, compare with interrupt
//! flags, capture of input edges with the capture timestamp and overflow
//! (COV), TAIV/TBIV, and Timer_B's double-buffered compare latches (CLLD)
//! and output units. The counter is computed from time, not ticked: an
//! event is the moment the counter next reaches a value somebody watches.

use crate::bus::BusError;

/// Timer control register bits shared by both timers.
pub mod bits {
    pub const TAIFG: u16 = 0x0001;
    pub const TAIE: u16 = 0x0002;
    pub const TACLR: u16 = 0x0004;
    pub const CCIFG: u16 = 0x0001;
    pub const COV: u16 = 0x0002;
    pub const OUT: u16 = 0x0004;
    pub const CCI: u16 = 0x0008;
    pub const CCIE: u16 = 0x0010;
    pub const CAP: u16 = 0x0100;
    pub const SCS: u16 = 0x0800;
}
use bits::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    A,
    B,
}

#[derive(Debug, Clone, Copy, Default)]
struct Channel {
    cctl: u16,
    ccr: u16,
    /// Timer_B compare latch TBCLx (Timer_A compares CCRx directly).
    cl: u16,
    /// Timer_B: TBCCRx written, latch loads at the next TBR = 0.
    load_pending: bool,
    /// Level of the selected capture input.
    input: bool,
    /// Next time the counter reaches this channel's compare value, ps.
    next_ps: Option<u64>,
}

/// What an event did, for the chip to route on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Fired {
    /// Output units whose output rose (bit per channel).
    pub rose: u8,
}

#[derive(Debug, Clone)]
pub struct Timer {
    pub kind: Kind,
    ctl: u16,
    /// Channels 0..n (a fixed array: the event loop walks them at every
    /// compare, without a pointer to follow or a bound to check).
    ch: [Channel; 7],
    n: usize,
    /// Counter value at `base_ps` and the tick length (`None`: not counting).
    base_ps: u64,
    base_count: u16,
    tick_ps: Option<u64>,
    /// Next time the counter wraps to 0 (TAIFG, and Timer_B's CLLD = 1).
    wrap_ps: Option<u64>,
    /// Sources' periods, ps, by TASSEL: (TACLK, ACLK, SMCLK, INCLK).
    src_ps: [Option<u64>; 4],
    /// When CCR0's flag was last set, and the longest wait from there to
    /// the acceptance of its interrupt, ps (the tick's latency).
    ccr0_set_at: Option<u64>,
    pub ccr0_latency_max_ps: u64,
    /// The earliest of the channels' `next_ps` and `wrap_ps`, kept up to
    /// date wherever they change (the chip asks for it after every access).
    next: Option<u64>,
}

const MC_STOP: u16 = 0;
const MC_UP: u16 = 1;

impl Timer {
    pub fn new(kind: Kind) -> Self {
        let n = if kind == Kind::A { 3 } else { 7 };
        Self {
            kind,
            ctl: 0,
            ch: [Channel::default(); 7],
            n,
            base_ps: 0,
            base_count: 0,
            tick_ps: None,
            wrap_ps: None,
            src_ps: [None; 4],
            ccr0_set_at: None,
            ccr0_latency_max_ps: 0,
            next: None,
        }
    }

    fn mode(&self) -> u16 {
        (self.ctl >> 4) & 3
    }

    /// The counter's modulus in the current mode.
    fn modulus(&self) -> u32 {
        match self.mode() {
            MC_UP => u32::from(self.compare_value(0)) + 1,
            _ => 0x1_0000,
        }
    }

    fn compare_value(&self, i: usize) -> u16 {
        match self.kind {
            Kind::A => self.ch[i].ccr,
            Kind::B => self.ch[i].cl,
        }
    }

    /// Counter value at `t`.
    pub fn count_at(&self, t: u64) -> u16 {
        match self.tick_ps {
            Some(tick) if self.mode() != MC_STOP => {
                let n = (t.saturating_sub(self.base_ps)) / tick;
                let m = u64::from(self.modulus());
                ((u64::from(self.base_count) + n) % m) as u16
            }
            _ => self.base_count,
        }
    }

    /// Freezes the counter at `t` as the new base (before a change of
    /// clock, mode or modulus), keeping the phase inside the current tick.
    fn rebase(&mut self, t: u64) {
        let c = self.count_at(t);
        if let Some(tick) = self.tick_ps {
            if self.mode() != MC_STOP && t > self.base_ps {
                let n = (t - self.base_ps) / tick;
                self.base_ps += n * tick;
            } else {
                self.base_ps = t;
            }
        } else {
            self.base_ps = t;
        }
        self.base_count = c;
    }

    /// Clock source periods changed (SMCLK switched, or stopped).
    pub fn set_sources(&mut self, t: u64, src_ps: [Option<u64>; 4]) {
        if src_ps != self.src_ps {
            self.rebase(t);
            self.base_ps = t;
            self.src_ps = src_ps;
            self.retick();
            self.reschedule(t);
        }
    }

    fn retick(&mut self) {
        let src = ((self.ctl >> 8) & 3) as usize;
        let div = 1u64 << ((self.ctl >> 6) & 3);
        self.tick_ps = self.src_ps[src].map(|p| p * div);
    }

    /// Next time the counter reaches `value` strictly after `t`.
    fn next_reach(&self, t: u64, value: u16) -> Option<u64> {
        let tick = self.tick_ps?;
        if self.mode() == MC_STOP {
            return None;
        }
        let m = u64::from(self.modulus());
        if u64::from(value) >= m {
            return None;
        }
        let e = t.saturating_sub(self.base_ps) / tick;
        let now = (u64::from(self.base_count) + e) % m;
        let mut d = (u64::from(value) + m - now) % m;
        if d == 0 {
            d = m;
        }
        Some(self.base_ps + (e + d) * tick)
    }

    fn reschedule(&mut self, t: u64) {
        self.wrap_ps = self.next_reach(t, 0);
        for i in 0..self.n {
            let v = self.compare_value(i);
            let cap = self.ch[i].cctl & CAP != 0;
            self.ch[i].next_ps = if cap { None } else { self.next_reach(t, v) };
        }
        self.next = self.compute_next();
    }

    fn compute_next(&self) -> Option<u64> {
        let mut next = self.wrap_ps.unwrap_or(u64::MAX);
        for c in &self.ch[..self.n] {
            next = next.min(c.next_ps.unwrap_or(u64::MAX));
        }
        (next != u64::MAX).then_some(next)
    }

    /// Earliest pending event.
    #[inline]
    pub fn next_event(&self) -> Option<u64> {
        self.next
    }

    /// Processes every event up to `t`.
    #[inline]
    pub fn advance(&mut self, t: u64) -> Fired {
        if self.next.is_none_or(|n| n > t) {
            return Fired::default();
        }
        self.advance_events(t)
    }

    /// The counter's period, ps, while it counts (a value it reaches now
    /// it reaches again one period later).
    fn period_ps(&self) -> Option<u64> {
        match self.tick_ps {
            Some(tick) if self.mode() != MC_STOP => Some(u64::from(self.modulus()) * tick),
            _ => None,
        }
    }

    fn advance_events(&mut self, t: u64) -> Fired {
        let mut fired = Fired::default();
        while let Some(at) = self.next_event().filter(|&at| at <= t) {
            // Every scheduled time is a time the counter reaches its value
            // under the current base, tick and modulus (any change of them
            // reschedules), so the next one is a period on.
            let period = self.period_ps();
            if self.wrap_ps == Some(at) {
                self.ctl |= TAIFG;
                if self.kind == Kind::B {
                    let mut changed = false;
                    for c in &mut self.ch[..self.n] {
                        if c.load_pending {
                            c.cl = c.ccr;
                            c.load_pending = false;
                            changed = true;
                        }
                    }
                    if changed {
                        // The latches moved: the modulus (up mode) and the
                        // compare times with them.
                        self.reschedule(at);
                        self.wrap_ps = self.next_reach(at, 0);
                    } else {
                        self.wrap_ps = period.map(|p| at + p);
                    }
                } else {
                    self.wrap_ps = period.map(|p| at + p);
                }
            }
            for i in 0..self.n {
                if self.ch[i].next_ps == Some(at) {
                    if i == 0 && self.ch[0].cctl & CCIFG == 0 {
                        self.ccr0_set_at = Some(at);
                    }
                    self.ch[i].cctl |= CCIFG;
                    self.ch[i].next_ps = period.map(|p| at + p);
                    if self.kind == Kind::B && self.output_event(i, at) {
                        fired.rose |= 1 << i;
                    }
                }
            }
            self.next = self.compute_next();
        }
        fired
    }

    /// Output unit of Timer_B channel `i` at its compare (and, for the
    /// others, channel 0's): returns whether an output rose.
    fn output_event(&mut self, i: usize, _at: u64) -> bool {
        let mut rose = false;
        // Only channel 0's compare acts on the other channels' outputs.
        let (first, last) = if i == 0 { (0, self.n) } else { (i, i + 1) };
        for k in first..last {
            let c = &mut self.ch[k];
            let before = c.cctl & OUT != 0;
            let after = out_after((c.cctl >> 5) & 7, before, k == i);
            if after != before {
                c.cctl ^= OUT;
                rose |= after & (k == 1);
            }
        }
        rose
    }

    /// Output level of channel `i`.
    pub fn output(&self, i: usize) -> bool {
        self.ch[i].cctl & OUT != 0
    }

    /// High time of output `i` per period, in counts, and the period: what
    /// an averaging load (the H-bridge and motor) sees. `None` for output
    /// modes that do not give a steady duty cycle in up mode.
    pub fn duty(&self, i: usize) -> Option<(u32, u32)> {
        let period = self.modulus();
        let mode = (self.ch[i].cctl >> 5) & 7;
        let cl = u32::from(self.ch[i].cl).min(period);
        match mode {
            0 => Some((if self.output(i) { period } else { 0 }, period)),
            _ if self.mode() != MC_UP => None,
            7 => Some((cl, period)),
            3 => Some((period - cl, period)),
            _ => None,
        }
    }

    /// An edge on channel `i`'s capture input at `t`.
    pub fn input(&mut self, i: usize, level: bool, t: u64) {
        let Some(c) = self.ch[..self.n].get(i) else {
            return;
        };
        if c.input == level {
            return;
        }
        let count = self.count_at(t);
        let c = &mut self.ch[i];
        c.input = level;
        if c.cctl & CAP == 0 {
            return;
        }
        let cm = c.cctl >> 14;
        let fires = match cm {
            1 => level,
            2 => !level,
            3 => true,
            _ => false,
        };
        if fires {
            if c.cctl & CCIFG != 0 {
                c.cctl |= COV;
            }
            c.ccr = count;
            c.cctl |= CCIFG;
        }
    }

    /// Interrupt requests: (CCR0 vector pending, other-sources pending).
    pub fn irq(&self) -> (bool, bool) {
        let c0 = self.ch[0].cctl & (CCIE | CCIFG) == CCIE | CCIFG;
        let rest = self.ch[1..self.n]
            .iter()
            .any(|c| c.cctl & (CCIE | CCIFG) == CCIE | CCIFG)
            || self.ctl & (TAIE | TAIFG) == TAIE | TAIFG;
        (c0, rest)
    }

    /// Whether any of its flags may request an interrupt (an enable bit
    /// is set): otherwise its events leave [`Timer::irq`] as it was.
    pub fn may_request(&self) -> bool {
        self.ctl & TAIE != 0 || self.ch[..self.n].iter().any(|c| c.cctl & CCIE != 0)
    }

    /// CCR0's flag is cleared when its interrupt is accepted.
    pub fn ack_ccr0(&mut self, t: u64) {
        self.ch[0].cctl &= !CCIFG;
        if let Some(s) = self.ccr0_set_at.take() {
            self.ccr0_latency_max_ps = self.ccr0_latency_max_ps.max(t.saturating_sub(s));
        }
    }

    /// TAIV/TBIV: the highest-priority enabled flag; a read clears it.
    pub fn iv(&mut self, clear: bool) -> u16 {
        for i in 1..self.n {
            let c = &mut self.ch[i];
            if c.cctl & (CCIE | CCIFG) == CCIE | CCIFG {
                if clear {
                    c.cctl &= !CCIFG;
                }
                return 2 * i as u16;
            }
        }
        if self.ctl & (TAIE | TAIFG) == TAIE | TAIFG {
            if clear {
                self.ctl &= !TAIFG;
            }
            return if self.kind == Kind::A { 0x0A } else { 0x0E };
        }
        0
    }

    /// Register offset from the control register (0x0160 / 0x0180).
    pub fn read(&mut self, off: u16, t: u64) -> Result<u16, BusError> {
        let n = self.n as u16;
        Ok(match off {
            0x00 => self.ctl,
            0x02..=0x0E if (off - 2) / 2 < n => {
                let c = &self.ch[usize::from((off - 2) / 2)];
                (c.cctl & !CCI) | if c.input { CCI } else { 0 }
            }
            0x10 => self.count_at(t),
            0x12..=0x1E if (off - 0x12) / 2 < n => self.ch[usize::from((off - 0x12) / 2)].ccr,
            _ => return Err(self.unimpl(off, false)),
        })
    }

    fn unimpl(&self, off: u16, write: bool) -> BusError {
        let base = if self.kind == Kind::A { 0x0160 } else { 0x0180 };
        BusError::Unimplemented {
            addr: base + off,
            write,
        }
    }

    pub fn write(&mut self, off: u16, v: u16, t: u64) -> Result<(), BusError> {
        let n = self.n as u16;
        match off {
            0x00 => {
                if self.kind == Kind::B && v & 0x7800 != 0 {
                    return Err(BusError::Peripheral {
                        addr: 0x0180,
                        why: "Timer_B counter lengths below 16 bits and compare-latch groups are not modelled"
                            .into(),
                    });
                }
                if (v >> 4) & 3 == 3 {
                    return Err(BusError::Peripheral {
                        addr: if self.kind == Kind::A { 0x0160 } else { 0x0180 },
                        why: "up/down mode is not modelled".into(),
                    });
                }
                self.rebase(t);
                if v & TACLR != 0 {
                    self.base_count = 0;
                    self.base_ps = t;
                }
                self.ctl = v & !TACLR;
                self.retick();
                self.base_ps = t;
            }
            0x02..=0x0E if (off - 2) / 2 < n => {
                let i = usize::from((off - 2) / 2);
                let c = &mut self.ch[i];
                // CCI and SCCI are read-only.
                c.cctl = (v & !(CCI | 0x0400)) | (c.cctl & CCI);
                if self.kind == Kind::B && (v & CCIE != 0) {
                    return Err(BusError::Peripheral {
                        addr: 0x0182 + 2 * i as u16,
                        why: "Timer_B interrupts are not modelled".into(),
                    });
                }
            }
            0x10 => {
                self.base_count = v;
                self.base_ps = t;
            }
            0x12..=0x1E if (off - 0x12) / 2 < n => {
                let i = usize::from((off - 0x12) / 2);
                if i == 0 && self.mode() == MC_UP {
                    self.rebase(t);
                }
                self.ch[i].ccr = v;
                if self.kind == Kind::B {
                    let clld = (self.ch[i].cctl >> 9) & 3;
                    match clld {
                        0 => self.ch[i].cl = v,
                        1 => self.ch[i].load_pending = true,
                        _ => {
                            return Err(BusError::Peripheral {
                                addr: 0x0192 + 2 * i as u16,
                                why: "compare latch loads CLLD = 2, 3 are not modelled".into(),
                            })
                        }
                    }
                }
            }
            _ => return Err(self.unimpl(off, true)),
        }
        self.reschedule(t);
        Ok(())
    }
}

/// The output of a unit in mode `mode` after a compare: its own (`own`)
/// or, for another channel, channel 0's. Bit masks of the modes instead of
/// a match (a jump table the compare loop mispredicts): own compare sets
/// in modes 1 and 3, resets in 5 and 7, toggles in 2, 4 and 6; channel 0's
/// resets in 2 and 3 and sets in 6 and 7.
#[inline(always)]
fn out_after(mode: u16, before: bool, own: bool) -> bool {
    let m = 1u8 << mode;
    if own {
        (m & 0x0A != 0) | ((m & 0xA0 == 0) & (before ^ (m & 0x54 != 0)))
    } else {
        (m & 0xC0 != 0) | ((m & 0x0C == 0) & before)
    }
}

#[cfg(test)]
mod tests {
    /// The masks against SLAU049's table of output modes, case by case.
    #[test]
    fn output_modes_as_the_table() {
        for mode in 0..8u16 {
            for before in [false, true] {
                let own = match mode {
                    1 | 3 => true,
                    5 | 7 => false,
                    2 | 4 | 6 => !before,
                    _ => before,
                };
                let zero = match mode {
                    2 | 3 => false,
                    6 | 7 => true,
                    _ => before,
                };
                assert_eq!(super::out_after(mode, before, true), own, "{mode} {before}");
                assert_eq!(
                    super::out_after(mode, before, false),
                    zero,
                    "{mode} {before}"
                );
            }
        }
    }
}
