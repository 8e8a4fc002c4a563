//! The MCAP writer thread: the link's tap feeds it, it writes zstd chunks
//! and makes them durable about once a second, so a killed daemon loses at
//! most the last second.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, OnceLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use mcap::records::{MessageHeader, Metadata};
use mcap::{Attachment, Writer};
use sledge_protocol::{DeviceMessage, Telemetry};
use tokio_util::sync::CancellationToken;

use super::channels::{ChannelSpec, Channels, Typed};
use super::schemas::{self as sch, Time};
use super::RecordError;
use crate::live::{LiveFeed, LiveView};
use sledge_judge::eval::StepOutcome;
use sledge_link::{HostClock, LinkEvent, Tap};

/// How often chunks are closed and synced to disk.
pub const FLUSH_INTERVAL: Duration = Duration::from_secs(1);

/// Longest span of device time (log time) one chunk covers (R6): at
/// `--speed max` a whole run takes less than [`FLUSH_INTERVAL`] of wall
/// time, and a run in one open chunk left `recover` nothing after a crash
/// or a full disk. A chunk is closed (and handed to the kernel, no fsync)
/// once it spans this much, besides the size limit and the wall-clock sync.
pub const CHUNK_SPAN_NS: u64 = 1_000_000_000;

/// Device control period assumed until a `Hello` says otherwise, µs.
const DEFAULT_PERIOD_US: u32 = 4_000;

/// Envelope samples per telemetry frame (one in N): enough to draw the lines.
const ENVELOPE_EVERY: u32 = 10;

/// `File` shared so the writer thread can `sync_data` under the `BufWriter`.
struct SharedFile(Arc<File>);

impl Write for SharedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        (&*self.0).write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        (&*self.0).flush()
    }
}

impl Seek for SharedFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        (&*self.0).seek(pos)
    }
}

enum Item {
    Tap(Tap),
    Metadata(String, BTreeMap<String, String>),
    Attachment {
        name: String,
        media_type: String,
        data: Vec<u8>,
    },
    /// Anything worth a log line (step started, verdict...).
    Log {
        level: u8,
        name: String,
        message: String,
    },
    SetPeriod(u32),
    /// Feed the live view from now on.
    Live(Arc<LiveView>),
    /// The runner's record of one step, so a cut file keeps them.
    Step {
        host_time_ns: u64,
        outcome: StepOutcome,
    },
    /// One measurement's (or the run's) verdict, for `/verdicts`.
    Verdict {
        host_time_ns: u64,
        verdict: sch::Verdict,
    },
    Finish(mpsc::Sender<Result<PathBuf, RecordError>>),
}

/// Handle to a recording in progress. Cloneable senders feed it from the
/// link's tap; [`Recorder::finish`] writes the summary and index.
pub struct Recorder {
    tx: mpsc::Sender<Item>,
    clock: HostClock,
    join: Option<JoinHandle<()>>,
    path: PathBuf,
    failure: Arc<Failure>,
}

/// The writer's first I/O error, for whoever must stop at once (the runner).
#[derive(Debug, Default)]
struct Failure {
    token: CancellationToken,
    message: OnceLock<String>,
}

impl Failure {
    fn set(&self, e: &RecordError) {
        if self.message.set(e.to_string()).is_ok() {
            self.token.cancel();
        }
    }
}

/// Cheap sender for the link's tap.
#[derive(Clone)]
pub struct RecorderTap(mpsc::Sender<Item>, HostClock, Arc<Failure>);

impl RecorderTap {
    /// Resolves with the error once writing the recording has failed.
    pub async fn failed(&self) -> String {
        self.2.token.cancelled().await;
        self.2.message.get().cloned().unwrap_or_default()
    }

    /// The writer's first error, if any.
    pub fn failure(&self) -> Option<String> {
        self.2.message.get().cloned()
    }

