//! The emulated board: the MSP430F149 image `cargo xtask firmware` builds,
//! running instruction by instruction in `msp430-emu`, with the plant wired
//! to its pins (the pin map of `firmware/mcu/src/board.rs`):
//!
//! * Timer_B's PWM output (P4.2) with DIRECTION (P4.3) and BRAKE (P4.4)
//!   drive the LMD18200 model: its average voltage over each PWM period is
//!   what the plant integrates;
//! * the plant's encoder edges, with the times the plant computes for
//!   them, change the quadrature levels on P1.2 (A, TA1 capture) and P1.3
//!   (B, TA2 capture);
//! * the plant's armature current (with its noise) through the LMD18200's
//!   unsigned sense output (377 µA/A into 2.2 kΩ) is ADC12 input A0;
//! * the glass sensor drives P2.0; the clamp solenoid follows P2.1;
//! * the host's bytes reach URXD0 at the host's baud rate, the bytes the
//!   UART sends leave the same way.
//!
//! The plant advances in lock step with the CPU, one PWM period (50 µs) at
//! a time: the drive sampled at the start of a chunk holds for the chunk
//! (the image's compare latches load at the period start as well), and the
//! encoder edges of the chunk are scheduled at their times before the CPU
//! runs through it.
//!
//! Simulation commands are applied to the plant when the image
//! acknowledges them (as the virtual device does): the board watches both
//! directions of the wire.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use msp430_emu::cpu::Stats;
use msp430_emu::f149::{Chip, Mcu, Pin};
use msp430_emu::{Cpu, Image};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use sledge_core::io::{ActuatorOutputs, CONTROL_PERIOD_US, PWM_PERIOD_COUNTS};
use sledge_plant::Plant;
use sledge_protocol::{Accumulator, DeviceMessage, HostMessage, SimCommand};

use crate::{SimConfig, VirtualError};

const PS_PER_US: u64 = 1_000_000;
/// Lock-step chunk: one PWM period.
pub const CHUNK_US: u32 = 50;
const CHUNKS_PER_PERIOD: u32 = CONTROL_PERIOD_US / CHUNK_US;

/// LMD18200 current sense: 377 µA per A into 2.2 kΩ, in mV per A.
pub const SENSE_MV_PER_A: f64 = 377e-6 * 2_200.0 * 1e3;

/// Info flash: device id (segment A, 0x1080) and the board-kind word the
/// image reads to say it is emulated (see `sledge-firmware.rs`).
const INFO_DEVICE_ID: u16 = 0x1080;
const INFO_BOARD_KIND: u16 = 0x1084;
const EMULATED_BOARD: u16 = 0xEB01;

const ENC_A: Pin = Pin { port: 1, bit: 2 };
const ENC_B: Pin = Pin { port: 1, bit: 3 };
const PWM: Pin = Pin { port: 4, bit: 2 };
const DIR: Pin = Pin { port: 4, bit: 3 };
const BRAKE: Pin = Pin { port: 4, bit: 4 };
const GLASS: Pin = Pin { port: 2, bit: 0 };
const CLAMPS: Pin = Pin { port: 2, bit: 1 };

/// The default image: what `cargo xtask firmware` builds.
pub fn default_image() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../firmware/mcu/target/msp430-none-elf/release/sledge-firmware")
}

/// What the emulated board measured over its run (budget figures).
#[derive(Debug, Clone)]
pub struct BoardReport {
    pub cpu: Stats,
    pub cycles: u64,
    pub uart_overruns: u64,
    pub uart_framing_errors: u64,
    pub tx_overwrites: u64,
    pub adc_trigger_overflows: u64,
    pub resets: usize,
    /// Lowest stack pointer and the RAM top, for the stack depth.
    pub ram_end: u16,
}

/// The emulated board and its plant on one clock.
pub struct BoardSim {
    config: SimConfig,
    image: Image,
    mcu: Mcu,
    plant: Plant,
    /// Quadrature position the pins show (never reset: it is the disc).
    phys_count: i64,
    glass: bool,
    chunks: u64,
    out: Vec<u8>,
    /// Host bytes not yet on the wire, and when the line is free, ps.
    rx_queue: VecDeque<u8>,
    rx_free_ps: u64,
    host_bit_ps: u64,
    host_frames: Accumulator,
    device_frames: Accumulator,
    pending_sim: VecDeque<(u16, SimCommand)>,
    garbage_rng: Pcg64,
    garbage: VecDeque<u8>,
    /// The emulator's straightforward path ([`BoardSim::set_reference`]).
    reference: bool,
}

