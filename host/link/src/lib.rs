//! The host end of the wire: handshake, heartbeat, commands with Ack/Nack,
//! supervision (loss, reconnect, board reset) and the counters.
//!
//! One task owns the connection (`task.rs`): a `select!` over shutdown,
//! requests from [`LinkHandle`]s, the transport and the timers (answer
//! timeouts, heartbeat, silence). Every frame goes first to the tap (the
//! recorder), so every byte is recorded before anything else sees it; then
//! Acks/Nacks to the command waiting for that sequence number, and the rest
//! in order to the one subscriber ([`Frames`], the runner). Observers (live
//! view) get the same taps on a broadcast channel. The status (state,
//! Hello, counters) is a `watch` that never blocks.
//!
//! The link knows no plan, no judge and no virtual device: [`ports`] names
//! the serial ports, [`frames`] splits and counts the byte stream (sans-io),
//! and the lock-step numbers come from `sledge_protocol::lockstep`.

#![forbid(unsafe_code)]

pub mod diagnose;
pub mod frames;
pub mod ports;
mod task;

use std::future::Future;
use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use bytes::Bytes;
use serde::Serialize;
use sledge_protocol::{
    Command, DeviceMessage, Frame, FrameError, Hello, HostMessage, NackReason, PROTOCOL_VERSION,
};
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::sync::{broadcast, mpsc, oneshot, watch, Notify};
use tokio_util::sync::CancellationToken;

pub use frames::{decode_rx, LinkCounters, RxAccounting, SeqStep, SeqTracker, Splitter};

use ports::PortSpec;

/// Any byte transport: a serial port, a PTY, or an in-process duplex.
pub trait Transport: AsyncRead + AsyncWrite + Unpin + Send {}
impl<T: AsyncRead + AsyncWrite + Unpin + Send> Transport for T {}
pub type BoxTransport = Box<dyn Transport>;
pub type ConnectFuture = Pin<Box<dyn Future<Output = io::Result<BoxTransport>> + Send>>;
/// Opens the transport again; called at start and for every reconnect.
pub type Connector = Box<dyn FnMut() -> ConnectFuture + Send>;

use sledge_protocol::lockstep::{
    CORE_PING_EVERY_TICKS, LOCKSTEP_GRANT_EVERY_TICKS, LOCKSTEP_STOP_GRANT_TICKS,
};

/// Largest single read from the transport, bytes.
const READ_CHUNK: usize = 256;

pub use sledge_protocol::DEFAULT_BAUD;

/// How long one connection attempt to a `tcp://` port may take.
pub const TCP_CONNECT_TIMEOUT: Duration = Duration::from_secs(5);

/// A connector for a serial device (or a `tcp://` remote port); USB
/// identities are re-resolved on each attempt so a replugged adapter with a
/// new path is found.
pub fn serial_connector(spec: PortSpec, baud: u32) -> Connector {
    Box::new(move || {
        let spec = spec.clone();
        Box::pin(async move {
            if let PortSpec::Tcp(addr) = &spec {
                // A remote port: raw bytes over TCP; a closed connection
                // is a lost link, reconnected like an unplugged adapter.
                // A black-holed host would otherwise hold the attempt for
                // the OS's SYN timeout (minutes).
                let s = tokio::time::timeout(
                    TCP_CONNECT_TIMEOUT,
                    tokio::net::TcpStream::connect(addr.as_str()),
                )
                .await
                .map_err(|_| {
                    io::Error::new(
                        io::ErrorKind::TimedOut,
                        format!("tcp://{addr}: no connection in {TCP_CONNECT_TIMEOUT:?}"),
                    )
                })?
                .map_err(|e| io::Error::new(e.kind(), format!("tcp://{addr}: {e}")))?;
                s.set_nodelay(true).ok();
                return Ok(Box::new(s) as BoxTransport);
            }
            let path = ports::resolve(&spec)
                .map_err(|e| io::Error::new(io::ErrorKind::NotFound, e.to_string()))?;
            let port = tokio_serial::SerialStream::open(&tokio_serial::new(&path, baud))
                .map_err(|e| io::Error::other(format!("{path}: {e}")))?;
            Ok(Box::new(port) as BoxTransport)
        })
    })
}

