//! `cargo xtask firmware cycles`: cycle figures on the simulated MSP430 at
//! 8 MHz (one 4 ms period = 32,000 cycles), every figure measured:
//!
//! - each `__mspabi_*` operation (the `mspabi-test` image, Timer_A counting
//!   MCLK, timer-read cost subtracted);
//! - `Controller::step` for each law with the preset gains;
//! - `Device::tick`, `receive` and `poll_transmit` (one telemetry frame's
//!   encoding) per period of the 4,000-period PIL run;
//! - the whole 250 Hz interrupt of the production image, entry to `reti`
//!   with the tracer, in the states the bare simulator reaches (homing,
//!   idle), plus the worst case from the PIL run's costliest tick;
//! - which helpers the costliest tick calls and how often (breakpoints).

use anyhow::{bail, Result};
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use crate::layout::*;
use crate::pil::{self, Period};
use crate::sim::{Script, Symbols};
use crate::{helpers, sim, stack};

/// One period at 8 MHz.
pub const PERIOD_CYCLES: u64 = 32_000;
/// The target for the whole interrupt, and for the control step.
pub const ISR_TARGET_CYCLES: u64 = 3_200;
pub const STEP_TARGET_CYCLES: u64 = 1_000;
/// Interrupt entry (6) and `reti` (5): not inside the traced window.
const ISR_ENTRY_EXIT: u64 = 11;

fn stats(v: &[u16]) -> (u16, u16, u16) {
    if v.is_empty() {
        return (0, 0, 0);
    }
    let mut s = v.to_vec();
    s.sort();
    let mean = (s.iter().map(|&x| x as u64).sum::<u64>() / s.len() as u64) as u16;
    (*s.last().unwrap_or(&0), mean, s[s.len() / 2])
}

/// Production image: cycles of the TIMERA0 handler, entry to `reti`.
fn production_isr(elf_dir: &Path, ticks: usize) -> Result<Vec<u64>> {
    let elf = elf_dir.join("sledge-firmware");
    let sym = Symbols::load(&elf)?;
    let entry = sym.addr("TIMERA0")?;
    let dis = Command::new("llvm-objdump-22")
        .args(["-d", "--disassemble-symbols=TIMERA0"])
        .arg(&elf)
        .output()?;
    let text = String::from_utf8_lossy(&dis.stdout);
    let retis: Vec<u16> = text
        .lines()
        .filter(|l| l.trim_end().ends_with("reti"))
        .filter_map(|l| u16::from_str_radix(l.trim().split(':').next()?, 16).ok())
        .collect();
    if retis.is_empty() {
        bail!("no reti found in TIMERA0");
    }
    let mut s = Script::new(&elf);
    s.cmd("simio add timer ta");
    s.cmd("simio config ta irq0 6");
    s.cmd("simio config ta irq1 5");
    s.cmd(format!("setbreak 0x{entry:04x}"));
    for r in &retis {
        s.cmd(format!("setbreak 0x{r:04x}"));
    }
    let mut ids = Vec::new();
    for _ in 0..ticks {
        s.cmd("run");
        s.trace_clear();
        s.cmd("run");
        ids.push(s.trace());
    }
    let out = s.execute(Duration::from_secs(300))?;
    Ok(ids
        .into_iter()
        .map(|id| out.mclk(id) + ISR_ENTRY_EXIT)
        .collect())
}

