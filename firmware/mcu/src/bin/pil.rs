//! Processor-in-the-loop image: runs the control core on the MSP430 over
//! input records the host pokes into the mailbox, a batch at a time, and
//! returns the outputs and wire frames for a bit-for-bit comparison with the
//! host build (`cargo xtask firmware pil`). In measure mode it also times
//! each call with Timer_A counting MCLK (the simulator has MCLK = SMCLK).
#![no_std]
#![no_main]

use sledge_core::controller::Controller;
use sledge_core::{presets, Device, SensorInputs};
use sledge_firmware::board::{MainContext, TickShared};
use sledge_firmware::harness::{harness_mark, harness_ready, stack_depth_bytes};
use sledge_firmware::reg;
use sledge_pil_layout::*;
use sledge_protocol::MAX_FRAME_LEN;

#[no_mangle]
#[link_section = ".noinit"]
pub static mut PIL_COUNT: u16 = 0;
/// Non-zero: time every call into `PIL_CYCLES`; 2: also call
/// `harness_mark` after each tick (for the helper-call profile).
#[no_mangle]
#[link_section = ".noinit"]
pub static mut PIL_MEASURE: u16 = 0;
#[no_mangle]
#[link_section = ".noinit"]
pub static mut PIL_IN: [u16; BATCH * IN_WORDS] = [0; BATCH * IN_WORDS];
#[no_mangle]
#[link_section = ".noinit"]
pub static mut PIL_RX: [u8; RX_CAP] = [0; RX_CAP];
#[no_mangle]
#[link_section = ".noinit"]
pub static mut PIL_OUT: [u16; BATCH * OUT_WORDS] = [0; BATCH * OUT_WORDS];
#[no_mangle]
#[link_section = ".noinit"]
pub static mut PIL_CYCLES: [u16; BATCH * CYCLE_WORDS] = [0; BATCH * CYCLE_WORDS];
#[no_mangle]
#[link_section = ".noinit"]
pub static mut PIL_TX_LEN: u16 = 0;
#[no_mangle]
#[link_section = ".noinit"]
pub static mut PIL_TX: [u8; TX_CAP] = [0; TX_CAP];
/// Controller::step cycles: [max, mean] per kind, measured at boot.
#[no_mangle]
pub static mut PIL_STEP_CYCLES: [u16; STEP_KINDS * 2] = [0; STEP_KINDS * 2];
#[no_mangle]
pub static mut PIL_STATUS: [u16; STATUS_WORDS] = [0; STATUS_WORDS];

/// Timer_A free-running on SMCLK: one count per cycle in the simulator.
fn cycle_counter_start() {
    // Emulated by `simio add timer`.
    reg::TACTL.write(reg::TSSEL_SMCLK | reg::MC_CONTINUOUS);
}

#[inline(always)]
fn now() -> u16 {
    reg::TAR.read()
}

/// Cycles of one `Controller::step` for each law (the preset gains), over
/// a reference step from rest: saturated at first, then tracking.
#[inline(never)]
fn time_controllers() {
    let configs = [
        presets::OPEN_LOOP_SLOW,
        presets::ZIEGLER_NICHOLS_PID,
        presets::PI_ANTI_WINDUP,
        presets::STATE_FEEDBACK,
    ];
    // SAFETY: no interrupts in this image; the host reads after the stop.
    let table = unsafe { &mut *core::ptr::addr_of_mut!(PIL_STEP_CYCLES) };
    for (k, config) in configs.into_iter().enumerate() {
        let Ok(mut c) = Controller::new(config) else {
            continue;
        };
        let (mut max, mut sum) = (0u16, 0u32);
        for i in 0..STEP_CALLS as i16 {
            // 0.16 m/s reference in Q4 mm/s, the measured speed rising to it.
            let reference = core::hint::black_box(2_560i16);
            let measured = core::hint::black_box(i * 160);
            let t0 = now();
            let out = c.step(reference, measured, 1);
            let dt = now().wrapping_sub(t0);
            core::hint::black_box(out);
            max = max.max(dt);
            sum += dt as u32;
        }
        table[2 * k] = max;
        table[2 * k + 1] = (sum / STEP_CALLS as u32) as u16;
    }
}

fn inputs(rec: &[u16]) -> SensorInputs {
    SensorInputs {
        encoder_count: ((rec[1] as u32) << 16 | rec[0] as u32) as i32,
        edge_interval_us: rec[2],
        since_edge_us: rec[3],
        current_ma: rec[4] as i16,
        glass_open: rec[5] & 1 != 0,
    }
}

