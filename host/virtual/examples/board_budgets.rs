//! The image's budgets measured by the emulator on a whole scripted
//! campaign (homing; every controller preset; fast and slow travel both
//! ways; the glass opening during a fast move; a clamp request during a
//! fast move (the clamp-speed check) and clamp and release at rest; host
//! pings, bursts of frames and telemetry-rate changes): the worst cycles of
//! each interrupt (entry to the end of `reti`, nested interrupts included),
//! the longest interrupt-disabled window, UART overruns and framing errors,
//! the stack high-water mark and the RAM in use. Exits 1 if a budget is
//! exceeded: tick <= 2,560 cycles (20 % below the 3,200-cycle, 10 %
//! budget of the period), interrupts masked <= one UART byte, no UART
//! overrun or framing error, no reset, a tick every period, static RAM +
//! deepest stack <= 1,536 B of the 2,048. `cargo xtask firmware budgets`,
//! `firmware cycles` and `firmware ci` (so CI) run it.
//!
//! `cargo run -p sledge-virtual --example board_budgets [ELF] [--profile]`
//! (`--profile`: also where the worst tick's cycles went, per function, and
//! its instructions as `pc cycles` lines in `target/tick-profile.txt` for
//! `llvm-addr2line -i`).

use msp430_emu::f149::vector;
use sledge_core::presets;
use sledge_protocol::{
    decode, encode, Command, DeviceMessage, EventKind, HostMessage, ModeRequest, NackReason,
    SimCommand, MAX_FRAME_LEN,
};
use sledge_virtual::board::{default_image, BoardSim};
use sledge_virtual::SimConfig;

/// The 250 Hz interrupt's budget: 20 % below 3,200 cycles (10 % of the
/// 32,000-cycle period), the margin for what is still to come.
const TICK_BUDGET_CYCLES: u64 = 3_200 * 8 / 10;
/// One 10-bit UART frame at 115200 baud, 8 MHz MCLK: interrupts masked for
/// longer can lose a received byte (RXBUF holds one, the shifter the next).
const GIE_OFF_BUDGET_CYCLES: u64 = 694;
/// The F149's RAM, and the budget for static RAM + stack: a quarter kept
/// free.
const RAM_BYTES: u64 = 2_048;
const RAM_BUDGET_BYTES: u64 = 1_536;
const RAM_START: u16 = 0x0200;
const RAM_END: u16 = 0x0A00;

/// (period, message) of the script; pings every 100 ms come on top.
fn script() -> Vec<(u32, HostMessage)> {
    let c = HostMessage::Command;
    // Homing takes ~4.3 s with its load probe (ends near period 1,060):
    // the campaign starts after it (`HOMING_PERIODS` on every period
    // below). Fast moves take ~0.73 s (~185 periods), slow ~4.2 s
    // (~1,060), a fast one the glass slows ~2.6 s.
    let mut s = vec![
        (900, c(Command::SelectController(presets::PI_ANTI_WINDUP))),
        (901, c(Command::SetMode(ModeRequest::Fast))),
        (902, c(Command::MoveTo { slot: 6 })),
        (1_250, c(Command::MoveTo { slot: 1 })),
        (1_600, c(Command::SelectController(presets::STATE_FEEDBACK))),
        (1_601, c(Command::MoveTo { slot: 6 })),
        (2_000, c(Command::MoveTo { slot: 1 })),
        (
            2_400,
            c(Command::SelectController(presets::ZIEGLER_NICHOLS_PID)),
        ),
        (2_401, c(Command::SetMode(ModeRequest::Slow))),
        (2_402, c(Command::MoveTo { slot: 6 })),
        (3_600, c(Command::SelectController(presets::PI_ANTI_WINDUP))),
        (3_601, c(Command::SetMode(ModeRequest::Fast))),
        (3_602, c(Command::MoveTo { slot: 1 })),
        // The clamp-speed check: clamps asked for at speed (refused).
        (CLAMP_AT_SPEED, c(Command::Clamp)),
        (4_000, c(Command::MoveTo { slot: 6 })),
        (4_050, HostMessage::Sim(SimCommand::SetGlass { open: true })),
        (
            4_700,
            HostMessage::Sim(SimCommand::SetGlass { open: false }),
        ),
        (4_701, c(Command::Clamp)),
        (4_800, c(Command::Release)),
        (4_801, c(Command::SetTelemetryRate { rate_hz: 125 })),
        (4_900, c(Command::SetTelemetryRate { rate_hz: 250 })),
        (4_901, c(Command::GetInfo)),
        // Slow travel the other way (6 -> 1).
        (
            4_950,
            c(Command::SelectController(presets::ZIEGLER_NICHOLS_PID)),
        ),
        (4_951, c(Command::SetMode(ModeRequest::Slow))),
        (4_952, c(Command::MoveTo { slot: 1 })),
    ];
    // Bursts: ten frames back to back, during a move and at rest.
    for at in [1_000, 4_850] {
        for k in 0..10 {
            s.push((at, c(Command::Ping { nonce: 7_000 + k })));
        }
    }
    for (p, _) in &mut s {
        *p += HOMING_PERIODS;
    }
    s.sort_by_key(|(p, _)| *p);
    s
}