#[derive(Debug, Clone)]
pub struct LinkConfig {
    /// Wait for one Ack/Nack before retransmitting.
    pub ack_timeout: Duration,
    /// Retransmissions after the first attempt.
    pub retries: u32,
    /// No frame at all for this long: the link is lost.
    pub silence_timeout: Duration,
    /// Ping after this many device ticks (device time; the move watchdog
    /// runs on device time, and the virtual device may run faster).
    pub ping_every_ticks: u32,
    /// Ping at least this often in wall time, whatever the device clock does.
    pub ping_wall_floor: Duration,
    pub reconnect_backoff_start: Duration,
    pub reconnect_backoff_max: Duration,
    /// Give up reconnecting after this long.
    pub reconnect_deadline: Duration,
    /// How long to wait for `Hello` after `GetInfo`.
    pub hello_timeout: Duration,
    /// Lock step with a virtual device that follows the host's Pings
    /// (`sledge_protocol::lockstep`): the link pings only with ticks its
    /// subscriber has read (at the tick each heartbeat fell due, not
    /// whenever the task got to it), never on its own timers, and holds
    /// no silence against a device it is not granting ticks to; commands
    /// sent with [`LinkHandle::command_at`] go behind a `Ping` of their
    /// anchor tick.
    pub lockstep: bool,
}

impl LinkConfig {
    /// The configuration for a lock-stepped virtual device: also a longer
    /// answer timeout, since a retransmission would add a frame to the
    /// device's output (a machine under load may stall the host this long).
    pub fn lockstep() -> Self {
        LinkConfig {
            lockstep: true,
            // The device runs only a few ticks past the last Ping.
            ping_every_ticks: LOCKSTEP_GRANT_EVERY_TICKS,
            ack_timeout: Duration::from_secs(2),
            silence_timeout: Duration::from_secs(5),
            ..LinkConfig::default()
        }
    }
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            ack_timeout: Duration::from_millis(300),
            retries: 3,
            silence_timeout: Duration::from_millis(1500),
            ping_every_ticks: CORE_PING_EVERY_TICKS,
            ping_wall_floor: Duration::from_millis(100),
            reconnect_backoff_start: Duration::from_millis(50),
            reconnect_backoff_max: Duration::from_secs(1),
            reconnect_deadline: Duration::from_secs(15),
            hello_timeout: Duration::from_secs(2),
            lockstep: false,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("cannot open the port: {0}")]
    Open(io::Error),
    /// The transport went away (a write failed, the device vanished).
    #[error("link lost: {0}")]
    Lost(String),
    /// A command was given while the link was down (the last loss, if any).
    #[error("not connected{}", .0.as_deref().map(|w| format!(": {w}")).unwrap_or_default())]
    NotConnected(Option<String>),
    /// The device answered `GetInfo` with a `Nack`: it is there, but it
    /// will not identify itself (not a lost link).
    #[error("the device refused the handshake (GetInfo: {0:?})")]
    HandshakeRefused(NackReason),
    /// The link came up but its status carries no `Hello` (a link bug).
    #[error("link up without a Hello")]
    NoHello,
    /// The link's task is gone: the handle outlived it.
    #[error("link task ended")]
    TaskEnded,
    /// The link was shut down while this waited.
    #[error("link shut down")]
    ShutDown,
    #[error("no frame from the device for {0:?}")]
    Silent(Duration),
    #[error("no answer to {what} (seq {seq}) after {attempts} attempts")]
    NoAnswer {
        what: String,
        seq: u16,
        attempts: u32,
    },
    /// The port never answered the handshake's `GetInfo`; what it sent
    /// meanwhile says why (silent, text, another baud rate, garbage).
    #[error("no answer to GetInfo after {attempts} attempts: {diagnosis}")]
    NoHandshake {
        attempts: u32,
        diagnosis: diagnose::PortDiagnosis,
    },
    #[error("timed out after {0:?} waiting for {1}")]
    Timeout(Duration, &'static str),
    /// The device's `Hello` (or frame version) is not this host's protocol
    /// (`Hello::check_compatible`, the one check both ends share).
    #[error("protocol mismatch: {0}")]
    Incompatible(sledge_protocol::Incompatible),
    #[error("cannot encode a frame: {0}")]
    Encode(FrameError),
    #[error("reconnect gave up after {0:?}: {1}")]
    ReconnectFailed(Duration, String),
}

