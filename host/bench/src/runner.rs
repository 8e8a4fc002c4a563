//! Executes a [`RunPlan`] over the link and collects [`RunData`].
//!
//! The [`Collector`] is fed from the link's ordered frame stream, attached
//! in the same step as the recorder's tap, so it sees exactly what the
//! recorder writes to `/raw/rx`; replay feeds the recorded bytes through
//! the same [`Collector`], so live and replayed `RunData` agree by
//! construction.
//! Time inside a run is device time (ticks): the virtual device may run far
//! faster than real time. Wall-clock bounds only catch a device that hangs.

use std::time::Duration;

use tokio_util::sync::CancellationToken;

use sledge_protocol::{Command, DeviceKind, Hello, HostMessage};

use sledge_judge::collector::Collector;
use sledge_judge::eval::{Reply, RunData, StepOutcome};
use sledge_judge::plan::{RunPlan, Step};
use sledge_link::{Answer, Frames, LinkCounters, LinkError, LinkHandle, LinkItem, TapFn};
use sledge_record::RecorderTap;

/// What ended a run early.
#[derive(Debug, thiserror::Error)]
pub enum Abort {
    #[error("{0}")]
    Link(#[from] LinkError),
    #[error("cancelled (Ctrl-C or client gone)")]
    Cancelled,
    #[error("recording failed: {0}; run stopped")]
    Recording(String),
    #[error("{0}")]
    Bench(String),
}

/// Resolves when the recording has failed (never without one).
async fn recording_failed(rec: Option<&RecorderTap>) -> String {
    match rec {
        Some(r) => r.failed().await,
        None => std::future::pending().await,
    }
}

/// Drives one plan over a [`LinkHandle`]. It owns the link's ordered frame
/// stream for the run and feeds its own [`Collector`]; the recorder saw
/// every frame first (the link's tap).
pub struct Runner {
    link: LinkHandle,
    frames: Frames,
    col: Collector,
    rec: Option<RecorderTap>,
    cancel: CancellationToken,
    period_us: u32,
    /// Lock step (`LinkConfig::lockstep`): frames are judged strictly one by
    /// one, never drained in bulk, and every command is anchored at the
    /// tick its wait condition was met, so a lock-stepped virtual device
    /// gives the same run whatever the host's timing.
    lockstep: bool,
    /// Lock step: the tick after which the device applied the last command.
    applied: Option<u32>,
}

impl Runner {
    /// Attaches the recorder tap and this runner's frame stream to `link`
    /// for the duration of the run.
    pub async fn new(
        link: &LinkHandle,
        rec: Option<RecorderTap>,
        cancel: CancellationToken,
    ) -> Self {
        let tap: Option<TapFn> = rec.clone().map(|r| Box::new(move |t| r.tap(t)) as TapFn);
        let frames = link.attach(tap).await;
        let hello = link.hello();
        let period_us = hello
            .map(|h| h.control_period_us)
            .filter(|p| *p > 0)
            .unwrap_or(4_000);
        Runner {
            link: link.clone(),
            frames,
            col: Collector::new(hello),
            rec,
            cancel,
            period_us,
            lockstep: link.config().lockstep,
            applied: None,
        }
    }

    /// Lock step: the device tick the host's judgement has reached: the
    /// last telemetry taken, or the last command's application if later.
    fn now(&self) -> Option<u32> {
        match (self.col.last_tick(), self.applied) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        }
    }

    fn ticks(&self, ms: u32) -> u32 {
        ((u64::from(ms) * 1000).div_ceil(u64::from(self.period_us))) as u32
    }

    fn last_tick(&self) -> Option<u32> {
        self.col.last_tick()
    }

    /// One item from the link into the collector.
    fn take(&mut self, item: Option<LinkItem>) -> Result<(), Abort> {
        match item {
            Some(LinkItem::Frame(f)) => {
                self.col.push(&f.message);
                Ok(())
            }
            Some(LinkItem::Lost(why)) => Err(LinkError::Lost(why).into()),
            Some(LinkItem::Up(_)) => Ok(()),
            // A board that rebooted mid-run lost its state: the run cannot be judged.
            Some(LinkItem::DeviceReset(why)) => {
                Err(Abort::Bench(format!("device reset during the run ({why})")))
            }
            None if self.frames.overflowed() => Err(Abort::Bench(
                "the runner fell behind the link (frames dropped; the recording has them)".into(),
            )),
            None => Err(LinkError::TaskEnded.into()),
        }
    }