impl BoardSim {
    /// Loads `elf` and powers the board up.
    pub fn new(config: SimConfig, elf: &Path) -> Result<Self, VirtualError> {
        let image = Image::load(elf).map_err(|e| {
            VirtualError::Board(format!("{e} (build the image with `cargo xtask firmware`)"))
        })?;
        let plant = Plant::new(config.plant.clone(), config.seed);
        let baud = config.baud.unwrap_or(crate::DEFAULT_BAUD).max(1);
        let mcu = Self::power_up(&image, &config, 0)?;
        let mut b = Self {
            image,
            mcu,
            plant,
            phys_count: 0,
            glass: false,
            chunks: 0,
            out: Vec::new(),
            rx_queue: VecDeque::new(),
            rx_free_ps: 0,
            host_bit_ps: 1_000_000_000_000 / u64::from(baud),
            host_frames: Accumulator::new(),
            device_frames: Accumulator::new(),
            pending_sim: VecDeque::new(),
            garbage_rng: Pcg64::seed_from_u64(config.seed ^ 0x6a7b_a6e0),
            garbage: VecDeque::new(),
            reference: false,
            config,
        };
        b.glass = b.plant.state().glass_open;
        let now = b.mcu.chip.now_ps();
        b.mcu.chip.drive(now, GLASS, b.glass);
        Ok(b)
    }