/// Where the script's periods start: homing (with the load probe) is over.
const HOMING_PERIODS: u32 = 300;

const PERIODS: u32 = 6_100 + HOMING_PERIODS;
/// The period of the clamp request during a fast move.
const CLAMP_AT_SPEED: u32 = 3_640;

/// What the image reported doing, from its own frames: the campaign has to
/// have happened for its figures to mean "a whole campaign".
#[derive(Default)]
struct Coverage {
    moves_finished: u32,
    clamp_refused: u32,
    clamp_engaged: u32,
    glass_opened: u32,
}

impl Coverage {
    /// `clamp_seq`: the seq of the clamp request sent at speed, whose
    /// `Nack(Moving)` is a refusal too.
    fn note(&mut self, m: &DeviceMessage, clamp_seq: Option<u16>) {
        if let DeviceMessage::Nack(n) = m {
            if Some(n.seq) == clamp_seq && n.reason == NackReason::Moving {
                self.clamp_refused += 1;
            }
        }
        if let DeviceMessage::Event(e) = m {
            match e.kind {
                EventKind::MoveFinished { .. } => self.moves_finished += 1,
                EventKind::ClampRefused { .. } => self.clamp_refused += 1,
                EventKind::ClampEngaged { .. } => self.clamp_engaged += 1,
                EventKind::GlassOpened => self.glass_opened += 1,
                _ => {}
            }
        }
    }
}

