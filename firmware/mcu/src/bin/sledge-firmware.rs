//! The sledge firmware: the 250 Hz Timer_A interrupt runs the control core
//! (`Device::tick`), the main loop moves UART bytes to and from the core's
//! protocol handling.
#![no_std]
#![no_main]
#![feature(abi_msp430_interrupt)]
#![feature(asm_experimental_arch)]

use sledge_core::{ActuatorOutputs, Device, Identity};
use sledge_firmware::board::{self, IrqCell, TickShared};
use sledge_firmware::rt;
use sledge_protocol::{DeviceKind, FaultKind, FirmwareVersion, MAX_FRAME_LEN};

static DEVICE: TickShared<Device> = TickShared::new();

/// The build id `Hello` carries, as a symbol: the bench reads it from the
/// ELF to check that the board runs this image.
#[no_mangle]
#[used]
pub static SLEDGE_BUILD_ID: u32 = sledge_firmware::BUILD_ID;

/// Tick bookkeeping: re-entry guard, overruns, heartbeat divider.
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

/// Device id from info flash segment A (0x1080); erased (0xFFFF_FFFF) = 0.
fn device_id() -> u32 {
    // SAFETY: info memory is readable flash.
    let (lo, hi) = unsafe {
        (
            sledge_firmware::reg::r16(0x1080),
            sledge_firmware::reg::r16(0x1082),
        )
    };
    let id = (hi as u32) << 16 | lo as u32;
    if id == u32::MAX {
        0
    } else {
        id
    }
}

/// Info flash segment A word after the device id: the programmer of the
/// emulated board (`msp430-emu`) writes [`EMULATED_BOARD`] there; on a real
/// board it stays erased.
const BOARD_KIND_ADDR: u16 = 0x1084;
const EMULATED_BOARD: u16 = 0xEB01;

fn device_kind() -> DeviceKind {
    // SAFETY: info memory is readable flash.
    if unsafe { sledge_firmware::reg::r16(BOARD_KIND_ADDR) } == EMULATED_BOARD {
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
    board::init_pins();
    let _xt2_ok = board::init_clock();
    board::init_pwm();
    board::init_adc();
    board::init_uart();
    DEVICE.init(|| Device::new(identity()));
    board::init_timer_a();
    board::watchdog_start();
    // SAFETY: everything the ISRs touch is initialised.
    unsafe { rt::interrupt_enable() };
    serve()
}

/// The main loop, out of line: its buffers are not on the stack while the
/// device is built (the deepest path of the image, with 2 KB of RAM).
#[inline(never)]
fn serve() -> ! {
    let mut rx = [0u8; 16];
    let mut frame = [0u8; MAX_FRAME_LEN];
    let mut clock_reported = false;
    let mut skips_seen = board::encoder_skips();
    loop {
        board::watchdog_kick();
        // Faults the board detects: the core decides what they mean.
        if !clock_reported && board::CLOCK_FALLBACK.with(|f| *f) {
            clock_reported = true;
            DEVICE.lock(|d| d.board_fault(FaultKind::ClockFallback));
        }
        let skips = board::encoder_skips();
        if skips != skips_seen {
            skips_seen = skips;
            DEVICE.lock(|d| d.board_fault(FaultKind::Encoder));
        }
        // The emulated board's plant follows the acknowledged simulation
        // commands from the wire; the image only has to accept them.
        DEVICE.lock(|d| while d.take_sim_command().is_some() {});
        let n = board::uart_read(&mut rx);
        // Frames are handled under the lock (tick masked), except the
        // building of a selected controller (64-bit divides, ~23,000
        // cycles), which runs between two locks with the tick enabled.
        let mut rest = &rx[..n.min(rx.len())];
        while !rest.is_empty() {
            let Some((used, pending)) = DEVICE.lock(|d| d.receive_until_select(rest)) else {
                break;
            };
            rest = rest.get(used..).unwrap_or(&[]);
            if let Some(p) = pending {
                let prepared = p.prepare();
                DEVICE.lock(|d| d.complete_select(prepared));
            }
        }
        if board::uart_tx_free() >= MAX_FRAME_LEN {
            if let Some(Some(len)) = DEVICE.lock(|d| d.poll_transmit(&mut frame)) {
                board::uart_write(&frame[..len.min(MAX_FRAME_LEN)]);
                // More may be queued: go round again before sleeping.
                continue;
            }
        }
        // A full read may have left bytes in the ring: round again.
        // Otherwise nothing to do until an interrupt brings something: the
        // tick (every 4 ms, so the watchdog is still kicked), a received
        // byte, room for a frame in the TX ring, or the oscillator fault.
        if n < rx.len() {
            rt::sleep_until_woken();
        }
    }
}

// The interrupts that bring the main loop work wake it (rt::waking_isr).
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
    let reentered = TICK.with(|t| {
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
    unsafe { rt::interrupt_enable() };
    // SAFETY: tick ISR, re-entry guarded.
    let out = unsafe { DEVICE.in_tick(|d| d.tick(&inputs)) }.unwrap_or(ActuatorOutputs::default());
    rt::interrupt_disable();
    board::apply(&out);
    TICK.with(|t| {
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

/// USART0TX: wakes the main loop once the ring has room for a whole frame
/// again (not on every byte).
#[no_mangle]
pub extern "C" fn usart0tx_body() -> bool {
    board::on_usart0_tx() == MAX_FRAME_LEN
}

/// NMI (oscillator fault): the main loop reports the clock fallback.
#[no_mangle]
pub extern "C" fn nmi_body() -> bool {
    board::on_nmi();
    true
}
