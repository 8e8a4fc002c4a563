//! A [`RunPlan`] executed in process, in lock step with the virtual device:
//! the same core, plant and UART model as behind the PTY, the same frames
//! through the same [`Collector`], the host's side played period by period
//! without a pseudo-terminal, a socket or a clock. The result is the
//! [`RunData`] the PTY runner would have collected (up to where in a 4 ms
//! period a host command lands), judged by the same evaluator.
//!
//! The host side is the PTY runner's own step executor (`crate::steps`):
//! full telemetry, Reset if faulted, wait for homing, the plan's
//! `sim_setup`, then every step with its timeout in device time; a `Ping`
//! every 25 periods, as the link's heartbeat, feeds the move watchdog; a
//! timed-out step ends with an `EmergencyStop`, as over the link.

use sledge_protocol::{Command, DeviceMessage, HostMessage};
use sledge_virtual::{SimConfig, Simulation};

use crate::eval::{Reply, RunData, StepOutcome};
use crate::plan::RunPlan;
use crate::runner::Collector;

/// Periods between heartbeats (the link pings every 25 ticks read).
const PING_EVERY_PERIODS: u64 = 25;
/// Periods to wait for an Ack (1 s of device time; the link retries for
/// ~0.5 s wall at its default, a device that has not answered in a second of
/// its own time is not going to).
const ACK_TIMEOUT_PERIODS: u32 = 250;

/// What the host side needs per run, and the bytes it saw (for MCAP).
pub struct Lockstep {
    sim: Simulation,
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
    /// The device's messages of one period (reused).
    values: Vec<DeviceMessage>,
}

impl Lockstep {
    pub fn new(config: SimConfig, keep_bytes: bool) -> Self {
        let mut sim = Simulation::new(config);
        // Without a recording nothing needs the bytes: the frames arrive as
        // values, at the same device times.
        sim.set_frame_values(!keep_bytes);
        let mut col = Collector::new(None);
        // A fast travel from power-up is ~1,300 periods of telemetry: room
        // for it at once instead of a dozen copies as the vector grows.
        col.data.telemetry.reserve(2_048);
        Lockstep {
            sim,
            values: Vec::new(),
            col,
            answers: Vec::new(),
            rx_log: keep_bytes.then(Vec::new),
            tx_log: keep_bytes.then(Vec::new),
            period_us: sledge_core::io::CONTROL_PERIOD_US,
            decoder_for_log: sledge_protocol::Accumulator::new(),
            truth: false,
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

    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    /// Simulated time so far, s.
    pub fn sim_seconds(&self) -> f64 {
        self.sim.time_us() as f64 * 1e-6
    }

    fn period(&mut self) {
        self.sim.step_period();
        if self.sim.periods().is_multiple_of(PING_EVERY_PERIODS) {
            let nonce = self.col.last_tick().unwrap_or(0);
            self.send(HostMessage::Command(Command::Ping { nonce }));
        }
        let t = self.sim.time_us();
        if self.rx_log.is_some() {
            // The raw bytes, before decoding (the recorder's /raw/rx).
            let out = self.sim.take_output();
            if !out.is_empty() {
                self.decode(&out);
                if let Some(log) = &mut self.rx_log {
                    log.push((t, out));
                }
            }
        } else {
            let mut values = std::mem::take(&mut self.values);
            self.sim.take_values_into(&mut values);
            for m in values.drain(..) {
                self.push(m);
            }
            self.values = values;
        }
    }

    fn decode(&mut self, bytes: &[u8]) {
        let mut acc = std::mem::take(&mut self.decoder_for_log);
        let msgs: Vec<_> = acc.feed::<DeviceMessage>(bytes).flatten().collect();
        self.decoder_for_log = acc;
        for f in msgs {
            self.push(f.message);
        }
    }

    fn push(&mut self, m: DeviceMessage) {
        match m {
            DeviceMessage::Ack(a) => self.answers.push((a.seq, Reply::Ack)),
            DeviceMessage::Nack(n) => self.answers.push((n.seq, Reply::Nack(n.reason))),
            DeviceMessage::Hello(h) if h.control_period_us > 0 => {
                self.period_us = h.control_period_us;
            }
            _ => {}
        }
        self.col.push(&m);
    }

    fn send(&mut self, msg: HostMessage) -> u16 {
        // Every message the plans use encodes (the protocol's size tests).
        let seq = self.sim.send(&msg).unwrap_or(u16::MAX);
        if let Some(log) = &mut self.tx_log {
            let mut buf = [0u8; sledge_protocol::MAX_FRAME_LEN];
            if let Ok(n) = sledge_protocol::encode(seq, &msg, &mut buf) {
                log.push((self.sim.time_us(), buf[..n].to_vec()));
            }
        }
        seq
    }

    /// Sends and waits (in device time) for its answer.
    fn exchange(&mut self, msg: HostMessage) -> Reply {
        let seq = self.send(msg);
        for _ in 0..ACK_TIMEOUT_PERIODS {
            if let Some(i) = self.answers.iter().position(|(s, _)| *s == seq) {
                let (_, r) = self.answers.swap_remove(i);
                self.answers.clear();
                return r;
            }
            self.period();
        }
        Reply::NoReply
    }

    fn ticks(&self, ms: u32) -> u64 {
        (u64::from(ms) * 1000).div_ceil(u64::from(self.period_us.max(1)))
    }

    /// Runs periods until `done` holds or `device_ms` have passed.
    fn pump_now(&mut self, device_ms: u32, mut done: impl FnMut(&Collector) -> bool) -> bool {
        let limit = self.ticks(device_ms);
        for _ in 0..limit {
            if done(&self.col) {
                return true;
            }
            self.period();
        }
        done(&self.col)
    }

    /// Executes `plan` from power-up and returns what was collected.
    pub fn run(mut self, plan: &RunPlan) -> (RunData, Lockstep) {
        let mut outcomes: Vec<StepOutcome> = Vec::with_capacity(plan.steps.len());
        let bench_error = self.run_steps(plan, &mut outcomes).err();
        if bench_error.is_some() {
            self.exchange(HostMessage::Command(Command::EmergencyStop));
        }
        while outcomes.len() < plan.steps.len() {
            outcomes.push(StepOutcome::not_sent(outcomes.len() as u32));
        }
        let mut data = std::mem::take(&mut self.col.data);
        data.step_outcomes = outcomes;
        data.bench_error = bench_error;
        (data, self)
    }

    fn run_steps(&mut self, plan: &RunPlan, outcomes: &mut Vec<StepOutcome>) -> Result<(), String> {
        // The device's boot Hello arrives in the first period.
        self.period();
        // Nothing in it waits on anything but the simulation: done at once.
        futures::executor::block_on(crate::steps::run_steps(self, plan, outcomes))
    }
}

/// The PTY runner's steps, played period by period.
impl crate::steps::StepHost for Lockstep {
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
    use crate::eval::{evaluate, Verdict};
    use crate::plan::{controller_preset, plan_for, SequenceKind};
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