/// Moves in the script: PI fast 1->6->1, SF fast 1->6->1, ZN slow 1->6,
/// PI fast 6->1 (clamps asked for at speed) and 1->6 (the glass opens,
/// the move ends slow), ZN slow 6->1.
const SCRIPT_MOVES: u32 = 8;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let profile = args.iter().any(|a| a == "--profile");
    let elf = args
        .iter()
        .find(|a| !a.starts_with("--"))
        .map(Into::into)
        .unwrap_or_else(default_image);
    let mut b = match BoardSim::new(SimConfig::default(), &elf) {
        Ok(b) => b,
        Err(e) => {
            eprintln!("budgets: {e}");
            std::process::exit(2);
        }
    };
    if profile {
        b.cpu_mut().profile_isr(vector::TIMERA0);
        b.cpu_mut().trace_calls();
    }
    let script = script();
    let mut seen = Coverage::default();
    let mut clamp_seq = None;
    let mut wire: Vec<u8> = Vec::new();
    let mut next = 0;
    let mut seq = 0u16;
    for p in 0..PERIODS {
        let mut msgs = Vec::new();
        if p % 25 == 0 {
            msgs.push(HostMessage::Command(Command::Ping { nonce: p }));
        }
        while next < script.len() && script[next].0 == p {
            msgs.push(script[next].1);
            next += 1;
        }
        for m in msgs {
            if p == CLAMP_AT_SPEED + HOMING_PERIODS && m == HostMessage::Command(Command::Clamp) {
                clamp_seq = Some(seq);
            }
            let mut buf = [0u8; MAX_FRAME_LEN];
            let n = encode(seq, &m, &mut buf).expect("host frame");
            seq = seq.wrapping_add(1);
            b.receive(&buf[..n]);
        }
        if let Err(e) = b.step_period() {
            eprintln!("budgets: {e}");
            std::process::exit(2);
        }
        wire.extend(b.take_output());
        while let Some(end) = wire.iter().position(|&x| x == 0) {
            let frame: Vec<u8> = wire.drain(..=end).collect();
            if let Ok(f) = decode::<DeviceMessage>(&frame) {
                if std::env::var_os("BUDGETS_EVENTS").is_some()
                    && !matches!(f.message, DeviceMessage::Telemetry(_))
                {
                    eprintln!("period {p}: {:?}", f.message);
                }
                seen.note(&f.message, clamp_seq);
            }
        }
    }
    let r = b.report();
    let image = b.image();
    let isr = |v: u8| r.cpu.isr[usize::from(v)];
    println!(
        "emulated board, {:.1} s scripted campaign (homing, PI/SF/ZN, fast and slow both ways, glass during fast, clamps at speed and at rest, bursts):",
        f64::from(PERIODS) * 4e-3
    );
    for (name, v) in [
        ("TIMERA0 (250 Hz tick)", vector::TIMERA0),
        ("TIMERA1 (encoder)", vector::TIMERA1),
        ("USART0RX", vector::USART0RX),
        ("USART0TX", vector::USART0TX),
        ("NMI", vector::NMI),
    ] {
        let s = isr(v);
        println!(
            "  {name:24} {:>6} times, worst {:>5} cycles entry to reti ({} without nested interrupts)",
            s.count, s.max_cycles, s.max_own_cycles
        );
    }
    let gie_fn = image.function_at(r.cpu.gie_off_max_pc).unwrap_or("?");
    println!(
        "  longest interrupt-disabled window: {} cycles, from 0x{:04x} ({gie_fn})",
        r.cpu.gie_off_max, r.cpu.gie_off_max_pc
    );
    println!(
        "  UART: {} overruns, {} framing errors; ADC12 trigger overflows {}; resets {}",
        r.uart_overruns, r.uart_framing_errors, r.adc_trigger_overflows, r.resets
    );
    let static_ram = image
        .symbol("_enoinit")
        .map_or(0, |e| u64::from(e.saturating_sub(RAM_START)));
    let stack = u64::from(RAM_END.saturating_sub(r.cpu.sp_min));
    println!(
        "  RAM: {static_ram} B static + {stack} B stack (deepest SP 0x{:04x} at 0x{:04x}, {}) = {} B of {RAM_BYTES}",
        r.cpu.sp_min,
        r.cpu.sp_min_pc,
        image.function_at(r.cpu.sp_min_pc).unwrap_or("?"),
        static_ram + stack
    );
    if let Some(p) = b.cpu().isr_profile().filter(|_| profile) {
        print_profile(image, p);
    }
    if let Some(calls) = b.cpu().deepest_calls().filter(|_| profile) {
        print_calls(image, r.cpu.sp_min, calls);
    }
    let mut failed = Vec::new();
    // The tick's own cycles: the encoder and UART interrupts it lets in
    // are their own (listed above).
    let tick = isr(vector::TIMERA0).max_own_cycles;
    let mut check = |ok: bool, what: String| {
        println!("  {} {what}", if ok { "ok  " } else { "FAIL" });
        if !ok {
            failed.push(what);
        }
    };
    check(
        tick <= TICK_BUDGET_CYCLES,
        format!("tick interrupt {tick} <= {TICK_BUDGET_CYCLES} cycles (20 % below 3,200)"),
    );
    check(
        r.cpu.gie_off_max <= GIE_OFF_BUDGET_CYCLES,
        format!(
            "interrupts masked at most {} <= {GIE_OFF_BUDGET_CYCLES} cycles (one UART byte)",
            r.cpu.gie_off_max
        ),
    );
    check(
        r.uart_overruns == 0 && r.uart_framing_errors == 0,
        format!(
            "UART overruns {} and framing errors {} are 0",
            r.uart_overruns, r.uart_framing_errors
        ),
    );
    check(r.resets == 0, format!("no reset ({})", r.resets));
    check(
        isr(vector::TIMERA0).count >= u64::from(PERIODS) - 60,
        format!(
            "the tick ran every period ({} of {PERIODS}, less the boot)",
            isr(vector::TIMERA0).count
        ),
    );
    check(
        static_ram > 0 && static_ram + stack <= RAM_BUDGET_BYTES,
        format!(
            "static RAM + stack {} <= {RAM_BUDGET_BYTES} B of {RAM_BYTES}",
            static_ram + stack
        ),
    );
    check(
        seen.moves_finished >= SCRIPT_MOVES
            && seen.clamp_refused >= 1
            && seen.clamp_engaged >= 1
            && seen.glass_opened >= 1,
        format!(
            "the campaign ran (image's events): {} of {SCRIPT_MOVES} moves finished, clamps refused at speed {}, engaged at rest {}, glass opened {}",
            seen.moves_finished, seen.clamp_refused, seen.clamp_engaged, seen.glass_opened
        ),
    );
    if !failed.is_empty() {
        eprintln!("budgets exceeded: {}", failed.join("; "));
        std::process::exit(1);
    }
}

