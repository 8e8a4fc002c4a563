//! `__mspabi_*` helpers on the simulated CPU against host arithmetic: the
//! `mspabi-test` image applies 21 operations to each vector (16-, 32- and
//! 64-bit multiply, divide, remainder, shifts).

use anyhow::{bail, Result};
use std::path::Path;
use std::time::Duration;

use crate::sim::{Script, Symbols};

/// Must match `src/bin/mspabi-test.rs`.
const BATCH: usize = 4;
const OPS: usize = 21;

const OP_NAMES: [&str; OPS] = [
    "u16 mul", "u32 mul", "u16 div", "u16 rem", "i16 div", "i16 rem", "u32 div", "u32 rem",
    "i32 div", "i32 rem", "u32 shl", "u32 shr", "i32 sar", "u16 shl", "u16 shr", "i16 sar",
    "u64 mul", "u64 div", "u64 rem", "i64 div", "i64 rem",
];

/// The host's value of each operation, written the same way as the image.
pub fn expected(a64: u64, b64: u64) -> [u64; OPS] {
    let (a, b) = (a64 as u32, b64 as u32);
    let (a16, b16) = (a as u16, b as u16);
    let r32 = [
        a16.wrapping_mul(b16) as u32,
        a.wrapping_mul(b),
        a16.checked_div(b16).unwrap_or(0) as u32,
        a16.checked_rem(b16).unwrap_or(0) as u32,
        (a16 as i16).checked_div(b16 as i16).unwrap_or(0) as u16 as u32,
        (a16 as i16).checked_rem(b16 as i16).unwrap_or(0) as u16 as u32,
        a.checked_div(b).unwrap_or(0),
        a.checked_rem(b).unwrap_or(0),
        (a as i32).checked_div(b as i32).unwrap_or(0) as u32,
        (a as i32).checked_rem(b as i32).unwrap_or(0) as u32,
        a.wrapping_shl(b),
        a.wrapping_shr(b),
        (a as i32).wrapping_shr(b) as u32,
        a16.wrapping_shl(b) as u32,
        a16.wrapping_shr(b) as u32,
        (a16 as i16).wrapping_shr(b) as u16 as u32,
    ];
    let mut r = [0u64; OPS];
    for (dst, src) in r.iter_mut().zip(r32) {
        *dst = src as u64;
    }
    r[16] = a64.wrapping_mul(b64);
    r[17] = a64.checked_div(b64).unwrap_or(0);
    r[18] = a64.checked_rem(b64).unwrap_or(0);
    r[19] = (a64 as i64).checked_div(b64 as i64).unwrap_or(0) as u64;
    r[20] = (a64 as i64).checked_rem(b64 as i64).unwrap_or(0) as u64;
    r
}

/// Edge cases (signs, extremes, word boundaries, shift counts) crossed with
/// each other, then pseudo-random vectors from a fixed seed.
pub fn vectors() -> Vec<(u64, u64)> {
    let edges: [u64; 16] = [
        0,
        1,
        2,
        3,
        7,
        0x7FFF,
        0x8000,
        0xFFFF,
        0x1_0000,
        0x7FFF_FFFF,
        0x8000_0000,
        0xFFFF_FFFF,
        0x1_0000_0001,
        i64::MAX as u64,
        i64::MIN as u64,
        u64::MAX,
    ];
    let mut v = Vec::new();
    for &a in &edges {
        for &b in &edges {
            v.push((a, b));
        }
    }
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut next = || {
        // xorshift64*
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    };
    for i in 0..256 {
        let (a, b) = (next(), next());
        // Mix magnitudes so that short divisors and small shift counts occur.
        let b = match i % 4 {
            0 => b,
            1 => b >> 40,
            2 => (b >> 16) as i16 as i64 as u64,
            _ => b & 0x3F,
        };
        v.push((a >> (i % 7 * 8), b));
    }
    v
}

/// Runs the vectors; returns the most cycles each operation took.
pub fn run(elf_dir: &Path) -> Result<Vec<(&'static str, u16)>> {
    let elf = elf_dir.join("mspabi-test");
    let sym = Symbols::load(&elf)?;
    let mailbox = sym.addr("MSPABI_MAILBOX")?;
    let inputs_at = mailbox + 2;
    let results_at = inputs_at + (BATCH * 16) as u16;
    let all = vectors();
    let mut script = Script::new(&elf);
    script.cmd("simio add timer ta");
    script.cmd("setbreak harness_ready");
    script.cmd("run");
    let mut reads = Vec::new();
    for batch in all.chunks(BATCH) {
        let mut bytes = (batch.len() as u16).to_le_bytes().to_vec();
        for &(a, b) in batch {
            bytes.extend_from_slice(&a.to_le_bytes());
            bytes.extend_from_slice(&b.to_le_bytes());
        }
        script.write(mailbox, &bytes);
        script.cmd("run");
        reads.push(script.read(results_at, batch.len() * OPS * 8));
    }
    let _ = inputs_at;
    let cycles_id = script.read(sym.addr("MSPABI_CYCLES")?, (OPS + 1) * 2);
    let out = script.execute(Duration::from_secs(120))?;
    let mut failures = Vec::new();
    for (batch, id) in all.chunks(BATCH).zip(&reads) {
        let got = out.bytes(*id);
        for (k, &(a, b)) in batch.iter().enumerate() {
            let want = expected(a, b);
            for (op, &w) in want.iter().enumerate() {
                let at = (k * OPS + op) * 8;
                let g = u64::from_le_bytes(got[at..at + 8].try_into()?);
                if g != w {
                    failures.push(format!(
                        "{}: a = {a:#x}, b = {b:#x}: MSP430 {g:#x}, host {w:#x}",
                        OP_NAMES[op]
                    ));
                }
            }
        }
    }
    println!(
        "mspabi helpers: {} vectors x {OPS} operations on the simulated MSP430: {} passed, {} failed",
        all.len(),
        all.len() * OPS - failures.len(),
        failures.len()
    );
    if !failures.is_empty() {
        for f in failures.iter().take(20) {
            println!("  {f}");
        }
        bail!("{} helper results differ from the host", failures.len());
    }
    let c = out.words(cycles_id);
    let timer = c[OPS];
    Ok(OP_NAMES
        .iter()
        .zip(&c)
        .map(|(n, &x)| (*n, x.saturating_sub(timer)))
        .collect())
}
