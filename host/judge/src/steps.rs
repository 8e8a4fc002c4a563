//! One executor of a [`RunPlan`]'s steps for both ways a run is driven:
//! over the link (`sledge_bench::runner::Runner`, async, against a board or a
//! virtual device on a port) and in process (`sledge_bench::sweep::lockstep`,
//! period by period). Each supplies the few primitives of [`StepHost`];
//! what a step waits for, in device time, and what it records is decided
//! here once, so the two cannot drift apart.

use sledge_protocol::{
    Command, EventKind, HostMessage, SimCommand, SledgeState, BURST_CHUNK, BURST_SAMPLES,
};

use crate::collector::{
    rest_ticks, Collector, HOMING_TIMEOUT_MS, SETTLE_TIMEOUT_MS, TELEMETRY_RATE_HZ,
};
use crate::eval::{DuringOutcome, Reply, StepOutcome};
use crate::limits::Limits;
use crate::plan::{DuringAction, RunPlan, Step};

/// What a transport gives the step executor. Its futures need not be
/// `Send`: a run is driven on one task.
#[allow(async_fn_in_trait)]
pub trait StepHost {
    type Error;
    /// A bench problem that ends the run (an `error` verdict).
    fn bench_error(why: String) -> Self::Error;
    fn collector(&self) -> &Collector;
    /// Control period of the device, µs.
    fn period_us(&self) -> u32;
    /// Sends `msg` and waits for its answer.
    async fn command(&mut self, msg: HostMessage) -> Result<Reply, Self::Error>;
    /// Takes frames until `done` holds or `device_ms` of device time have
    /// passed; whether `done` held.
    async fn pump(
        &mut self,
        device_ms: u32,
        done: impl FnMut(&Collector) -> bool,
    ) -> Result<bool, Self::Error>;
    /// Ask the device for its sim-only ground truth (`/plant/truth`): a
    /// virtual device; never a board.
    fn wants_truth(&self) -> bool;
    /// A step timed out: motor off, the run is judged as it is.
    async fn stop_after_timeout(&mut self) -> Result<(), Self::Error>;
    /// About to run step `index` (the recorder logs it).
    fn step_started(&mut self, _index: u32, _step: &Step) {}
    /// Step finished (the recorder writes its outcome).
    fn step_done(&mut self, _outcome: &StepOutcome) {}
    /// Shows the operator `prompt` and waits for them, taking frames
    /// meanwhile; whether anyone answered. No operator (in process, no
    /// terminal): goes on at once.
    async fn pause(&mut self, _prompt: &str) -> Result<bool, Self::Error> {
        Ok(false)
    }
}

/// A burst's frames follow its step within two control periods and the
/// UART time of two frames; a second is a bench problem.
const BURST_TIMEOUT_MS: u32 = 1_000;

fn ms_between(period_us: u32, a: u32, b: u32) -> u32 {
    (u64::from(b.wrapping_sub(a)) * u64::from(period_us) / 1000) as u32
}

/// Brings the device to a known state: full telemetry, no fault, homed.
pub async fn prepare<H: StepHost>(h: &mut H) -> Result<(), H::Error> {
    h.command(HostMessage::Command(Command::SetTelemetryRate {
        rate_hz: TELEMETRY_RATE_HZ,
    }))
    .await?;
    // One telemetry frame tells the state.
    h.pump(1_000, |c| c.last_tick().is_some()).await?;
    let (faulted, homed) = (h.collector().faulted(), h.collector().homed());
    if faulted {
        tracing::info!("device in fault before the run: Reset");
        let r = h.command(HostMessage::Command(Command::Reset)).await?;
        if r != Reply::Ack {
            return Err(H::bench_error(format!("Reset before the run: {r:?}")));
        }
    }
    if faulted || !homed {
        let ok = h
            .pump(HOMING_TIMEOUT_MS, |c| {
                c.homed() && matches!(c.state(), Some(SledgeState::Idle | SledgeState::Arrived))
            })
            .await?;
        if !ok {
            return Err(H::bench_error("device did not finish homing".into()));
        }
    }
    Ok(())
}