/// Cycles of the worst tick per function (inlined code counts for the
/// function it was inlined into), most first; the raw instructions go to
/// `target/tick-profile.txt`.
fn print_profile(image: &msp430_emu::Image, p: &msp430_emu::cpu::IsrProfile) {
    let mut per_fn: Vec<(String, u64, u64)> = Vec::new();
    for &(pc, c) in &p.worst {
        let name = image.function_at(pc).unwrap_or("?").to_string();
        match per_fn.iter_mut().find(|(n, _, _)| *n == name) {
            Some(e) => {
                e.1 += u64::from(c);
                e.2 += 1;
            }
            None => per_fn.push((name, u64::from(c), 1)),
        }
    }
    per_fn.sort_by_key(|e| std::cmp::Reverse(e.1));
    println!(
        "  worst tick: {} cycles in {} instructions (+6 entry), by function:",
        p.worst_cycles,
        p.worst.len()
    );
    for (name, cycles, n) in &per_fn {
        println!("    {cycles:>6} cycles {n:>5} instructions  {name}");
    }
    let text: String = p
        .worst
        .iter()
        .map(|(pc, c)| format!("0x{pc:04x} {c}\n"))
        .collect();
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/tick-profile.txt");
    match std::fs::write(&path, text) {
        Ok(()) => println!("  instructions: {}", path.display()),
        Err(e) => eprintln!("budgets: {}: {e}", path.display()),
    }
}

/// The calls and interrupts open at the deepest SP, with the stack each
/// had used when it was entered.
fn print_calls(image: &msp430_emu::Image, sp: u16, calls: &[(u16, u16)]) {
    println!(
        "  deepest stack {} B (SP 0x{sp:04x}); open there, outermost first:",
        RAM_END - sp
    );
    for &(entry, at) in calls {
        let name = image.function_at(entry).unwrap_or("?");
        println!(
            "    {:>4} B  0x{entry:04x} {name}",
            RAM_END.saturating_sub(at)
        );
    }
}
