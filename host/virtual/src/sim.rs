//! The in-process simulation: the control core and the plant on a simulated
//! clock, with the board's timing.
//!
//! # One control period (4 ms)
//! 1. the board samples the sensors at the start of the period;
//! 2. the core computes (`Device::tick`), which takes `compute_delay_us`
//!    (default 300 µs, as the MSP430 image: `sledge_core::io::OUTPUT_DELAY_US`);
//! 3. during that time the H-bridge still applies the previous outputs;
//! 4. the new outputs then hold for the rest of the period.
//!
//! So: `sample → tick → advance(old, delay) → advance(new, period − delay)`.
//! Host bytes are handed to the core as they arrive (the UART RX interrupt),
//! simulation controls the core acknowledged are applied to the plant right
//! away, and the device's frames leave through a UART model at the
//! configured baud rate (or unlimited, for tests that want every frame).

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use sledge_core::io::{ActuatorOutputs, SensorInputs, CONTROL_PERIOD_US};
use sledge_core::model;
use sledge_core::{BurstSource, Device, DeviceConfig, Identity};
use sledge_plant::{OverrideError, Param, Plant, PlantOverrides, PlantParams};
use sledge_protocol::{
    encode, Accumulator, DeviceKind, DeviceMessage, FirmwareVersion, Frame, FrameError,
    HostMessage, BURST_SAMPLES, MAX_FRAME_LEN,
};

pub use sledge_plant::DEFAULT_COMPUTE_DELAY_US;
/// Delay of a burst's first current sample after the step reaches the
/// motor, µs: the middle of the first PWM period, where the board's ADC
/// strobe (TB1, mid on-time) samples at full duty.
pub const BURST_FIRST_SAMPLE_US: u32 = 25;
/// Time between burst samples, µs: one per 50 µs PWM period, as the board.
pub const BURST_INTERVAL_US: u32 = 50;

/// The samples of the last burst (`Command::CaptureBurst`), taken from
/// the plant's current sensor at the exact sample instants.
#[derive(Debug, Clone, Copy, Default)]
struct BurstSamples {
    current_ma: Option<[i16; BURST_SAMPLES as usize]>,
}

impl BurstSource for BurstSamples {
    fn timing(&self) -> Option<(i32, u32)> {
        self.current_ma.map(|_| {
            (
                (BURST_FIRST_SAMPLE_US * 1_000) as i32,
                BURST_INTERVAL_US * 1_000,
            )
        })
    }
    fn current_ma(&self, index: u8) -> i16 {
        self.current_ma
            .and_then(|c| c.get(usize::from(index)).copied())
            .unwrap_or(0)
    }
}

pub use sledge_protocol::DEFAULT_BAUD;

/// Everything a simulation is made of.
#[derive(Debug, Clone)]
pub struct SimConfig {
    pub plant: PlantParams,
    /// Seeds the plant (noise, friction map) and injected garbage.
    pub seed: u64,
    /// Time from the sample to the new outputs, µs; must be below 4,000.
    pub compute_delay_us: u32,
    pub device_id: u32,
    /// Core configuration (homing, slot pitch, controller, watchdog, rate).
    pub device: DeviceConfig,
    /// UART rate, baud; `None` hands every frame out in the period it is
    /// produced (no link limit).
    pub baud: Option<u32>,
    /// Encoder resolution study: the core sees a sensor of the plant's
    /// resolution (`plant.encoder_counts_per_rev`) in its own units (see
    /// [`EncoderView`]). Off: the core reads the plant's counts as if they
    /// were its own 1,000 per revolution (a mismatch test).
    pub encoder_study: bool,
    /// Serve the emulated board (this MSP430 image in `msp430-emu`, the
    /// plant on its pins) instead of the host-compiled core. Only the PTY
    /// server and [`crate::board::BoardSim`] read it.
    pub board_image: Option<std::path::PathBuf>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            plant: PlantParams::default(),
            seed: 0,
            compute_delay_us: DEFAULT_COMPUTE_DELAY_US,
            device_id: 0x5EED_0001,
            device: DeviceConfig::default(),
            baud: Some(DEFAULT_BAUD),
            encoder_study: false,
            board_image: None,
        }
    }
}

impl SimConfig {
    /// Plant and core agree on the slot pitch; use this after changing
    /// `plant.slot_pitch_m`.
    pub fn with_slot_pitch_m(mut self, pitch_m: f64) -> Self {
        self.plant.slot_pitch_m = pitch_m;
        self.device.slot_pitch_um = (pitch_m * 1e6).round().clamp(0.0, f64::from(u32::MAX)) as u32;
        self
    }

