//! USART0 in UART mode: interrupt-driven receive and transmit rings.

use super::IrqRefCell;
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
/// 32 B: 2.8 ms of sending at 115200 baud. A frame (up to
/// `MAX_FRAME_LEN`, 71 B) goes in as room frees up (RAM: the 32 B it saved
/// are issue 13's burst buffer's).
pub const TX_RING: usize = 32;
/// Room in the TX ring at which its interrupt wakes the main loop to
/// refill it: 16 B (1.4 ms) are still queued then, more than a main-loop
/// pass that receives a command (~1.2 ms) or encodes telemetry (~1 ms).
/// Building a selected controller (~2.9 ms) leaves the line idle for
/// ~1.5 ms once per `SelectController`: a gap, nothing lost.
pub const TX_WAKE_FREE: usize = 16;

/// UART receive side: ring plus error counters.
pub struct Rx {
    pub ring: Ring<RX_RING>,
    pub overruns: u16,
    pub line_errors: u16,
}

pub static UART_RX: IrqRefCell<Rx> = IrqRefCell::new(Rx {
    ring: Ring::new(),
    overruns: 0,
    line_errors: 0,
});
pub static UART_TX: IrqRefCell<Ring<TX_RING>> = IrqRefCell::new(Ring::new());

/// Baud-rate divider for 115200 baud from the 8 MHz SMCLK (8e6 / 115200 =
/// 69.44).
const UBR_115200: u16 = 69;
/// Modulation pattern: one extra clock on every other bit, 69.5 on
/// average (worst bit error 0.8 %, computed over the 10-bit frame).
const UMCTL_115200: u8 = 0xAA;

/// USART0 as UART, 115200 8N1 from the 8 MHz SMCLK.
pub fn init_uart() {
    U0CTL.write(SWRST | CHAR);
    U0TCTL.write(SSEL_SMCLK);
    U0BR0.write(UBR_115200 as u8);
    U0BR1.write((UBR_115200 >> 8) as u8);
    U0MCTL.write(UMCTL_115200);
    U0RCTL.write(0);
    ME1.set(UTXE0 | URXE0);
    U0CTL.clear(SWRST);
    IE1.set(URXIE0);
}

/// USART0RX body.
pub fn on_usart0_rx() {
    // Reading RXBUF clears URXIFG0.
    let (status, byte) = (U0RCTL.read(), U0RXBUF.read());
    UART_RX.with(|rx| {
        if status & URX_ERRORS != 0 {
            rx.line_errors = rx.line_errors.wrapping_add(1);
            // Clears the sticky error flags.
            U0RCTL.write(0);
        }
        if !rx.ring.push(byte) {
            rx.overruns = rx.overruns.wrapping_add(1);
        }
    });
}

/// USART0TX body; returns the free space in the ring afterwards.
pub fn on_usart0_tx() -> usize {
    UART_TX.with(|tx| match tx.pop() {
        Some(b) => {
            U0TXBUF.write(b);
            tx.free()
        }
        None => {
            // Servicing cleared UTXIFG0 although TXBUF is empty: set it
            // again so the next enable starts sending at once.
            IE1.clear(UTXIE0);
            IFG1.set(UTXIFG0);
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
    // The TX ISR drains the ring.
    IE1.set(UTXIE0);
    n
}
