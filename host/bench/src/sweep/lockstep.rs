//! A [`RunPlan`] executed in process, in lock step with the virtual device:
//! the same core, plant and UART model as behind the PTY, the same frames
//! through the same [`Collector`], the host's side played period by period
//! without a pseudo-terminal, a socket or a clock. The result is the
//! [`RunData`] the PTY runner would have collected (up to where in a 4 ms
//! period a host command lands), judged by the same evaluator.
//!
//! The host side follows `runner::Runner` step for step: full telemetry,
//! Reset if faulted, wait for homing, the plan's `sim_setup`, then every
//! step with its timeout in device time; a `Ping` every 25 periods, as the
//! link's heartbeat, feeds the move watchdog; a timed-out step ends with an
//! `EmergencyStop`, as over the link.

use sledge_protocol::{Command, DeviceMessage, EventKind, Flags, HostMessage, SledgeState};
use sledge_virtual::{SimConfig, Simulation};

use crate::eval::{DuringOutcome, Reply, RunData, StepOutcome};
use crate::plan::{DuringAction, RunPlan, Step};
use crate::runner::{Collector, TELEMETRY_RATE_HZ};

/// Device-time allowance for homing, ms (as the PTY runner).
const HOMING_TIMEOUT_MS: u32 = 20_000;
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
}

impl Lockstep {
    pub fn new(config: SimConfig, keep_bytes: bool) -> Self {
        Lockstep {
            sim: Simulation::new(config),
            col: Collector::new(None),
            answers: Vec::new(),
            rx_log: keep_bytes.then(Vec::new),
            tx_log: keep_bytes.then(Vec::new),
            period_us: sledge_core::io::CONTROL_PERIOD_US,
            decoder_for_log: sledge_protocol::Accumulator::new(),
        }
    }