/// Helper and core-function calls inside `Device::tick` of period `k`
/// (breakpoints on every function symbol of interest, counted until
/// `harness_mark`).
fn profile_tick(elf_dir: &Path, periods: &[Period], k: usize) -> Result<Vec<(String, u64)>> {
    let elf = elf_dir.join("pil");
    let sym = Symbols::load(&elf)?;
    let names = sym.names();
    // 32 breakpoints: harness_ready, harness_mark, every helper, then the
    // core's out-of-line functions.
    let mut targets: Vec<&String> = names
        .iter()
        .filter(|n| n.starts_with("__mspabi_"))
        .collect();
    targets.extend(
        names
            .iter()
            .filter(|n| n.starts_with("_R") && n.contains("sledge_core"))
            .take(30usize.saturating_sub(targets.len())),
    );
    let mut s = Script::new(&elf);
    s.write(sym.addr("PIL_MEASURE")?, &1u16.to_le_bytes());
    s.cmd("simio add timer ta");
    s.cmd("setbreak harness_ready");
    s.cmd("run");
    let batch_of_k = k / BATCH;
    for (b, batch) in periods.chunks(BATCH).enumerate().take(batch_of_k + 1) {
        let mut input = Vec::new();
        let mut rx = Vec::new();
        for p in batch {
            input.extend(pil::record(p).iter().flat_map(|w| w.to_le_bytes()));
            rx.extend_from_slice(&p.rx);
        }
        // The profiled batch runs period k alone, with its RX.
        let (count, input, rx) = if b == batch_of_k {
            let p = &periods[k];
            let i: Vec<u8> = pil::record(p)
                .iter()
                .flat_map(|w| w.to_le_bytes())
                .collect();
            (1u16, i, p.rx.clone())
        } else {
            (batch.len() as u16, input, rx)
        };
        if b == batch_of_k {
            // Periods of this batch before k run first, unprofiled.
            for p in &periods[b * BATCH..k] {
                let i: Vec<u8> = pil::record(p)
                    .iter()
                    .flat_map(|w| w.to_le_bytes())
                    .collect();
                s.write(sym.addr("PIL_COUNT")?, &1u16.to_le_bytes());
                s.write(sym.addr("PIL_IN")?, &i);
                if !p.rx.is_empty() {
                    s.write(sym.addr("PIL_RX")?, &p.rx);
                }
                s.cmd("run");
            }
            s.write(sym.addr("PIL_MEASURE")?, &2u16.to_le_bytes());
            s.cmd("setbreak harness_mark");
            for t in &targets {
                s.cmd(format!("setbreak {t}"));
            }
        }
        s.write(sym.addr("PIL_COUNT")?, &count.to_le_bytes());
        s.write(sym.addr("PIL_IN")?, &input);
        if !rx.is_empty() {
            s.write(sym.addr("PIL_RX")?, &rx);
        }
        if b == batch_of_k {
            for _ in 0..400 {
                s.trace_clear();
                s.cmd("run");
                s.cmd("simio info tr");
            }
        } else {
            s.cmd("run");
        }
    }
    let text = s.execute_text(Duration::from_secs(300))?;
    // Each stop prints the function it stopped at; the tracer reading after
    // it is the cycles from the previous stop to this one.
    let mut timeline: Vec<(String, u64)> = Vec::new();
    let mut on = false;
    let mut last: Option<String> = None;
    let mut ending = false;
    for line in text.lines() {
        let l = line.trim();
        if let Some(v) = l.strip_prefix("MCLK:") {
            let cycles = v.trim().parse().unwrap_or(0);
            if let (true, Some(name)) = (on, last.take()) {
                timeline.push((name, cycles));
            }
            if ending {
                break;
            }
            continue;
        }
        let Some(name) = l.strip_suffix(':') else {
            continue;
        };
        if name.contains(' ') || name.contains('+') || name.starts_with("=>") {
            continue;
        }
        // The window runs from the mark before the tick to the one after.
        if name == "harness_mark" {
            if on {
                ending = true;
                last = Some("(tick returns)".to_string());
                continue;
            }
            on = true;
            continue;
        }
        if on {
            last = Some(sim::demangle_short(name));
        }
    }
    Ok(timeline)
}