    pub fn tap(&self, t: Tap) {
        // A dead writer thread has already reported its error on finish.
        self.0.send(Item::Tap(t)).ok();
    }
    /// Records the outcome of one plan step on `/steps`, stamped now.
    // `clone`, not a copy: the outcome need not stay `Copy`.
    #[allow(clippy::clone_on_copy)]
    pub fn step(&self, outcome: &StepOutcome) {
        self.0
            .send(Item::Step {
                host_time_ns: self.1.now_ns(),
                outcome: outcome.clone(),
            })
            .ok();
    }

    /// A line on `/events`, stamped with the device time of the last frame
    /// received before this call (items reach the writer in call order).
    pub fn log(&self, level: u8, name: &str, message: &str) {
        self.0
            .send(Item::Log {
                level,
                name: name.into(),
                message: message.into(),
            })
            .ok();
    }
}

impl Recorder {
    /// Creates `path` (which must not exist: never truncates another
    /// recording) and starts the writer thread.
    pub fn create(path: &Path) -> Result<Recorder, RecordError> {
        if let Some(dir) = path.parent() {
            if !dir.as_os_str().is_empty() {
                std::fs::create_dir_all(dir).map_err(|e| RecordError::io(dir, e))?;
            }
        }
        let file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|e| RecordError::io(path, e))?;
        Self::start(file, path)
    }

    /// A new recording in `dir` named after `run_name` and the time; the
    /// name gets `-2`, `-3`... if another run took it first (concurrent
    /// runs never share a file).
    pub fn create_unique(
        dir: &Path,
        run_name: &str,
        unix_ns: u64,
    ) -> Result<Recorder, RecordError> {
        std::fs::create_dir_all(dir).map_err(|e| RecordError::io(dir, e))?;
        let base = super::run_file_name(dir, run_name, unix_ns);
        for n in 1u32.. {
            let path = if n == 1 {
                base.clone()
            } else {
                base.with_file_name(format!(
                    "{}-{n}.mcap",
                    base.file_stem()
                        .map(|s| s.to_string_lossy())
                        .unwrap_or_default()
                ))
            };
            match Self::create(&path) {
                Err(RecordError::Io { source, .. })
                    if source.kind() == std::io::ErrorKind::AlreadyExists && n < 10_000 =>
                {
                    continue
                }
                other => return other,
            }
        }
        unreachable!("the loop returns")
    }

    fn start(file: File, path: &Path) -> Result<Recorder, RecordError> {
        let file = Arc::new(file);
        let writer = super::write_options().create(BufWriter::with_capacity(
            256 * 1024,
            SharedFile(file.clone()),
        ))?;
        let clock = HostClock::default();
        let failure = Arc::new(Failure::default());
        let mut state = WriterState::new(
            writer,
            file,
            path.to_path_buf(),
            clock.now_ns(),
            failure.clone(),
        )?;
        let (tx, rx) = mpsc::channel::<Item>();
        let join = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || state.run(rx))
            .map_err(|e| RecordError::io(path, e))?;
        Ok(Recorder {
            tx,
            clock,
            join: Some(join),
            path: path.to_path_buf(),
            failure,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn tap(&self) -> RecorderTap {
        RecorderTap(self.tx.clone(), self.clock, self.failure.clone())
    }

    pub fn metadata(&self, name: &str, map: BTreeMap<String, String>) {
        self.tx.send(Item::Metadata(name.into(), map)).ok();
    }

    pub fn attach(&self, name: &str, media_type: &str, data: Vec<u8>) {
        self.tx
            .send(Item::Attachment {
                name: name.into(),
                media_type: media_type.into(),
                data,
            })
            .ok();
    }

    /// The device's control period, for tick → time mapping.
    pub fn set_period_us(&self, period_us: u32) {
        self.tx.send(Item::SetPeriod(period_us)).ok();
    }

    pub fn log(&self, level: u8, name: &str, message: &str) {
        self.tap().log(level, name, message)
    }

    /// A verdict on `/verdicts`, stamped with the device time of the last
    /// frame received (a run is judged after its last frame).
    pub fn verdict(&self, verdict: crate::schemas::Verdict) {
        self.tx
            .send(Item::Verdict {
                host_time_ns: self.clock.now_ns(),
                verdict,
            })
            .ok();
    }

    /// Serves everything written from now on on `view` too.
    pub fn set_live(&self, view: Arc<LiveView>) {
        self.tx.send(Item::Live(view)).ok();
    }

    /// Writes the summary; the file is complete and indexed afterwards.
    pub fn finish(mut self) -> Result<PathBuf, RecordError> {
        self.finish_inner()
    }

    fn finish_inner(&mut self) -> Result<PathBuf, RecordError> {
        let (rtx, rrx) = mpsc::channel();
        let sent = self.tx.send(Item::Finish(rtx)).is_ok();
        let result = if sent {
            rrx.recv().unwrap_or(Err(RecordError::WriterGone))
        } else {
            Err(RecordError::WriterGone)
        };
        if let Some(j) = self.join.take() {
            j.join().ok();
        }
        result
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        if self.join.is_some() {
            if let Err(e) = self.finish_inner() {
                tracing::warn!(%e, path = %self.path.display(), "recording not finished cleanly");
            }
        }
    }
}

/// The file's one time base: device time (tick × control period) anchored
/// at the recording's wall-clock start. Host-originated
/// messages take the device time of the last frame received before them
/// (the writer sees items in the order they happened).
struct DeviceClock {
    period_us: u32,
    /// log time − device time, ns; set by the first ticked frame after a
    /// (re)connect or a `Hello`.
    offset_ns: Option<i128>,
    /// Log time of the last frame; before any, the recording's start.
    last_ns: u64,
    /// A frame has set the anchor once.
    anchored: bool,
}

impl DeviceClock {
    fn new(start_ns: u64) -> Self {
        DeviceClock {
            period_us: DEFAULT_PERIOD_US,
            offset_ns: None,
            last_ns: start_ns,
            anchored: false,
        }
    }

    /// Device time of `tick` received at `host_ns`. A new anchor never
    /// lands before the last time written (a board reset or reconnect
    /// continues the timeline, it does not go back).
    fn tick(&mut self, tick: u32, host_ns: u64) -> u64 {
        let device_ns = i128::from(tick) * i128::from(self.period_us) * 1000;
        let last = self.last_ns;
        let first = !self.anchored;
        self.anchored = true;
        // The first frame lands on the recording's wall-clock start (so the
        // file spans exactly the device time of the run); later anchors on
        // the host clock of their frame, never before what was written.
        let offset = *self.offset_ns.get_or_insert_with(|| {
            let at = if first { last } else { host_ns.max(last) };
            i128::from(at) - device_ns
        });
        let t = (device_ns + offset).clamp(0, i128::from(u64::MAX)) as u64;
        self.last_ns = self.last_ns.max(t);
        t
    }

    fn reanchor(&mut self) {
        self.offset_ns = None;
    }

    /// For a message without a tick of its own.
    fn now(&self) -> u64 {
        self.last_ns
    }
}

/// The MCAP writer with the per-channel bookkeeping.
struct Out {
    writer: Option<Writer<BufWriter<SharedFile>>>,
    /// The live view, fed every message as it is written.
    live: Option<LiveFeed>,
    /// Last log time per channel id: log times never go back on a channel.
    last_log: Vec<u64>,
    buf: Vec<u8>,
    /// Log time of the first message of the open chunk, if one is open.
    chunk_start: Option<u64>,
}

impl Out {
    fn write(
        &mut self,
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let Some(w) = self.writer.as_mut() else {
            return Err(RecordError::WriterGone);
        };
        let i = usize::from(channel_id);
        if self.last_log.len() <= i {
            self.last_log.resize(i + 1, 0);
        }
        let log_time = log_time.max(self.last_log[i]);
        self.last_log[i] = log_time;
        match self.chunk_start {
            // A message a second of device time after the chunk's first
            // starts a new chunk; the closed one reaches the file now.
            Some(t0) if log_time.saturating_sub(t0) >= CHUNK_SPAN_NS => {
                w.flush()?;
                self.chunk_start = Some(log_time);
            }
            Some(_) => {}
            None => self.chunk_start = Some(log_time),
        }
        if let Some(live) = self.live.as_mut() {
            live.log(channel_id, log_time, data);
        }
        w.write_to_known_channel(
            &MessageHeader {
                channel_id,
                sequence,
                log_time,
                publish_time,
            },
            data,
        )?;
        Ok(())
    }

    fn json<T: serde::Serialize + schemars::JsonSchema>(
        &mut self,
        ch: &Typed<T>,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        msg: &T,
    ) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        let r = ch
            .ty
            .encode(msg, &mut buf)
            .map_err(|e| RecordError::Json(e.to_string()))
            .and_then(|()| self.write(ch.id, sequence, log_time, publish_time, &buf));
        self.buf = buf;
        r
    }
}

