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
use serde_json::{json, Value};
use sledge_core::model::demands;
use sledge_protocol::{DeviceMessage, Mode, Telemetry, PROTOCOL_VERSION, SCHEMA_FINGERPRINT};
use tokio_util::sync::CancellationToken;

use super::schemas::{self as sch, RAW_ENCODING};
use super::{topics, RecordError};
use crate::link::{LinkCounters, Tap};

/// How often chunks are closed and synced to disk.
pub const FLUSH_INTERVAL: Duration = Duration::from_secs(1);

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
    /// The runner's record of one step (JSON), so a cut file keeps them.
    Step(Value),
    Finish(mpsc::Sender<Result<PathBuf, RecordError>>),
}

/// Handle to a recording in progress. Cloneable senders feed it from the
/// link's tap; [`Recorder::finish`] writes the summary and index.
pub struct Recorder {
    tx: mpsc::Sender<Item>,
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
pub struct RecorderTap(mpsc::Sender<Item>, Arc<Failure>);

impl RecorderTap {
    /// Resolves with the error once writing the recording has failed.
    pub async fn failed(&self) -> String {
        self.1.token.cancelled().await;
        self.1.message.get().cloned().unwrap_or_default()
    }

    /// The writer's first error, if any.
    pub fn failure(&self) -> Option<String> {
        self.1.message.get().cloned()
    }