pub fn run(elf_dir: &Path) -> Result<()> {
    let helper_costs = helpers::run(elf_dir)?;
    // The PIL test on the emulator, then mspdebug as the cross-check (its
    // cycle figures are the ones reported below).
    let (periods, _) = pil::compare(elf_dir, pil::Sim::Emulator)?;
    let (periods, mcu) = pil::compare_with(elf_dir, pil::Sim::Mspdebug, periods)?;
    println!();
    println!(
        "cycles on the simulated MSP430F149 (8 MHz: one 4 ms period = {PERIOD_CYCLES} cycles)"
    );
    println!();
    println!("__mspabi operations (worst over the test vectors):");
    let mut line = String::new();
    for (i, (name, c)) in helper_costs.iter().enumerate() {
        line.push_str(&format!("  {name:<8} {c:>5}"));
        if i % 4 == 3 {
            println!("{line}");
            line.clear();
        }
    }
    if !line.is_empty() {
        println!("{line}");
    }
    println!();
    println!("control step (Controller::step, preset gains, {STEP_CALLS} calls):      max   mean");
    let kinds = ["open loop", "PID", "PI anti-windup", "state feedback"];
    let mut worst_step = 0u64;
    for (name, (max, mean)) in kinds.iter().zip(&mcu.step_cycles) {
        worst_step = worst_step.max(*max as u64);
        let flag = if *max as u64 > STEP_TARGET_CYCLES {
            "  over the 1,000 aim"
        } else {
            ""
        };
        println!("  {name:<48} {max:>6} {mean:>6}{flag}");
    }
    println!();
    println!(
        "Device::tick per period of the PIL run, by controller:     max   mean median  periods"
    );
    let mut by: BTreeMap<&str, Vec<u16>> = BTreeMap::new();
    for (p, c) in periods.iter().zip(&mcu.cycles) {
        let key = if p.outputs.pwm_counts != 0 {
            p.controller
        } else {
            "(motor off)"
        };
        by.entry(key).or_default().push(c[1]);
    }
    for (k, v) in &by {
        let (max, mean, med) = stats(v);
        println!("  {k:<48} {max:>6} {mean:>6} {med:>6} {:>8}", v.len());
    }
    let ticks: Vec<u16> = mcu.cycles.iter().map(|c| c[1]).collect();
    let (tick_max, _, _) = stats(&ticks);
    let k_max = ticks.iter().position(|&t| t == tick_max).unwrap_or(0);
    let polls: Vec<u16> = mcu.cycles.iter().map(|c| c[3]).filter(|&x| x > 0).collect();
    let (pmax, pmean, pmed) = stats(&polls);
    println!(
        "  {:<48} {pmax:>6} {pmean:>6} {pmed:>6} {:>8}",
        "poll_transmit, one frame (telemetry encoding)",
        polls.len()
    );
    let rxs: Vec<u16> = periods
        .iter()
        .zip(&mcu.cycles)
        .filter(|(p, _)| !p.rx.is_empty())
        .map(|(_, c)| c[0])
        .collect();
    let (rmax, rmean, rmed) = stats(&rxs);
    println!(
        "  {:<48} {rmax:>6} {rmean:>6} {rmed:>6} {:>8}",
        "receive, one command frame",
        rxs.len()
    );
    println!();
    let isr = production_isr(elf_dir, 60)?;
    let isr_max = isr.iter().copied().max().unwrap_or(0);
    let isr_min = isr.iter().copied().min().unwrap_or(0);
    // The board's share: the cheapest ISR minus the cheapest tick of the
    // PIL run is a lower bound of the tick's share, so this over-estimates.
    let tick_min = ticks.iter().copied().min().unwrap_or(0) as u64;
    let board = isr_min.saturating_sub(tick_min);
    let worst = board + tick_max as u64;
    println!(
        "whole 250 Hz interrupt (production image, TIMERA0 entry to reti, 60 ticks homing/idle):"
    );
    println!("  measured max {isr_max}, min {isr_min}; board share <= {board}");
    println!(
        "  worst case (board share + costliest Device::tick of the PIL run, period {k_max} in {:?}): {worst} = {:.1} % of the period",
        periods[k_max].state,
        100.0 * worst as f64 / PERIOD_CYCLES as f64
    );
    println!();
    let (worst_stack, detail) = stack::production_worst(&elf_dir.join("sledge-firmware"))?;
    let static_ram = static_ram(&elf_dir.join("sledge-firmware"))?;
    println!(
        "stack (static analysis of the production image's call graph): worst case {worst_stack} B"
    );
    println!("  {detail}");
    println!(
        "  RAM: {static_ram} B static + {worst_stack} B stack = {} B of 2048 ({} B spare)",
        static_ram + worst_stack,
        2048i64 - (static_ram + worst_stack) as i64
    );
    println!(
        "  measured (painted RAM) in the PIL image: {} B deepest",
        mcu.stack_bytes
    );
    if static_ram + worst_stack > 2048 {
        bail!("the production image's static RAM plus its worst-case stack exceed 2 KB");
    }
    let profile = profile_tick(elf_dir, &periods, k_max)?;
    println!();
    println!("inside that costliest Device::tick (period {k_max}), stop by stop: the function");
    println!("entered and the cycles since the previous stop (helpers' typical cost in brackets):");
    let cost: BTreeMap<&str, u16> = helper_costs.iter().map(|(n, c)| (*n, *c)).collect();
    let mut line = String::from("  ");
    for (name, cycles) in &profile {
        let unit = helper_unit(name, &cost)
            .map(|c| format!(" [{c}]"))
            .unwrap_or_default();
        let item = format!("+{cycles} {name}{unit}; ");
        if line.len() + item.len() > 100 {
            println!("{line}");
            line = String::from("  ");
        }
        line.push_str(&item);
    }
    println!("{line}");
    println!();
    if worst > ISR_TARGET_CYCLES || isr_max > ISR_TARGET_CYCLES {
        println!("cycles: WARNING: the interrupt exceeds the {ISR_TARGET_CYCLES}-cycle target (see the calls above)");
    } else {
        println!("cycles: the interrupt is within the {ISR_TARGET_CYCLES}-cycle target");
    }
    if worst_step > STEP_TARGET_CYCLES {
        println!("cycles: NOTE: a control step exceeds the {STEP_TARGET_CYCLES}-cycle aim");
    }
    if worst >= PERIOD_CYCLES || isr_max >= PERIOD_CYCLES {
        bail!("the interrupt does not fit its {PERIOD_CYCLES}-cycle period");
    }
    Ok(())
}