/// The plan after `prepare`: its simulation setup, every step (a move
/// from rest), the last move's rest. Outcomes are pushed as steps end; a
/// timed-out step stops the motor and ends the run without an error.
pub async fn run_steps<H: StepHost>(
    h: &mut H,
    plan: &RunPlan,
    outcomes: &mut Vec<StepOutcome>,
) -> Result<(), H::Error> {
    if h.wants_truth() {
        // The plant's truth beside the telemetry, for the evaluator's
        // estimate-vs-truth rows. A virtual device from before the truth
        // frame answers Nack: the run is judged on telemetry alone.
        h.command(HostMessage::Sim(SimCommand::SetTruth { on: true }))
            .await?;
    }
    prepare(h).await?;
    for sim in &plan.sim_setup {
        let r = h.command(HostMessage::Sim(*sim)).await?;
        if r != Reply::Ack {
            return Err(H::bench_error(format!("setup {sim:?}: {r:?}")));
        }
    }
    for (i, step) in plan.steps.iter().enumerate() {
        // A move and a burst start from rest.
        if matches!(step, Step::MoveTo { .. } | Step::CaptureBurst { .. }) {
            settle(h, &plan.limits).await?;
        }
        h.step_started(i as u32, step);
        let start_tick = h.collector().last_tick();
        let o = match step {
            Step::WaitAtRest => {
                settle(h, &plan.limits).await?;
                host_step(i as u32, start_tick, h.collector().last_tick())
            }
            Step::Pause { prompt } => {
                let text = plan
                    .prompts
                    .get(usize::from(*prompt))
                    .map_or("(no text)", String::as_str);
                // Unanswered (no operator) is no failure: the host says so.
                let _answered = h.pause(text).await?;
                host_step(i as u32, start_tick, h.collector().last_tick())
            }
            _ => run_step(h, i as u32, step).await?,
        };
        h.step_done(&o);
        let (timed_out, reply) = (o.timed_out, o.reply);
        outcomes.push(o);
        if reply == Reply::NoReply {
            return Err(H::bench_error(format!("no answer to step {i} ({step:?})")));
        }
        if timed_out {
            h.stop_after_timeout().await?;
            return Ok(());
        }
    }
    // The last move's rest belongs to the run too.
    settle(h, &plan.limits).await
}

/// The outcome of a step the host does itself (no command to the device).
fn host_step(step: u32, start_tick: Option<u32>, end_tick: Option<u32>) -> StepOutcome {
    StepOutcome {
        step,
        reply: Reply::Ack,
        start_tick,
        end_tick,
        timed_out: false,
        during: None,
    }
}

/// Waits, in device time, until the sledge is at rest as the evaluator
/// defines it (`rest_still_s` without an encoder count), so a move starts
/// from rest and every move's rest is in the data. A sledge that does not
/// settle within `SETTLE_TIMEOUT_MS` is left to the evaluator to report.
pub async fn settle<H: StepHost>(h: &mut H, limits: &Limits) -> Result<(), H::Error> {
    let ticks = rest_ticks(limits, h.period_us());
    h.pump(SETTLE_TIMEOUT_MS, |c| c.at_rest_for(ticks)).await?;
    Ok(())
}

/// Whether an event after the first `seen` ends a step.
fn any_event_since(c: &Collector, seen: usize, ends: impl Fn(&EventKind) -> bool) -> bool {
    c.data.events[seen.min(c.data.events.len())..]
        .iter()
        .any(|e| ends(&e.kind))
}

