//! A [`RunPlan`] executed in process, in lock step with the virtual device:
//! the same core, plant and UART model as behind the PTY, the same frames
//! through the same [`Collector`], the host's side played period by period
//! without a pseudo-terminal, a socket or a clock. The result is the
//! [`RunData`] the PTY runner would have collected (up to where in a 4 ms
//! period a host command lands), judged by the same evaluator.
//!
//! The host side is the PTY runner's own step executor (`sledge_judge::steps`):
//! full telemetry, Reset if faulted, wait for homing, the plan's
//! `sim_setup`, then every step with its timeout in device time; a
//! timed-out step ends with an `EmergencyStop`, as over the link.
//!
//! Host frames go through the virtual device's own lock-step [`Gate`], as
//! the runner's do over the PTY (`Runner::command_lockstep` and the link's
//! heartbeats): a Ping every `LOCKSTEP_GRANT_EVERY_TICKS` telemetry ticks
//! read, every command anchored at the tick the host has judged up to and
//! handed to the core `LOCKSTEP_LEAD_TICKS` later. So a run here and its
//! reproduce command over the PTY give the same frames, tick for tick.

use sledge_protocol::{Command, DeviceMessage, HostMessage};
use sledge_virtual::{
    Gate, SimConfig, Simulation, LOCKSTEP_GRANT_EVERY_TICKS, LOCKSTEP_LEAD_TICKS,
};

use sledge_judge::collector::Collector;
use sledge_judge::eval::{Reply, RunData, StepOutcome};
use sledge_judge::plan::RunPlan;

/// Periods to wait for an Ack (1 s of device time; the link retries for
/// ~0.5 s wall at its default, a device that has not answered in a second of
/// its own time is not going to).
const ACK_TIMEOUT_PERIODS: u32 = 250;

/// What the host side drives period by period: the host-compiled core
/// with its plant ([`Simulation`]), or the emulated board
/// (`super::board::Board`).
pub trait Device {
    /// One control period; an error is the device failing (the emulator
    /// stopping), which ends the run.
    fn step_period(&mut self) -> Result<(), String>;
    /// The core's tick, as the lock-step gate counts it.
    fn core_tick(&self) -> u32;
    /// Host bytes, onto the device's line.
    fn receive(&mut self, bytes: &[u8]);
    /// The device's bytes since the last call.
    fn take_output(&mut self) -> Vec<u8>;
    /// The device's frames since the last call, decoded.
    fn take_values_into(&mut self, into: &mut Vec<DeviceMessage>);
    /// Device time, µs.
    fn time_us(&self) -> u64;
    /// Before the host's first Ping: send what is queued (the boot Hello).
    fn transmit_now(&mut self);
}

impl Device for Simulation {
    fn step_period(&mut self) -> Result<(), String> {
        Simulation::step_period(self);
        Ok(())
    }
    fn core_tick(&self) -> u32 {
        self.device().tick_count()
    }
    fn receive(&mut self, bytes: &[u8]) {
        Simulation::receive(self, bytes);
    }
    fn take_output(&mut self) -> Vec<u8> {
        Simulation::take_output(self)
    }
    fn take_values_into(&mut self, into: &mut Vec<DeviceMessage>) {
        Simulation::take_values_into(self, into);
    }
    fn time_us(&self) -> u64 {
        Simulation::time_us(self)
    }
    fn transmit_now(&mut self) {
        Simulation::transmit_now(self);
    }
}

/// What the host side needs per run, and the bytes it saw (for MCAP).
pub struct Lockstep<D: Device = Simulation> {
    sim: D,
    /// The device failed (the emulated board's CPU stopped): the run ends.
    fault: Option<String>,
    col: Collector,
    /// `(seq, reply)` of answers not yet claimed.
    answers: Vec<(u16, Reply)>,
    /// Every device→host byte, in order, if asked for (worst-run MCAP).
    pub rx_log: Option<Vec<(u64, Vec<u8>)>>,
    /// Every host→device frame with the device time it was sent, µs.
    pub tx_log: Option<Vec<(u64, Vec<u8>)>>,
    period_us: u32,
    decoder_for_log: sledge_protocol::Accumulator,
    /// Ask for truth frames (`with_truth`).
    truth: bool,
    /// The device's messages the host side has not read yet, from
    /// `values[read..]` (answers are picked out as they arrive, as the
    /// link task does; the runner reads the rest frame by frame).
    values: Vec<DeviceMessage>,
    read: usize,
    /// Host frames until the tick they reach the core at.
    gate: Gate,
    /// Sequence number of the next host frame (Pings take one each, as
    /// over the link).
    seq: u16,
    /// The telemetry tick the last heartbeat fell due at (the link's pace).
    heartbeat: Option<u32>,
    /// The tick after which the last command reached the core.
    applied: Option<u32>,
    /// The first tick the core ran past the gate's lead: over the PTY the
    /// device would have waited there for good.
    overran: Option<u32>,
}