    /// The built-in device of a run: `sledge-bench virtual`'s defaults
    /// ([`PlantParams::bench`]), the run's seed and its plant settings.
    pub fn of_plan(seed: u64, plant: &PlantOverrides) -> Result<Self, OverrideError> {
        let bench = PlantParams::bench();
        SimConfig {
            plant: bench.clone(),
            seed,
            ..SimConfig::default()
        }
        .with_slot_pitch_m(bench.slot_pitch_m)
        .with_overrides(plant)
    }

    /// Applies plant variations (see `sledge_plant::PlantOverrides`) on top
    /// of this configuration: plant parameters, the compute delay, the slot
    /// pitch of plant and core, and whether the core follows the encoder.
    pub fn with_overrides(mut self, o: &PlantOverrides) -> Result<Self, OverrideError> {
        o.apply(&mut self.plant, &mut self.compute_delay_us)?;
        if o.get(Param::SlotPitch).is_some() {
            let pitch_m = self.plant.slot_pitch_m;
            self = self.with_slot_pitch_m(pitch_m);
        }
        if o.get(Param::EncoderCounts).is_some() {
            self.encoder_study = true;
        } else if o.get(Param::PlantEncoderCounts).is_some() {
            self.encoder_study = false;
        }
        Ok(self)
    }

    fn identity(&self) -> Identity {
        Identity {
            device_id: self.device_id,
            device_kind: DeviceKind::Virtual,
            build_id: build_id(),
            firmware_version: firmware_version(),
        }
    }
}

/// The crate version as the firmware version of the virtual device.
pub fn firmware_version() -> FirmwareVersion {
    let mut it = env!("CARGO_PKG_VERSION")
        .split('.')
        .map(|s| s.parse::<u8>().unwrap_or(0));
    FirmwareVersion {
        major: it.next().unwrap_or(0),
        minor: it.next().unwrap_or(0),
        patch: it.next().unwrap_or(0),
    }
}

/// First 32 bits of `SLEDGE_BUILD_ID` (hex git revision) at build time, or 0.
pub fn build_id() -> u32 {
    option_env!("SLEDGE_BUILD_ID")
        .and_then(|s| u32::from_str_radix(s.get(..8).unwrap_or(s), 16).ok())
        .unwrap_or(0)
}

/// How the core sees an encoder of another resolution in a resolution
/// study: the plant's counts scaled to the core's 1,000 per revolution, the
/// capture times (real µs) untouched. The core's M/T estimator computes
/// `Δcount · m_per_count / window`, so position and speed are what a core
/// built for the plant's resolution would compute, up to rounding, from the
/// plant encoder's information (its quantisation, its edge timing). One
/// difference is left: without an edge in a period the core bounds the
/// speed by one of *its* counts per `since_edge`, a coarser encoder's core
/// by one of its own (it would decay faster).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EncoderView {
    /// Core counts per plant count.
    ratio: f64,
}

impl EncoderView {
    /// `None` when the resolutions agree (nothing to translate).
    pub fn new(plant_counts_per_rev: u32) -> Option<Self> {
        let core = model::ENCODER_COUNTS_PER_REV;
        (plant_counts_per_rev != core && plant_counts_per_rev > 0).then(|| EncoderView {
            ratio: f64::from(core) / f64::from(plant_counts_per_rev),
        })
    }

    pub fn translate(&self, s: SensorInputs) -> SensorInputs {
        SensorInputs {
            encoder_count: (f64::from(s.encoder_count) * self.ratio).round() as i32,
            ..s
        }
    }
}

/// The device's UART transmitter: bytes leave at `baud / 10` per second;
/// the next frame is fetched from the core when the previous one is out,
/// as the firmware's TX interrupt does.
#[derive(Debug, Clone)]
struct UartTx {
    bytes_per_period: Option<f64>,
    budget: f64,
    pending: std::collections::VecDeque<u8>,
    /// Frames as values ([`Simulation::set_frame_values`]): what is on the
    /// line, in order, as byte counts still to send and what they are.
    line: std::collections::VecDeque<(usize, OnLine)>,
}