// Not `#[from]`: that would make it the error's source as well, and a
// report would print the mismatch twice.
impl From<sledge_protocol::Incompatible> for LinkError {
    fn from(e: sledge_protocol::Incompatible) -> Self {
        LinkError::Incompatible(e)
    }
}

impl LinkError {
    /// Errors after which the transport is gone and a reconnect may help.
    pub fn is_lost(&self) -> bool {
        matches!(
            self,
            LinkError::Lost(_) | LinkError::Silent(_) | LinkError::NotConnected(_)
        )
    }
}

/// One decoded device frame with its exact wire bytes.
#[derive(Debug, Clone)]
pub struct RxFrame {
    /// Host receive time, ns since the Unix epoch.
    pub host_time_ns: u64,
    pub raw: Bytes,
    pub seq: u16,
    pub message: DeviceMessage,
}

/// The answer to a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Answer {
    Ack,
    Nack(#[serde(serialize_with = "debug_string")] NackReason),
}

fn debug_string<T: std::fmt::Debug, S: serde::Serializer>(v: &T, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&format!("{v:?}"))
}

/// Link-level happenings, recorded as diagnostics and log lines.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum LinkEvent {
    Lost { reason: String },
    Reconnected { attempts: u32 },
    DeviceReset { reason: String },
    BadFrame { error: String, len: usize },
    Retry { seq: u16, attempt: u32 },
    EmergencyStop { reason: String, answered: bool },
}

/// What the tap sees: every byte in each direction, and link events.
#[derive(Debug, Clone)]
pub enum Tap {
    Rx {
        host_time_ns: u64,
        raw: Bytes,
        frame: Option<Frame<DeviceMessage>>,
    },
    Tx {
        host_time_ns: u64,
        raw: Bytes,
        seq: u16,
        message: HostMessage,
    },
    Event {
        host_time_ns: u64,
        event: LinkEvent,
        counters: LinkCounters,
    },
}

pub type TapFn = Box<dyn FnMut(Tap) + Send>;

/// Host wall clock made monotonic: epoch at start plus `Instant` elapsed.
#[derive(Debug, Clone, Copy)]
pub struct HostClock {
    origin: Instant,
    origin_ns: u64,
}

impl Default for HostClock {
    fn default() -> Self {
        HostClock {
            origin: Instant::now(),
            origin_ns: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map(|d| d.as_nanos() as u64)
                .unwrap_or(0),
        }
    }
}

impl HostClock {
    pub fn now_ns(&self) -> u64 {
        self.origin_ns + self.origin.elapsed().as_nanos() as u64
    }
}

/// Where the link is; published on a `watch` that never blocks the reader.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkState {
    /// First open and handshake.
    Connecting,
    /// Handshake done; commands go out.
    Up,
    /// The transport was lost; the task reopens it with backoff.
    Reconnecting,
    /// The task has ended (shutdown, or the first connect failed).
    Closed,
}

/// A snapshot of the link, always current, cheap to read.
#[derive(Debug, Clone, Serialize)]
pub struct LinkStatus {
    pub state: LinkState,
    /// The device's last `Hello`.
    pub hello: Option<Hello>,
    pub counters: LinkCounters,
    /// Why the link last went down, or why the last attempt failed.
    pub last_error: Option<String>,
    /// Attempts in the current reconnect.
    pub reconnect_attempts: u32,
}