struct WriterState {
    out: Out,
    file: Arc<File>,
    path: PathBuf,
    ch: Channels,
    specs: Vec<ChannelSpec>,
    clock: DeviceClock,
    last_state: Option<sch::StateMsg>,
    last_flush: Instant,
    error: Option<RecordError>,
    telemetry_seen: u32,
    verdicts_seq: u32,
    failure: Arc<Failure>,
}

impl WriterState {
    fn new(
        mut w: Writer<BufWriter<SharedFile>>,
        file: Arc<File>,
        path: PathBuf,
        start_ns: u64,
        failure: Arc<Failure>,
    ) -> Result<Self, RecordError> {
        let mut specs = Vec::new();
        let ch = Channels::new(&mut w, &mut specs)?;
        Ok(WriterState {
            specs,
            out: Out {
                live: None,
                writer: Some(w),
                last_log: Vec::new(),
                buf: Vec::with_capacity(1024),
                chunk_start: None,
            },
            file,
            path,
            ch,
            clock: DeviceClock::new(start_ns),
            last_state: None,
            last_flush: Instant::now(),
            error: None,
            telemetry_seen: 0,
            verdicts_seq: 0,
            failure,
        })
    }

    fn run(&mut self, rx: mpsc::Receiver<Item>) {
        // Reading the clock per item cost ~5 % of the writer at 250 Hz x
        // max speed; a backlog is drained with `try_recv` and the flush
        // deadline is checked every `CLOCK_EVERY` items or when idle.
        const CLOCK_EVERY: u32 = 64;
        let mut since_clock = 0u32;
        loop {
            let next = match rx.try_recv() {
                Ok(item) if since_clock < CLOCK_EVERY => {
                    since_clock += 1;
                    Ok(item)
                }
                Ok(item) => {
                    since_clock = 0;
                    self.flush_if_due();
                    Ok(item)
                }
                Err(mpsc::TryRecvError::Empty) => {
                    since_clock = 0;
                    self.flush_if_due();
                    let wait = FLUSH_INTERVAL.saturating_sub(self.last_flush.elapsed());
                    rx.recv_timeout(wait)
                }
                Err(mpsc::TryRecvError::Disconnected) => Err(RecvTimeoutError::Disconnected),
            };
            match next {
                Ok(Item::Finish(reply)) => {
                    reply.send(self.finish()).ok();
                    return;
                }
                // After the first failure nothing more is written (the
                // MCAP writer refuses anyway); the runner stops at once.
                Ok(_) if self.error.is_some() => {}
                Ok(item) => {
                    if let Err(e) = self.handle(item) {
                        self.fail(e);
                    }
                }
                Err(RecvTimeoutError::Timeout) => self.flush_if_due(),
                Err(RecvTimeoutError::Disconnected) => {
                    // Every handle dropped without finish: close the file properly.
                    if let Err(e) = self.finish() {
                        tracing::warn!(%e, "recording finish on drop failed");
                    }
                    return;
                }
            }
        }
    }

