//! Differential test: the images `cargo xtask firmware` builds run on this
//! emulator (with mspdebug's cycle rules, [`Timing::Mspdebug`]) and on
//! mspdebug 0.22's simulator, and after the same number of steps both have
//! the same registers, the same RAM and multiplier registers, and the same
//! MCLK cycle count.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use msp430_emu::flat::FlatBus;
use msp430_emu::{Bus, Cpu, Image, Timing};

/// What mspdebug reported at one checkpoint.
#[derive(Debug, Default)]
struct Snapshot {
    regs: [u16; 16],
    mem: Vec<u8>,
    mclk: u64,
}

/// Memory compared at each checkpoint: the multiplier's registers and the
/// RAM, as (address, bytes `md` reads, bytes compared). mspdebug's `md`
/// does not decode SUMEXT (0x013E reads 0xFFFF), and reads the last word
/// of a read that ends inside the peripheral space from plain memory, so
/// the multiplier is read 16 bytes wide and compared up to RESHI.
const RANGES: [(u16, u16, u16); 2] = [(0x0130, 16, 14), (0x0200, 0x0800, 0x0800)];

fn parse_regs(block: &str) -> Option<[u16; 16]> {
    let mut regs = [0u16; 16];
    let mut seen = 0;
    for part in block.split('(').skip(1) {
        let (name, rest) = part.split_once(':')?;
        let val = rest
            .trim()
            .trim_end_matches(|c| c != ')' && !char::is_alphanumeric(c));
        let val = val.split(')').next()?.trim();
        let v = u32::from_str_radix(val, 16).ok()? as u16;
        let idx = match name.trim() {
            "PC" => 0,
            "SP" => 1,
            "SR" => 2,
            n => n.strip_prefix('R')?.parse::<usize>().ok()?,
        };
        regs[idx] = v;
        seen += 1;
    }
    (seen == 16).then_some(regs)
}

/// Runs mspdebug: pokes `pokes`, then steps `steps[i]` instructions and
/// reads registers, memory and the tracer at each checkpoint.
fn mspdebug_run(elf: &Path, pokes: &[(u16, Vec<u8>)], steps: &[u32]) -> Vec<Snapshot> {
    let mut script = vec![
        format!("prog {}", elf.display()),
        "simio add tracer tr".into(),
        "simio add hwmult hw".into(),
    ];
    for (addr, bytes) in pokes {
        for (i, chunk) in bytes.chunks(32).enumerate() {
            let mut line = format!("mw 0x{:04x}", *addr as usize + 32 * i);
            for b in chunk {
                line.push_str(&format!(" 0x{b:02x}"));
            }
            script.push(line);
        }
    }
    for &n in steps {
        script.push(format!("step {n}"));
        script.push("regs".into());
        for (a, n, _) in RANGES {
            script.push(format!("md 0x{a:04x} {n}"));
        }
        script.push("simio info tr".into());
    }
    let path = std::env::temp_dir().join(format!(
        "msp430-emu-diff-{}-{}.mspd",
        std::process::id(),
        elf.file_name().unwrap().to_string_lossy()
    ));
    std::fs::write(&path, script.join("\n") + "\n").unwrap();
    let out = Command::new("mspdebug")
        .args(["-q", "-n", "sim"])
        .arg(format!("read {}", path.display()))
        .output()
        .expect("mspdebug runs");
    std::fs::remove_file(&path).ok();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "mspdebug failed: {text}");
    // Split the transcript at the command echoes.
    let mut snaps = Vec::new();
    let mut cur = Snapshot::default();
    let mut section = String::new();
    let mut body = String::new();
    let flush = |section: &str, body: &str, cur: &mut Snapshot, snaps: &mut Vec<Snapshot>| {
        if section == "regs" {
            let block: String = body
                .lines()
                .filter(|l| l.trim_start().starts_with('('))
                .collect::<Vec<_>>()
                .join(" ");
            cur.regs = parse_regs(&block).unwrap_or_else(|| panic!("regs: {body}"));
        } else if section.starts_with("md ") {
            let keep = RANGES
                .iter()
                .find(|r| section == format!("md 0x{:04x} {}", r.0, r.1))
                .map(|r| r.2 as usize)
                .expect("an md of RANGES");
            let start = cur.mem.len();
            for line in body.lines() {
                let t = line.trim_start();
                let Some((addr, rest)) = t.split_once(": ") else {
                    continue;
                };
                if u32::from_str_radix(addr, 16).is_err() {
                    continue;
                }
                let hex = rest.split('|').next().unwrap();
                for h in hex.split_whitespace() {
                    cur.mem.push(u8::from_str_radix(h, 16).unwrap());
                }
            }
            cur.mem.truncate(start + keep);
        } else if section == "simio info tr" {
            let mclk = body
                .lines()
                .find_map(|l| l.strip_prefix("MCLK:"))
                .expect("tracer MCLK");
            cur.mclk = mclk.trim().parse().unwrap();
            snaps.push(std::mem::take(cur));
        }
    };
    for line in text.lines() {
        if let Some(cmd) = line.strip_prefix("=> ") {
            flush(&section, &body, &mut cur, &mut snaps);
            section = cmd.trim().to_string();
            body.clear();
        } else {
            body.push_str(line);
            body.push('\n');
        }
    }
    flush(&section, &body, &mut cur, &mut snaps);
    assert_eq!(snaps.len(), steps.len(), "mspdebug transcript: {text}");
    for s in &snaps {
        assert_eq!(
            s.mem.len(),
            RANGES.iter().map(|r| r.2 as usize).sum::<usize>()
        );
    }
    snaps
}