    /// Everything already received, into the collector (before a command,
    /// so what the command causes is told apart from what came before).
    fn drain(&mut self) -> Result<(), Abort> {
        if self.lockstep {
            // What is queued is judged frame by frame by the next wait.
            return Ok(());
        }
        while let Some(item) = self.frames.try_recv() {
            self.take(Some(item))?;
        }
        Ok(())
    }

    /// Reads frames until `done` holds, `device_ms` of device time have
    /// passed, or the wall bound expires. Returns whether `done` held.
    async fn pump(
        &mut self,
        device_ms: u32,
        mut done: impl FnMut(&Collector) -> bool,
    ) -> Result<bool, Abort> {
        self.drain()?;
        let start_tick = if self.lockstep {
            self.now()
        } else {
            self.last_tick()
        };
        let limit = self.ticks(device_ms);
        // A device far slower than real time is broken; 3× plus slack.
        let wall = Duration::from_millis(u64::from(device_ms) * 3 + 3_000);
        let deadline = tokio::time::Instant::now() + wall;
        loop {
            if done(&self.col) {
                return Ok(true);
            }
            if let (Some(s), Some(now)) =
                (start_tick.or(self.col.last_tick()), self.col.last_tick())
            {
                if now.wrapping_sub(s) >= limit {
                    return Ok(false);
                }
            }
            let item = tokio::select! {
                biased;
                _ = self.cancel.cancelled() => return Err(Abort::Cancelled),
                why = recording_failed(self.rec.as_ref()) => return Err(Abort::Recording(why)),
                item = self.frames.recv() => item,
                _ = tokio::time::sleep_until(deadline) => return Ok(false),
            };
            self.take(item)?;
        }
    }

    async fn command(&mut self, msg: HostMessage) -> Result<Reply, Abort> {
        if self.cancel.is_cancelled() {
            return Err(Abort::Cancelled);
        }
        self.drain()?;
        let answer = if self.lockstep {
            self.command_lockstep(msg).await?
        } else {
            tokio::select! {
                biased;
                _ = self.cancel.cancelled() => return Err(Abort::Cancelled),
                why = recording_failed(self.rec.as_ref()) => return Err(Abort::Recording(why)),
                a = self.link.command(msg) => a,
            }
        };
        match answer {
            Ok(Answer::Ack) => Ok(Reply::Ack),
            Ok(Answer::Nack(r)) => Ok(Reply::Nack(r)),
            Err(LinkError::NoAnswer { .. }) => Ok(Reply::NoReply),
            Err(e) => Err(e.into()),
        }
    }

