//! USART0 in UART mode (SLAU049 chapter 13): 7/8 data bits, parity, one or
//! two stop bits, the baud generator (UBR and the modulation pattern UMCTL,
//! bit by bit), the transmit buffer and shift register, the receive buffer
//! with overrun (OE) and framing errors when the host's bit timing and the
//! receiver's sampling disagree, and the interrupt flags in IFG1.

use crate::bus::BusError;

pub const U0CTL: u16 = 0x0070;
pub const U0TCTL: u16 = 0x0071;
pub const U0RCTL: u16 = 0x0072;
pub const U0MCTL: u16 = 0x0073;
pub const U0BR0: u16 = 0x0074;
pub const U0BR1: u16 = 0x0075;
pub const U0RXBUF: u16 = 0x0076;
pub const U0TXBUF: u16 = 0x0077;

const SWRST: u8 = 0x01;
const SYNC: u8 = 0x04;
const LISTEN: u8 = 0x08;
const CHAR: u8 = 0x10;
const SPB: u8 = 0x20;
const PENA: u8 = 0x80;
const TXEPT: u8 = 0x01;
const OE: u8 = 0x20;
const FE: u8 = 0x80;
const RXERR: u8 = 0x01;

#[derive(Debug, Clone, Default)]
pub struct Usart0 {
    pub ctl: u8,
    tctl: u8,
    rctl: u8,
    mctl: u8,
    br0: u8,
    br1: u8,
    rxbuf: u8,
    txbuf: Option<u8>,
    last_shifted: u8,
    /// Byte in the shift register and when its stop bit ends, ps.
    shifting: Option<(u8, u64)>,
    /// Bytes that left the pin: (time the stop bit ended, byte).
    pub sent: Vec<(u64, u8)>,
    /// Incoming frames from the host: (start-bit time, byte, bit time ps).
    incoming: std::collections::VecDeque<(u64, u8, u64)>,
    pub overruns: u64,
    pub framing_errors: u64,
    /// TXBUF written while full: a byte lost by the firmware.
    pub tx_overwrites: u64,
}

/// Flags the USART sets or clears in IFG1, as (set, clear) masks.
#[derive(Debug, Clone, Copy, Default)]
pub struct Flags {
    pub rx: Option<bool>,
    pub tx: Option<bool>,
}

impl Usart0 {
    pub fn new() -> Self {
        Self {
            ctl: SWRST,
            tctl: TXEPT,
            ..Self::default()
        }
    }

    fn running(&self) -> bool {
        self.ctl & SWRST == 0
    }

    fn bits(&self) -> u32 {
        1 + if self.ctl & CHAR != 0 { 8 } else { 7 }
            + u32::from(self.ctl & PENA != 0)
            + 1
            + u32::from(self.ctl & SPB != 0)
    }

    /// BRCLK period, ps, from (ACLK, SMCLK) periods.
    fn brclk_ps(&self, aclk_ps: u64, smclk_ps: Option<u64>) -> Option<u64> {
        match (self.tctl >> 4) & 3 {
            1 => Some(aclk_ps),
            2 | 3 => smclk_ps,
            _ => None,
        }
    }

    /// Length of bit `i` of a frame, in BRCLK cycles: UBR plus the
    /// modulation bit for that bit position (start bit = UMCTL bit 0).
    /// Computed per bit, not collected: this runs for every byte.
    fn bit_cycles(&self, i: u32) -> u64 {
        let ubr = u64::from(u16::from_le_bytes([self.br0, self.br1]));
        ubr + u64::from((self.mctl >> (i % 8)) & 1)
    }

    /// Length of a whole frame, in BRCLK cycles.
    fn frame_cycles(&self) -> u64 {
        (0..self.bits()).map(|i| self.bit_cycles(i)).sum()
    }

    pub fn check_config(&self) -> Result<(), BusError> {
        if self.ctl & (SYNC | LISTEN) != 0 {
            return Err(BusError::Peripheral {
                addr: U0CTL,
                why: "SPI (SYNC) and listen modes are not modelled".into(),
            });
        }
        let ubr = u16::from_le_bytes([self.br0, self.br1]);
        if self.running() && ubr < 3 {
            return Err(BusError::Peripheral {
                addr: U0BR0,
                why: format!("UBR = {ubr}: SLAU049 requires at least 3"),
            });
        }
        Ok(())
    }

    /// A byte from the host whose start bit begins at `t`, `bit_ps` long
    /// per bit (the host's baud rate).
    pub fn receive(&mut self, t: u64, byte: u8, bit_ps: u64) {
        self.incoming.push_back((t, byte, bit_ps));
    }

    pub fn next_event(&self, aclk_ps: u64, smclk_ps: Option<u64>) -> Option<u64> {
        let rx = self
            .incoming
            .front()
            .map(|&(t, _, bit)| t + bit * 10 - bit / 2);
        let tx = self.shifting.map(|(_, t)| t);
        let _ = (aclk_ps, smclk_ps);
        match (rx, tx) {
            (Some(r), Some(t)) => Some(r.min(t)),
            (r, t) => r.or(t),
        }
    }