impl LinkStatus {
    pub fn is_up(&self) -> bool {
        self.state == LinkState::Up
    }
}

/// What the subscriber of a link receives, in wire order. Acks and Nacks
/// go to the command that waits for them, not here.
#[derive(Debug, Clone)]
pub enum LinkItem {
    Frame(RxFrame),
    /// The transport is gone; everything received before is above.
    Lost(String),
    /// Reconnected and handshaken again.
    Up(Hello),
    /// The board rebooted (unexpected `Hello`, device tick went back); in
    /// order, before the frame that showed it.
    DeviceReset(String),
}

/// Frames in the order they arrived, for the one task that owns them (the
/// runner). The channel is bounded; a subscriber that falls this far
/// behind is cut off (the recorder still has every byte) and sees the end.
pub struct Frames {
    rx: mpsc::Receiver<LinkItem>,
    pace: Arc<Pace>,
    /// Link counters when this stream (and its tap) started.
    pub counters_at_start: LinkCounters,
}

/// Shared between a subscriber and the link task: the heartbeat follows
/// the device ticks the subscriber has *read*, not only received, so a
/// device that runs as fast as the host keeps up (the virtual one at
/// `--speed max`, paced by the tick in each Ping) never runs far ahead of
/// what the runner has judged.
#[derive(Debug, Default)]
struct Pace {
    /// Last telemetry tick the subscriber took; `u64::MAX` for none yet.
    read_tick: AtomicU64,
    /// Tick in the last Ping sent.
    ping_tick: AtomicU64,
    every_ticks: u32,
    /// Woken when `read_tick` is `every_ticks` past `ping_tick`.
    wake: Notify,
    /// Set by the link task when it cut this subscriber off.
    overflowed: AtomicBool,
    /// Lock step: the ticks read at which a heartbeat fell due, in order,
    /// each 25 past the one before (decided here, on the subscriber's side,
    /// so the set does not depend on when the link task gets to them).
    due: std::sync::Mutex<(Option<u32>, std::collections::VecDeque<u32>)>,
}

impl Pace {
    fn new(every_ticks: u32) -> Self {
        Pace {
            read_tick: AtomicU64::new(u64::MAX),
            ping_tick: AtomicU64::new(u64::MAX),
            every_ticks,
            ..Pace::default()
        }
    }

    /// Takes the ticks at which a heartbeat fell due (lock step), up to
    /// `upto` if given (later ones wait for a later call).
    fn take_due(&self, upto: Option<u32>) -> Vec<u32> {
        self.due
            .lock()
            .map(|mut d| {
                let q = &mut d.1;
                let n = q
                    .iter()
                    .take_while(|t| upto.is_none_or(|u| **t <= u))
                    .count();
                q.drain(..n).collect()
            })
            .unwrap_or_default()
    }

    fn any_due(&self) -> bool {
        self.due.lock().is_ok_and(|d| !d.1.is_empty())
    }

    fn read_tick(&self) -> Option<u32> {
        let t = self.read_tick.load(Ordering::Relaxed);
        (t != u64::MAX).then_some(t as u32)
    }

    fn took(&self, item: &LinkItem) {
        if let LinkItem::Frame(RxFrame {
            message: DeviceMessage::Telemetry(t),
            ..
        }) = item
        {
            self.read_tick.store(u64::from(t.tick), Ordering::Relaxed);
            if let Ok(mut due) = self.due.lock() {
                let (last, queue) = &mut *due;
                if last.is_none_or(|l| t.tick.wrapping_sub(l) >= self.every_ticks) {
                    *last = Some(t.tick);
                    queue.push_back(t.tick);
                }
            }
            let ping = self.ping_tick.load(Ordering::Relaxed);
            if ping == u64::MAX || t.tick.wrapping_sub(ping as u32) >= self.every_ticks {
                self.wake.notify_one();
            }
        }
    }
}

