//! Processor in the loop: one input sequence through the control core
//! compiled for the MSP430 (the `pil` image on the simulated CPU) and
//! through the host build, outputs and wire frames compared bit for bit.
//!
//! The sequence comes from a closed-loop host run: `sledge-plant` produces
//! the `SensorInputs` of each period from the host core's outputs, and a
//! scripted host sends commands (homing, moves with each controller, a
//! glass opening mid-move, clamping). The image then replays exactly those
//! inputs and bytes; since the core is deterministic, every output and every
//! frame must match.

use anyhow::{bail, Result};
use std::path::Path;
use std::time::Duration;

use sledge_core::{presets, ActuatorOutputs, Device, SensorInputs};
use sledge_plant::{Plant, PlantParams};
use sledge_protocol::{
    decode, encode, Command, ControllerConfig, DeviceMessage, HostMessage, ModeRequest,
    SledgeState, MAX_FRAME_LEN,
};

use crate::layout::*;
use crate::sim::{ReadId, Script, Symbols};

/// Which simulated MSP430 runs the `pil` image.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sim {
    /// `msp430-emu`'s F149 (SLAU049 cycle counts): the test.
    Emulator,
    /// mspdebug 0.22's simulator: the cross-check.
    Mspdebug,
}

impl Sim {
    pub fn name(self) -> &'static str {
        match self {
            Sim::Emulator => "msp430-emu",
            Sim::Mspdebug => "mspdebug",
        }
    }
}

/// One control period of the reference run.
pub struct Period {
    /// Bytes fed to `receive` before the tick.
    pub rx: Vec<u8>,
    pub inputs: SensorInputs,
    pub outputs: ActuatorOutputs,
    /// Frames from draining `poll_transmit` after the tick.
    pub tx: Vec<u8>,
    pub state: SledgeState,
    pub controller: &'static str,
}

fn controller_name(c: &ControllerConfig) -> &'static str {
    match c {
        ControllerConfig::OpenLoop { .. } => "open loop",
        ControllerConfig::Pid { .. } => "PID",
        ControllerConfig::PiAntiWindup { .. } => "PI anti-windup",
        ControllerConfig::StateFeedback { .. } => "state feedback",
    }
}

/// Steps of the scripted host: each waits until the device is at rest (or
/// a timeout), then sends its commands.
fn steps() -> Vec<(&'static str, Vec<Command>)> {
    vec![
        (
            "PI to slot 6",
            vec![
                Command::SelectController(presets::PI_ANTI_WINDUP),
                Command::MoveTo { slot: 6 },
            ],
        ),
        ("clamp", vec![Command::Clamp]),
        (
            "release, PID to slot 2",
            vec![
                Command::Release,
                Command::SelectController(presets::ZIEGLER_NICHOLS_PID),
                Command::MoveTo { slot: 2 },
            ],
        ),
        (
            "state feedback to slot 5, glass opens",
            vec![
                Command::SelectController(presets::STATE_FEEDBACK),
                Command::MoveTo { slot: 5 },
            ],
        ),
        (
            "open loop to slot 3",
            vec![
                Command::SetMode(ModeRequest::Auto),
                Command::SelectController(presets::OPEN_LOOP_SLOW),
                Command::MoveTo { slot: 3 },
            ],
        ),
        (
            "ping",
            vec![Command::Ping { nonce: 0x1234_5678 }, Command::GetInfo],
        ),
    ]
}

fn at_rest(s: SledgeState) -> bool {
    matches!(
        s,
        SledgeState::Idle | SledgeState::Arrived | SledgeState::Clamped | SledgeState::Fault
    )
}