/// What a run of bytes on the line is, in values mode.
#[derive(Debug, Clone, Copy)]
enum OnLine {
    /// A frame: the host has this message once its last byte is out
    /// (`None`: the boot delimiter, a lone 0x00).
    Frame(Option<DeviceMessage>),
    /// Injected garbage: whether it holds a 0x00 (which ends whatever
    /// junk came before) and whether bytes follow its last 0x00 (glued to
    /// the next frame, which the host's decoder then drops).
    Garbage { zero: bool, tail: bool },
}

/// What the plant really did when the board sampled it for one tick
/// (sim-only ground truth; a real board has nothing like it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// The core tick whose telemetry was sampled at the same instant.
    pub tick: u32,
    pub position_m: f64,
    pub speed_m_s: f64,
    pub current_a: f64,
    pub end_stop: bool,
}

/// The core and the plant on one simulated clock.
pub struct Simulation {
    config: SimConfig,
    device: Device,
    plant: Plant,
    outputs: ActuatorOutputs,
    inputs: SensorInputs,
    periods: u64,
    uart: UartTx,
    out: Vec<u8>,
    frame_buf: [u8; MAX_FRAME_LEN],
    garbage_rng: Pcg64,
    host_seq: u16,
    decoder: Accumulator,
    encoder_view: Option<EncoderView>,
    /// Ground truth per period, when asked for ([`Simulation::record_truth`]).
    truth: Option<Vec<Truth>>,
    /// The host asked for truth frames (`SimCommand::SetTruth`).
    truth_frames: bool,
    /// Truth frames waiting for a frame boundary on the line.
    truth_out: Vec<u8>,
    /// Frames as values, not bytes ([`Simulation::set_frame_values`]).
    frame_values: bool,
    /// Messages whose last byte has left the UART (values mode).
    delivered: Vec<DeviceMessage>,
    /// Truth frames waiting for a frame boundary (values mode).
    truth_values: Vec<DeviceMessage>,
    /// Bytes of truth frames waiting (values mode; the same bound as `truth_out`).
    truth_values_len: usize,
    /// Garbage ended mid-frame: the host decodes the next frame glued to
    /// it and drops it (values mode; what the byte stream would do).
    garbled: bool,
    /// The last burst's samples.
    burst: BurstSamples,
}