/// Frames a subscriber may have queued before it is cut off (~65 s at 250 Hz).
pub const SUBSCRIBER_QUEUE: usize = 16_384;

impl Frames {
    /// Next item; `None` when the link detached this subscriber or ended.
    pub async fn recv(&mut self) -> Option<LinkItem> {
        let item = self.rx.recv().await;
        if let Some(i) = &item {
            self.pace.took(i);
        }
        item
    }

    /// Next item if one is queued now.
    pub fn try_recv(&mut self) -> Option<LinkItem> {
        let item = self.rx.try_recv().ok();
        if let Some(i) = &item {
            self.pace.took(i);
        }
        item
    }

    /// Whether the link cut this subscriber off because it fell behind.
    pub fn overflowed(&self) -> bool {
        self.pace.overflowed.load(Ordering::Relaxed)
    }
}

/// A request to the link task.
enum Request {
    Command {
        msg: HostMessage,
        retries: u32,
        /// Lock step: sent right behind a `Ping` of this tick.
        anchor: Option<u32>,
        reply: oneshot::Sender<Result<Answer, LinkError>>,
        /// Told (or dropped) once the frame is written.
        written: Option<oneshot::Sender<()>>,
        /// Lock step: a `Ping` of this tick right after the frame, so the
        /// device runs on to send the answer although nobody reads.
        then_grant: Option<u32>,
    },
    /// Replace the recorder tap and the frame subscriber (atomically, so
    /// both see the stream from the same frame on).
    Attach {
        tap: Option<TapFn>,
        frames: Option<(mpsc::Sender<LinkItem>, Arc<Pace>)>,
        /// The counters at the switch: what the new tap sees starts here.
        done: oneshot::Sender<LinkCounters>,
    },
    /// Replace the recorder tap only.
    SetTap {
        tap: Option<TapFn>,
        done: oneshot::Sender<()>,
    },
    Event(LinkEvent),
}

/// A cheap, cloneable handle to the task that owns one device link.
/// Commands are matched to their Ack/Nack by sequence number; the status is
/// a `watch`, so reading it never waits for the link.
#[derive(Clone)]
pub struct LinkHandle {
    requests: mpsc::UnboundedSender<Request>,
    status: watch::Receiver<LinkStatus>,
    shutdown: CancellationToken,
    taps: broadcast::Sender<Tap>,
    clock: HostClock,
    cfg: LinkConfig,
    /// Largest Ping nonce sent on the current connection (`u64::MAX`: none).
    last_nonce: Arc<AtomicU64>,
}

/// Taps an observer (live view) may lag behind before it misses some.
pub const OBSERVER_QUEUE: usize = 4_096;

impl LinkHandle {
    /// Opens the transport and performs the handshake; fails if either
    /// fails. After that the task reconnects on its own whenever the link
    /// is lost.
    pub async fn connect(connector: Connector, cfg: LinkConfig) -> Result<LinkHandle, LinkError> {
        let (ready_tx, ready_rx) = oneshot::channel();
        let handle = Self::start(connector, cfg, Some(ready_tx));
        match ready_rx.await {
            Ok(Ok(_)) => Ok(handle),
            Ok(Err(e)) => Err(e),
            Err(_) => Err(LinkError::TaskEnded),
        }
    }

    /// Starts the task and returns at once; it keeps trying to connect
    /// (the daemon: a board may be plugged in later).
    pub fn spawn(connector: Connector, cfg: LinkConfig) -> LinkHandle {
        Self::start(connector, cfg, None)
    }