fn emu_snapshot(cpu: &Cpu, bus: &mut FlatBus) -> Snapshot {
    let mem = RANGES
        .iter()
        .flat_map(|&(a, _, n)| a..a + n)
        .map(|a| bus.read8(a, cpu.cycles).unwrap())
        .collect();
    Snapshot {
        regs: cpu.regs,
        mem,
        mclk: cpu.cycles,
    }
}

/// Checkpoints: the first instructions one by one, then growing strides.
fn checkpoints(total: u32) -> Vec<u32> {
    let mut v = vec![1; 40];
    let mut done: u32 = 40;
    let mut stride = 10;
    while done < total {
        let s = stride.min(total - done);
        v.push(s);
        done += s;
        stride = (stride * 2).min(20_000);
    }
    v
}

fn compare(name: &str, pokes: &[(u16, Vec<u8>)], total: u32) {
    let Some(dir) = common::images_dir() else {
        return;
    };
    if !common::have_mspdebug() {
        return;
    }
    let elf = dir.join(name);
    let image = Image::load(&elf).unwrap();
    let steps = checkpoints(total);
    let theirs = mspdebug_run(&elf, pokes, &steps);
    let mut bus = FlatBus::with_image(&image);
    for (addr, bytes) in pokes {
        for (i, b) in bytes.iter().enumerate() {
            bus.mem[usize::from(*addr) + i] = *b;
        }
    }
    let mut cpu = Cpu::new(Timing::Mspdebug);
    cpu.reset(&mut bus).unwrap();
    let mut executed = 0u64;
    for (k, (&n, want)) in steps.iter().zip(&theirs).enumerate() {
        for _ in 0..n {
            cpu.step(&mut bus).unwrap();
        }
        executed += u64::from(n);
        let got = emu_snapshot(&cpu, &mut bus);
        let where_ = format!("{name}, checkpoint {k} after {executed} instructions");
        assert_eq!(got.regs, want.regs, "registers differ: {where_}");
        assert_eq!(got.mclk, want.mclk, "MCLK cycles differ: {where_}");
        let diffs: BTreeMap<usize, (u8, u8)> = got
            .mem
            .iter()
            .zip(&want.mem)
            .enumerate()
            .filter(|(_, (a, b))| a != b)
            .map(|(i, (a, b))| (i, (*a, *b)))
            .take(8)
            .collect();
        assert_eq!(got.mem.len(), want.mem.len(), "md length: {where_}");
        assert!(
            diffs.is_empty(),
            "memory differs (addr: (emulator, mspdebug)): {diffs:x?}: {where_}"
        );
    }
    println!(
        "{name}: {executed} instructions, {} cycles: registers, memory and cycles match mspdebug at {} checkpoints",
        cpu.cycles,
        steps.len()
    );
}

/// The processor-in-the-loop image from reset: it builds the device and
/// times every controller kind before it first waits for the host, which
/// exercises most of the instruction set the compiler emits.
#[test]
fn pil_image_matches_mspdebug() {
    compare("pil", &[], 400_000);
}

/// The helper-test image with a batch of vectors poked into its mailbox:
/// the 16-, 32- and 64-bit multiply, divide and shift helpers.
#[test]
fn mspabi_image_matches_mspdebug() {
    let Some(dir) = common::images_dir() else {
        return;
    };
    let image = Image::load(&dir.join("mspabi-test")).unwrap();
    let mailbox = image.symbol("MSPABI_MAILBOX").expect("mailbox symbol");
    let vectors: [(u64, u64); 4] = [
        (0xFFFF_FFFF_FFFF_FFFF, 3),
        (0x8000_0000_0000_0000, 0xFFFF_FFFF_FFFF_FFFF),
        (0x1234_5678_9ABC_DEF0, 0x0FED_CBA9),
        (0x7FFF, 0x8000),
    ];
    let mut bytes = 4u16.to_le_bytes().to_vec();
    for (a, b) in vectors {
        bytes.extend_from_slice(&a.to_le_bytes());
        bytes.extend_from_slice(&b.to_le_bytes());
    }
    compare("mspabi-test", &[(mailbox, bytes)], 120_000);
}