    /// Lock step: `msg` anchored at [`Runner::now`]; frames are taken
    /// while the answer comes (their heartbeats let the device run on),
    /// then up to the tick the device applied `msg` at, so what the next
    /// wait sees does not depend on when the answer arrived.
    async fn command_lockstep(
        &mut self,
        msg: HostMessage,
    ) -> Result<Result<Answer, LinkError>, Abort> {
        let anchor = match (self.now(), self.link.last_nonce()) {
            (Some(a), Some(b)) => a.max(b),
            (Some(a), None) => a,
            // A runner that has judged nothing yet, on a device an earlier
            // one left waiting at `b + lead` (its last frames went to nobody):
            // let it run on, so its frames come and the heartbeats with them.
            (None, Some(b)) => b.saturating_add(sledge_virtual::LOCKSTEP_LEAD_TICKS / 2),
            (None, None) => 0,
        };
        let link = self.link.clone();
        let sent = tokio::select! {
            biased;
            _ = self.cancel.cancelled() => return Err(Abort::Cancelled),
            r = link.command_at(msg, anchor) => r,
        };
        let answer = match sent {
            Ok(rx) => rx,
            Err(e) => return Ok(Err(e)),
        };
        let answer = async { answer.await.unwrap_or(Err(LinkError::TaskEnded)) };
        tokio::pin!(answer);
        let reset = matches!(msg, HostMessage::Command(Command::Reset));
        let applied = anchor.saturating_add(sledge_virtual::LOCKSTEP_LEAD_TICKS);
        // Frames up to the tick the device applies `msg` after, no further:
        // what the runner has judged when the answer comes must not depend
        // on when it comes (the device runs on meanwhile).
        let caught_up = |c: &Collector| reset || c.last_tick().is_some_and(|t| t >= applied);
        let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
        let mut answered = None;
        loop {
            if answered.is_some()
                && (caught_up(&self.col) || answered.as_ref().is_some_and(Result::is_err))
            {
                break;
            }
            let reading = !caught_up(&self.col);
            let item = tokio::select! {
                biased;
                _ = self.cancel.cancelled() => return Err(Abort::Cancelled),
                why = recording_failed(self.rec.as_ref()) => return Err(Abort::Recording(why)),
                a = &mut answer, if answered.is_none() => {
                    answered = Some(a);
                    continue;
                }
                item = self.frames.recv(), if reading => item,
                _ = tokio::time::sleep_until(deadline), if answered.is_some() => break,
            };
            self.take(item)?;
        }
        let Some(answer) = answered else {
            return Err(Abort::Bench("lock step: no answer".into()));
        };
        if answer.is_ok() {
            if reset {
                // The device's ticks start again.
                self.applied = None;
                self.col.device_reset();
            } else {
                self.applied = Some(applied);
            }
        }
        Ok(answer)
    }

    /// Executes `plan` and returns everything seen. Never fails: bench
    /// problems end up in `RunData::bench_error` (an `error` verdict).
    pub async fn run(self, plan: &RunPlan) -> RunData {
        self.run_counted(plan).await.0
    }

    /// [`Runner::run`], with the link counters over exactly the traffic
    /// the recorder's tap saw.
    pub async fn run_counted(mut self, plan: &RunPlan) -> (RunData, LinkCounters) {
        let mut outcomes: Vec<StepOutcome> = Vec::with_capacity(plan.steps.len());
        let result = self.run_steps(plan, &mut outcomes).await;
        let bench_error = match result {
            Ok(()) => None,
            Err(abort) => {
                let why = abort.to_string();
                tracing::warn!(%why, "run aborted");
                if let Some(r) = &self.rec {
                    r.log(sledge_record::schemas::LOG_ERROR, "runner", &why);
                }
                if !self.link.is_connected() {
                    // Stop the motor as soon as the device is back (the
                    // link task reconnects); Ctrl-C ends the wait.
                    let wait = self.link.config().reconnect_deadline;
                    let back = tokio::select! {
                        r = self.link.wait_up(wait) => r.map(|_| ()),
                        _ = self.cancel.cancelled(), if !matches!(abort, Abort::Cancelled) => {
                            Err(LinkError::Lost("cancelled while reconnecting".into()))
                        }
                    };
                    if let Err(e) = back {
                        tracing::error!(%e, "device not back after link loss");
                    }
                }
                self.link.emergency_stop(&why).await;
                Some(why)
            }
        };
        while outcomes.len() < plan.steps.len() {
            let step = outcomes.len() as u32;
            let o = StepOutcome::not_sent(step);
            self.record_step(&o);
            outcomes.push(o);
        }
        // Detach, then take what is still queued: the collector ends with
        // exactly the frames the recorder got, as replay will see them.
        let counters = self
            .link
            .detach()
            .await
            .since(&self.frames.counters_at_start);
        while let Some(item) = self.frames.recv().await {
            if let LinkItem::Frame(f) = item {
                self.col.push(&f.message);
            }
        }
        let mut data = std::mem::take(&mut self.col.data);
        data.step_outcomes = outcomes;
        data.bench_error = bench_error;
        (data, counters)
    }

    fn record_step(&self, o: &StepOutcome) {
        if let Some(r) = &self.rec {
            r.step(o);
        }
    }

