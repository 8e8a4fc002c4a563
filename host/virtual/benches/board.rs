//! The emulated board's speed: the MSP430 image in `msp430-emu` with the
//! plant in lock step (homing, then idle with the host's pings), single
//! threaded. Prints emulated MCLK cycles per wall second and the real-time
//! factor (target: ≥ 10× real time at 8 MHz with the plant).
//!
//! `cargo bench -p sledge-virtual --bench board` (needs `cargo xtask firmware`)

use std::time::Instant;

use sledge_protocol::{encode, Command, HostMessage, MAX_FRAME_LEN};
use sledge_virtual::board::{default_image, BoardSim};
use sledge_virtual::SimConfig;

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
    let t = Instant::now();
    for k in 0..periods {
        if k % 25 == 0 {
            let mut buf = [0u8; MAX_FRAME_LEN];
            let msg = HostMessage::Command(Command::Ping { nonce: k });
            let n = encode(k as u16, &msg, &mut buf).expect("ping");
            b.receive(&buf[..n]);
        }
        b.step_period().expect("emulated board");
        b.take_output();
    }
    let wall = t.elapsed().as_secs_f64();
    let sim = f64::from(periods) * 4e-3;
    let cycles = b.cpu().cycles as f64;
    println!(
        "emulated board: {:.1} s simulated in {wall:.2} s wall: {:.1} M MCLK cycles/s, {:.1}x real time at {} MHz ({} instructions)",
        sim,
        cycles / wall / 1e6,
        sim / wall,
        b.chip().mclk_hz() / 1_000_000,
        b.cpu().stats.instructions
    );
}