impl Lockstep<Simulation> {
    pub fn new(config: SimConfig, keep_bytes: bool) -> Self {
        let mut sim = Simulation::new(config);
        // Without a recording nothing needs the bytes: the frames arrive as
        // values, at the same device times.
        sim.set_frame_values(!keep_bytes);
        Lockstep::on(sim, keep_bytes)
    }

    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }
}

impl<D: Device> Lockstep<D> {
    /// The host side of a run on `sim`; `keep_bytes` logs the wire bytes.
    pub fn on(sim: D, keep_bytes: bool) -> Self {
        let mut col = Collector::new(None);
        // A fast travel from power-up is ~1,300 periods of telemetry: room
        // for it at once instead of a dozen copies as the vector grows.
        col.data.telemetry.reserve(2_048);
        Lockstep {
            sim,
            fault: None,
            values: Vec::new(),
            read: 0,
            col,
            answers: Vec::new(),
            rx_log: keep_bytes.then(Vec::new),
            tx_log: keep_bytes.then(Vec::new),
            period_us: sledge_core::io::CONTROL_PERIOD_US,
            decoder_for_log: sledge_protocol::Accumulator::new(),
            truth: false,
            gate: Gate::new(),
            seq: 0,
            heartbeat: None,
            applied: None,
            overran: None,
        }
    }

    /// Also ask the device for the plant's ground truth (truth frames, as
    /// over the PTY: in `RunData::truth` and in a worst-run recording),
    /// which the evaluator then judges too. Off by default: it costs the
    /// sweeps' throughput.
    pub fn with_truth(mut self) -> Self {
        self.truth = true;
        self
    }

    /// The device.
    pub fn device(&self) -> &D {
        &self.sim
    }

    /// Simulated time so far, s.
    pub fn sim_seconds(&self) -> f64 {
        self.sim.time_us() as f64 * 1e-6
    }

    /// One period of the device; what it sent waits to be read.
    fn period(&mut self) {
        if self.fault.is_some() {
            return;
        }
        let tick = self.sim.core_tick();
        if self.overran.is_none() && self.gate.started() && !self.gate.may_run(tick) {
            self.overran = Some(tick);
        }
        if let Err(e) = self.sim.step_period() {
            self.fault = Some(e);
            return;
        }
        for f in self.gate.due(self.sim.core_tick()) {
            self.sim.receive(&f);
        }
        self.take_output();
    }

    /// What the device sent since the last call, queued for the host side;
    /// answers are noted at once.
    fn take_output(&mut self) {
        if self.read == self.values.len() {
            self.values.clear();
            self.read = 0;
        }
        let from = self.values.len();
        if self.rx_log.is_some() {
            // The raw bytes, before decoding (the recorder's /raw/rx).
            let out = self.sim.take_output();
            if !out.is_empty() {
                let t = self.sim.time_us();
                let mut acc = std::mem::take(&mut self.decoder_for_log);
                self.values
                    .extend(acc.feed::<DeviceMessage>(&out).flatten().map(|f| f.message));
                self.decoder_for_log = acc;
                if let Some(log) = &mut self.rx_log {
                    log.push((t, out));
                }
            }
        } else {
            self.sim.take_values_into(&mut self.values);
        }
        for m in &self.values[from..] {
            match m {
                DeviceMessage::Ack(a) => self.answers.push((a.seq, Reply::Ack)),
                DeviceMessage::Nack(n) => self.answers.push((n.seq, Reply::Nack(n.reason))),
                _ => {}
            }
        }
    }

    /// Reads the next message (running periods until there is one, at
    /// most `periods_left` of them); false if none came.
    fn read_one(&mut self, periods_left: &mut u32) -> bool {
        while self.read == self.values.len() {
            if *periods_left == 0 || self.fault.is_some() {
                return false;
            }
            *periods_left -= 1;
            self.period();
        }
        let m = self.values[self.read];
        self.read += 1;
        self.push(m);
        true
    }

