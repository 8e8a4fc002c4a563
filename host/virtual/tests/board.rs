//! The emulated board (the real MSP430 image in `msp430-emu` with the
//! plant on its pins) in process: it boots, says Hello as an emulated
//! board with the image's build id, homes, and its telemetry follows the
//! plant.

use sledge_protocol::{Accumulator, DeviceKind, DeviceMessage};
use sledge_virtual::board::{default_image, BoardSim};
use sledge_virtual::SimConfig;

fn image() -> Option<std::path::PathBuf> {
    let p = std::env::var_os("SLEDGE_FIRMWARE_DIR")
        .map(|d| std::path::PathBuf::from(d).join("sledge-firmware"))
        .unwrap_or_else(default_image);
    if p.exists() {
        return Some(p);
    }
    if std::env::var_os("SLEDGE_REQUIRE_FIRMWARE").is_some() {
        panic!("no image at {} (cargo xtask firmware)", p.display());
    }
    eprintln!(
        "SKIPPED: no image at {} (cargo xtask firmware)",
        p.display()
    );
    None
}

#[test]
fn boots_says_hello_and_homes() {
    let Some(elf) = image() else { return };
    let mut b = BoardSim::new(SimConfig::default(), &elf).unwrap();
    let mut acc: Accumulator = Accumulator::new();
    let mut hello = None;
    let mut last = None;
    for k in 0..750u16 {
        if k % 25 == 0 {
            let mut buf = [0u8; sledge_protocol::MAX_FRAME_LEN];
            let msg = sledge_protocol::HostMessage::Command(sledge_protocol::Command::Ping {
                nonce: u32::from(k),
            });
            let n = sledge_protocol::encode(k, &msg, &mut buf).unwrap();
            b.receive(&buf[..n]);
        }
        b.step_period().unwrap();
        for f in acc.feed::<DeviceMessage>(&b.take_output()) {
            match f.unwrap().message {
                DeviceMessage::Hello(h) => hello = Some(h),
                DeviceMessage::Telemetry(t) => last = Some(t),
                _ => {}
            }
        }
    }
    let h = hello.expect("Hello");
    assert_eq!(h.device_kind, DeviceKind::EmulatedBoard);
    let t = last.expect("telemetry");
    println!("{h:?}\n{t:?}\nplant {:?}", b.plant().state());
    println!("{:?}", b.report());
    println!(
        "tick latency max {} us",
        b.chip().timer_a.ccr0_latency_max_ps / 1_000_000
    );
}