impl Simulation {
    pub fn new(config: SimConfig) -> Self {
        let mut config = config;
        config.compute_delay_us = config.compute_delay_us.min(CONTROL_PERIOD_US);
        // The simulation samples bursts (`BurstSamples`).
        config.device.burst_capture = true;
        let device = Device::with_config(config.identity(), config.device);
        let plant = Plant::new(config.plant.clone(), config.seed);
        let bytes_per_period = config
            .baud
            .map(|b| f64::from(b) / 10.0 * f64::from(CONTROL_PERIOD_US) * 1e-6);
        Self {
            device,
            plant,
            outputs: ActuatorOutputs::default(),
            inputs: SensorInputs::default(),
            periods: 0,
            uart: UartTx {
                bytes_per_period,
                budget: 0.0,
                pending: Default::default(),
                line: Default::default(),
            },
            out: Vec::new(),
            frame_buf: [0; MAX_FRAME_LEN],
            garbage_rng: Pcg64::seed_from_u64(config.seed ^ 0x6a7b_a6e0),
            host_seq: 0,
            decoder: Accumulator::new(),
            truth: None,
            truth_frames: false,
            truth_out: Vec::new(),
            frame_values: false,
            delivered: Vec::new(),
            truth_values: Vec::new(),
            truth_values_len: 0,
            garbled: false,
            burst: BurstSamples::default(),
            encoder_view: config
                .encoder_study
                .then(|| EncoderView::new(config.plant.encoder_counts_per_rev))
                .flatten(),
            config,
        }
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// One 4 ms control period (see module docs).
    pub fn step_period(&mut self) {
        self.inputs = self.plant.sample();
        if let Some(v) = &self.encoder_view {
            self.inputs = v.translate(self.inputs);
        }
        if self.truth.is_some() || self.truth_frames {
            let st = self.plant.state();
            let t = Truth {
                // `tick` below advances the core's counter by one.
                tick: self.device.tick_count().wrapping_add(1),
                position_m: st.position_m,
                speed_m_s: st.speed_m_s,
                current_a: st.current_a,
                end_stop: st.end_stop.is_some(),
            };
            if let Some(log) = &mut self.truth {
                log.push(t);
            }
            if self.truth_frames {
                self.queue_truth_frame(&t);
            }
        }
        let new = self.device.tick(&self.inputs);
        let delay = self.config.compute_delay_us;
        if self.device.burst_stepping() {
            self.plant.advance(&self.outputs, delay);
            self.sample_burst(&new, CONTROL_PERIOD_US - delay);
        } else {
            self.plant
                .advance_period(&self.outputs, delay, &new, CONTROL_PERIOD_US - delay);
        }
        self.outputs = new;
        self.apply_sim_commands();
        self.periods += 1;
        self.transmit();
        self.flush_truth();
    }

    /// The rest of a period whose outputs are a burst's step: the plant's
    /// current sensor read at each sample instant.
    fn sample_burst(&mut self, step: &ActuatorOutputs, rest_us: u32) {
        let mut c = [0i16; BURST_SAMPLES as usize];
        let mut at = 0;
        for (k, slot) in (0u32..).zip(c.iter_mut()) {
            let t = BURST_FIRST_SAMPLE_US + k * BURST_INTERVAL_US;
            self.plant.advance(step, t - at);
            at = t;
            *slot = self.plant.current_reading_ma();
        }
        self.plant.advance(step, rest_us.saturating_sub(at));
        self.burst.current_ma = Some(c);
    }

    /// One sim-only truth frame (seq 0: outside the device's numbered
    /// stream), sent at the next frame boundary.
    fn queue_truth_frame(&mut self, t: &Truth) {
        let clamp_i32 = |v: f64| v.round().clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
        let msg = DeviceMessage::Truth(sledge_protocol::PlantTruth {
            tick: t.tick,
            position_um: clamp_i32(t.position_m * 1e6),
            speed_um_s: clamp_i32(t.speed_m_s * 1e6),
            current_ma: (t.current_a * 1e3)
                .round()
                .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16,
            end_stop: t.end_stop,
        });
        let mut buf = [0u8; MAX_FRAME_LEN];
        if let Ok(n) = encode(0, &msg, &mut buf) {
            // A host that stopped reading must not grow this without bound.
            if self.frame_values {
                if self.truth_values_len < 64 * MAX_FRAME_LEN {
                    self.truth_values.push(msg);
                    self.truth_values_len += n;
                }
            } else if self.truth_out.len() < 64 * MAX_FRAME_LEN {
                self.truth_out.extend_from_slice(&buf[..n]);
            }
        }
    }

    /// Truth frames go out between the device's frames, never inside one,
    /// and outside its UART budget: the board's own timing is unchanged.
    fn flush_truth(&mut self) {
        if self.frame_values {
            if !self.truth_values.is_empty() && self.uart.line.is_empty() {
                self.truth_values_len = 0;
                for m in std::mem::take(&mut self.truth_values) {
                    self.deliver(m);
                }
            }
            return;
        }
        if !self.truth_out.is_empty() && self.uart.pending.is_empty() {
            self.out.append(&mut self.truth_out);
        }
    }

    /// Hands the device's frames to the host as values instead of bytes
    /// ([`Simulation::take_values_into`]), with the same UART timing: a
    /// message arrives in the period its last byte leaves the line, as the
    /// host's decoder would have it. Saves encoding's inverse (COBS, CRC,
    /// postcard) per frame for in-process hosts such as the sweeps' lock
    /// step; the device still encodes every frame (its length is the
    /// line time). Switch it before the first period.
    pub fn set_frame_values(&mut self, on: bool) {
        self.frame_values = on;
    }

    /// Messages that arrived since the last call (values mode), appended.
    pub fn take_values_into(&mut self, into: &mut Vec<DeviceMessage>) {
        if into.is_empty() {
            // The same, without copying the messages (64 B each).
            std::mem::swap(into, &mut self.delivered);
        } else {
            into.append(&mut self.delivered);
        }
    }

    /// A whole frame reached the host (values mode).
    fn deliver(&mut self, m: DeviceMessage) {
        if std::mem::take(&mut self.garbled) {
            return;
        }
        self.delivered.push(m);
    }

    /// The last byte of the line's head left (values mode).
    fn line_head_done(&mut self) {
        match self.uart.line.pop_front() {
            Some((_, OnLine::Frame(Some(m)))) => self.deliver(m),
            // The delimiter ends any junk before it.
            Some((_, OnLine::Frame(None))) => self.garbled = false,
            Some((_, OnLine::Garbage { zero, tail })) => self.garbage_done(zero, tail),
            None => {}
        }
    }

    fn garbage_done(&mut self, zero: bool, tail: bool) {
        self.garbled = if zero { tail } else { self.garbled || tail };
    }

    /// Starts (or stops) keeping the plant's ground truth of every period.
    pub fn record_truth(&mut self, on: bool) {
        self.truth = on.then(Vec::new);
    }

    /// Ground truth recorded since the last call.
    pub fn take_truth(&mut self) -> Vec<Truth> {
        self.truth.as_mut().map(std::mem::take).unwrap_or_default()
    }

    /// Runs `n` control periods.
    pub fn run_periods(&mut self, n: u64) {
        for _ in 0..n {
            self.step_period();
        }
    }

    /// Runs until `done` holds (checked after every period) or `max_periods`
    /// have passed; returns whether `done` held.
    pub fn run_until(
        &mut self,
        max_periods: u64,
        mut done: impl FnMut(&Simulation) -> bool,
    ) -> bool {
        for _ in 0..max_periods {
            self.step_period();
            if done(self) {
                return true;
            }
        }
        false
    }

    /// Bytes from the host, delivered to the core at once.
    pub fn receive(&mut self, bytes: &[u8]) {
        self.device.receive(bytes);
        self.apply_sim_commands();
    }

    /// Encodes `msg` with the next host sequence number and delivers it;
    /// returns the sequence number used.
    pub fn send(&mut self, msg: &HostMessage) -> Result<u16, FrameError> {
        let seq = self.host_seq;
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(seq, msg, &mut buf)?;
        self.host_seq = self.host_seq.wrapping_add(1);
        self.receive(&buf[..n]);
        Ok(seq)
    }

    /// Sends everything the core has queued at once, whatever the baud
    /// rate, without a tick: lock step before the host's first Ping (the
    /// handshake's `Ack` and `Hello`, while the clock holds). The line is
    /// idle afterwards, as it would be after a pause of the right length.
    pub fn transmit_now(&mut self) {
        if self.frame_values {
            while !self.uart.line.is_empty() {
                self.line_head_done();
            }
            while let Some((_, m)) = self.poll_value() {
                self.line_head_done_for(m);
            }
            self.uart.budget = 0.0;
            return;
        }
        self.out.extend(self.uart.pending.drain(..));
        while let Some(n) = self
            .device
            .poll_transmit_from(&mut self.frame_buf, &self.burst)
        {
            self.out.extend_from_slice(&self.frame_buf[..n]);
        }
        self.uart.budget = 0.0;
    }

    /// Device → host bytes produced since the last call.
    pub fn take_output(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.out)
    }