    async fn run_steps(
        &mut self,
        plan: &RunPlan,
        outcomes: &mut Vec<StepOutcome>,
    ) -> Result<(), Abort> {
        let kind = self.link.hello().map(|h| h.device_kind);
        if plan.requires_virtual && !kind.is_some_and(DeviceKind::is_simulated) {
            return Err(Abort::Bench(format!(
                "sequence {} needs the virtual device (simulation commands); this is a {:?}",
                plan.sequence.name(),
                kind
            )));
        }
        sledge_judge::steps::run_steps(self, plan, outcomes).await
    }
}

impl sledge_judge::steps::StepHost for Runner {
    type Error = Abort;

    fn bench_error(why: String) -> Abort {
        Abort::Bench(why)
    }

    fn collector(&self) -> &Collector {
        &self.col
    }

    fn period_us(&self) -> u32 {
        self.period_us
    }

    async fn command(&mut self, msg: HostMessage) -> Result<Reply, Abort> {
        Runner::command(self, msg).await
    }

    async fn pump(
        &mut self,
        device_ms: u32,
        done: impl FnMut(&Collector) -> bool,
    ) -> Result<bool, Abort> {
        Runner::pump(self, device_ms, done).await
    }

    fn wants_truth(&self) -> bool {
        self.link.hello().map(|h| h.device_kind) == Some(DeviceKind::Virtual)
    }

    async fn pause(&mut self, prompt: &str) -> Result<bool, Abort> {
        use std::io::IsTerminal as _;
        if !std::io::stdin().is_terminal() {
            crate::note!("pause (no operator at a terminal; going on): {prompt}");
            return Ok(false);
        }
        crate::note!("{prompt}\n  (press Enter to go on)");
        let mut line = tokio::task::spawn_blocking(|| {
            let mut s = String::new();
            std::io::stdin().read_line(&mut s).map(|_| ())
        });
        // The device streams on meanwhile: keep taking its frames.
        loop {
            tokio::select! {
                done = &mut line => return Ok(matches!(done, Ok(Ok(())))),
                r = Runner::pump(self, 100, |_| false) => { r?; }
            }
        }
    }

    async fn stop_after_timeout(&mut self) -> Result<(), Abort> {
        if self.lockstep {
            // At a tick of the run's own making, as every command.
            let r = Runner::command(self, HostMessage::Command(Command::EmergencyStop)).await?;
            self.link.emit(sledge_link::LinkEvent::EmergencyStop {
                reason: "step timed out".into(),
                answered: r != Reply::NoReply,
            });
        } else {
            self.link.emergency_stop("step timed out").await;
        }
        Ok(())
    }

    fn step_started(&mut self, index: u32, step: &Step) {
        if let Some(r) = &self.rec {
            r.log(
                sledge_record::schemas::LOG_INFO,
                "runner",
                &format!("step {index}: {}", sledge_record::schemas::plain_text(step)),
            );
        }
    }

    fn step_done(&mut self, outcome: &StepOutcome) {
        self.record_step(outcome);
    }
}

/// Where and how runs are recorded.
#[derive(Debug, Clone)]
pub struct RunSettings {
    pub out_dir: std::path::PathBuf,
    /// Port path or identity, for the run record.
    pub port: String,
    pub baud: u32,
    /// Seed of the built-in virtual device, if that is what runs.
    pub virtual_seed: Option<u64>,
    /// Campaign file (name, bytes), attached to every recording.
    pub campaign: Option<(String, Vec<u8>)>,
    /// Live view fed by each run's recorder.
    pub live: Option<std::sync::Arc<sledge_record::live::LiveView>>,
}

/// One finished run: what the runner hands on, the daemon sends its
/// client, and the reports are made from.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct RunOutcome {
    pub result: sledge_judge::eval::RunResult,
    pub data: RunData,
    pub recording: Option<std::path::PathBuf>,
    /// Link counters for this run alone.
    pub counters: sledge_link::LinkCounters,
    /// Host wall clock at the start of the run, ns since the Unix epoch.
    pub started_unix_ns: u64,
    /// Wall-clock duration of the run, s.
    pub wall_s: f64,
    /// Writing the recording failed (disk full...): the run stopped at
    /// once; what it judged is in `result`. Later runs should not start.
    pub record_error: Option<String>,
    /// The device it ran on, as its `Hello` and the port say.
    #[serde(default)]
    pub device: Option<crate::report::DeviceIdentity>,
}