/// One step, with its waits in device time.
pub async fn run_step<H: StepHost>(
    h: &mut H,
    index: u32,
    step: &Step,
) -> Result<StepOutcome, H::Error> {
    let mut out = StepOutcome {
        step: index,
        reply: Reply::NotSent,
        start_tick: h.collector().last_tick(),
        end_tick: None,
        timed_out: false,
        during: None,
    };
    match *step {
        Step::SetMode(m) => {
            out.reply = h.command(HostMessage::Command(Command::SetMode(m))).await?
        }
        Step::SelectController(c) => {
            out.reply = h
                .command(HostMessage::Command(Command::SelectController(c)))
                .await?
        }
        Step::Sim(s) => out.reply = h.command(HostMessage::Sim(s)).await?,
        Step::SetStopRule(r) => {
            out.reply = h
                .command(HostMessage::Command(Command::SetStopRule(r)))
                .await?
        }
        Step::Release => out.reply = h.command(HostMessage::Command(Command::Release)).await?,
        Step::CaptureBurst { voltage_mv } => {
            let seen = h.collector().data.bursts.len();
            out.reply = h
                .command(HostMessage::Command(Command::CaptureBurst { voltage_mv }))
                .await?;
            if out.reply == Reply::Ack {
                let chunks = usize::from(BURST_SAMPLES / BURST_CHUNK);
                let ok = h
                    .pump(BURST_TIMEOUT_MS, |c| c.data.bursts.len() >= seen + chunks)
                    .await?;
                out.timed_out = !ok;
            }
        }
        Step::Wait { ms } => {
            h.pump(ms, |_| false).await?;
            out.reply = Reply::Ack;
        }
        // Run by `run_steps`, which has the plan's limits and prompts.
        Step::WaitAtRest | Step::Pause { .. } => out.reply = Reply::Ack,
        Step::Clamp { timeout_ms, .. } => {
            let seen = h.collector().data.events.len();
            out.reply = h.command(HostMessage::Command(Command::Clamp)).await?;
            if out.reply == Reply::Ack {
                let ok = h
                    .pump(timeout_ms, |c| {
                        any_event_since(c, seen, |k| {
                            matches!(
                                k,
                                EventKind::ClampEngaged { .. }
                                    | EventKind::ClampRefused { .. }
                                    | EventKind::Fault { .. }
                            )
                        })
                    })
                    .await?;
                out.timed_out = !ok;
            }
        }
        Step::MoveTo {
            slot,
            timeout_ms,
            during,
            ..
        } => {
            let seen = h.collector().data.events.len();
            out.reply = h
                .command(HostMessage::Command(Command::MoveTo { slot }))
                .await?;
            if out.reply == Reply::Ack {
                let finished = move |c: &Collector| {
                    any_event_since(c, seen, |k| match k {
                        EventKind::MoveFinished { slot: s, .. } => *s == slot,
                        EventKind::Fault { .. } => true,
                        _ => false,
                    })
                };
                let ack_tick = h.collector().last_tick();
                let mut done = false;
                let mut budget = timeout_ms;
                let mut coasting = false;
                if let Some(d) = during {
                    done = h.pump(d.after_ms.min(timeout_ms), finished).await?;
                    if !done {
                        let msg = match d.action {
                            DuringAction::Sim(s) => HostMessage::Sim(s),
                            DuringAction::Clamp => HostMessage::Command(Command::Clamp),
                            DuringAction::Coast => HostMessage::Command(Command::Coast),
                        };
                        let tick = h.collector().last_tick();
                        let reply = h.command(msg).await?;
                        coasting = d.action == DuringAction::Coast && reply == Reply::Ack;
                        out.during = Some(DuringOutcome { reply, tick });
                    }
                    let used = match (ack_tick, h.collector().last_tick()) {
                        (Some(a), Some(b)) => ms_between(h.period_us(), a, b),
                        _ => d.after_ms,
                    };
                    budget = timeout_ms.saturating_sub(used);
                }
                if !done && coasting {
                    // A coasting move ends at rest, without `MoveFinished`
                    // (telemetry after the Ack is newer than the command).
                    done = h
                        .pump(budget, |c| {
                            finished(c) || matches!(c.state(), Some(SledgeState::Idle))
                        })
                        .await?;
                }
                if !done {
                    done = h.pump(budget, finished).await?;
                }
                out.timed_out = !done;
            }
        }
    }
    // The event that ended the step may be newer than the last telemetry.
    out.end_tick = h.collector().last_device_tick();
    Ok(out)
}
