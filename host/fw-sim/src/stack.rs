//! Worst-case stack depth by static analysis of the disassembly: each
//! function's frame (pushes + `sub #N, r1`), the call graph from its
//! `call #addr` instructions, the deepest path from an entry point. Every
//! push in a function counts, even on exclusive paths: an upper bound.

use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::path::Path;
use std::process::Command;

pub struct Graph {
    frames: HashMap<String, u32>,
    /// Call targets with the bytes the transfer itself pushes.
    calls: HashMap<String, Vec<(u32, u32)>>,
    tail: Vec<(String, u32)>,
    at: HashMap<u32, String>,
    indirect: Vec<String>,
}

impl Graph {
    pub fn load(elf: &Path) -> Result<Self> {
        let out = Command::new("llvm-objdump-22")
            .arg("-d")
            .arg(elf)
            .output()
            .context("llvm-objdump-22")?;
        let text = String::from_utf8_lossy(&out.stdout);
        let mut g = Graph {
            frames: HashMap::new(),
            calls: HashMap::new(),
            tail: Vec::new(),
            at: HashMap::new(),
            indirect: Vec::new(),
        };
        let mut cur = String::new();
        for line in text.lines() {
            if let Some((addr, rest)) = line.split_once(" <") {
                if let (Ok(a), Some(name)) = (
                    u32::from_str_radix(addr.trim(), 16),
                    rest.strip_suffix(">:"),
                ) {
                    cur = name.to_string();
                    g.at.insert(a, cur.clone());
                    g.frames.insert(cur.clone(), 0);
                    continue;
                }
            }
            if cur.is_empty() {
                continue;
            }
            let ins: Vec<&str> = line.split('\t').collect();
            let (Some(op), arg) = (
                ins.get(1).map(|s| s.trim()),
                ins.get(2).map(|s| s.trim()).unwrap_or(""),
            ) else {
                continue;
            };
            let frame = g.frames.get_mut(&cur).expect("current function");
            match op {
                "push" | "push.w" => *frame += 2,
                "sub" | "sub.w" => {
                    if let Some(n) = arg.strip_prefix('#').and_then(|a| a.strip_suffix(", r1")) {
                        *frame += n.parse::<u32>().unwrap_or(0);
                    }
                }
                "call" => match arg.strip_prefix('#').and_then(|a| a.parse::<u32>().ok()) {
                    Some(t) => g.calls.entry(cur.clone()).or_default().push((t, 2)),
                    None => g.indirect.push(cur.clone()),
                },
                // A branch to another function's start is a tail call: no
                // return address, and (conservatively) the frame still held.
                "br" => {
                    if let Some(t) = arg.strip_prefix('#').and_then(|a| a.parse::<u32>().ok()) {
                        g.tail.push((cur.clone(), t));
                    }
                }
                _ => {}
            }
        }
        // Branches to a function start (not to labels inside the function).
        for (from, t) in std::mem::take(&mut g.tail) {
            if g.at.get(&t).is_some_and(|to| *to != from) {
                g.calls.entry(from).or_default().push((t, 0));
            }
        }
        if g.frames.is_empty() {
            bail!("no functions in {}", elf.display());
        }
        Ok(g)
    }

    pub fn frame(&self, f: &str) -> u32 {
        self.frames.get(f).copied().unwrap_or(0)
    }

    /// Deepest stack below the caller's return address: frames plus 2 bytes
    /// per call, along the deepest path; the path itself for the report.
    pub fn depth(&self, f: &str) -> Result<(u32, Vec<String>)> {
        let mut memo = HashMap::new();
        self.walk(f, &mut Vec::new(), &mut memo)
    }

    fn walk(
        &self,
        f: &str,
        path: &mut Vec<String>,
        memo: &mut HashMap<String, (u32, Vec<String>)>,
    ) -> Result<(u32, Vec<String>)> {
        if let Some(r) = memo.get(f) {
            return Ok(r.clone());
        }
        if self.indirect.iter().any(|i| i == f) {
            bail!("{f} calls through a pointer: the static bound does not hold");
        }
        if path.iter().any(|p| p == f) {
            bail!("recursion through {f}: no static bound");
        }
        path.push(f.to_string());
        let mut best = (0, Vec::new());
        for (t, ret) in self.calls.get(f).into_iter().flatten() {
            // Calls to local labels (inside a helper) cost a return address.
            let (d, p) = match self.at.get(t) {
                Some(g) => self.walk(g, path, memo)?,
                None => (0, vec!["(local label)".to_string()]),
            };
            if d + ret > best.0 {
                best = (d + ret, p);
            }
        }
        path.pop();
        let mut p = vec![f.to_string()];
        p.extend(best.1);
        let r = (self.frame(f) + best.0, p);
        memo.insert(f.to_string(), r.clone());
        Ok(r)
    }
}

/// Worst case for the production image. The deepest main-loop paths
/// (device construction at boot, `receive` → controller selection) run with
/// the tick masked, so the tick ISR nests only on main's own frame; the
/// short ISRs (encoder, UART) and the NMI can nest anywhere, each costing its
/// frame plus PC and SR (4 bytes).
pub fn production_worst(elf: &Path) -> Result<(u32, String)> {
    let g = Graph::load(elf)?;
    let (main, path) = g.depth("main")?;
    let (tick, _) = g.depth("TIMERA0")?;
    let mut small = 0;
    for isr in ["TIMERA1", "USART0RX", "USART0TX"] {
        small = small.max(g.depth(isr)?.0 + 4);
    }
    let nmi = g.depth("NMI")?.0 + 4;
    let locked = main + small + nmi;
    let unlocked = g.frame("main") + tick + 4 + small + nmi;
    let short: Vec<String> = path.iter().map(|p| crate::sim::demangle_short(p)).collect();
    Ok((
        locked.max(unlocked),
        format!(
            "main {main} B (deepest: {}), tick ISR {} B, encoder/UART ISR {small} B, NMI {nmi} B",
            short.join(" > "),
            tick + 4
        ),
    ))
}