    fn start(
        connector: Connector,
        cfg: LinkConfig,
        ready: Option<oneshot::Sender<Result<Hello, LinkError>>>,
    ) -> LinkHandle {
        let (req_tx, req_rx) = mpsc::unbounded_channel();
        let (status_tx, status_rx) = watch::channel(LinkStatus {
            state: LinkState::Connecting,
            hello: None,
            counters: LinkCounters::default(),
            last_error: None,
            reconnect_attempts: 0,
        });
        let shutdown = CancellationToken::new();
        let (taps, _) = broadcast::channel(OBSERVER_QUEUE);
        let clock = HostClock::default();
        let last_nonce = Arc::new(AtomicU64::new(u64::MAX));
        let task = task::LinkTask::new(
            connector,
            cfg.clone(),
            clock,
            status_tx,
            taps.clone(),
            shutdown.clone(),
            last_nonce.clone(),
        );
        tokio::spawn(task.run(req_rx, ready));
        LinkHandle {
            requests: req_tx,
            status: status_rx,
            shutdown,
            taps,
            clock,
            cfg,
            last_nonce,
        }
    }

    pub fn config(&self) -> &LinkConfig {
        &self.cfg
    }

    pub fn clock(&self) -> HostClock {
        self.clock
    }

    /// The current status (a copy; never waits).
    pub fn status(&self) -> LinkStatus {
        self.status.borrow().clone()
    }

    /// A receiver of every status change.
    pub fn watch_status(&self) -> watch::Receiver<LinkStatus> {
        self.status.clone()
    }

    pub fn counters(&self) -> LinkCounters {
        self.status.borrow().counters
    }

    /// The device's last `Hello`.
    pub fn hello(&self) -> Option<Hello> {
        self.status.borrow().hello
    }

    pub fn is_connected(&self) -> bool {
        self.status.borrow().is_up()
    }

    /// Every tap (bytes both ways, link events) after the recorder has had
    /// it, for observers such as a live view. A slow observer misses taps
    /// (`RecvError::Lagged`); the recorder never does.
    pub fn taps(&self) -> broadcast::Receiver<Tap> {
        self.taps.subscribe()
    }

    /// Sends a command and waits for its Ack/Nack (retransmitted with the
    /// same seq after each `ack_timeout`, `retries` times).
    pub async fn command(&self, msg: HostMessage) -> Result<Answer, LinkError> {
        self.command_with_retries(msg, self.cfg.retries).await
    }

    pub async fn command_with_retries(
        &self,
        msg: HostMessage,
        retries: u32,
    ) -> Result<Answer, LinkError> {
        self.command_inner(msg, retries, None).await
    }

    /// Lock step: writes `Ping { nonce: anchor }` and right behind it
    /// `msg`, so a lock-stepped virtual device applies `msg` after its tick
    /// `anchor + LOCKSTEP_LEAD_TICKS`; returns once both are written (the
    /// caller must not read frames before: a heartbeat for a tick read
    /// after deciding must not go ahead of the anchor), with the answer to
    /// come. `anchor` must be at least [`LinkHandle::last_nonce`].
    pub async fn command_at(
        &self,
        msg: HostMessage,
        anchor: u32,
    ) -> Result<oneshot::Receiver<Result<Answer, LinkError>>, LinkError> {
        let (reply, rx) = oneshot::channel();
        let (written, was_written) = oneshot::channel();
        self.send(Request::Command {
            msg,
            retries: self.cfg.retries,
            anchor: Some(anchor),
            reply,
            written: Some(written),
            then_grant: None,
        })?;
        // Dropped unwritten: the answer says why.
        was_written.await.ok();
        Ok(rx)
    }

    async fn command_inner(
        &self,
        msg: HostMessage,
        retries: u32,
        anchor: Option<u32>,
    ) -> Result<Answer, LinkError> {
        // Lock step, nobody reading (an abort): applied where the device
        // waits, then a grant so its answer gets out.
        let then_grant = anchor.map(|a| a.saturating_add(LOCKSTEP_STOP_GRANT_TICKS));
        let (reply, rx) = oneshot::channel();
        self.send(Request::Command {
            msg,
            retries,
            anchor,
            reply,
            written: None,
            then_grant,
        })?;
        rx.await.unwrap_or(Err(LinkError::TaskEnded))
    }