pub(crate) fn run_record(
    plan: &RunPlan,
    hello: Option<&Hello>,
    settings: &RunSettings,
    run_id: &str,
) -> std::collections::BTreeMap<String, String> {
    use sledge_record::replay::keys;
    let mut m = std::collections::BTreeMap::new();
    let mut put = |k: &str, v: String| {
        m.insert(k.to_string(), v);
    };
    put("run_id", run_id.to_string());
    put("run_name", plan.run_name.clone());
    put("sequence", plan.sequence.name());
    put("mode", sledge_judge::plan::mode_name(plan.mode).to_string());
    put("repetition", plan.repetition.to_string());
    put("controller", plan.controller_name.clone());
    put(
        "controller_gains",
        serde_json::to_string(&plan.controller).unwrap_or_default(),
    );
    put(
        sledge_record::meta::TIME_BASE_KEY,
        sledge_record::meta::TIME_BASE.to_string(),
    );
    put(
        "limits_json",
        serde_json::to_string(&plan.limits).unwrap_or_default(),
    );
    put(
        sledge_record::meta::PLAN_KEY,
        serde_json::to_string(plan).unwrap_or_default(),
    );
    if let Some(h) = hello {
        let v = h.firmware_version;
        put(
            "firmware_version",
            format!("{}.{}.{}", v.major, v.minor, v.patch),
        );
        put("firmware_build_id", format!("{:08x}", h.build_id));
        put("device_id", format!("{:08x}", h.device_id));
        put(
            "device_kind",
            serde_json::to_string(&h.device_kind).unwrap_or_default(),
        );
        put(keys::HELLO, serde_json::to_string(h).unwrap_or_default());
    }
    put("port", settings.port.clone());
    put("baud", settings.baud.to_string());
    let (version, rev) = crate::report::host_version();
    put("host_version", version);
    put("host_git_revision", rev);
    put(
        "virtual_seed",
        settings
            .virtual_seed
            .or(plan.plant_seed)
            .map(|s| s.to_string())
            .unwrap_or_default(),
    );
    put(
        "protocol_version",
        sledge_protocol::PROTOCOL_VERSION.to_string(),
    );
    put(
        "schema_fingerprint",
        format!("{:#010x}", sledge_protocol::SCHEMA_FINGERPRINT),
    );
    m
}

