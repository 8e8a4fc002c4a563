//! USART0 in UART mode: interrupt-driven receive and transmit rings.

use super::IrqCell;
use crate::reg::*;

/// Power-of-two ring of bytes; indices wrap on `u8`.
pub struct Ring<const N: usize> {
    buf: [u8; N],
    head: u8,
    tail: u8,
}

impl<const N: usize> Ring<N> {
    const MASK: u8 = (N - 1) as u8;
    pub const fn new() -> Self {
        assert!(N.is_power_of_two() && N <= 128);
        Self {
            buf: [0; N],
            head: 0,
            tail: 0,
        }
    }
    pub fn len(&self) -> usize {
        self.head.wrapping_sub(self.tail) as usize
    }
    pub fn is_empty(&self) -> bool {
        self.head == self.tail
    }
    pub fn free(&self) -> usize {
        N - self.len()
    }
    pub fn push(&mut self, byte: u8) -> bool {
        if self.len() >= N {
            return false;
        }
        self.buf[(self.head & Self::MASK) as usize] = byte;
        self.head = self.head.wrapping_add(1);
        true
    }
    pub fn pop(&mut self) -> Option<u8> {
        if self.is_empty() {
            return None;
        }
        let b = self.buf[(self.tail & Self::MASK) as usize];
        self.tail = self.tail.wrapping_add(1);
        Some(b)
    }
}

impl<const N: usize> Default for Ring<N> {
    fn default() -> Self {
        Self::new()
    }
}

pub const RX_RING: usize = 64;
/// 64 B: 5.6 ms of sending at 115200 baud. A frame (up to
/// `MAX_FRAME_LEN`, 71 B) goes in as room frees up.
pub const TX_RING: usize = 64;
/// Room in the TX ring at which its interrupt wakes the main loop to
/// refill it: 40 B (3.5 ms) are still queued then, more than the main
/// loop's longest pass (building a selected controller, ~2.9 ms).
pub const TX_WAKE_FREE: usize = 24;

/// UART receive side: ring plus error counters.
pub struct Rx {
    pub ring: Ring<RX_RING>,
    pub overruns: u16,
    pub line_errors: u16,
}

pub static UART_RX: IrqCell<Rx> = IrqCell::new(Rx {
    ring: Ring::new(),
    overruns: 0,
    line_errors: 0,
});
pub static UART_TX: IrqCell<Ring<TX_RING>> = IrqCell::new(Ring::new());

/// USART0 as UART, 115200 8N1 from the 8 MHz SMCLK: UBR = 69, modulation
/// 0xAA (69.5 average against 69.44; worst bit error 0.8 %, computed over
/// the 10-bit frame).
pub fn init_uart() {
    // SAFETY: USART0 and SFR registers of this chip.
    unsafe {
        w8(U0CTL, SWRST | CHAR);
        w8(U0TCTL, SSEL_SMCLK);
        w8(U0BR0, 69);
        w8(U0BR1, 0);
        w8(U0MCTL, 0xAA);
        w8(U0RCTL, 0);
        set8(ME1, UTXE0 | URXE0);
        clr8(U0CTL, SWRST);
        set8(IE1, URXIE0);
    }
}

/// USART0RX body.
pub fn on_usart0_rx() {
    // SAFETY: USART0 registers; reading RXBUF clears URXIFG0.
    let (status, byte) = unsafe { (r8(U0RCTL), r8(U0RXBUF)) };
    UART_RX.with(|rx| {
        if status & URX_ERRORS != 0 {
            rx.line_errors = rx.line_errors.wrapping_add(1);
            // SAFETY: clears the sticky error flags.
            unsafe { w8(U0RCTL, 0) };
        }
        if !rx.ring.push(byte) {
            rx.overruns = rx.overruns.wrapping_add(1);
        }
    });
}

/// USART0TX body; returns the free space in the ring afterwards.
pub fn on_usart0_tx() -> usize {
    UART_TX.with(|tx| match tx.pop() {
        // SAFETY: USART0 TX buffer.
        Some(b) => {
            unsafe { w8(U0TXBUF, b) };
            tx.free()
        }
        None => {
            // Servicing cleared UTXIFG0 although TXBUF is empty: set it
            // again so the next enable starts sending at once.
            // SAFETY: SFR registers.
            unsafe {
                clr8(IE1, UTXIE0);
                set8(IFG1, UTXIFG0);
            }
            TX_RING
        }
    })
}

/// Copies received bytes into `out`; returns how many.
pub fn uart_read(out: &mut [u8]) -> usize {
    let mut n = 0;
    for slot in out.iter_mut() {
        match UART_RX.with(|rx| rx.ring.pop()) {
            Some(b) => {
                *slot = b;
                n += 1;
            }
            None => break,
        }
    }
    n
}

/// Free space in the transmit ring.
pub fn uart_tx_free() -> usize {
    UART_TX.with(|tx| tx.free())
}

/// Queues `bytes` for sending (the caller checked [`uart_tx_free`]);
/// returns how many fitted.
pub fn uart_write(bytes: &[u8]) -> usize {
    let mut n = 0;
    for &b in bytes {
        if !UART_TX.with(|tx| tx.push(b)) {
            break;
        }
        n += 1;
    }
    // SAFETY: SFR register; the TX ISR drains the ring.
    unsafe { set8(IE1, UTXIE0) };
    n
}