    /// Device → host bytes waiting, without taking them.
    pub fn output_len(&self) -> usize {
        self.out.len()
    }

    /// Takes the output and decodes it (partial frames stay buffered). Use
    /// either this or [`Simulation::take_output`] on one simulation: bytes
    /// taken raw never reach the decoder.
    pub fn take_messages(&mut self) -> Vec<Result<Frame<DeviceMessage>, FrameError>> {
        let out = std::mem::take(&mut self.out);
        self.decoder.feed::<DeviceMessage>(&out).collect()
    }

    /// Puts `n` random bytes into the device → host stream after the frame
    /// being sent (a glitching cable).
    pub fn inject_garbage(&mut self, n: usize) {
        let bytes: Vec<u8> = (0..n).map(|_| self.garbage_rng.gen()).collect();
        if self.frame_values {
            if bytes.is_empty() {
                return;
            }
            let zero = bytes.contains(&0);
            let tail = bytes.last() != Some(&0);
            match self.uart.bytes_per_period {
                // After the frame being sent, as in the byte stream.
                Some(_) => self
                    .uart
                    .line
                    .push_back((bytes.len(), OnLine::Garbage { zero, tail })),
                None => self.garbage_done(zero, tail),
            }
            return;
        }
        match self.uart.bytes_per_period {
            Some(_) => self.uart.pending.extend(bytes),
            None => self.out.extend(bytes),
        }
    }

    /// Reboots the MCU: a new core (which homes and says Hello again), the
    /// encoder count and capture registers cleared; the mechanics carry on
    /// and the outputs go to their reset state. The reboot happens at a
    /// frame boundary (the frame on the wire finishes first): a cut frame
    /// would glue onto the boot `Hello` and lose it, since frames carry no
    /// leading delimiter.
    pub fn reset_device(&mut self) {
        self.device = Device::with_config(self.config.identity(), self.config.device);
        self.plant.reboot_board();
        self.outputs = ActuatorOutputs::default();
    }