    /// A freshly programmed chip whose clock starts at `t_ps`.
    fn power_up(image: &Image, config: &SimConfig, t_ps: u64) -> Result<Mcu, VirtualError> {
        let mut mcu = Mcu::new(image).map_err(|e| VirtualError::Board(e.to_string()))?;
        mcu.chip.start_at(t_ps);
        mcu.chip
            .set_info_flash(INFO_DEVICE_ID, &config.device_id.to_le_bytes());
        mcu.chip
            .set_info_flash(INFO_BOARD_KIND, &EMULATED_BOARD.to_le_bytes());
        mcu.cpu.cycles = 0;
        Ok(mcu)
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    pub fn image(&self) -> &Image {
        &self.image
    }

    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    pub fn chip(&self) -> &Chip {
        &self.mcu.chip
    }

    pub fn cpu(&self) -> &Cpu {
        &self.mcu.cpu
    }

    /// The CPU, to switch on its profiler ([`Cpu::profile_isr`]).
    pub fn cpu_mut(&mut self) -> &mut Cpu {
        &mut self.mcu.cpu
    }

    /// Runs the emulator on its straightforward path (one step at a time,
    /// the general decoder), also after a reset: slow, for checking that
    /// the fast path gives the same cycles, registers and bytes.
    pub fn set_reference(&mut self, on: bool) {
        self.reference = on;
        self.mcu.set_reference(on);
    }

    /// 4 ms periods run.
    pub fn periods(&self) -> u64 {
        self.chunks / u64::from(CHUNKS_PER_PERIOD)
    }

    pub fn time_us(&self) -> u64 {
        self.plant.state().time_us
    }

    /// What the H-bridge does with the pins now (LMD18200 truth table).
    pub fn drive(&self) -> Result<ActuatorOutputs, VirtualError> {
        let clamps_engaged = self.mcu.chip.pin(CLAMPS);
        let p4 = &self.mcu.chip.ports[3];
        let (high, period) = if p4.sel & (1 << PWM.bit) != 0 {
            self.mcu.chip.timer_b.duty(2).ok_or_else(|| {
                VirtualError::Board(
                    "TB2 (the PWM pin) is in an output mode without a steady duty cycle".into(),
                )
            })?
        } else {
            (u32::from(self.mcu.chip.pin(PWM)), 1)
        };
        let pwm_high = high > 0;
        if self.mcu.chip.pin(BRAKE) {
            // BRAKE with PWM high shorts the motor; with PWM low all the
            // switches are open.
            return Ok(ActuatorOutputs {
                pwm_counts: 0,
                brake: pwm_high,
                clamps_engaged,
            });
        }
        if !pwm_high {
            // PWM low with BRAKE low: both high-side switches on, the motor
            // shorted (the firmware opens the bridge with BRAKE high).
            return Ok(ActuatorOutputs {
                pwm_counts: 0,
                brake: true,
                clamps_engaged,
            });
        }
        let counts = (u64::from(high) * u64::from(PWM_PERIOD_COUNTS as u16)
            / u64::from(period.max(1))) as i16;
        let pwm_counts = if self.mcu.chip.pin(DIR) {
            counts
        } else {
            -counts
        };
        Ok(ActuatorOutputs {
            pwm_counts,
            brake: false,
            clamps_engaged,
        })
    }

    /// Levels (A, B) of quadrature position `c`: forward is 00, 01, 11, 10.
    fn levels(c: i64) -> (bool, bool) {
        match c.rem_euclid(4) {
            0 => (false, false),
            1 => (false, true),
            2 => (true, true),
            _ => (true, false),
        }
    }

    fn chunk(&mut self) -> Result<(), VirtualError> {
        let t0 = self.plant.state().time_us;
        let c0 = i64::from(self.plant.state().encoder_count);
        let outputs = self.drive()?;
        self.plant.advance(&outputs, CHUNK_US);
        let sample = self.plant.sample();
        let st = self.plant.state();
        let t1 = st.time_us;
        // ADC12 A0: the unsigned sense voltage.
        let mv = (f64::from(sample.current_ma).abs() * 1e-3 * SENSE_MV_PER_A).round();
        self.mcu.chip.adc.input_mv[0] = mv as u32;
        // Encoder edges at the plant's times (whole µs, as it computes
        // them): the last two are exact, more (above ~1 edge per 25 µs)
        // are spread over the chunk.
        let c1 = i64::from(st.encoder_count);
        let n = (c1 - c0).unsigned_abs();
        if n > 0 {
            let step = (c1 - c0).signum();
            let last = t1.saturating_sub(u64::from(sample.since_edge_us)).max(t0);
            let prev = last
                .saturating_sub(u64::from(sample.edge_interval_us))
                .max(t0);
            for k in 1..=n {
                let at_us = if k == n {
                    last
                } else if k == n - 1 {
                    prev
                } else {
                    t0 + (prev - t0) * k / (n - 1)
                };
                self.phys_count += step;
                let (a, b) = Self::levels(self.phys_count);
                let at = at_us * PS_PER_US;
                self.mcu.chip.drive(at, ENC_A, a);
                self.mcu.chip.drive(at, ENC_B, b);
            }
        }
        if st.glass_open != self.glass {
            self.glass = st.glass_open;
            self.mcu.chip.drive(t0 * PS_PER_US, GLASS, self.glass);
        }
        // Host bytes onto URXD0 at the host's rate.
        let end_ps = t1 * PS_PER_US;
        while self.rx_free_ps < end_ps {
            let Some(b) = self.rx_queue.pop_front() else {
                break;
            };
            let start = self.rx_free_ps.max(t0 * PS_PER_US);
            self.mcu.chip.uart_receive(start, b, self.host_bit_ps);
            self.rx_free_ps = start + 10 * self.host_bit_ps;
        }
        self.mcu
            .run_to_ps(end_ps)
            .map_err(|e| self.emu_error(&e.to_string()))?;
        let sent: Vec<u8> = self
            .mcu
            .chip
            .uart_take_sent()
            .into_iter()
            .map(|(_, b)| b)
            .collect();
        if !sent.is_empty() {
            self.device_output(&sent);
            self.out.extend_from_slice(&sent);
        }
        if !self.garbage.is_empty() {
            self.out.extend(self.garbage.drain(..));
        }
        self.chunks += 1;
        Ok(())
    }

    fn emu_error(&self, what: &str) -> VirtualError {
        let pc = self.mcu.cpu.pc();
        let func = self.image.function_at(pc).unwrap_or("?");
        VirtualError::Board(format!(
            "emulated MSP430 stopped: {what} (in {func}, at {:.6} s)",
            self.mcu.chip.now_ps() as f64 * 1e-12
        ))
    }

    /// Device frames: an Ack of a pending simulation command applies it.
    fn device_output(&mut self, bytes: &[u8]) {
        let acks: Vec<u16> = self
            .device_frames
            .feed::<DeviceMessage>(bytes)
            .filter_map(|f| match f {
                Ok(f) => match f.message {
                    DeviceMessage::Ack(a) => Some(a.seq),
                    _ => None,
                },
                Err(_) => None,
            })
            .collect();
        for seq in acks {
            if let Some(i) = self.pending_sim.iter().position(|&(s, _)| s == seq) {
                if let Some((_, cmd)) = self.pending_sim.remove(i) {
                    tracing::debug!(?cmd, "sim command (emulated board)");
                    self.plant.apply(&cmd);
                }
            }
        }
    }

    /// One 4 ms period.
    pub fn step_period(&mut self) -> Result<(), VirtualError> {
        for _ in 0..CHUNKS_PER_PERIOD {
            self.chunk()?;
        }
        Ok(())
    }

    /// Host bytes: onto the UART line, paced at the baud rate.
    pub fn receive(&mut self, bytes: &[u8]) {
        for f in self.host_frames.feed::<HostMessage>(bytes).flatten() {
            if let HostMessage::Sim(cmd) = f.message {
                self.pending_sim.push_back((f.header.seq, cmd));
                if self.pending_sim.len() > 32 {
                    self.pending_sim.pop_front();
                }
            }
        }
        self.rx_queue.extend(bytes);
    }

    pub fn take_output(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.out)
    }

