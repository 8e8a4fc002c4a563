//! The emulated board's speed: the MSP430 image in `msp430-emu` with the
//! plant in lock step, single threaded: 10 s simulated of homing, idle with
//! the host's pings, and fast moves 1 <-> 6. Prints emulated MCLK cycles
//! per second and the real-time factor, per wall second and per second of
//! this thread's CPU time (the machine is shared: wall time alone measures
//! the neighbours too), each beside the baseline it is measured against.
//! Target (issue 26): >= 100x real time per CPU second, goal 200x.
//!
//! `cargo bench -p sledge-virtual --bench board` (needs `cargo xtask firmware`)

use std::time::Instant;

use sledge_protocol::{encode, Command, HostMessage, ModeRequest, MAX_FRAME_LEN};
use sledge_virtual::board::{default_image, BoardSim};
use sledge_virtual::SimConfig;

/// The baseline of issue 26: main at 9135c79 on an idle 2-core machine
/// (MCLK cycles/s, real-time factor).
const BASELINE: (&str, f64, f64) = ("9135c79", 199.7e6, 25.0);
/// The target and the goal of issue 26, real-time factor per CPU second.
const TARGET: (f64, f64) = (100.0, 200.0);

/// CPU time of this thread, s (from the scheduler, ns resolution).
fn thread_cpu_s() -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .next()
                .and_then(|w| w.parse::<u64>().ok())
        })
        .map_or(f64::NAN, |ns| ns as f64 * 1e-9)
}

fn main() {
    let elf = std::env::var_os("SLEDGE_FIRMWARE_DIR")
        .map(|d| std::path::PathBuf::from(d).join("sledge-firmware"))
        .unwrap_or_else(default_image);
    if !elf.exists() {
        eprintln!("no image at {} (run `cargo xtask firmware`)", elf.display());
        std::process::exit(1);
    }
    let mut b = BoardSim::new(SimConfig::default(), &elf).expect("image");
    let periods = 2_500u32; // 10 s simulated
    let mut seq = 0u16;
    let mut send = |b: &mut BoardSim, m: HostMessage| {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(seq, &m, &mut buf).expect("frame");
        seq = seq.wrapping_add(1);
        b.receive(&buf[..n]);
    };
    let (t, cpu0) = (Instant::now(), thread_cpu_s());
    for k in 0..periods {
        if k % 25 == 0 {
            send(&mut b, HostMessage::Command(Command::Ping { nonce: k }));
        }
        // After homing (~1.5 s): fast moves to 6 and back, 1.5 s apart.
        if k == 500 {
            send(
                &mut b,
                HostMessage::Command(Command::SetMode(ModeRequest::Fast)),
            );
        }
        if k >= 500 && k % 375 == 125 {
            let slot = if (k / 375) % 2 == 0 { 6 } else { 1 };
            send(&mut b, HostMessage::Command(Command::MoveTo { slot }));
        }
        b.step_period().expect("emulated board");
        b.take_output();
    }
    let wall = t.elapsed().as_secs_f64();
    let cpu = thread_cpu_s() - cpu0;
    let sim = f64::from(periods) * 4e-3;
    let cycles = b.cpu().cycles as f64;
    let r = b.report();
    println!(
        "emulated board: {sim:.1} s simulated at {} MHz ({} instructions, {:.0} % of the cycles awake), plant at {:.3} m",
        b.chip().mclk_hz() / 1_000_000,
        r.cpu.instructions,
        100.0 * (1.0 - r.cpu.sleep_cycles as f64 / cycles.max(1.0)),
        b.plant().state().position_m,
    );
    println!(
        "  per wall second: {:.1} M MCLK cycles/s = {:.1}x real time ({wall:.2} s)",
        cycles / wall / 1e6,
        sim / wall
    );
    println!(
        "  per CPU second:  {:.1} M MCLK cycles/s = {:.1}x real time ({cpu:.2} s)",
        cycles / cpu / 1e6,
        sim / cpu
    );
    let (at, base_cycles, base_rt) = BASELINE;
    println!(
        "  baseline ({at}): {:.1} M MCLK cycles/s = {base_rt:.1}x real time; now {:.2}x the baseline per CPU second (target {:.0}x real time, goal {:.0}x)",
        base_cycles / 1e6,
        (sim / cpu) / base_rt,
        TARGET.0,
        TARGET.1,
    );
    println!(
        "  USART0 TX interrupts: {} in {sim:.1} s simulated",
        r.cpu.isr[usize::from(msp430_emu::f149::vector::USART0TX)].count
    );
}