/// The closed-loop reference run on the host.
pub fn reference_run(max_periods: usize) -> Result<Vec<Period>> {
    let mut dev = Device::new(identity());
    let mut plant = Plant::new(PlantParams::default(), 0x5EED_0149);
    let mut pending: Vec<Vec<u8>> = Vec::new();
    let mut steps = steps().into_iter();
    let mut seq: u16 = 0;
    let mut rest_periods = 0usize;
    let mut since_step = 0usize;
    let mut glass_at: Option<usize> = None;
    let mut out = Vec::with_capacity(max_periods);
    let mut frame = [0u8; MAX_FRAME_LEN];
    for k in 0..max_periods {
        // Next scripted step after 40 ms at rest (or 4 s without rest).
        rest_periods = if at_rest(dev.state()) {
            rest_periods + 1
        } else {
            0
        };
        since_step += 1;
        if pending.is_empty() && (rest_periods >= 10 || since_step >= 1_000) && dev.is_homed() {
            if let Some((name, cmds)) = steps.next() {
                if std::env::var_os("FW_SIM_VERBOSE").is_some() {
                    eprintln!(
                        "period {k}: {name} (state {:?}, fault {:?})",
                        dev.state(),
                        dev.fault()
                    );
                }
                if name.contains("glass") {
                    glass_at = Some(k + 60);
                }
                for c in cmds {
                    let mut buf = [0u8; MAX_FRAME_LEN];
                    let n = encode(seq, &HostMessage::Command(c), &mut buf)
                        .map_err(|e| anyhow::anyhow!("encode: {e:?}"))?;
                    seq = seq.wrapping_add(1);
                    pending.push(buf[..n].to_vec());
                }
                since_step = 0;
                rest_periods = 0;
            }
        }
        // The move watchdog wants to hear from the host: ping every 0.4 s.
        if pending.is_empty() && k % 100 == 50 {
            let mut buf = [0u8; MAX_FRAME_LEN];
            let ping = HostMessage::Command(Command::Ping { nonce: k as u32 });
            let n = encode(seq, &ping, &mut buf).map_err(|e| anyhow::anyhow!("encode: {e:?}"))?;
            seq = seq.wrapping_add(1);
            pending.push(buf[..n].to_vec());
        }
        if glass_at == Some(k) {
            plant.set_glass_open(true);
        }
        // At most one frame per period, and a batch's bytes must fit RX_CAP.
        let rx = take_rx(&mut pending, &out, k);
        if !rx.is_empty() {
            dev.receive(&rx);
        }
        let inputs = plant.sample();
        let outputs = dev.tick(&inputs);
        let mut tx = Vec::new();
        while let Some(n) = dev.poll_transmit(&mut frame) {
            tx.extend_from_slice(&frame[..n]);
        }
        plant.advance(&outputs, 4_000);
        let controller = controller_name(&dev.controller().config());
        out.push(Period {
            rx,
            inputs,
            outputs,
            tx,
            state: dev.state(),
            controller,
        });
    }
    Ok(out)
}

/// Next pending frame if it still fits this batch's RX_CAP.
// BATCH is a layout knob; with 1 the modulo is 0 by design.
#[allow(clippy::modulo_one)]
fn take_rx(pending: &mut Vec<Vec<u8>>, done: &[Period], k: usize) -> Vec<u8> {
    let batch_start = k - k % BATCH;
    let used: usize = done[batch_start..k].iter().map(|p| p.rx.len()).sum();
    match pending.first() {
        Some(f) if used + f.len() <= RX_CAP && f.len() < 256 => pending.remove(0),
        _ => Vec::new(),
    }
}

pub fn record(p: &Period) -> [u16; IN_WORDS] {
    let c = p.inputs.encoder_count as u32;
    [
        c as u16,
        (c >> 16) as u16,
        p.inputs.edge_interval_us,
        p.inputs.since_edge_us,
        p.inputs.current_ma as u16,
        p.inputs.glass_open as u16 | (p.rx.len() as u16) << 8,
    ]
}

/// One batch's input records and RX bytes, as the mailbox takes them.
fn mailbox(batch: &[Period]) -> Result<(Vec<u16>, Vec<u8>)> {
    let mut input = Vec::new();
    let mut rx = Vec::new();
    for p in batch {
        input.extend_from_slice(&record(p));
        rx.extend_from_slice(&p.rx);
    }
    if rx.len() > RX_CAP {
        bail!(
            "a batch carries {} RX bytes, the mailbox holds {RX_CAP}",
            rx.len()
        );
    }
    Ok((input, rx))
}