fn helper_unit(name: &str, cost: &BTreeMap<&str, u16>) -> Option<u16> {
    let op = match name {
        "__mspabi_mpyi_hw" => "u16 mul",
        "__mspabi_mpyl_hw" => "u32 mul",
        "__mspabi_mpyll_hw" => "u64 mul",
        "__mspabi_divu" => "u16 div",
        "__mspabi_remu" => "u16 rem",
        "__mspabi_divi" => "i16 div",
        "__mspabi_remi" => "i16 rem",
        "__mspabi_divul" => "u32 div",
        "__mspabi_remul" => "u32 rem",
        "__mspabi_divli" => "i32 div",
        "__mspabi_remli" => "i32 rem",
        "__mspabi_divull" => "u64 div",
        "__mspabi_remull" => "u64 rem",
        "__mspabi_divlli" => "i64 div",
        "__mspabi_remlli" => "i64 rem",
        "__mspabi_slll" => "u32 shl",
        "__mspabi_srll" => "u32 shr",
        "__mspabi_sral" => "i32 sar",
        _ => return None,
    };
    cost.get(op).copied()
}

/// .data + .bss + .noinit of an image.
fn static_ram(elf: &Path) -> Result<u32> {
    let out = Command::new("llvm-size-22").arg("-A").arg(elf).output()?;
    let mut ram = 0;
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() >= 2 && matches!(f[0], ".data" | ".bss" | ".noinit") {
            ram += f[1].parse::<u32>().unwrap_or(0);
        }
    }
    Ok(ram)
}