    fn push(&mut self, m: DeviceMessage) {
        match m {
            DeviceMessage::Hello(h) if h.control_period_us > 0 => {
                self.period_us = h.control_period_us;
            }
            // The link's heartbeat: a Ping of each tick read that is
            // LOCKSTEP_GRANT_EVERY_TICKS past the last one.
            DeviceMessage::Telemetry(t)
                if self
                    .heartbeat
                    .is_none_or(|l| t.tick.wrapping_sub(l) >= LOCKSTEP_GRANT_EVERY_TICKS) =>
            {
                self.heartbeat = Some(t.tick);
                self.ping(t.tick);
            }
            _ => {}
        }
        self.col.push(&m);
    }

    /// A Ping of `nonce`: encoded only if the gate hands it to the core.
    fn ping(&mut self, nonce: u32) {
        let seq = self.take_seq();
        if self.gate.ping(nonce) {
            self.enqueue(seq, &HostMessage::Command(Command::Ping { nonce }));
        }
    }

    fn take_seq(&mut self) -> u16 {
        let seq = self.seq;
        self.seq = seq.wrapping_add(1);
        seq
    }

    fn enqueue(&mut self, seq: u16, msg: &HostMessage) {
        let mut buf = [0u8; sledge_protocol::MAX_FRAME_LEN];
        // Every message the plans use encodes (the protocol's size tests).
        let Ok(n) = sledge_protocol::encode(seq, msg, &mut buf) else {
            return;
        };
        if let Some(log) = &mut self.tx_log {
            log.push((self.sim.time_us(), buf[..n].to_vec()));
        }
        self.gate.enqueue(buf[..n].to_vec());
        if !self.gate.started() {
            // Before the first Ping the gate hands frames over at once.
            for f in self.gate.due(self.sim.core_tick()) {
                self.sim.receive(&f);
            }
        }
    }

    /// The tick the host has judged up to: the last telemetry read, or
    /// where the last command was applied if later (`Runner::now`).
    fn now(&self) -> Option<u32> {
        match (self.col.last_tick(), self.applied) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }

    /// Sends and waits (in device time) for its answer, as
    /// `Runner::command_lockstep` does over the PTY: a Ping of the tick
    /// the host has judged up to, the command right behind it, both handed
    /// to the core `LOCKSTEP_LEAD_TICKS` later; frames are read up to that
    /// tick and no further, whenever the answer comes.
    fn exchange(&mut self, msg: HostMessage) -> Reply {
        let anchor = match (self.now(), self.gate.anchor()) {
            (Some(a), Some(b)) => a.max(b),
            (Some(a), None) => a,
            (None, Some(b)) => b,
            (None, None) => 0,
        };
        self.ping(anchor);
        let seq = self.take_seq();
        self.answers.clear();
        self.enqueue(seq, &msg);
        let reset = matches!(msg, HostMessage::Command(Command::Reset));
        let applied = anchor.saturating_add(LOCKSTEP_LEAD_TICKS);
        let mut periods_left = ACK_TIMEOUT_PERIODS + LOCKSTEP_LEAD_TICKS;
        let answer = loop {
            let answer = self
                .answers
                .iter()
                .find(|(s, _)| *s == seq)
                .map(|(_, r)| *r);
            let caught_up = reset || self.col.last_tick().is_some_and(|t| t >= applied);
            match (answer, caught_up) {
                (Some(r), true) => break Some(r),
                (_, false) => {
                    if !self.read_one(&mut periods_left) {
                        break answer;
                    }
                }
                (None, true) => {
                    // The link task sees the answer; the runner reads on
                    // only after it.
                    if periods_left == 0 || self.fault.is_some() {
                        break None;
                    }
                    periods_left -= 1;
                    self.period();
                }
            }
        };
        let Some(r) = answer else {
            return Reply::NoReply;
        };
        if reset {
            // The device's ticks start again.
            self.applied = None;
            self.col.device_reset();
        } else {
            self.applied = Some(applied);
        }
        r
    }

    fn ticks(&self, ms: u32) -> u64 {
        (u64::from(ms) * 1000).div_ceil(u64::from(self.period_us.max(1)))
    }

    /// Reads frames until `done` holds or `device_ms` of device time have
    /// passed since the tick judged up to (`Runner::pump` in lock step).
    fn pump_now(&mut self, device_ms: u32, mut done: impl FnMut(&Collector) -> bool) -> bool {
        let start = self.now();
        let limit = self.ticks(device_ms);
        // A device that sends nothing at all: as long as the PTY runner's
        // wall bound would give it at full speed, and no longer.
        let mut periods_left = u32::try_from(limit)
            .unwrap_or(u32::MAX)
            .saturating_mul(3)
            .saturating_add(750);
        loop {
            if done(&self.col) {
                return true;
            }
            if let (Some(s), Some(now)) = (start.or(self.col.last_tick()), self.col.last_tick()) {
                if u64::from(now.wrapping_sub(s)) >= limit {
                    return false;
                }
            }
            if !self.read_one(&mut periods_left) {
                return false;
            }
        }
    }

