//! Drives mspdebug's simulated MSP430 with a command script and parses what
//! it prints: memory dumps (`md`) and tracer cycle counts (`simio info`).

use anyhow::{bail, Context, Result};
use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

/// Symbol addresses of an ELF, from `llvm-nm-22`.
pub struct Symbols(HashMap<String, u16>);

impl Symbols {
    pub fn load(elf: &Path) -> Result<Self> {
        let out = Command::new("llvm-nm-22")
            .arg(elf)
            .output()
            .context("llvm-nm-22 not found (cargo xtask setup)")?;
        if !out.status.success() {
            bail!("llvm-nm-22 {} failed", elf.display());
        }
        let mut map = HashMap::new();
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() == 3 {
                if let Ok(addr) = u32::from_str_radix(f[0], 16) {
                    map.insert(f[2].to_string(), addr as u16);
                }
            }
        }
        Ok(Symbols(map))
    }

    pub fn names(&self) -> Vec<String> {
        let mut v: Vec<String> = self.0.keys().cloned().collect();
        v.sort();
        v
    }

    pub fn addr(&self, name: &str) -> Result<u16> {
        self.0
            .get(name)
            .copied()
            .with_context(|| format!("symbol `{name}` not in the image"))
    }
}

/// Index of a memory read in [`Output::reads`].
#[derive(Clone, Copy)]
pub struct ReadId(usize);
/// Index of a tracer reading in [`Output::mclk`].
#[derive(Clone, Copy)]
pub struct TraceId(usize);

/// A command script for one mspdebug session.
pub struct Script {
    lines: Vec<String>,
    read_lens: Vec<usize>,
    traces: usize,
}

impl Script {
    /// Loads `elf` with the tracer (`tr`) and the hardware multiplier.
    pub fn new(elf: &Path) -> Self {
        let mut s = Script {
            lines: Vec::new(),
            read_lens: Vec::new(),
            traces: 0,
        };
        s.cmd(format!("prog {}", elf.display()));
        s.cmd("simio add tracer tr");
        s.cmd("simio add hwmult hw");
        s
    }

    pub fn cmd(&mut self, line: impl Into<String>) {
        self.lines.push(line.into());
    }

    pub fn write(&mut self, addr: u16, bytes: &[u8]) {
        for (i, chunk) in bytes.chunks(32).enumerate() {
            let mut line = format!("mw 0x{:04x}", addr as usize + 32 * i);
            for b in chunk {
                line.push_str(&format!(" 0x{b:02x}"));
            }
            self.cmd(line);
        }
    }

    pub fn read(&mut self, addr: u16, len: usize) -> ReadId {
        self.cmd(format!("md 0x{addr:04x} {len}"));
        self.read_lens.push(len);
        ReadId(self.read_lens.len() - 1)
    }

    pub fn trace_clear(&mut self) {
        self.cmd("simio config tr clear");
    }

    pub fn trace(&mut self) -> TraceId {
        self.cmd("simio info tr");
        self.traces += 1;
        TraceId(self.traces - 1)
    }

    /// Runs mspdebug and parses the reads and tracer readings.
    pub fn execute(&self, timeout: Duration) -> Result<Output> {
        let text = self.execute_text(timeout)?;
        Output::parse(&text, &self.read_lens, self.traces)
    }