/// Records, runs and judges one plan. Only recording I/O errors escape;
/// everything the bench hits on the way is in the result as `error`.
pub async fn run_plan(
    link: &LinkHandle,
    plan: &RunPlan,
    settings: &RunSettings,
    cancel: &CancellationToken,
) -> Result<RunOutcome, sledge_record::RecordError> {
    use sledge_record::{meta, Recorder};
    let now_ns = sledge_link::HostClock::default().now_ns();
    let rec = Recorder::create_unique(&settings.out_dir, &plan.run_name, now_ns)?;
    if let Some(view) = &settings.live {
        rec.set_live(view.clone());
    }
    let path = rec.path().to_path_buf();
    let run_id = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let reconnect_error = if link.is_connected() {
        None
    } else {
        // The link task is reconnecting; wait for it, Ctrl-C ends the wait.
        tokio::select! {
            r = link.wait_up(link.config().reconnect_deadline) => r.err().map(|e| e.to_string()),
            _ = cancel.cancelled() => Some("cancelled while reconnecting".to_string()),
        }
    };
    let hello = link.hello();
    if let Some(h) = hello {
        rec.set_period_us(h.control_period_us);
    }
    rec.metadata(
        meta::RUN,
        run_record(plan, hello.as_ref(), settings, &run_id),
    );
    rec.metadata(meta::FOXGLOVE, meta::foxglove(hello.as_ref(), &run_id));
    if let Some((name, bytes)) = &settings.campaign {
        rec.attach(name, "application/toml", bytes.clone());
    }
    let (data, counters) = match reconnect_error {
        None => {
            Runner::new(link, Some(rec.tap()), cancel.clone())
                .await
                .run_counted(plan)
                .await
        }
        Some(e) => {
            let mut d = RunData {
                hello,
                bench_error: Some(format!("device not connected: {e}")),
                ..RunData::default()
            };
            d.step_outcomes = (0..plan.steps.len() as u32)
                .map(StepOutcome::not_sent)
                .collect();
            (d, LinkCounters::default())
        }
    };
    let result = sledge_judge::eval::evaluate(plan, &data, &plan.limits);
    for v in verdicts(&result) {
        rec.verdict(v);
    }
    let m = result_record(&result, &data, Some(&counters));
    rec.metadata(meta::RESULT, m);
    let (recording, record_error) = match rec.finish() {
        Ok(p) => (Some(p), None),
        Err(e) => (None, Some(e.to_string())),
    };
    let mut result = result;
    if let Some(e) = &record_error {
        result.notes.push(format!(
            "recording {} failed: {e} (`sledge-bench recover` keeps what reached the disk)",
            path.display()
        ));
    }
    let mut device =
        crate::report::DeviceIdentity::on_port(data.hello.as_ref(), &settings.port, settings.baud);
    if let Some(d) = device.as_mut().filter(|d| d.is_simulated()) {
        d.plant = Some(crate::report::PlantSettings {
            seed: settings.virtual_seed.or(plan.plant_seed),
            speed: None,
            overrides: plan.plant.clone(),
        });
    }
    Ok(RunOutcome {
        device,
        result,
        data,
        recording,
        counters,
        started_unix_ns: now_ns,
        wall_s: sledge_link::HostClock::default()
            .now_ns()
            .saturating_sub(now_ns) as f64
            / 1e9,
        record_error,
    })
}

/// What `/verdicts` gets: each measurement, then the run's verdict (with
/// its errors or failed measurements as the note).
pub fn verdicts(result: &sledge_judge::eval::RunResult) -> Vec<sledge_record::schemas::Verdict> {
    use sledge_record::schemas::Verdict;
    let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
    let mut out: Vec<Verdict> = result
        .measurements
        .iter()
        .map(|m| Verdict {
            kind: "measurement".into(),
            name: m.name.clone(),
            value: finite(m.value),
            value_text: format!("{}", m.value),
            unit: m.unit.clone(),
            low: m.low.map_or(0.0, finite),
            has_low: m.low.is_some_and(f64::is_finite),
            high: m.high.map_or(0.0, finite),
            has_high: m.high.is_some_and(f64::is_finite),
            verdict: m.verdict.as_str().to_string(),
            note: m.note.clone().unwrap_or_default(),
        })
        .collect();
    out.push(Verdict {
        kind: "run".into(),
        name: result.plan.run_name.clone(),
        value_text: result.verdict.as_str().to_string(),
        verdict: result.verdict.as_str().to_string(),
        note: crate::report::problems(result),
        ..Verdict::default()
    });
    out
}

/// The recording's `result` metadata: what `replay` reads back and checks.
/// `counters` are the link's (none in lock step, where there is no link).
pub(crate) fn result_record(
    result: &sledge_judge::eval::RunResult,
    data: &RunData,
    counters: Option<&LinkCounters>,
) -> std::collections::BTreeMap<String, String> {
    let mut m = std::collections::BTreeMap::new();
    m.insert(
        sledge_record::replay::keys::VERDICT.to_string(),
        result.verdict.as_str().to_string(),
    );
    m.insert(
        sledge_record::replay::keys::BENCH_ERROR.to_string(),
        data.bench_error.clone().unwrap_or_default(),
    );
    if let Some(c) = counters {
        m.insert(
            sledge_record::replay::keys::COUNTERS.to_string(),
            serde_json::to_string(c).unwrap_or_default(),
        );
    }
    m.insert(
        "measurements".to_string(),
        result.measurements.len().to_string(),
    );
    m.insert(
        "failed".to_string(),
        result.failed_measurements().count().to_string(),
    );
    m.insert(
        sledge_record::replay::keys::RESULT.to_string(),
        serde_json::to_string(result).unwrap_or_default(),
    );
    m
}

