//! The production image boots on the emulated F149: clocks, watchdog,
//! Timer_A tick, Timer_B PWM, ADC12, USART0 come up without touching an
//! unimplemented register, and the boot Hello leaves the UART.

mod common;

use msp430_emu::f149::{vector, Chip};
use msp430_emu::{Cpu, Image, Timing};

#[test]
fn production_image_boots_and_ticks() {
    let Some(dir) = common::images_dir() else {
        return;
    };
    let image = Image::load(&dir.join("sledge-firmware")).unwrap();
    let mut chip = Chip::new(&image).unwrap();
    let mut cpu = Cpu::new(Timing::Slau049);
    cpu.reset(&mut chip).unwrap();
    // 300 ms of chip time; the image boots in under 200 ms (most of it
    // the ADC reference's settling wait).
    let mut sent = Vec::new();
    let mut ticks_at_200ms = None;
    while chip.now_ps() < 300_000_000_000 {
        if ticks_at_200ms.is_none() && chip.now_ps() >= 200_000_000_000 {
            ticks_at_200ms = Some(cpu.stats.isr[usize::from(vector::TIMERA0)].count);
        }
        let limit = cpu.cycles + 10_000;
        if let Err(e) = cpu.run_until(&mut chip, limit) {
            panic!("{e} (at {} ps)", chip.now_ps());
        }
        sent.extend(chip.uart_take_sent());
    }
    assert_eq!(chip.mclk_hz(), 8_000_000, "running from XT2");
    let ticks = cpu.stats.isr[usize::from(vector::TIMERA0)].count - ticks_at_200ms.unwrap();
    assert!(
        (24..=26).contains(&ticks),
        "{ticks} ticks in 100 ms at 250 Hz"
    );
    assert!(!sent.is_empty(), "the boot Hello");
    assert!(chip.resets.is_empty(), "{:?}", chip.resets);
    println!(
        "{} ticks, worst {} cycles; {} UART bytes; {} instructions",
        ticks,
        cpu.stats.isr[usize::from(vector::TIMERA0)].max_cycles,
        sent.len(),
        cpu.stats.instructions
    );
}