    pub fn tap(&self, t: Tap) {
        // A dead writer thread has already reported its error on finish.
        self.0.send(Item::Tap(t)).ok();
    }
    /// Records the outcome of one plan step on `/steps`.
    pub fn step(&self, outcome: Value) {
        self.0.send(Item::Step(outcome)).ok();
    }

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
        let failure = Arc::new(Failure::default());
        let mut state = WriterState::new(writer, file, path.to_path_buf(), failure.clone())?;
        let (tx, rx) = mpsc::channel::<Item>();
        let join = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || state.run(rx))
            .map_err(|e| RecordError::io(path, e))?;
        Ok(Recorder {
            tx,
            join: Some(join),
            path: path.to_path_buf(),
            failure,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn tap(&self) -> RecorderTap {
        RecorderTap(self.tx.clone(), self.failure.clone())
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

struct Channels {
    raw_rx: u16,
    raw_tx: u16,
    telemetry: u16,
    state: u16,
    events: u16,
    link: u16,
    commands: u16,
    reference: u16,
    envelope: u16,
    steps: u16,
}

struct WriterState {
    writer: Option<Writer<BufWriter<SharedFile>>>,
    file: Arc<File>,
    path: PathBuf,
    ch: Channels,
    period_us: u32,
    /// host_ns − device_ns, set by the first telemetry after (re)connect.
    offset_ns: Option<i128>,
    last_state: Option<(u8, u8, u8, u8)>,
    last_flush: Instant,
    error: Option<RecordError>,
    last_counters: LinkCounters,
    telemetry_seen: u32,
    failure: Arc<Failure>,
}

impl WriterState {
    fn new(
        mut w: Writer<BufWriter<SharedFile>>,
        file: Arc<File>,
        path: PathBuf,
        failure: Arc<Failure>,
    ) -> Result<Self, RecordError> {
        let json_schema = |w: &mut Writer<_>, v: Value| -> Result<u16, RecordError> {
            let name = v["title"].as_str().unwrap_or("object").to_string();
            Ok(w.add_schema(&name, "jsonschema", v.to_string().as_bytes())?)
        };
        let mut meta = BTreeMap::new();
        meta.insert("protocol_version".into(), PROTOCOL_VERSION.to_string());
        meta.insert(
            "schema_fingerprint".into(),
            format!("{SCHEMA_FINGERPRINT:#010x}"),
        );
        meta.insert(
            "format".into(),
            "exact wire bytes of one frame: COBS(header|postcard|crc16) 0x00".into(),
        );
        let raw_rx = w.add_channel(0, topics::RAW_RX, RAW_ENCODING, &meta)?;
        let raw_tx = w.add_channel(0, topics::RAW_TX, RAW_ENCODING, &meta)?;
        let none = BTreeMap::new();
        let s = json_schema(&mut w, sch::telemetry_schema())?;
        let telemetry = w.add_channel(s, topics::TELEMETRY, "json", &none)?;
        let s = json_schema(&mut w, sch::state_schema())?;
        let state = w.add_channel(s, topics::STATE, "json", &none)?;
        let log = json_schema(&mut w, sch::log_schema())?;
        let events = w.add_channel(log, topics::EVENTS, "json", &none)?;
        let s = json_schema(&mut w, link_schema())?;
        let link = w.add_channel(s, topics::LINK, "json", &none)?;
        let s = json_schema(
            &mut w,
            sch::object_schema(
                "sledge.Command",
                &[("seq", "integer"), ("command", "string")],
            ),
        )?;
        let commands = w.add_channel(s, topics::COMMANDS, "json", &none)?;
        let s = json_schema(
            &mut w,
            sch::object_schema("sledge.SpeedReference", &[("speed_m_s", "number")]),
        )?;
        let reference = w.add_channel(s, topics::REFERENCE, "json", &none)?;
        let s = json_schema(
            &mut w,
            sch::object_schema(
                "sledge.Envelope",
                &[
                    ("cruise_m_s", "number"),
                    ("upper_m_s", "number"),
                    ("lower_m_s", "number"),
                    ("clamp_max_m_s", "number"),
                ],
            ),
        )?;
        let envelope = w.add_channel(s, topics::ENVELOPE, "json", &none)?;
        let s = json_schema(
            &mut w,
            sch::object_schema(
                "sledge.StepOutcome",
                &[("step", "integer"), ("reply", "string")],
            ),
        )?;
        let steps = w.add_channel(s, topics::STEPS, "json", &none)?;
        Ok(WriterState {
            writer: Some(w),
            file,
            path,
            ch: Channels {
                raw_rx,
                raw_tx,
                telemetry,
                state,
                events,
                link,
                commands,
                reference,
                envelope,
                steps,
            },
            period_us: DEFAULT_PERIOD_US,
            offset_ns: None,
            last_state: None,
            last_flush: Instant::now(),
            error: None,
            last_counters: LinkCounters::default(),
            telemetry_seen: 0,
            failure,
        })
    }

    fn run(&mut self, rx: mpsc::Receiver<Item>) {
        loop {
            let wait = FLUSH_INTERVAL.saturating_sub(self.last_flush.elapsed());
            match rx.recv_timeout(wait) {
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
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    // Every handle dropped without finish: close the file properly.
                    if let Err(e) = self.finish() {
                        tracing::warn!(%e, "recording finish on drop failed");
                    }
                    return;
                }
            }
            if self.error.is_none() && self.last_flush.elapsed() >= FLUSH_INTERVAL {
                if let Err(e) = self.flush() {
                    self.fail(e);
                }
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
        if let Some(w) = self.writer.as_mut() {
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
        if let Some(mut w) = self.writer.take() {
            w.finish()?;
            let mut inner = w.into_inner();
            inner.flush().map_err(|e| RecordError::io(&self.path, e))?;
            self.file
                .sync_all()
                .map_err(|e| RecordError::io(&self.path, e))?;
        }
        Ok(self.path.clone())
    }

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

    fn write_json(
        &mut self,
        channel_id: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        v: &Value,
    ) -> Result<(), RecordError> {
        let data = serde_json::to_vec(v).map_err(|e| RecordError::Json(e.to_string()))?;
        self.write(channel_id, sequence, log_time, publish_time, &data)
    }

    /// Device tick on the host clock.
    fn device_time(&mut self, tick: u32, host_ns: u64) -> u64 {
        let device_ns = i128::from(tick) * i128::from(self.period_us) * 1000;
        let offset = *self
            .offset_ns
            .get_or_insert(i128::from(host_ns) - device_ns);
        (device_ns + offset).max(0) as u64
    }

    fn handle(&mut self, item: Item) -> Result<(), RecordError> {
        match item {
            Item::Tap(Tap::Rx {
                host_time_ns,
                raw,
                frame,
            }) => {
                let seq = frame.map(|f| u32::from(f.header.seq)).unwrap_or(0);
                let publish = match frame.map(|f| f.message) {
                    Some(DeviceMessage::Telemetry(t)) => self.device_time(t.tick, host_time_ns),
                    Some(DeviceMessage::Event(e)) => self.device_time(e.tick, host_time_ns),
                    _ => host_time_ns,
                };
                self.write(self.ch.raw_rx, seq, host_time_ns, publish, &raw)?;
                match frame.map(|f| f.message) {
                    Some(DeviceMessage::Telemetry(t)) => {
                        self.telemetry(seq, host_time_ns, publish, &t)?
                    }
                    Some(DeviceMessage::Event(e)) => {
                        let msg = format!("{:?}", e.kind);
                        let v = sch::log_json(publish, sch::event_level(&e), "device", &msg);
                        self.write_json(self.ch.events, seq, host_time_ns, publish, &v)?;
                    }
                    Some(DeviceMessage::Hello(h)) => {
                        self.period_us = h.control_period_us.max(1);
                        self.offset_ns = None;
                        let v =
                            sch::log_json(host_time_ns, sch::LOG_INFO, "device", &format!("{h:?}"));
                        self.write_json(self.ch.events, seq, host_time_ns, host_time_ns, &v)?;
                    }
                    Some(DeviceMessage::Nack(n)) => {
                        let v = sch::log_json(
                            host_time_ns,
                            sch::LOG_WARNING,
                            "device",
                            &format!("Nack seq {}: {:?}", n.seq, n.reason),
                        );
                        self.write_json(self.ch.events, seq, host_time_ns, host_time_ns, &v)?;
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
                self.write(self.ch.raw_tx, seq.into(), host_time_ns, host_time_ns, &raw)?;
                let v = json!({"seq": seq, "command": format!("{message:?}")});
                self.write_json(self.ch.commands, seq.into(), host_time_ns, host_time_ns, &v)?;
            }
            Item::Tap(Tap::Event {
                host_time_ns,
                event,
                counters,
            }) => {
                self.last_counters = counters;
                if matches!(event, crate::link::LinkEvent::Reconnected { .. }) {
                    self.offset_ns = None;
                }
                let mut v =
                    serde_json::to_value(&event).map_err(|e| RecordError::Json(e.to_string()))?;
                v["counters"] =
                    serde_json::to_value(counters).map_err(|e| RecordError::Json(e.to_string()))?;
                self.write_json(self.ch.link, 0, host_time_ns, host_time_ns, &v)?;
                let level = match event {
                    crate::link::LinkEvent::BadFrame { .. } => sch::LOG_WARNING,
                    crate::link::LinkEvent::Retry { .. } => sch::LOG_WARNING,
                    crate::link::LinkEvent::Reconnected { .. } => sch::LOG_INFO,
                    _ => sch::LOG_ERROR,
                };
                let text = v["event"].as_str().unwrap_or("link").to_string();
                let log = sch::log_json(host_time_ns, level, "link", &format!("{text}: {v}"));
                self.write_json(self.ch.events, 0, host_time_ns, host_time_ns, &log)?;
            }
            Item::Metadata(name, metadata) => {
                if let Some(w) = self.writer.as_mut() {
                    w.write_metadata(&Metadata { name, metadata })?;
                }
            }
            Item::Attachment {
                name,
                media_type,
                data,
            } => {
                let now = crate::link::HostClock::default().now_ns();
                if let Some(w) = self.writer.as_mut() {
                    w.attach(&Attachment {
                        log_time: now,
                        create_time: now,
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
                let now = crate::link::HostClock::default().now_ns();
                let v = sch::log_json(now, level, &name, &message);
                self.write_json(self.ch.events, 0, now, now, &v)?;
            }
            Item::SetPeriod(p) => self.period_us = p.max(1),
            Item::Step(v) => {
                let now = crate::link::HostClock::default().now_ns();
                let seq = v["step"].as_u64().unwrap_or(0) as u32;
                self.write_json(self.ch.steps, seq, now, now, &v)?;
            }
            // Handled in `run`.
            Item::Finish(_) => {}
        }
        Ok(())
    }

    fn telemetry(
        &mut self,
        seq: u32,
        log_time: u64,
        publish: u64,
        t: &Telemetry,
    ) -> Result<(), RecordError> {
        let v = sch::telemetry_json(t, self.period_us);
        self.write_json(self.ch.telemetry, seq, log_time, publish, &v)?;
        let key = (
            t.state as u8,
            t.mode as u8,
            t.controller as u8,
            t.target_slot,
        );
        if self.last_state != Some(key) {
            self.last_state = Some(key);
            let v = sch::state_json(t);
            self.write_json(self.ch.state, seq, log_time, publish, &v)?;
        }
        let r = json!({"speed_m_s": f64::from(t.speed_setpoint_um_s) / 1e6});
        self.write_json(self.ch.reference, seq, log_time, publish, &r)?;
        if self.telemetry_seen.is_multiple_of(ENVELOPE_EVERY) {
            let e = envelope_json(t);
            self.write_json(self.ch.envelope, seq, log_time, publish, &e)?;
        }
        self.telemetry_seen = self.telemetry_seen.wrapping_add(1);
        Ok(())
    }
}

/// Requirement lines for a plot: cruise ± the oscillation demand in the
/// direction of travel, and the clamp speed limit.
fn envelope_json(t: &Telemetry) -> Value {
    let cruise = match t.mode {
        Mode::Fast => demands::FAST_SPEED_M_S,
        Mode::Slow => demands::SLOW_SPEED_M_S,
    };
    let sign = if t.speed_setpoint_um_s < 0 { -1.0 } else { 1.0 };
    json!({
        "cruise_m_s": sign * cruise,
        "upper_m_s": sign * cruise * (1.0 + demands::OSCILLATION_MAX_FRACTION),
        "lower_m_s": sign * cruise * (1.0 - demands::OSCILLATION_MAX_FRACTION),
        "clamp_max_m_s": sign * demands::CLAMP_SPEED_MAX_M_S,
    })
}

fn link_schema() -> Value {
    let mut props = serde_json::Map::new();
    props.insert("event".into(), json!({"type": "string"}));
    let counters: serde_json::Map<String, Value> = serde_json::to_value(LinkCounters::default())
        .ok()
        .and_then(|v| v.as_object().cloned())
        .unwrap_or_default()
        .into_iter()
        .map(|(k, _)| (k, json!({"type": "integer"})))
        .collect();
    props.insert(
        "counters".into(),
        json!({"type": "object", "properties": counters}),
    );
    json!({"title": "sledge.LinkEvent", "type": "object", "properties": props})
}