    /// Runs mspdebug; returns what it printed. Fails if it does not finish
    /// within `timeout` (a run that never reaches its breakpoint: a hang or
    /// a panic loop).
    pub fn execute_text(&self, timeout: Duration) -> Result<String> {
        let path = script_path();
        std::fs::write(&path, self.lines.join("\n") + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
        let mut child = Command::new("mspdebug")
            .args(["-q", "-n", "sim"])
            .arg(format!("read {}", path.display()))
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .context("mspdebug not found (cargo xtask setup)")?;
        let mut stdout = child.stdout.take().context("mspdebug stdout")?;
        let reader = std::thread::spawn(move || {
            let mut s = String::new();
            stdout.read_to_string(&mut s).map(|_| s)
        });
        let start = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait()? {
                break status;
            }
            if start.elapsed() > timeout {
                child.kill().ok();
                child.wait().ok();
                bail!(
                    "mspdebug did not finish within {timeout:?}: the image hung or panicked \
                     (script {})",
                    path.display()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        };
        let text = reader
            .join()
            .map_err(|_| anyhow::anyhow!("reader thread"))??;
        if !status.success() {
            let mut err = String::new();
            if let Some(mut e) = child.stderr.take() {
                e.read_to_string(&mut err).ok();
            }
            bail!("mspdebug failed with {status}: {err}");
        }
        if std::env::var_os("FW_SIM_KEEP").is_some() {
            let log = path.with_extension("log");
            std::fs::write(&log, &text).ok();
            eprintln!("fw-sim: kept {} and {}", path.display(), log.display());
        } else {
            std::fs::remove_file(&path).ok();
        }
        Ok(text)
    }
}

fn script_path() -> PathBuf {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    std::env::temp_dir().join(format!("fw-sim-{}-{n}.mspdebug", std::process::id()))
}

/// What a script printed, in command order.
pub struct Output {
    reads: Vec<Vec<u8>>,
    mclk: Vec<u64>,
}

impl Output {
    fn parse(text: &str, read_lens: &[usize], traces: usize) -> Result<Self> {
        let mut bytes = Vec::new();
        let mut mclk = Vec::new();
        for line in text.lines() {
            if let Some(v) = line.strip_prefix("MCLK:") {
                mclk.push(v.trim().parse::<u64>().context("tracer MCLK")?);
                continue;
            }
            // md lines: "    002d2: 01 00 07 ... |................|"
            let t = line.trim_start();
            let Some((addr, rest)) = t.split_once(": ") else {
                continue;
            };
            if addr.len() != 5 || !addr.bytes().all(|b| b.is_ascii_hexdigit()) {
                continue;
            }
            let Some(hex) = rest
                .split('|')
                .next()
                .filter(|_| rest.trim_end().ends_with('|'))
            else {
                continue;
            };
            for h in hex.split_whitespace() {
                bytes.push(u8::from_str_radix(h, 16).context("md byte")?);
            }
        }
        let want: usize = read_lens.iter().sum();
        if bytes.len() != want {
            bail!(
                "mspdebug printed {} memory bytes, the script read {want}",
                bytes.len()
            );
        }
        if mclk.len() != traces {
            bail!(
                "mspdebug printed {} tracer readings, the script asked for {traces}",
                mclk.len()
            );
        }
        let mut reads = Vec::new();
        let mut at = 0;
        for &len in read_lens {
            reads.push(bytes[at..at + len].to_vec());
            at += len;
        }
        Ok(Output { reads, mclk })
    }

    pub fn bytes(&self, id: ReadId) -> &[u8] {
        &self.reads[id.0]
    }

    pub fn words(&self, id: ReadId) -> Vec<u16> {
        self.reads[id.0]
            .chunks_exact(2)
            .map(|c| u16::from_le_bytes([c[0], c[1]]))
            .collect()
    }

    pub fn mclk(&self, id: TraceId) -> u64 {
        self.mclk[id.0]
    }
}

/// `Type::method` from a v0-mangled Rust symbol (the last two identifiers);
/// other names unchanged.
pub fn demangle_short(sym: &str) -> String {
    if !sym.starts_with("_R") {
        return sym.to_string();
    }
    let b = sym.as_bytes();
    let mut idents: Vec<String> = Vec::new();
    let mut i = 2;
    while i < b.len() {
        // Back-references (`B<base-62>_`) and crate hashes (`Cs<hash>_`)
        // are not identifiers.
        if b[i] == b'B' || (b[i] == b's' && b[i - 1] == b'C') {
            let mut j = i + 1;
            while j < b.len() && b[j].is_ascii_alphanumeric() {
                j += 1;
            }
            if j < b.len() && b[j] == b'_' {
                i = j + 1;
                continue;
            }
        }
        if b[i].is_ascii_digit() && !b[i - 1].is_ascii_digit() {
            let start = i;
            while i < b.len() && b[i].is_ascii_digit() {
                i += 1;
            }
            let n: usize = sym[start..i].parse().unwrap_or(0);
            let from = if i < b.len() && b[i] == b'_' {
                i + 1
            } else {
                i
            };
            if n > 0 && from + n <= b.len() {
                idents.push(sym[from..from + n].to_string());
                i = from + n;
                continue;
            }
        }
        i += 1;
    }
    match idents.len() {
        0 => sym.to_string(),
        1 => idents[0].clone(),
        n => format!("{}::{}", idents[n - 2], idents[n - 1]),
    }
}
