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

/// Host commands as the link frames them, numbered from 0.
#[derive(Default)]
struct Sender {
    seq: u16,
}

impl Sender {
    fn frame(&mut self, m: sledge_protocol::Command) -> Vec<u8> {
        let mut buf = [0u8; sledge_protocol::MAX_FRAME_LEN];
        let msg = sledge_protocol::HostMessage::Command(m);
        let n = sledge_protocol::encode(self.seq, &msg, &mut buf).unwrap();
        self.seq += 1;
        buf[..n].to_vec()
    }
}

/// The image on the paper's ideal plant (no noise, no friction map).
fn ideal_board(elf: &std::path::Path) -> BoardSim {
    let cfg = SimConfig {
        plant: sledge_plant::PlantParams::ideal(),
        ..SimConfig::default()
    };
    BoardSim::new(cfg, elf).unwrap()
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

/// Telemetry (speed µm/s, current mA, position µm) per period from the
/// move's start, and the `MoveFinished` travel time, of one fast move 1 -> 6
/// with the PI preset selected first (what `sledge-bench run` does), the
/// same host frames for both devices: from `Idle` after homing, the select,
/// 25 periods, the move.
struct MoveRun {
    /// (tick since `MoveStarted`, speed, current, position, state).
    samples: Vec<(u32, i32, i16, i32, sledge_protocol::SledgeState)>,
    travel_ms: Option<u32>,
}

fn fast_move(
    step: &mut dyn FnMut(),
    rx: &mut dyn FnMut(&[u8]),
    out: &mut dyn FnMut() -> Vec<u8>,
) -> MoveRun {
    use sledge_protocol::{Command, EventKind, ModeRequest, SledgeState};
    let mut acc: Accumulator = Accumulator::new();
    let mut sender = Sender::default();
    let mut send = |rx: &mut dyn FnMut(&[u8]), m: Command| rx(&sender.frame(m));
    let mut run = MoveRun {
        samples: Vec::new(),
        travel_ms: None,
    };
    let mut start_tick: Option<u32> = None;
    // None: homing; Some(k): the move was sent k periods ago.
    let mut started: Option<u32> = None;
    let mut idle_at = None;
    for p in 0..2_500u32 {
        if p % 25 == 0 {
            send(rx, Command::Ping { nonce: p });
        }
        if idle_at == Some(p) {
            send(
                rx,
                Command::SelectController(sledge_core::presets::PI_ANTI_WINDUP),
            );
        }
        if idle_at.map(|i| i + 25) == Some(p) {
            send(rx, Command::SetMode(ModeRequest::Fast));
            send(rx, Command::MoveTo { slot: 6 });
            started = Some(0);
        }
        step();
        for f in acc.feed::<DeviceMessage>(&out()).flatten() {
            match f.message {
                DeviceMessage::Telemetry(t) => {
                    if idle_at.is_none() && started.is_none() && t.state == SledgeState::Idle {
                        idle_at = Some(p + 1);
                    }
                    if let (Some(s), None) = (start_tick, run.travel_ms) {
                        if t.tick >= s {
                            run.samples.push((
                                t.tick - s,
                                t.speed_um_s,
                                t.current_ma,
                                t.position_um,
                                t.state,
                            ));
                        }
                    }
                }
                DeviceMessage::Event(e) => match e.kind {
                    EventKind::MoveStarted { .. } => start_tick = Some(e.tick),
                    EventKind::MoveFinished { travel_time_ms, .. } => {
                        run.travel_ms = Some(travel_time_ms)
                    }
                    _ => {}
                },
                _ => {}
            }
        }
        if let Some(k) = started.as_mut() {
            *k += 1;
        }
    }
    run
}

/// The emulated board against the host-compiled core (the virtual device)
/// on the same move with the same host frames: the image is the core, so
/// the only differences are the board's real effects, bounded here: the
/// current through ADC12 (12-bit, 16 samples per tick; the core gets the
/// plant's current), the tick's interrupt latency (the sample is taken at
/// the nominal instant, the outputs apply up to ~30 µs late), and the
/// image's boot (its homing starts ~23 periods later; the move is aligned
/// on its start).
#[test]
fn board_and_core_agree_on_a_fast_move() {
    let Some(elf) = image() else { return };
    let cfg = SimConfig::default();
    let mut core = sledge_virtual::Simulation::new(cfg.clone());
    let core_run = {
        let c = std::cell::RefCell::new(&mut core);
        fast_move(
            &mut || c.borrow_mut().step_period(),
            &mut |b| c.borrow_mut().receive(b),
            &mut || c.borrow_mut().take_output(),
        )
    };
    let mut board = BoardSim::new(cfg, &elf).unwrap();
    let board_run = {
        let b = std::cell::RefCell::new(&mut board);
        fast_move(
            &mut || b.borrow_mut().step_period().unwrap(),
            &mut |x| b.borrow_mut().receive(x),
            &mut || b.borrow_mut().take_output(),
        )
    };
    let (tc, tb) = (
        core_run.travel_ms.expect("core finished"),
        board_run.travel_ms.expect("board finished"),
    );
    // Accelerating and cruising: the same trajectory. From the approach on,
    // where a stop decision falls one period earlier or later on either
    // side, the speeds part for a few periods (the outcome is compared
    // instead: travel time, where it came to rest).
    use sledge_protocol::SledgeState::{Accelerating, Cruising};
    let mut n = 0;
    let mut speed_diff = 0i32;
    let mut pos_diff = 0i32;
    let mut current_diff = 0i32;
    for c in core_run
        .samples
        .iter()
        .filter(|c| matches!(c.4, Accelerating | Cruising))
    {
        let Some(b) = board_run.samples.iter().find(|b| b.0 == c.0) else {
            continue;
        };
        n += 1;
        if std::env::var_os("BOARD_VS_CORE").is_some() {
            println!("{} core {:?} board {:?}", c.0, c, b);
        }
        speed_diff = speed_diff.max((c.1 - b.1).abs());
        current_diff = current_diff.max((i32::from(c.2) - i32::from(b.2)).abs());
        pos_diff = pos_diff.max((c.3 - b.3).abs());
    }
    let rest = |r: &MoveRun| r.samples.last().map_or(0, |s| s.3);
    let rest_diff = (rest(&core_run) - rest(&board_run)).abs();
    println!(
        "travel core {tc} ms, board {tb} ms; accelerating and cruising, {n} periods: speed differs by <= {speed_diff} µm/s, current by <= {current_diff} mA, position by <= {pos_diff} µm; at rest {rest_diff} µm apart"
    );
    assert!(n > 100, "accelerating and cruising lasted {n} periods");
    assert!(tc.abs_diff(tb) <= 12, "travel core {tc} ms, board {tb} ms");
    assert!(speed_diff <= 8_000, "speed differs by {speed_diff} µm/s");
    assert!(pos_diff <= 500, "position differs by {pos_diff} µm");
    assert!(current_diff <= 150, "current differs by {current_diff} mA");
    assert!(rest_diff <= 1_000, "at rest {rest_diff} µm apart");
}

/// A current burst on the emulated board: the image switches the ADC12 to
/// one sequence at the step and sends the 16 conversions; they follow the
/// plant's RL rise `U/R_a·(1 − e^{−t/τ})` at the instants the image
/// reports (within the ADC's 0.74 mA count, the sense gain's rounding and
/// the sampling jitter of a few µs), and the image's ADC returns to the
/// running ring after (the telemetry current is the plant's again).
#[test]
fn a_burst_on_the_board_samples_the_current_rise() {
    use sledge_core::model;
    use sledge_protocol::{Command, SledgeState};
    let Some(elf) = image() else { return };
    let mut b = ideal_board(&elf);
    let mut acc: Accumulator = Accumulator::new();
    let mut sender = Sender::default();
    let mut send = |b: &mut BoardSim, m: Command| b.receive(&sender.frame(m));
    let mut bursts = Vec::new();
    let mut idle_at = None;
    let mut nacks = Vec::new();
    let mut after = Vec::new();
    for p in 0..1_500u32 {
        if p % 25 == 0 {
            send(&mut b, Command::Ping { nonce: p });
        }
        if idle_at.map(|i| i + 50) == Some(p) {
            send(&mut b, Command::CaptureBurst { voltage_mv: 14_000 });
        }
        b.step_period().unwrap();
        for f in acc.feed::<DeviceMessage>(&b.take_output()).flatten() {
            match f.message {
                DeviceMessage::Telemetry(t) => {
                    if idle_at.is_none() && t.state == SledgeState::Idle {
                        idle_at = Some(p);
                    }
                    if bursts.len() == 2 {
                        after.push(t.current_ma);
                    }
                }
                DeviceMessage::Burst(x) => bursts.push(x),
                DeviceMessage::Nack(n) => nacks.push(n),
                _ => {}
            }
        }
        if after.len() > 50 {
            break;
        }
    }
    assert!(nacks.is_empty(), "{nacks:?}");
    assert_eq!(bursts.len(), 2, "two chunks");
    let tau = model::L_A_H / model::R_A_OHM;
    let i_inf = 14.0 / model::R_A_OHM;
    // The image times its samples from the instant it switches the bridge;
    // the plant takes the new drive at the start of the emulator's next
    // lock-step chunk (`sledge_virtual::board::CHUNK_US`), so the rise the
    // samples follow starts up to one chunk later. The fit allows exactly
    // that shift, one for both bursts, and no more.
    let residual = |shift_ns: f64| -> f64 {
        let mut worst = f64::NEG_INFINITY;
        for x in &bursts {
            for (k, &ma) in x.current_ma.iter().enumerate() {
                let t = (f64::from(x.first_sample_ns) - shift_ns
                    + f64::from(x.interval_ns) * (usize::from(x.first_index) + k) as f64)
                    * 1e-9;
                let want = i_inf * (1.0 - (-t.max(0.0) / tau).exp()) * 1e3;
                // 5 µs of timing is ~7 mA early in the rise.
                worst = worst.max((f64::from(ma) - want).abs() - (10.0 + 0.01 * want));
            }
        }
        worst
    };
    let chunk_ns = f64::from(sledge_virtual::board::CHUNK_US) * 1e3;
    let (shift_ns, worst) = (0..=100)
        .map(|i| f64::from(i) * chunk_ns / 100.0)
        .map(|s| (s, residual(s)))
        .fold((0.0, f64::INFINITY), |b, c| if c.1 < b.1 { c } else { b });
    for x in &bursts {
        assert_eq!(x.interval_ns, 50_000);
        println!("{x:?}");
    }
    assert!(
        worst <= 0.0,
        "no shift within one chunk fits the RL rise: best {shift_ns:.0} ns, {worst:.1} mA over"
    );
    // Braked again, the ring running: the telemetry current back at 0.
    assert!(
        after.iter().rev().take(10).all(|&c| c.abs() <= 5),
        "{after:?}"
    );
}

/// `Command::Coast` on the board: the image opens the LMD18200 (BRAKE
/// high, PWM low: every switch off; PWM low with BRAKE low would short the
/// motor through the high sides), so the plant's current is 0 and the
/// sledge decelerates by friction alone, `M_t·a = −K_f·v − F_c`; at rest
/// the image brakes again.
#[test]
fn a_coast_on_the_board_opens_the_bridge() {
    use sledge_core::model;
    use sledge_protocol::{Command, ControllerConfig, SledgeState};
    let Some(elf) = image() else { return };
    let mut b = ideal_board(&elf);
    let mut acc: Accumulator = Accumulator::new();
    let mut sender = Sender::default();
    let mut send = |b: &mut BoardSim, m: Command| b.receive(&sender.frame(m));
    let mut state = None;
    let mut idle_at = None;
    let mut nacks = Vec::new();
    // (period, position m, speed m/s, current A) of the plant while the
    // image reports the coast.
    let mut coast = Vec::new();
    let mut drives = Vec::new();
    let mut coast_sent = None;
    for p in 0..3_000u32 {
        if p % 25 == 0 {
            send(&mut b, Command::Ping { nonce: p });
        }
        if idle_at.map(|i| i + 20) == Some(p) {
            send(
                &mut b,
                Command::SelectController(ControllerConfig::OpenLoop { voltage_mv: 14_000 }),
            );
        }
        if idle_at.map(|i| i + 30) == Some(p) {
            send(&mut b, Command::MoveTo { slot: 5 });
        }
        if idle_at.map(|i| i + 30 + 75) == Some(p) {
            send(&mut b, Command::Coast);
            coast_sent = Some(p);
        }
        b.step_period().unwrap();
        for f in acc.feed::<DeviceMessage>(&b.take_output()).flatten() {
            match f.message {
                DeviceMessage::Telemetry(t) => state = Some(t.state),
                DeviceMessage::Nack(n) => nacks.push(n),
                _ => {}
            }
        }
        if idle_at.is_none() && state == Some(SledgeState::Idle) {
            idle_at = Some(p);
        }
        if coast_sent.is_some() {
            let s = b.plant().state();
            if state == Some(SledgeState::Decelerating) {
                coast.push((s.time_us, s.speed_m_s, s.current_a));
                drives.push(b.drive().unwrap());
            } else if !coast.is_empty() && state == Some(SledgeState::Idle) {
                break;
            }
        }
    }
    assert!(nacks.is_empty(), "{nacks:?}");
    assert!(coast.len() > 20, "{} coasting periods", coast.len());
    // Bridge off while coasting (the telemetry lags the drive by a period
    // at each end; the freewheel current is gone after the first).
    let n = coast.len();
    assert!(
        drives[1..n - 1]
            .iter()
            .all(|d| d.pwm_counts == 0 && !d.brake),
        "{drives:?}"
    );
    assert!(
        coast[2..n - 1].iter().all(|c| c.2.abs() < 1e-3),
        "{coast:?}"
    );
    // Friction alone: between two instants 40 ms apart in the coast.
    let (a, z) = (coast[2], coast[12]);
    let dt = (z.0 - a.0) as f64 * 1e-6;
    let v_mid = 0.5 * (a.1 + z.1);
    let want = -(model::K_VISCOUS_N_PER_M_S * v_mid + model::F_COULOMB_N) / model::M_TOTAL_KG;
    let got = (z.1 - a.1) / dt;
    assert!(
        (got - want).abs() < 0.03 * want.abs(),
        "{got} m/s² vs friction alone {want} m/s²"
    );
    // At rest where it stopped, braked (BRAKE high, PWM high).
    b.step_period().unwrap();
    assert!(b.drive().unwrap().brake);
    let rest = b.plant().state();
    assert!(
        rest.end_stop.is_none() && rest.position_m < 0.45,
        "{rest:?}"
    );
}

/// The board bench's script (`benches/board.rs`) for `periods`: a ping
/// every 25 periods, fast mode at period 500, then moves to 6 and back
/// 1.5 s apart. Returns every byte the image sent.
fn bench_script(b: &mut BoardSim, periods: u32) -> Vec<u8> {
    let mut seq = 0u16;
    let mut out = Vec::new();
    let mut send = |b: &mut BoardSim, m: sledge_protocol::HostMessage| {
        let mut buf = [0u8; sledge_protocol::MAX_FRAME_LEN];
        let n = sledge_protocol::encode(seq, &m, &mut buf).unwrap();
        seq = seq.wrapping_add(1);
        b.receive(&buf[..n]);
    };
    use sledge_protocol::{Command, HostMessage, ModeRequest};
    for k in 0..periods {
        if k % 25 == 0 {
            send(b, HostMessage::Command(Command::Ping { nonce: k }));
        }
        if k == 500 {
            send(b, HostMessage::Command(Command::SetMode(ModeRequest::Fast)));
        }
        if k >= 500 && k % 375 == 125 {
            let slot = if (k / 375) % 2 == 0 { 6 } else { 1 };
            send(b, HostMessage::Command(Command::MoveTo { slot }));
        }
        b.step_period().unwrap();
        out.extend(b.take_output());
    }
    out
}

/// FNV-1a, 64 bits: a digest that stays the same across Rust releases.
fn fnv(bytes: impl IntoIterator<Item = u8>) -> u64 {
    bytes.into_iter().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The emulator's fast path (predecoded run loop, events skipped through
/// in one step) and its straightforward path (one step at a time, the
/// general decoder, every peripheral event on its own) give the same
/// cycles, registers, measurements, bytes and plant: cycle-exactness.
#[test]
fn fast_and_reference_emulation_agree() {
    let Some(elf) = image() else { return };
    let mut fast = BoardSim::new(SimConfig::default(), &elf).unwrap();
    let mut slow = BoardSim::new(SimConfig::default(), &elf).unwrap();
    slow.set_reference(true);
    let periods = 1_000;
    let (a, b) = (
        bench_script(&mut fast, periods),
        bench_script(&mut slow, periods),
    );
    assert!(a.len() > 10_000, "the image talked ({} bytes)", a.len());
    assert_eq!(a, b, "bytes sent");
    assert_eq!(fast.cpu().cycles, slow.cpu().cycles);
    assert_eq!(fast.cpu().regs, slow.cpu().regs);
    assert_eq!(fast.cpu().stats, slow.cpu().stats);
    assert_eq!(fast.chip().now_ps(), slow.chip().now_ps());
    assert_eq!(fast.drive().unwrap(), slow.drive().unwrap());
    assert_eq!(fast.plant().state(), slow.plant().state());
}

/// Figures of the bench script measured before the emulator's speed-up
/// (issue 26), for the image they were measured on: a regression test of
/// cycle-exactness against the emulator as it was. Another image (the
/// firmware changed) gives other figures: re-pin them from this test's
/// message.
#[test]
fn pinned_figures_of_the_bench_script() {
    let Some(elf) = image() else { return };
    let mut b = BoardSim::new(SimConfig::default(), &elf).unwrap();
    let image = fnv(b.image().chunks.iter().flat_map(|c| {
        c.addr
            .to_le_bytes()
            .into_iter()
            .chain(c.bytes.iter().copied())
    }));
    let out = bench_script(&mut b, 1_000);
    let s = &b.cpu().stats;
    let got = (
        b.cpu().cycles,
        s.instructions,
        s.sleep_cycles,
        s.isr[usize::from(msp430_emu::f149::vector::USART0TX)].count,
        s.sp_min,
        out.len(),
        fnv(out.iter().copied()),
    );
    // Measured at fdda45c (main before the speed-up) on its image
    // 0xd831_e845_00fc_b645: (31_828_478, 7_673_377, 17_064_250, 31_511,
    // 1_946, 29_591, 10_667_032_441_744_457_731). Re-pinned for the image
    // whose probe keeps the stop's reference (homing's creep back), with the
    // emulator the fast-vs-reference test above holds to the reference path.
    const PINNED_IMAGE: u64 = 0xa498_4ac8_114d_e6f6;
    const PINNED: (u64, u64, u64, u64, u16, usize, u64) = (
        31_828_478,
        7_673_379,
        17_064_247,
        31_511,
        1_946,
        29_591,
        747_221_300_585_022_424,
    );
    if image != PINNED_IMAGE {
        eprintln!("SKIPPED: pinned for image {PINNED_IMAGE:#x}, this one is {image:#x}: {got:?}");
        return;
    }
    assert_eq!(got, PINNED);
}
