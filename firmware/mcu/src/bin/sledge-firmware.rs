//! The sledge firmware: the 250 Hz Timer_A interrupt runs the control core
//! (`Device::tick`), the main loop moves UART bytes to and from the core's
//! protocol handling.
#![no_std]
#![no_main]
#![feature(abi_msp430_interrupt)]
#![feature(asm_experimental_arch)]

use sledge_core::{ActuatorOutputs, Device, DeviceConfig, Identity, PendingSelect};
use sledge_firmware::board::{self, IrqCell, MainContext, TickShared};
use sledge_firmware::reg::{
    INFO_BOARD_KIND, INFO_DEVICE_ID_HI, INFO_DEVICE_ID_LO, INFO_EMULATED_BOARD,
};
use sledge_firmware::{cpu, rt};
use sledge_protocol::{DeviceKind, FaultKind, FirmwareVersion, MAX_FRAME_LEN};

static DEVICE: TickShared<Device> = TickShared::new();

/// The build id `Hello` carries, as a symbol: the bench reads it from the
/// ELF to check that the board runs this image.
#[no_mangle]
#[used]
pub static SLEDGE_BUILD_ID: u32 = sledge_firmware::BUILD_ID;

/// Tick bookkeeping: re-entry guard, overruns, heartbeat divider.
#[derive(Clone, Copy)]
struct TickState {
    busy: bool,
    overruns: u16,
    beat: u8,
}

static TICK: IrqCell<TickState> = IrqCell::new(TickState {
    busy: false,
    overruns: 0,
    beat: 0,
});

/// Device id from info flash segment A; erased (0xFFFF_FFFF) = 0.
fn device_id() -> u32 {
    let (lo, hi) = (INFO_DEVICE_ID_LO.read(), INFO_DEVICE_ID_HI.read());
    let id = (hi as u32) << 16 | lo as u32;
    if id == u32::MAX {
        0
    } else {
        id
    }
}

/// The programmer of the emulated board (`msp430-emu`) marks info flash;
/// on a real board the word stays erased.
fn device_kind() -> DeviceKind {
    if INFO_BOARD_KIND.read() == INFO_EMULATED_BOARD {
        DeviceKind::EmulatedBoard
    } else {
        DeviceKind::Board
    }
}

fn identity() -> Identity {
    Identity {
        device_id: device_id(),
        device_kind: device_kind(),
        build_id: sledge_firmware::BUILD_ID,
        firmware_version: FirmwareVersion {
            major: sledge_firmware::VERSION.0,
            minor: sledge_firmware::VERSION.1,
            patch: sledge_firmware::VERSION.2,
        },
    }
}

#[no_mangle]
pub extern "C" fn main() -> ! {
    // First thing, before interrupts are enabled: see `MainContext`.
    let Some(mut main) = MainContext::take() else {
        rt::reset()
    };
    board::init_pins();
    let _xt2_ok = board::init_clock();
    board::init_pwm();
    board::init_adc();
    board::init_uart();
    // The samples of a current burst stay in the ADC12 (board::AdcBurst).
    let config = DeviceConfig {
        burst_capture: true,
        ..DeviceConfig::default()
    };
    DEVICE.init(&mut main, || Device::with_config(identity(), config));
    board::init_timer_a();
    board::watchdog_start();
    // SAFETY: everything the ISRs touch is initialised, and the main
    // context is taken.
    unsafe { cpu::interrupt_enable() };
    serve(main)
}

/// The main loop, out of line: its buffers are not on the stack while the
/// device is built (the deepest path of the image, with 2 KB of RAM).
#[inline(never)]
fn serve(mut main: MainContext) -> ! {
    let mut rx = [0u8; 16];
    let mut out = Outbox {
        frame: [0; MAX_FRAME_LEN],
        len: 0,
        sent: 0,
    };
    let mut clock_reported = false;
    let mut skips_seen = board::encoder_skips();
    loop {
        board::watchdog_kick();
        // Faults the board detects: the core decides what they mean.
        if !clock_reported && board::CLOCK_FALLBACK.get() {
            clock_reported = true;
            DEVICE.lock(&mut main, |d| d.board_fault(FaultKind::ClockFallback));
        }
        let skips = board::encoder_skips();
        if skips != skips_seen {
            skips_seen = skips;
            DEVICE.lock(&mut main, |d| d.board_fault(FaultKind::Encoder));
        }
        let n = board::uart_read(&mut rx);
        let mut rest = &rx[..n.min(rx.len())];
        while !rest.is_empty() {
            let Some(used) = receive(&mut main, rest) else {
                break;
            };
            rest = rest.get(used..).unwrap_or(&[]);
        }
        // The frame in hand goes out first; once it is all in the TX ring,
        // the next one is encoded.
        if out.flush() && transmit(&mut main, &mut out) {
            // More may be queued: go round again before sleeping.
            continue;
        }
        // A full read may have left bytes in the ring: round again.
        // Otherwise nothing to do until an interrupt brings something: the
        // tick (every 4 ms, so the watchdog is still kicked), a received
        // byte, room in the TX ring (`board::TX_WAKE_FREE`), or the
        // oscillator fault.
        if n < rx.len() {
            cpu::sleep_until_woken();
        }
    }
}

