//! Why a port did not answer the handshake, from what it sent meanwhile:
//! nothing (silent), text (other firmware or a console), the bit patterns a
//! UART at another baud rate reads, or other bytes (garbage). The link
//! keeps the first bytes of every handshake for this.

use std::fmt;
use std::time::Duration;

/// Bytes of a handshake kept for the diagnosis.
pub const SAMPLE_BYTES: usize = 512;

/// What a port sent while the host waited for its `Hello`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct HandshakeRx {
    /// Every byte received, counted.
    pub bytes: u64,
    /// The first [`SAMPLE_BYTES`] of them.
    pub sample: Vec<u8>,
    /// Frames that decoded (Acks, telemetry, ...).
    pub good_frames: u64,
}

impl HandshakeRx {
    pub fn feed(&mut self, bytes: &[u8]) {
        self.bytes += bytes.len() as u64;
        let room = SAMPLE_BYTES.saturating_sub(self.sample.len());
        self.sample
            .extend_from_slice(&bytes[..bytes.len().min(room)]);
    }
}

/// The diagnosis of a port that did not identify itself as a sledge board.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PortDiagnosis {
    /// Not one byte in `waited`.
    Silent { waited: Duration },
    /// Printable text: another firmware, a boot loader's banner or a console.
    Text { bytes: u64, text: String },
    /// Mostly the bytes a UART reads from a line driven at a lower baud rate
    /// (runs of ones after runs of zeros: 0x00, 0x80, 0xC0 ... 0xFF).
    WrongBaud { bytes: u64, sample: String },
    /// Bytes, but no frame and no pattern.
    Garbage { bytes: u64, sample: String },
    /// Frames decoded, but none answered `GetInfo`.
    NoHello { frames: u64 },
}

fn hex(sample: &[u8], n: usize) -> String {
    let mut s: String = sample
        .iter()
        .take(n)
        .map(|b| format!("{b:02x}"))
        .collect::<Vec<_>>()
        .join(" ");
    if sample.len() > n {
        s.push_str(" ...");
    }
    s
}

/// Bytes a UART reads from a slower line: a start bit, then low bits while
/// the line stays low, high bits once it rose (LSB first), so only the
/// patterns `0b1..10..0`; a line that falls again inside a byte reads as
/// `0b0..01..1` read backwards (also counted).
fn slow_line_byte(b: u8) -> bool {
    let ones_high = (0..=8).any(|k| b == (0xFFu16 << k) as u8);
    let ones_low = (0..=8).any(|k| b == (0xFFu16 >> k) as u8);
    ones_high || ones_low
}

/// The diagnosis of `rx`, received over `waited`.
pub fn diagnose(rx: &HandshakeRx, waited: Duration) -> PortDiagnosis {
    if rx.bytes == 0 {
        return PortDiagnosis::Silent { waited };
    }
    if rx.good_frames > 0 {
        return PortDiagnosis::NoHello {
            frames: rx.good_frames,
        };
    }
    let s = &rx.sample;
    let n = s.len().max(1);
    let printable = s
        .iter()
        .filter(|&&b| b.is_ascii_graphic() || matches!(b, b' ' | b'\r' | b'\n' | b'\t'))
        .count();
    if s.len() >= 4 && printable * 100 >= n * 90 {
        let text: String = String::from_utf8_lossy(s)
            .chars()
            .map(|c| if c.is_control() { ' ' } else { c })
            .collect::<String>()
            .split_whitespace()
            .collect::<Vec<_>>()
            .join(" ");
        let mut text: String = text.chars().take(80).collect();
        if s.len() > 80 {
            text.push_str("...");
        }
        return PortDiagnosis::Text {
            bytes: rx.bytes,
            text,
        };
    }
    let slow = s.iter().filter(|&&b| slow_line_byte(b)).count();
    // Random bytes hit these 16 patterns 1 time in 16.
    if s.len() >= 8 && slow * 100 >= n * 75 {
        return PortDiagnosis::WrongBaud {
            bytes: rx.bytes,
            sample: hex(s, 16),
        };
    }
    PortDiagnosis::Garbage {
        bytes: rx.bytes,
        sample: hex(s, 16),
    }
}

impl fmt::Display for PortDiagnosis {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PortDiagnosis::Silent { waited } => write!(
                f,
                "silent port: not one byte in {:.1} s (no board on this port, board not \
                 powered or held in reset, TX and RX swapped, or no firmware flashed)",
                waited.as_secs_f64()
            ),
            PortDiagnosis::Text { bytes, text } => write!(
                f,
                "other firmware: the port sends text, not sledge frames ({bytes} bytes: \"{text}\"); \
                 flash the sledge image (`sledge-bench flash`)"
            ),
            PortDiagnosis::WrongBaud { bytes, sample } => write!(
                f,
                "wrong baud rate: {bytes} bytes that look like a UART at a lower rate than \
                 this port's ({sample}); check --baud (the firmware's is 115200 8N1), \
                 `sledge-bench ports --probe` tries the usual rates"
            ),
            PortDiagnosis::Garbage { bytes, sample } => write!(
                f,
                "garbage: {bytes} bytes, not one valid frame ({sample}); a baud rate \
                 above the device's, noise on the line, or another device on this port"
            ),
            PortDiagnosis::NoHello { frames } => write!(
                f,
                "{frames} frames decoded but none answered GetInfo (a sledge firmware that \
                 does not identify itself; reset the board)"
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rx(bytes: &[u8]) -> HandshakeRx {
        let mut r = HandshakeRx::default();
        r.feed(bytes);
        r
    }

    const W: Duration = Duration::from_secs(2);

    #[test]
    fn tells_silence_text_slow_uart_and_garbage_apart() {
        assert_eq!(diagnose(&rx(&[]), W), PortDiagnosis::Silent { waited: W });
        assert!(matches!(
            diagnose(&rx(b"U-Boot 2024.01\r\nlogin: "), W),
            PortDiagnosis::Text { .. }
        ));
        let slow = [
            0x00, 0x80, 0xf0, 0xff, 0x00, 0xc0, 0xfe, 0x00, 0xf8, 0x00, 0x7f,
        ];
        assert!(matches!(
            diagnose(&rx(&slow), W),
            PortDiagnosis::WrongBaud { .. }
        ));
        // A pseudo-random stream is neither.
        let mut x: u32 = 12345;
        let noise: Vec<u8> = (0..200)
            .map(|_| {
                x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
                (x >> 16) as u8
            })
            .collect();
        match diagnose(&rx(&noise), W) {
            PortDiagnosis::Garbage { bytes, .. } => assert_eq!(bytes, 200),
            other => panic!("{other:?}"),
        }
        let shown = diagnose(&rx(&noise), W).to_string();
        assert!(shown.starts_with("garbage: 200 bytes"), "{shown}");
    }

    #[test]
    fn keeps_a_bounded_sample() {
        let mut r = HandshakeRx::default();
        for _ in 0..100 {
            r.feed(&[0x55; 100]);
        }
        assert_eq!(r.bytes, 10_000);
        assert_eq!(r.sample.len(), SAMPLE_BYTES);
    }
}