    fn flush_if_due(&mut self) {
        if self.error.is_none() && self.last_flush.elapsed() >= FLUSH_INTERVAL {
            if let Err(e) = self.flush() {
                self.fail(e);
            }
        }
    }

    fn fail(&mut self, e: RecordError) {
        tracing::error!(%e, path = %self.path.display(), "recording write failed; stopping");
        self.failure.set(&e);
        self.error.get_or_insert(e);
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        self.last_flush = Instant::now();
        self.out.chunk_start = None;
        if let Some(w) = self.out.writer.as_mut() {
            w.flush()?;
            self.file
                .sync_data()
                .map_err(|e| RecordError::io(&self.path, e))?;
        }
        Ok(())
    }

    fn finish(&mut self) -> Result<PathBuf, RecordError> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        if let Some(mut w) = self.out.writer.take() {
            w.finish()?;
            let mut inner = w.into_inner();
            inner.flush().map_err(|e| RecordError::io(&self.path, e))?;
            self.file
                .sync_all()
                .map_err(|e| RecordError::io(&self.path, e))?;
        }
        Ok(self.path.clone())
    }

    fn log(
        &mut self,
        log_time: u64,
        level: u8,
        name: &str,
        message: String,
    ) -> Result<(), RecordError> {
        let m = sch::LogMsg::new(Time::from_ns(log_time), level, name, message);
        self.out.json(&self.ch.events, 0, log_time, log_time, &m)
    }

    fn handle(&mut self, item: Item) -> Result<(), RecordError> {
        match item {
            Item::Tap(Tap::Rx {
                host_time_ns,
                raw,
                frame,
            }) => {
                let seq = frame.map(|f| u32::from(f.header.seq)).unwrap_or(0);
                let message = frame.map(|f| f.message);
                let t = match message {
                    Some(DeviceMessage::Telemetry(t)) => self.clock.tick(t.tick, host_time_ns),
                    Some(DeviceMessage::Event(e)) => self.clock.tick(e.tick, host_time_ns),
                    Some(DeviceMessage::Truth(p)) => self.clock.tick(p.tick, host_time_ns),
                    _ => self.clock.now(),
                };
                self.out.write(self.ch.raw_rx, seq, t, host_time_ns, &raw)?;
                match message {
                    Some(DeviceMessage::Telemetry(tm)) => {
                        self.telemetry(seq, t, host_time_ns, &tm)?
                    }
                    Some(DeviceMessage::Event(e)) => {
                        let m = sch::LogMsg::new(
                            Time::from_ns(t),
                            sch::event_level(&e),
                            "device",
                            sch::plain_text(&e.kind),
                        );
                        self.out.json(&self.ch.events, seq, t, host_time_ns, &m)?;
                    }
                    Some(DeviceMessage::Hello(h)) => {
                        self.clock.period_us = h.control_period_us.max(1);
                        self.clock.reanchor();
                        let text = format!("Hello {}", sch::plain_text(&h));
                        self.log(t, sch::LOG_INFO, "device", text)?;
                    }
                    Some(DeviceMessage::Nack(n)) => {
                        let text = format!("Nack of seq {}: {}", n.seq, sch::plain_text(&n.reason));
                        self.log(t, sch::LOG_WARNING, "device", text)?;
                    }
                    Some(DeviceMessage::Truth(p)) => {
                        let m = sch::TruthMsg::new(&p, Time::from_ns(t));
                        self.out.json(&self.ch.truth, seq, t, host_time_ns, &m)?;
                    }
                    Some(DeviceMessage::Burst(b)) => {
                        let step_ns = self.clock.tick(b.tick, host_time_ns);
                        for (at, m) in sch::BurstSampleMsg::all(&b, step_ns) {
                            self.out.json(&self.ch.burst, seq, at, host_time_ns, &m)?;
                        }
                    }
                    Some(DeviceMessage::Ack(_)) | None => {}
                }
            }
            Item::Tap(Tap::Tx {
                host_time_ns,
                raw,
                seq,
                message,
            }) => {
                let t = self.clock.now();
                self.out
                    .write(self.ch.raw_tx, seq.into(), t, host_time_ns, &raw)?;
                let m = sch::CommandMsg {
                    timestamp: Time::from_ns(t),
                    sent_time: Time::from_ns(host_time_ns),
                    seq,
                    message: message.into(),
                };
                self.out
                    .json(&self.ch.commands, seq.into(), t, host_time_ns, &m)?;
            }
            Item::Tap(Tap::Event {
                host_time_ns,
                event,
                counters,
            }) => {
                if matches!(event, LinkEvent::Reconnected { .. }) {
                    self.clock.reanchor();
                }
                let t = self.clock.now();
                let level = match event {
                    LinkEvent::BadFrame { .. } | LinkEvent::Retry { .. } => sch::LOG_WARNING,
                    LinkEvent::Reconnected { .. } => sch::LOG_INFO,
                    _ => sch::LOG_ERROR,
                };
                let text = sch::json_text(&event);
                let m = sch::LinkMsg {
                    timestamp: Time::from_ns(t),
                    host_time: Time::from_ns(host_time_ns),
                    event,
                    counters,
                };
                self.out.json(&self.ch.link, 0, t, host_time_ns, &m)?;
                self.log(t, level, "link", text)?;
            }
            Item::Metadata(name, metadata) => {
                if let Some(w) = self.out.writer.as_mut() {
                    w.write_metadata(&Metadata { name, metadata })?;
                }
            }
            Item::Attachment {
                name,
                media_type,
                data,
            } => {
                let t = self.clock.now();
                if let Some(w) = self.out.writer.as_mut() {
                    w.attach(&Attachment {
                        log_time: t,
                        create_time: HostClock::default().now_ns(),
                        name,
                        media_type,
                        data: std::borrow::Cow::Owned(data),
                    })?;
                }
            }
            Item::Log {
                level,
                name,
                message,
            } => {
                let t = self.clock.now();
                self.log(t, level, &name, message)?;
            }
            Item::SetPeriod(p) => self.clock.period_us = p.max(1),
            Item::Live(view) => self.out.live = Some(view.feed(&self.specs)),
            Item::Step {
                host_time_ns,
                outcome,
            } => {
                let t = self.clock.now();
                let seq = outcome.step;
                let m = sch::StepMsg {
                    timestamp: Time::from_ns(t),
                    host_time: Time::from_ns(host_time_ns),
                    outcome,
                };
                self.out.json(&self.ch.steps, seq, t, host_time_ns, &m)?;
            }
            Item::Verdict {
                host_time_ns,
                verdict,
            } => {
                let t = self.clock.now();
                let m = sch::VerdictMsg {
                    timestamp: Time::from_ns(t),
                    host_time: Time::from_ns(host_time_ns),
                    verdict,
                };
                let seq = self.verdicts_seq;
                self.verdicts_seq += 1;
                self.out.json(&self.ch.verdicts, seq, t, host_time_ns, &m)?;
            }
            // Handled in `run`.
            Item::Finish(_) => {}
        }
        Ok(())
    }

    fn telemetry(
        &mut self,
        seq: u32,
        t: u64,
        host_time_ns: u64,
        tm: &Telemetry,
    ) -> Result<(), RecordError> {
        let ts = Time::from_ns(t);
        let m = sch::TelemetryMsg::new(tm, ts, Time::from_ns(host_time_ns));
        self.out
            .json(&self.ch.telemetry, seq, t, host_time_ns, &m)?;
        let state = sch::StateMsg::new(tm, ts);
        if !self.last_state.as_ref().is_some_and(|s| s.same_as(&state)) {
            self.out
                .json(&self.ch.state, seq, t, host_time_ns, &state)?;
            self.last_state = Some(state);
        }
        if self.telemetry_seen.is_multiple_of(ENVELOPE_EVERY) {
            let m = sch::EnvelopeMsg::new(tm, ts);
            self.out.json(&self.ch.envelope, seq, t, host_time_ns, &m)?;
        }
        self.telemetry_seen = self.telemetry_seen.wrapping_add(1);
        Ok(())
    }
}