/// In .bss like the production image's (the device is half the RAM).
static DEVICE: TickShared<Device> = TickShared::new();

#[no_mangle]
pub extern "C" fn main() -> ! {
    cycle_counter_start();
    time_controllers();
    let Some(mut main) = MainContext::take() else {
        sledge_firmware::rt::reset()
    };
    DEVICE.init(&mut main, || Device::new(identity()));
    let mut frame = [0u8; MAX_FRAME_LEN];
    loop {
        harness_ready();
        // SAFETY: the simulator is stopped while the host writes the
        // mailbox, and no interrupt is enabled in this image.
        let (count, measure_mode, input, rx, out, cycles, tx_len, tx, status) = unsafe {
            (
                PIL_COUNT as usize,
                PIL_MEASURE,
                &*core::ptr::addr_of!(PIL_IN),
                &*core::ptr::addr_of!(PIL_RX),
                &mut *core::ptr::addr_of_mut!(PIL_OUT),
                &mut *core::ptr::addr_of_mut!(PIL_CYCLES),
                &mut *core::ptr::addr_of_mut!(PIL_TX_LEN),
                &mut *core::ptr::addr_of_mut!(PIL_TX),
                &mut *core::ptr::addr_of_mut!(PIL_STATUS),
            )
        };
        let measure = measure_mode != 0;
        let mut rx_at = 0usize;
        let mut tx_at = 0usize;
        for i in 0..count.min(BATCH) {
            let rec = &input[i * IN_WORDS..(i + 1) * IN_WORDS];
            let rx_len = (rec[5] >> 8) as usize;
            let rx_end = (rx_at + rx_len).min(RX_CAP);
            let sample = inputs(rec);
            let (t0, t1, t2, o) = DEVICE
                .lock(&mut main, |device| {
                    let t0 = now();
                    // As the production main loop: a selected controller
                    // is built outside the device lock, so its time is
                    // not counted as `receive` (the lock's hold-off).
                    let mut unlocked: u16 = 0;
                    let mut rest = rx.get(rx_at..rx_end).unwrap_or(&[]);
                    while !rest.is_empty() {
                        let (used, pending) = device.receive_until_select(rest);
                        rest = rest.get(used..).unwrap_or(&[]);
                        if let Some(p) = pending {
                            let u0 = now();
                            let prepared = p.prepare();
                            unlocked = unlocked.wrapping_add(now().wrapping_sub(u0));
                            device.complete_select(prepared);
                        }
                    }
                    if measure_mode == 2 {
                        harness_mark();
                    }
                    let t1 = now().wrapping_sub(unlocked);
                    let o = device.tick(&sample);
                    let t2 = now().wrapping_sub(unlocked);
                    if measure_mode == 2 {
                        harness_mark();
                    }
                    (t0, t1, t2, o)
                })
                .unwrap_or_default();
            rx_at = rx_end;
            out[i * OUT_WORDS] = o.pwm_counts as u16;
            out[i * OUT_WORDS + 1] = o.brake as u16 | (o.clamps_engaged as u16) << 1;
            let mut poll_total: u16 = 0;
            let mut poll_max: u16 = 0;
            loop {
                let polled = DEVICE.lock(&mut main, |device| {
                    let p0 = now();
                    device
                        .poll_transmit(&mut frame)
                        .map(|n| (n, now().wrapping_sub(p0)))
                });
                let Some(Some((n, dt))) = polled else { break };
                poll_total = poll_total.wrapping_add(dt);
                poll_max = poll_max.max(dt);
                let n = n.min(MAX_FRAME_LEN);
                if tx_at + n <= TX_CAP {
                    tx[tx_at..tx_at + n].copy_from_slice(&frame[..n]);
                    tx_at += n;
                } else {
                    status[0] = status[0].wrapping_add(1);
                }
            }
            if measure {
                let c = &mut cycles[i * CYCLE_WORDS..(i + 1) * CYCLE_WORDS];
                c[0] = t1.wrapping_sub(t0);
                c[1] = t2.wrapping_sub(t1);
                c[2] = poll_total;
                c[3] = poll_max;
            }
        }
        *tx_len = tx_at as u16;
        status[1] = status[1].wrapping_add(1);
        status[2] = stack_depth_bytes();
    }
}