    /// Executes `plan` from power-up and returns what was collected.
    pub fn run(mut self, plan: &RunPlan) -> (RunData, Self) {
        let mut outcomes: Vec<StepOutcome> = Vec::with_capacity(plan.steps.len());
        let bench_error = self.run_steps(plan, &mut outcomes).err();
        let bench_error = match self.fault.take() {
            Some(f) => Some(format!("the device stopped: {f}")),
            None => bench_error,
        };
        if bench_error.is_some() {
            self.exchange(HostMessage::Command(Command::EmergencyStop));
        }
        while outcomes.len() < plan.steps.len() {
            outcomes.push(StepOutcome::not_sent(outcomes.len() as u32));
        }
        let mut data = std::mem::take(&mut self.col.data);
        data.step_outcomes = outcomes;
        data.bench_error = bench_error.or_else(|| {
            self.overran.map(|t| {
                format!(
                    "lock step: the core ran tick {t} past the host's anchor + {LOCKSTEP_LEAD_TICKS} \
                     (over the PTY the device would have waited there for good)"
                )
            })
        });
        (data, self)
    }

    fn run_steps(&mut self, plan: &RunPlan, outcomes: &mut Vec<StepOutcome>) -> Result<(), String> {
        // The device holds its clock until the first Ping and sends its
        // boot Hello meanwhile, as behind the PTY.
        self.sim.transmit_now();
        self.take_output();
        // Nothing in it waits on anything but the simulation: done at once.
        futures::executor::block_on(sledge_judge::steps::run_steps(self, plan, outcomes))
    }
}

/// The PTY runner's steps, played period by period.
impl<D: Device> sledge_judge::steps::StepHost for Lockstep<D> {
    type Error = String;

    fn bench_error(why: String) -> String {
        why
    }

    fn collector(&self) -> &Collector {
        &self.col
    }

    fn period_us(&self) -> u32 {
        self.period_us
    }

    async fn command(&mut self, msg: HostMessage) -> Result<Reply, String> {
        Ok(self.exchange(msg))
    }

    async fn pump(
        &mut self,
        device_ms: u32,
        done: impl FnMut(&Collector) -> bool,
    ) -> Result<bool, String> {
        Ok(self.pump_now(device_ms, done))
    }

    fn wants_truth(&self) -> bool {
        self.truth
    }

    async fn stop_after_timeout(&mut self) -> Result<(), String> {
        self.exchange(HostMessage::Command(Command::EmergencyStop));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sledge_judge::eval::{evaluate, Verdict};
    use sledge_judge::plan::{controller_preset, SequenceKind};
    use sledge_judge::sequences::plan_for;
    use sledge_protocol::ModeRequest;

    #[test]
    fn fast_travel_in_lock_step_is_judged_like_over_the_pty() {
        let plan = plan_for(
            SequenceKind::FastTravel,
            ModeRequest::Fast,
            "pi-anti-windup",
            controller_preset("pi").unwrap(),
            1,
        )
        .unwrap();
        let (data, ls) = Lockstep::new(SimConfig::default(), false).run(&plan);
        assert!(data.bench_error.is_none(), "{:?}", data.bench_error);
        assert!(data.hello.is_some());
        let r = evaluate(&plan, &data, &plan.limits);
        assert_eq!(r.verdict, Verdict::Pass, "{:#?}", r.measurements);
        let t = r
            .measurements
            .iter()
            .find(|m| m.name.starts_with("travel_time[1->6]"))
            .unwrap();
        // recordings/fast-travel-pi-anti-windup.mcap (over the PTY): 0.752 s.
        assert!((0.70..0.78).contains(&t.value), "{}", t.value);
        assert!(ls.sim_seconds() > 1.5);
    }

    #[test]
    fn a_jammed_sledge_times_out_and_is_stopped() {
        let mut plan = plan_for(
            SequenceKind::FastTravel,
            ModeRequest::Fast,
            "pi-anti-windup",
            controller_preset("pi").unwrap(),
            1,
        )
        .unwrap();
        plan.sim_setup
            .push(sledge_protocol::SimCommand::InjectFault(
                sledge_protocol::SimFault::Jam,
            ));
        let (data, _) = Lockstep::new(SimConfig::default(), false).run(&plan);
        let r = evaluate(&plan, &data, &plan.limits);
        assert_ne!(r.verdict, Verdict::Pass, "{:#?}", r.measurements);
    }
}