    pub fn device(&self) -> &Device {
        &self.device
    }
    pub fn device_mut(&mut self) -> &mut Device {
        &mut self.device
    }
    pub fn plant(&self) -> &Plant {
        &self.plant
    }
    pub fn plant_mut(&mut self) -> &mut Plant {
        &mut self.plant
    }
    /// Outputs the core returned in the last period.
    pub fn outputs(&self) -> ActuatorOutputs {
        self.outputs
    }
    /// Sensor sample the core got in the last period.
    pub fn inputs(&self) -> SensorInputs {
        self.inputs
    }
    /// Control periods run.
    pub fn periods(&self) -> u64 {
        self.periods
    }
    /// Simulated time, µs.
    pub fn time_us(&self) -> u64 {
        self.plant.time_us()
    }

    fn apply_sim_commands(&mut self) {
        while let Some(cmd) = self.device.take_sim_command() {
            tracing::debug!(?cmd, "sim command");
            if let sledge_protocol::SimCommand::SetTruth { on } = cmd {
                self.truth_frames = on;
                if !on {
                    self.truth_out.clear();
                }
            }
            self.plant.apply(&cmd);
        }
    }

    /// The device's next frame as its length and what it is (values mode).
    fn poll_value(&mut self) -> Option<(usize, OnLine)> {
        let (n, msg) = self.device.poll_transmit_value_from(&self.burst)?;
        Some((n, OnLine::Frame(msg)))
    }

    /// A frame that went out whole at once (values mode).
    fn line_head_done_for(&mut self, what: OnLine) {
        self.uart.line.push_front((0, what));
        self.line_head_done();
    }

    /// [`Simulation::transmit`] with frames as values: the same budget and
    /// byte counts, no bytes.
    fn transmit_values(&mut self) {
        let Some(bpp) = self.uart.bytes_per_period else {
            while !self.uart.line.is_empty() {
                self.line_head_done();
            }
            while let Some((_, what)) = self.poll_value() {
                self.line_head_done_for(what);
            }
            return;
        };
        self.uart.budget += bpp;
        loop {
            if self.uart.line.is_empty() {
                match self.poll_value() {
                    // Out whole within the budget (most frames): what
                    // queueing it and sending it below would do, without
                    // moving the message through the line queue.
                    Some((n, what)) if n > 0 && self.uart.budget as usize >= n => {
                        self.uart.budget -= n as f64;
                        match what {
                            OnLine::Frame(Some(m)) => self.deliver(m),
                            OnLine::Frame(None) => self.garbled = false,
                            OnLine::Garbage { zero, tail } => self.garbage_done(zero, tail),
                        }
                        continue;
                    }
                    Some(entry) => self.uart.line.push_back(entry),
                    None => {
                        // An idle line does not save up time.
                        self.uart.budget = self.uart.budget.min(1.0);
                        return;
                    }
                }
            }
            let Some(head) = self.uart.line.front_mut() else {
                return;
            };
            // The budget is never negative: truncation is its floor.
            let k = (self.uart.budget as usize).min(head.0);
            if k == 0 {
                return;
            }
            head.0 -= k;
            self.uart.budget -= k as f64;
            if head.0 == 0 {
                self.line_head_done();
            }
        }
    }

    fn transmit(&mut self) {
        if self.frame_values {
            self.transmit_values();
            return;
        }
        let Some(bpp) = self.uart.bytes_per_period else {
            while let Some(n) = self
                .device
                .poll_transmit_from(&mut self.frame_buf, &self.burst)
            {
                self.out.extend_from_slice(&self.frame_buf[..n]);
            }
            return;
        };
        self.uart.budget += bpp;
        loop {
            if self.uart.pending.is_empty() {
                match self
                    .device
                    .poll_transmit_from(&mut self.frame_buf, &self.burst)
                {
                    Some(n) => self.uart.pending.extend(&self.frame_buf[..n]),
                    None => {
                        // An idle line does not save up time.
                        self.uart.budget = self.uart.budget.min(1.0);
                        return;
                    }
                }
            }
            let k = (self.uart.budget as usize).min(self.uart.pending.len());
            if k == 0 {
                return;
            }
            self.out.extend(self.uart.pending.drain(..k));
            self.uart.budget -= k as f64;
        }
    }
}