    pub fn inject_garbage(&mut self, n: usize) {
        let bytes: Vec<u8> = (0..n).map(|_| self.garbage_rng.gen()).collect();
        self.garbage.extend(bytes);
    }

    /// Power cycle of the MCU (the plant carries on).
    pub fn reset_device(&mut self) -> Result<(), VirtualError> {
        let now = self.mcu.chip.now_ps();
        // The new chip's clock starts where the old one was.
        let mut mcu = Self::power_up(&self.image, &self.config, now)?;
        let (a, b) = Self::levels(self.phys_count);
        mcu.chip.drive(now, ENC_A, a);
        mcu.chip.drive(now, ENC_B, b);
        mcu.chip.drive(now, GLASS, self.glass);
        mcu.set_reference(self.reference);
        self.mcu = mcu;
        self.device_frames = Accumulator::new();
        self.pending_sim.clear();
        Ok(())
    }

    /// Budget figures so far.
    pub fn report(&self) -> BoardReport {
        BoardReport {
            cpu: self.mcu.cpu.stats.clone(),
            cycles: self.mcu.cpu.cycles,
            uart_overruns: self.mcu.chip.usart0.overruns,
            uart_framing_errors: self.mcu.chip.usart0.framing_errors,
            tx_overwrites: self.mcu.chip.usart0.tx_overwrites,
            adc_trigger_overflows: self.mcu.chip.adc.trigger_overflows,
            resets: self.mcu.chip.resets.len(),
            ram_end: 0x0A00,
        }
    }
}

/// What the PTY server runs: the host-compiled core or the emulated board.
pub(crate) enum Backend {
    Core(Box<crate::Simulation>),
    Board(Box<BoardSim>),
}

impl Backend {
    pub(crate) fn new(config: &SimConfig) -> Result<Self, VirtualError> {
        Ok(match &config.board_image {
            Some(elf) => Backend::Board(Box::new(BoardSim::new(config.clone(), elf)?)),
            None => Backend::Core(Box::new(crate::Simulation::new(config.clone()))),
        })
    }

    pub(crate) fn step_period(&mut self) -> Result<(), VirtualError> {
        match self {
            Backend::Core(s) => {
                s.step_period();
                Ok(())
            }
            Backend::Board(b) => b.step_period(),
        }
    }

    pub(crate) fn periods(&self) -> u64 {
        match self {
            Backend::Core(s) => s.periods(),
            Backend::Board(b) => b.periods(),
        }
    }

    pub(crate) fn time_us(&self) -> u64 {
        match self {
            Backend::Core(s) => s.time_us(),
            Backend::Board(b) => b.time_us(),
        }
    }

    pub(crate) fn take_output(&mut self) -> Vec<u8> {
        match self {
            Backend::Core(s) => s.take_output(),
            Backend::Board(b) => b.take_output(),
        }
    }

    pub(crate) fn receive(&mut self, bytes: &[u8]) {
        match self {
            Backend::Core(s) => s.receive(bytes),
            Backend::Board(b) => b.receive(bytes),
        }
    }

    pub(crate) fn inject_garbage(&mut self, n: usize) {
        match self {
            Backend::Core(s) => s.inject_garbage(n),
            Backend::Board(b) => b.inject_garbage(n),
        }
    }

    pub(crate) fn reset_device(&mut self) -> Result<(), VirtualError> {
        match self {
            Backend::Core(s) => {
                s.reset_device();
                Ok(())
            }
            Backend::Board(b) => b.reset_device(),
        }
    }
}