/// Appends the actuator outputs of one batch's `PIL_OUT` words.
fn outputs(run: &mut McuRun, out_words: &[u16]) {
    for w in out_words.chunks_exact(OUT_WORDS) {
        run.outputs.push(ActuatorOutputs {
            pwm_counts: w[0] as i16,
            brake: w[1] & 1 != 0,
            clamps_engaged: w[1] & 2 != 0,
        });
    }
}

fn words_to_bytes(w: &[u16]) -> Vec<u8> {
    w.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// What the image returned for one run.
pub struct McuRun {
    pub outputs: Vec<ActuatorOutputs>,
    /// Wire bytes per batch.
    pub tx: Vec<Vec<u8>>,
    /// Per period: receive, tick, all poll_transmit calls, dearest poll.
    pub cycles: Vec<[u16; CYCLE_WORDS]>,
    pub tx_overflows: u16,
    pub batches: u16,
    pub stack_bytes: u16,
    /// Controller::step cycles measured at boot: [kind][max, mean].
    pub step_cycles: Vec<(u16, u16)>,
}

/// MCLK cycles the emulator may spend between two mailbox stops (the boot,
/// with the controller timing, is the longest: well under 1 s of 8 MHz).
const EMU_STOP_LIMIT: u64 = 8_000_000;

/// The `pil` image on `msp430-emu`: the same mailbox protocol as on
/// mspdebug (poke, run to `harness_ready`, read), through the emulator's
/// bus.
pub fn run_on_emulator(elf: &Path, periods: &[Period]) -> Result<McuRun> {
    use msp430_emu::f149::Mcu;
    use msp430_emu::{Bus, Image};
    let image = Image::load(elf)?;
    let a = |n: &str| -> Result<u16> {
        image
            .symbol(n)
            .ok_or_else(|| anyhow::anyhow!("{}: no symbol {n}", elf.display()))
    };
    let mut mcu = Mcu::new(&image)?;
    let ready = a("harness_ready")?;
    let write = |mcu: &mut Mcu, addr: u16, bytes: &[u8]| -> Result<()> {
        let now = mcu.cpu.cycles;
        for (i, &b) in bytes.iter().enumerate() {
            mcu.chip.write8(addr + i as u16, b, now)?;
        }
        Ok(())
    };
    let read = |mcu: &Mcu, addr: u16, len: usize| -> Vec<u8> {
        (0..len).map(|i| mcu.chip.peek(addr + i as u16)).collect()
    };
    let words = |b: Vec<u8>| -> Vec<u16> {
        b.chunks_exact(2)
            .map(|w| u16::from_le_bytes([w[0], w[1]]))
            .collect()
    };
    let run_to_ready = |mcu: &mut Mcu| -> Result<()> {
        let limit = mcu.cpu.cycles + EMU_STOP_LIMIT;
        if !mcu.run_to_pc(ready, limit)? {
            bail!(
                "the pil image did not reach harness_ready within {EMU_STOP_LIMIT} cycles (pc 0x{:04x})",
                mcu.cpu.pc()
            );
        }
        Ok(())
    };
    // .noinit survives the reset: arm measure mode before the first run.
    write(&mut mcu, a("PIL_MEASURE")?, &1u16.to_le_bytes())?;
    run_to_ready(&mut mcu)?;
    let mut run = McuRun {
        outputs: Vec::new(),
        tx: Vec::new(),
        cycles: Vec::new(),
        tx_overflows: 0,
        batches: 0,
        stack_bytes: 0,
        step_cycles: words(read(&mcu, a("PIL_STEP_CYCLES")?, STEP_KINDS * 4))
            .chunks_exact(2)
            .map(|w| (w[0], w[1]))
            .collect(),
    };
    let (count, input_at, rx_at) = (a("PIL_COUNT")?, a("PIL_IN")?, a("PIL_RX")?);
    let (out_at, tx_len_at, tx_at, cycles_at) = (
        a("PIL_OUT")?,
        a("PIL_TX_LEN")?,
        a("PIL_TX")?,
        a("PIL_CYCLES")?,
    );
    for batch in periods.chunks(BATCH) {
        let (input, rx) = mailbox(batch)?;
        write(&mut mcu, count, &(batch.len() as u16).to_le_bytes())?;
        write(&mut mcu, input_at, &words_to_bytes(&input))?;
        write(&mut mcu, rx_at, &rx)?;
        run_to_ready(&mut mcu)?;
        outputs(
            &mut run,
            &words(read(&mcu, out_at, batch.len() * OUT_WORDS * 2)),
        );
        let len = (words(read(&mcu, tx_len_at, 2))[0] as usize).min(TX_CAP);
        run.tx.push(read(&mcu, tx_at, len));
        for w in
            words(read(&mcu, cycles_at, batch.len() * CYCLE_WORDS * 2)).chunks_exact(CYCLE_WORDS)
        {
            run.cycles.push([w[0], w[1], w[2], w[3]]);
        }
    }
    let status = words(read(&mcu, a("PIL_STATUS")?, STATUS_WORDS * 2));
    run.tx_overflows = status[0];
    run.batches = status[1];
    run.stack_bytes = status[2];
    Ok(run)
}

/// The `pil` image on mspdebug's simulator.
pub fn run_on_mspdebug(elf: &Path, periods: &[Period]) -> Result<McuRun> {
    let sym = Symbols::load(elf)?;
    let a = |n: &str| sym.addr(n);
    let mut script = Script::new(elf);
    // .noinit survives the reset: arm measure mode before the first run.
    script.write(a("PIL_MEASURE")?, &1u16.to_le_bytes());
    script.cmd("simio add timer ta");
    script.cmd("setbreak harness_ready");
    script.cmd("run");
    let steps_id = script.read(a("PIL_STEP_CYCLES")?, STEP_KINDS * 4);
    let mut ids: Vec<(ReadId, ReadId, ReadId, ReadId)> = Vec::new();
    for batch in periods.chunks(BATCH) {
        let (input, rx) = mailbox(batch)?;
        script.write(a("PIL_COUNT")?, &(batch.len() as u16).to_le_bytes());
        script.write(a("PIL_IN")?, &words_to_bytes(&input));
        if !rx.is_empty() {
            script.write(a("PIL_RX")?, &rx);
        }
        script.cmd("run");
        ids.push((
            script.read(a("PIL_OUT")?, batch.len() * OUT_WORDS * 2),
            script.read(a("PIL_TX_LEN")?, 2),
            script.read(a("PIL_TX")?, TX_CAP),
            script.read(a("PIL_CYCLES")?, batch.len() * CYCLE_WORDS * 2),
        ));
    }
    let status_id = script.read(a("PIL_STATUS")?, STATUS_WORDS * 2);
    let out = script.execute(Duration::from_secs(600))?;
    let mut run = McuRun {
        outputs: Vec::new(),
        tx: Vec::new(),
        cycles: Vec::new(),
        tx_overflows: 0,
        batches: 0,
        stack_bytes: 0,
        step_cycles: Vec::new(),
    };
    for (o, tl, t, c) in ids {
        outputs(&mut run, &out.words(o));
        let len = (out.words(tl)[0] as usize).min(TX_CAP);
        run.tx.push(out.bytes(t)[..len].to_vec());
        for w in out.words(c).chunks_exact(CYCLE_WORDS) {
            run.cycles.push([w[0], w[1], w[2], w[3]]);
        }
    }
    let status = out.words(status_id);
    run.tx_overflows = status[0];
    run.batches = status[1];
    run.stack_bytes = status[2];
    for w in out.words(steps_id).chunks_exact(2) {
        run.step_cycles.push((w[0], w[1]));
    }
    Ok(run)
}

pub const PERIODS: usize = 4_000;

/// Runs the comparison on `sim`; returns both runs for the cycle report.
pub fn compare(elf_dir: &Path, sim: Sim) -> Result<(Vec<Period>, McuRun)> {
    let periods = reference_run(PERIODS)?;
    compare_with(elf_dir, sim, periods)
}

/// [`compare`] with the reference run already made.
pub fn compare_with(
    elf_dir: &Path,
    sim: Sim,
    periods: Vec<Period>,
) -> Result<(Vec<Period>, McuRun)> {
    let elf = elf_dir.join("pil");
    let mcu = match sim {
        Sim::Emulator => run_on_emulator(&elf, &periods)?,
        Sim::Mspdebug => run_on_mspdebug(&elf, &periods)?,
    };
    let mut mismatches = Vec::new();
    if mcu.outputs.len() != periods.len() {
        bail!(
            "the image returned {} output records for {} periods",
            mcu.outputs.len(),
            periods.len()
        );
    }
    for (k, (p, o)) in periods.iter().zip(&mcu.outputs).enumerate() {
        if p.outputs != *o {
            mismatches.push(format!(
                "period {k}: outputs host {:?}, MSP430 {o:?}",
                p.outputs
            ));
        }
    }
    let mut frames = 0usize;
    let mut bytes = 0usize;
    for (b, (batch, tx)) in periods.chunks(BATCH).zip(&mcu.tx).enumerate() {
        let host: Vec<u8> = batch.iter().flat_map(|p| p.tx.iter().copied()).collect();
        frames += host.iter().filter(|&&x| x == 0).count();
        bytes += host.len();
        if host != *tx {
            let at = host
                .iter()
                .zip(tx)
                .position(|(x, y)| x != y)
                .unwrap_or(host.len().min(tx.len()));
            mismatches.push(format!(
                "periods {}..{}: wire bytes differ at byte {at} (host {} B, MSP430 {} B){}",
                b * BATCH,
                b * BATCH + batch.len(),
                host.len(),
                tx.len(),
                first_differing_frame(&host, tx)
            ));
        }
    }
    let sym = Symbols::load(&elf_dir.join("pil"))?;
    let room = sym
        .addr("_stack_start")?
        .wrapping_sub(sym.addr("_enoinit")?);
    if mcu.stack_bytes + 2 >= room {
        mismatches.push(format!(
            "the stack reached the mailbox ({} B used of {room} B): results not trustworthy",
            mcu.stack_bytes
        ));
    }
    if mcu.tx_overflows != 0 {
        mismatches.push(format!(
            "{} frames did not fit the image's TX buffer",
            mcu.tx_overflows
        ));
    }
    let moving = periods.iter().filter(|p| p.outputs.pwm_counts != 0).count();
    let mut kinds: Vec<&str> = periods
        .iter()
        .filter(|p| p.outputs.pwm_counts != 0)
        .map(|p| p.controller)
        .collect();
    kinds.sort();
    kinds.dedup();
    let mut states: Vec<String> = periods.iter().map(|p| format!("{:?}", p.state)).collect();
    states.sort();
    states.dedup();
    println!(
        "pil ({}): {} periods ({} driving; controllers {}; states {}), {} RX bytes, {} frames / {} wire bytes",
        sim.name(),
        periods.len(),
        moving,
        kinds.join(", "),
        states.join(" "),
        periods.iter().map(|p| p.rx.len()).sum::<usize>(),
        frames,
        bytes,
    );
    let compared = periods.len() + mcu.tx.len();
    println!(
        "pil ({}): MSP430 vs host, outputs per period and wire bytes per batch: {} passed, {} failed",
        sim.name(),
        compared - mismatches.len().min(compared),
        mismatches.len()
    );
    if !mismatches.is_empty() {
        for m in mismatches
            .iter()
            .filter(|m| m.contains("wire"))
            .take(2)
            .chain(mismatches.iter().take(4))
        {
            println!("  {m}");
        }
        bail!(
            "the MSP430 build of sledge-core differs from the host build (on {})",
            sim.name()
        );
    }
    if moving < periods.len() / 4 || kinds.len() < 4 {
        bail!("the reference run exercised too little: {moving} driving periods, controllers {kinds:?}");
    }
    Ok((periods, mcu))
}

/// The first pair of frames that differ, decoded, for the report.
fn first_differing_frame(host: &[u8], mcu: &[u8]) -> String {
    let split =
        |b: &[u8]| -> Vec<Vec<u8>> { b.split_inclusive(|&x| x == 0).map(|f| f.to_vec()).collect() };
    let (h, m) = (split(host), split(mcu));
    for (x, y) in h.iter().zip(&m) {
        if x != y {
            let dx = decode::<DeviceMessage>(x).map(|f| format!("{:?}", f.message));
            let dy = decode::<DeviceMessage>(y).map(|f| format!("{:?}", f.message));
            return format!("\n      host   {dx:?}\n      MSP430 {dy:?}");
        }
    }
    String::new()
}