    /// Processes frames that completed by `t`; returns IFG1 changes.
    pub fn advance(
        &mut self,
        t: u64,
        rx_enabled: bool,
        tx_enabled: bool,
        rxifg: bool,
        aclk_ps: u64,
        smclk_ps: Option<u64>,
    ) -> Flags {
        let mut flags = Flags::default();
        let mut rxifg = rxifg;
        while let Some(&(start, byte, bit)) = self.incoming.front() {
            // The receiver has the byte at the middle of the stop bit.
            let done = start + bit * 10 - bit / 2;
            if done > t {
                break;
            }
            self.incoming.pop_front();
            if !(self.running() && rx_enabled) {
                continue;
            }
            let framing_ok = self
                .brclk_ps(aclk_ps, smclk_ps)
                .is_some_and(|br| self.samples_inside_bits(br, bit));
            if rxifg {
                self.rctl |= OE | RXERR;
                self.overruns += 1;
            }
            if !framing_ok {
                self.rctl |= FE | RXERR;
                self.framing_errors += 1;
            }
            self.rxbuf = if framing_ok { byte } else { byte ^ 0x55 };
            rxifg = true;
            flags.rx = Some(true);
        }
        if let Some((_, end)) = self.shifting {
            if end <= t {
                self.shifting = None;
                self.sent.push((end, self.last_shifted));
                if let Some(b) = self.txbuf.take() {
                    self.start_shift(b, end, aclk_ps, smclk_ps);
                    flags.tx = Some(true);
                } else {
                    self.tctl |= TXEPT;
                }
            }
        }
        let _ = tx_enabled;
        flags
    }

    /// Whether the receiver's sample points (the middle of each of its own
    /// bits, from the start edge) fall inside the sender's bits.
    fn samples_inside_bits(&self, brclk_ps: u64, sender_bit_ps: u64) -> bool {
        let mut at = 0u64;
        for i in 0..self.bits() {
            let len = self.bit_cycles(i) * brclk_ps;
            let sample = at + len / 2;
            let i = u64::from(i);
            if sample < i * sender_bit_ps || sample >= (i + 1) * sender_bit_ps {
                return false;
            }
            at += len;
        }
        true
    }

    fn start_shift(&mut self, b: u8, t: u64, aclk_ps: u64, smclk_ps: Option<u64>) {
        let Some(br) = self.brclk_ps(aclk_ps, smclk_ps) else {
            // No clock: the byte sits in the shift register for ever.
            self.shifting = Some((b, u64::MAX));
            self.last_shifted = b;
            return;
        };
        let len: u64 = self.frame_cycles() * br;
        self.shifting = Some((b, t + br + len));
        self.last_shifted = b;
        self.tctl &= !TXEPT;
    }

    pub fn read8(&mut self, addr: u16) -> Result<(u8, Option<bool>), BusError> {
        Ok(match addr {
            U0CTL => (self.ctl, None),
            U0TCTL => (self.tctl, None),
            U0RCTL => (self.rctl, None),
            U0MCTL => (self.mctl, None),
            U0BR0 => (self.br0, None),
            U0BR1 => (self.br1, None),
            // Reading RXBUF clears URXIFG0 and the error flags but FE/PE/BRK.
            U0RXBUF => {
                self.rctl &= !(OE | RXERR);
                (self.rxbuf, Some(false))
            }
            U0TXBUF => (self.txbuf.unwrap_or(self.last_shifted), None),
            _ => return Err(BusError::Unimplemented { addr, write: false }),
        })
    }

    /// A register write; returns the new UTXIFG0 level if it changed.
    pub fn write8(
        &mut self,
        addr: u16,
        v: u8,
        t: u64,
        tx_enabled: bool,
        aclk_ps: u64,
        smclk_ps: Option<u64>,
    ) -> Result<Flags, BusError> {
        let mut flags = Flags::default();
        match addr {
            U0CTL => {
                self.ctl = v;
                if v & SWRST != 0 {
                    // SWRST: flags and buffers to their reset state.
                    self.txbuf = None;
                    self.shifting = None;
                    self.tctl |= TXEPT;
                    self.rctl = 0;
                    flags.rx = Some(false);
                    flags.tx = Some(true);
                }
                self.check_config()?;
            }
            U0TCTL => self.tctl = (v & !TXEPT) | (self.tctl & TXEPT),
            U0RCTL => self.rctl = v,
            U0MCTL => self.mctl = v,
            U0BR0 => self.br0 = v,
            U0BR1 => self.br1 = v,
            U0TXBUF => {
                if !self.running() || !tx_enabled {
                    return Err(BusError::Peripheral {
                        addr,
                        why: "TXBUF written with the transmitter off (SWRST or UTXE0 clear)".into(),
                    });
                }
                if self.shifting.is_none() {
                    self.start_shift(v, t, aclk_ps, smclk_ps);
                    flags.tx = Some(true);
                } else {
                    if self.txbuf.is_some() {
                        self.tx_overwrites += 1;
                    }
                    self.txbuf = Some(v);
                    flags.tx = Some(false);
                }
            }
            _ => return Err(BusError::Unimplemented { addr, write: true }),
        }
        Ok(flags)
    }
}