    /// Also collect the plant's ground truth into `RunData::truth`, which
    /// the evaluator then judges too. Off by default: a recording (the
    /// sweeps' worst runs) has no `/plant/truth` yet, and its replay must
    /// judge the same rows as the sweep did.
    pub fn with_truth(mut self) -> Self {
        self.sim.record_truth(true);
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
        for t in self.sim.take_truth() {
            self.col.data.truth.push(crate::eval::TruthSample {
                tick: t.tick,
                position_m: t.position_m,
                speed_m_s: t.speed_m_s,
                current_a: t.current_a,
                end_stop: t.end_stop,
            });
        }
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
            let frames = self.sim.take_messages();
            for f in frames.into_iter().flatten() {
                self.push(f.message);
            }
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
    fn command(&mut self, msg: HostMessage) -> Reply {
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
    fn pump(&mut self, device_ms: u32, mut done: impl FnMut(&Collector) -> bool) -> bool {
        let limit = self.ticks(device_ms);
        for _ in 0..limit {
            if done(&self.col) {
                return true;
            }
            self.period();
        }
        done(&self.col)
    }

    fn prepare(&mut self) -> Result<(), String> {
        self.command(HostMessage::Command(Command::SetTelemetryRate {
            rate_hz: TELEMETRY_RATE_HZ,
        }));
        self.pump(1_000, |c| c.last_tick().is_some());
        let (faulted, homed) = (self.col.faulted(), self.col.homed());
        if faulted {
            let r = self.command(HostMessage::Command(Command::Reset));
            if r != Reply::Ack {
                return Err(format!("Reset before the run: {r:?}"));
            }
        }
        if faulted || !homed {
            let ok = self.pump(HOMING_TIMEOUT_MS, |c| {
                c.homed() && matches!(c.state(), Some(SledgeState::Idle | SledgeState::Arrived))
            });
            if !ok {
                return Err("device did not finish homing".into());
            }
        }
        Ok(())
    }

    /// Executes `plan` from power-up and returns what was collected.
    pub fn run(mut self, plan: &RunPlan) -> (RunData, Lockstep) {
        let mut outcomes: Vec<StepOutcome> = Vec::with_capacity(plan.steps.len());
        let bench_error = self.run_steps(plan, &mut outcomes).err();
        if bench_error.is_some() {
            self.command(HostMessage::Command(Command::EmergencyStop));
        }
        while outcomes.len() < plan.steps.len() {
            outcomes.push(StepOutcome {
                step: outcomes.len() as u32,
                reply: Reply::NotSent,
                start_tick: None,
                end_tick: None,
                timed_out: false,
                during: None,
            });
        }
        let mut data = std::mem::take(&mut self.col.data);
        data.step_outcomes = outcomes;
        data.bench_error = bench_error;
        (data, self)
    }

    fn run_steps(&mut self, plan: &RunPlan, outcomes: &mut Vec<StepOutcome>) -> Result<(), String> {
        // The device's boot Hello arrives in the first period.
        self.period();
        self.prepare()?;
        for sim in &plan.sim_setup {
            let r = self.command(HostMessage::Sim(*sim));
            if r != Reply::Ack {
                return Err(format!("setup {sim:?}: {r:?}"));
            }
        }
        for (i, step) in plan.steps.iter().enumerate() {
            if matches!(step, Step::MoveTo { .. }) {
                self.settle(plan);
            }
            let o = self.step(i as u32, step);
            let (timed_out, reply) = (o.timed_out, o.reply);
            outcomes.push(o);
            if reply == Reply::NoReply {
                return Err(format!("no answer to step {i} ({step:?})"));
            }
            if timed_out {
                self.command(HostMessage::Command(Command::EmergencyStop));
                return Ok(());
            }
        }
        self.settle(plan);
        Ok(())
    }

    /// As the runner: a move starts from rest, and the last one's rest is
    /// in the data.
    fn settle(&mut self, plan: &RunPlan) {
        let ticks = crate::runner::rest_ticks(&plan.limits, self.period_us);
        self.pump(crate::runner::SETTLE_TIMEOUT_MS, |c| c.at_rest_for(ticks));
    }

    fn step(&mut self, index: u32, step: &Step) -> StepOutcome {
        let start_tick = self.col.last_tick();
        let mut out = StepOutcome {
            step: index,
            reply: Reply::NotSent,
            start_tick,
            end_tick: None,
            timed_out: false,
            during: None,
        };
        match *step {
            Step::SetMode(m) => out.reply = self.command(HostMessage::Command(Command::SetMode(m))),
            Step::SelectController(c) => {
                out.reply = self.command(HostMessage::Command(Command::SelectController(c)))
            }
            Step::Sim(s) => out.reply = self.command(HostMessage::Sim(s)),
            Step::Release => out.reply = self.command(HostMessage::Command(Command::Release)),
            Step::Wait { ms } => {
                self.pump(ms, |_| false);
                out.reply = Reply::Ack;
            }
            Step::Clamp { timeout_ms, .. } => {
                let seen = self.col.data.events.len();
                out.reply = self.command(HostMessage::Command(Command::Clamp));
                if out.reply == Reply::Ack {
                    let ok = self.pump(timeout_ms, |c| {
                        c.data.events[seen.min(c.data.events.len())..]
                            .iter()
                            .any(|e| {
                                matches!(
                                    e.kind,
                                    EventKind::ClampEngaged { .. }
                                        | EventKind::ClampRefused { .. }
                                        | EventKind::Fault { .. }
                                )
                            })
                    });
                    out.timed_out = !ok;
                }
            }
            Step::MoveTo {
                slot,
                timeout_ms,
                during,
                ..
            } => {
                let seen = self.col.data.events.len();
                out.reply = self.command(HostMessage::Command(Command::MoveTo { slot }));
                if out.reply == Reply::Ack {
                    let finished = move |c: &Collector| {
                        c.data.events[seen.min(c.data.events.len())..]
                            .iter()
                            .any(|e| match e.kind {
                                EventKind::MoveFinished { slot: s, .. } => s == slot,
                                EventKind::Fault { .. } => true,
                                _ => false,
                            })
                    };
                    let ack_tick = self.col.last_tick();
                    let mut done = false;
                    let mut budget = timeout_ms;
                    if let Some(d) = during {
                        done = self.pump(d.after_ms.min(timeout_ms), finished);
                        if !done {
                            let msg = match d.action {
                                DuringAction::Sim(s) => HostMessage::Sim(s),
                                DuringAction::Clamp => HostMessage::Command(Command::Clamp),
                            };
                            let tick = self.col.last_tick();
                            let reply = self.command(msg);
                            out.during = Some(DuringOutcome { reply, tick });
                        }
                        let used = match (ack_tick, self.col.last_tick()) {
                            (Some(a), Some(b)) => {
                                (u64::from(b.wrapping_sub(a)) * u64::from(self.period_us) / 1000)
                                    as u32
                            }
                            _ => d.after_ms,
                        };
                        budget = timeout_ms.saturating_sub(used);
                    }
                    if !done {
                        done = self.pump(budget, finished);
                    }
                    out.timed_out = !done;
                }
            }
        }
        out.end_tick = self.col.last_device_tick();
        out
    }
}

/// Whether the collector's latest telemetry says homed / faulted.
trait Seen {
    fn homed(&self) -> bool;
    fn faulted(&self) -> bool;
}

impl Seen for Collector {
    fn homed(&self) -> bool {
        self.last_flags().contains(Flags::HOMED)
    }
    fn faulted(&self) -> bool {
        self.last_flags().contains(Flags::FAULT) || self.state() == Some(SledgeState::Fault)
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