#[cfg(test)]
mod tests {
    use super::*;
    use sledge_judge::plan::{controller_preset, SequenceKind};
    use sledge_judge::sequences::plan_for;
    use sledge_link::{BoxTransport, Connector, LinkConfig};
    use sledge_protocol::{DeviceMessage, EventKind, ModeRequest, SledgeState};
    use sledge_virtual::{spawn_duplex, Speed, VirtualConfig};

    fn duplex_connector() -> Connector {
        Box::new(|| {
            Box::pin(async {
                let cfg = VirtualConfig {
                    speed: Speed::Factor(10.0),
                    ..VirtualConfig::default()
                };
                Ok(Box::new(spawn_duplex(cfg)) as BoxTransport)
            })
        })
    }

    fn fast_travel() -> RunPlan {
        let c = controller_preset("state-feedback").unwrap();
        plan_for(
            SequenceKind::FastTravel,
            ModeRequest::Fast,
            "state-feedback",
            c,
            1,
        )
        .unwrap()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn live_run_data_equals_what_replay_rebuilds_from_the_recording() {
        let link = LinkHandle::connect(duplex_connector(), LinkConfig::default())
            .await
            .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let settings = RunSettings {
            out_dir: dir.path().to_path_buf(),
            port: "duplex".into(),
            baud: 0,
            virtual_seed: Some(0),
            campaign: None,
            live: None,
        };
        let plan = fast_travel();
        let cancel = CancellationToken::new();
        let out = run_plan(&link, &plan, &settings, &cancel).await.unwrap();
        let d = &out.data;
        assert_eq!(d.bench_error, None);
        assert_eq!(d.step_outcomes.len(), plan.steps.len());
        assert!(d
            .step_outcomes
            .iter()
            .all(|o| o.reply == Reply::Ack && !o.timed_out));
        let finished: Vec<u8> = d
            .events
            .iter()
            .filter_map(|e| match e.kind {
                EventKind::MoveFinished { slot, .. } => Some(slot),
                _ => None,
            })
            .collect();
        assert!(finished.ends_with(&[6, 1]), "{finished:?}");
        assert!(out.counters.rx_frames as usize >= d.telemetry.len());
        assert!(out.counters.pings > 0);

        let replayed = sledge_record::replay::load(out.recording.as_deref().unwrap()).unwrap();
        assert_eq!(replayed.plan, plan);
        assert_eq!(
            &replayed.data, d,
            "replay rebuilds exactly the live RunData"
        );
        let again = sledge_judge::eval::evaluate(&replayed.plan, &replayed.data, &plan.limits);
        assert_eq!(again.verdict, out.result.verdict);
        assert_eq!(again.measurements, out.result.measurements);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn cancel_stops_the_motor_and_is_a_bench_error() {
        let link = LinkHandle::connect(duplex_connector(), LinkConfig::default())
            .await
            .unwrap();
        let cancel = CancellationToken::new();
        let flag = cancel.clone();
        tokio::spawn(async move {
            tokio::time::sleep(std::time::Duration::from_millis(150)).await;
            flag.cancel();
        });
        let data = Runner::new(&link, None, cancel)
            .await
            .run(&fast_travel())
            .await;
        assert!(
            data.bench_error
                .as_deref()
                .is_some_and(|e| e.contains("cancelled")),
            "{:?}",
            data.bench_error
        );
        assert!(data.step_outcomes.iter().any(|o| o.reply == Reply::NotSent));
        // The EmergencyStop put the device into its fault state.
        let mut frames = link.attach(None).await;
        let mut stopped = false;
        for _ in 0..100 {
            let next = tokio::time::timeout(std::time::Duration::from_secs(1), frames.recv());
            if let Ok(Some(LinkItem::Frame(f))) = next.await {
                if let DeviceMessage::Telemetry(t) = f.message {
                    stopped |= t.state == SledgeState::Fault;
                }
            }
        }
        assert!(stopped, "device not in Fault(EmergencyStop) after cancel");
    }
}