    /// The largest Ping nonce sent since the link came up (lock step: the
    /// device's clock may be up to `LOCKSTEP_LEAD_TICKS` past it).
    pub fn last_nonce(&self) -> Option<u32> {
        let n = self.last_nonce.load(Ordering::Relaxed);
        (n != u64::MAX).then_some(n as u32)
    }

    /// Motor off now; best effort (the link may be what failed). Recorded
    /// as a link event with whether the device answered.
    pub async fn emergency_stop(&self, reason: &str) -> bool {
        let stop = HostMessage::Command(Command::EmergencyStop);
        let anchor = self.cfg.lockstep.then(|| self.last_nonce().unwrap_or(0));
        let answered = self.is_connected() && self.command_inner(stop, 1, anchor).await.is_ok();
        self.emit(LinkEvent::EmergencyStop {
            reason: reason.into(),
            answered,
        });
        answered
    }

    /// Records a link event in order with the traffic.
    pub fn emit(&self, event: LinkEvent) {
        self.send(Request::Event(event)).ok();
    }

    /// Installs `tap` (the recorder) and a fresh frame subscriber in one
    /// step, replacing the previous ones; returns once the task has.
    pub async fn attach(&self, tap: Option<TapFn>) -> Frames {
        let (tx, rx) = mpsc::channel(SUBSCRIBER_QUEUE);
        let pace = Arc::new(Pace::new(self.cfg.ping_every_ticks));
        let (done, wait) = oneshot::channel();
        let sent = self.send(Request::Attach {
            tap,
            frames: Some((tx, pace.clone())),
            done,
        });
        let counters_at_start = match sent {
            Ok(()) => wait.await.unwrap_or_default(),
            Err(_) => self.counters(),
        };
        Frames {
            rx,
            pace,
            counters_at_start,
        }
    }

    /// Removes the tap and the subscriber; returns once the task has, so
    /// the old tap gets nothing more (its recording can be finished), with
    /// the counters at that moment: `since(counters_at_start)` counts
    /// exactly the bytes the tap saw.
    pub async fn detach(&self) -> LinkCounters {
        let (done, wait) = oneshot::channel();
        let sent = self.send(Request::Attach {
            tap: None,
            frames: None,
            done,
        });
        match sent {
            Ok(()) => wait.await.unwrap_or_else(|_| self.counters()),
            Err(_) => self.counters(),
        }
    }

    /// Replaces the recorder tap only (the subscriber stays).
    pub async fn set_tap(&self, tap: Option<TapFn>) {
        let (done, wait) = oneshot::channel();
        if self.send(Request::SetTap { tap, done }).is_ok() {
            wait.await.ok();
        }
    }

    /// Waits until the link is up (handshake done), at most `timeout`.
    pub async fn wait_up(&self, timeout: Duration) -> Result<Hello, LinkError> {
        let mut status = self.status.clone();
        let wait = async {
            status
                .wait_for(|s| s.is_up() || s.state == LinkState::Closed)
                .await
                .map(|s| s.clone())
        };
        match tokio::time::timeout(timeout, wait).await {
            Ok(Ok(s)) if s.is_up() => s.hello.ok_or(LinkError::NoHello),
            Ok(_) => Err(LinkError::TaskEnded),
            Err(_) => Err(LinkError::ReconnectFailed(
                timeout,
                self.status
                    .borrow()
                    .last_error
                    .clone()
                    .unwrap_or_else(|| "not connected".into()),
            )),
        }
    }

    /// Ends the task (closes the transport); every handle sees `Closed`.
    pub fn shutdown(&self) {
        self.shutdown.cancel();
    }

    /// Waits until the task has ended.
    pub async fn closed(&self) {
        let mut status = self.status.clone();
        status.wait_for(|s| s.state == LinkState::Closed).await.ok();
    }

    fn send(&self, r: Request) -> Result<(), LinkError> {
        self.requests.send(r).map_err(|_| LinkError::TaskEnded)
    }
}

#[cfg(test)]
mod tests;