/// Handles the frames in `bytes` up to and including the first
/// `SelectController`; returns how many bytes were used (`None`: the device
/// is not there). Frames are handled under the lock (tick masked), except
/// the building of a selected controller (64-bit divides, ~23,000 cycles),
/// which runs between two locks with the tick enabled. Out of line, like
/// [`select`]: what each holds is on the stack only while it runs (the
/// main loop's frame sits under every path).
#[inline(never)]
fn receive(main: &mut MainContext, bytes: &[u8]) -> Option<usize> {
    let (used, pending) = DEVICE.lock(main, |d| {
        let r = d.receive_until_select(bytes);
        // The emulated board's plant follows the acknowledged simulation
        // commands from the wire; the image only has to accept them (and
        // take them at once: the core holds two, see its SIM_QUEUE).
        while d.take_sim_command().is_some() {}
        r
    })?;
    if let Some(p) = pending {
        select(main, p);
    }
    Some(used)
}

#[inline(never)]
fn select(main: &mut MainContext, p: PendingSelect) {
    let prepared = p.prepare();
    DEVICE.lock(main, |d| d.complete_select(prepared));
}

/// The frame being handed to the UART: encoded whole, queued in the TX
/// ring piece by piece as it drains (the ring, 64 B, is smaller than the
/// largest frame).
struct Outbox {
    frame: [u8; MAX_FRAME_LEN],
    len: usize,
    sent: usize,
}

impl Outbox {
    /// Queues what fits of the rest of the frame; true when all of it is
    /// in the ring (or there was none).
    fn flush(&mut self) -> bool {
        if let Some(rest) = self.frame.get(self.sent..self.len) {
            self.sent += board::uart_write(rest);
        }
        self.sent >= self.len
    }
}

/// Encodes the next queued frame into the (empty) outbox and queues what
/// fits; false if nothing was queued. Out of line: the message and the
/// encoder's scratch (~150 B) are on the stack only while it runs, not
/// under the receive path, the deepest of the main loop.
#[inline(never)]
fn transmit(main: &mut MainContext, out: &mut Outbox) -> bool {
    let sent = DEVICE.lock(main, |d| {
        let n = d.poll_transmit_from(&mut out.frame, &board::AdcBurst);
        (n, d.burst_pending())
    });
    if let Some((_, false)) = sent {
        board::burst_release();
    }
    match sent.map(|s| s.0) {
        Some(Some(len)) => {
            out.len = len.min(MAX_FRAME_LEN);
            out.sent = 0;
            out.flush();
            true
        }
        _ => false,
    }
}

// The interrupts that bring the main loop work wake it (cpu::waking_isr).
sledge_firmware::waking_isr!("TIMERA0", "timera0_body");
sledge_firmware::waking_isr!("USART0RX", "usart0rx_body");
sledge_firmware::waking_isr!("USART0TX", "usart0tx_body");
sledge_firmware::waking_isr!("NMI", "nmi_body");

/// The 250 Hz control tick (TIMERA0). Samples with interrupts masked, runs
/// the core with them enabled (encoder captures and the UART must not wait
/// ~0.1 ms), applies the outputs; wakes the main loop (telemetry to send,
/// the watchdog to kick).
#[no_mangle]
pub extern "C" fn timera0_body() -> bool {
    board::advance_tick();
    let reentered = TICK.update(|t| {
        let was = t.busy;
        if was {
            t.overruns = t.overruns.wrapping_add(1);
        }
        t.busy = true;
        was
    });
    if reentered {
        return false;
    }
    let inputs = board::sample();
    // SAFETY: the tick interrupt cannot re-enter (guarded above); the other
    // ISRs do not touch the device.
    unsafe { cpu::interrupt_enable() };
    // SAFETY: tick ISR, re-entry guarded.
    let (out, stepping) = unsafe { DEVICE.in_tick(|d| (d.tick(&inputs), d.burst_stepping())) }
        .unwrap_or((ActuatorOutputs::default(), false));
    cpu::interrupt_disable();
    board::apply(&out);
    if stepping {
        board::burst_arm();
    }
    TICK.update(|t| {
        t.busy = false;
        t.beat += 1;
        if t.beat >= 125 {
            t.beat = 0;
            board::toggle_led();
        }
    });
    true
}

#[no_mangle]
pub extern "msp430-interrupt" fn TIMERA1() {
    board::on_timer_a1();
}

/// USART0RX: a byte for the main loop.
#[no_mangle]
pub extern "C" fn usart0rx_body() -> bool {
    board::on_usart0_rx();
    true
}

/// USART0TX: wakes the main loop when the ring has drained to
/// `TX_WAKE_FREE` bytes of room (not on every byte), with enough still
/// queued to keep the line busy meanwhile.
#[no_mangle]
pub extern "C" fn usart0tx_body() -> bool {
    board::on_usart0_tx() == board::TX_WAKE_FREE
}

/// NMI (oscillator fault): the main loop reports the clock fallback.
#[no_mangle]
pub extern "C" fn nmi_body() -> bool {
    board::on_nmi();
    true
}
