//! The one task that owns a device connection. Every wake-up is one arm of
//! a `select!`: shutdown, a request from a handle, bytes from the transport,
//! or the nearest timer (answer timeout, Hello timeout, heartbeat,
//! silence, next reconnect attempt). Frame handling is synchronous; the
//! only writes happen at the top of the loop, so a cancelled wait never
//! cuts a frame in half.

use std::collections::BTreeMap;

use bytes::Bytes;
use futures::FutureExt;
use sledge_protocol::{encode, MAX_FRAME_LEN};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::mpsc::error::TrySendError;

use super::*;

/// A write that takes longer than this means the port is wedged.
const WRITE_TIMEOUT: Duration = Duration::from_secs(1);

/// Who waits for an answer.
enum Waiter {
    Client(oneshot::Sender<Result<Answer, LinkError>>),
    /// The task's own `GetInfo`.
    Handshake,
}

struct Pending {
    msg: HostMessage,
    /// Attempts made so far (1 after the first send).
    attempts_made: u32,
    attempts: u32,
    deadline: Instant,
    waiter: Waiter,
}

enum Phase {
    /// `GetInfo` sent as `seq`; after its Ack, the Hello is due by `hello_deadline`.
    Handshake {
        hello_deadline: Option<Instant>,
    },
    Up,
    /// No transport; the next attempt is at `next`.
    Down {
        next: Instant,
    },
    Closed,
}

enum Wake {
    Shutdown,
    Request(Request),
    Read(io::Result<usize>),
    Timer,
    /// The subscriber read far enough for the next heartbeat.
    SubscriberRead,
}

pub(super) struct LinkTask {
    connector: Connector,
    cfg: LinkConfig,
    clock: HostClock,
    status: watch::Sender<LinkStatus>,
    taps: broadcast::Sender<Tap>,
    shutdown: CancellationToken,
    io: Option<BoxTransport>,
    phase: Phase,
    split: Splitter,
    acc: RxAccounting,
    next_seq: u16,
    hello: Option<Hello>,
    /// A `Hello` is expected (after `Reset`), not a sign of a reset.
    expect_hello: bool,
    last_tick: Option<u32>,
    last_ping_tick: Option<u32>,
    last_ping_at: Instant,
    last_rx_at: Instant,
    /// Telemetry said a heartbeat is due; sent at the top of the loop.
    ping_due: bool,
    pending: BTreeMap<u16, Pending>,
    tap: Option<TapFn>,
    sub: Option<(mpsc::Sender<LinkItem>, Arc<Pace>)>,
    /// Answered once: the first handshake's outcome (`LinkHandle::connect`).
    ready: Option<oneshot::Sender<Result<Hello, LinkError>>>,
    ever_up: bool,
    attempts: u32,
    backoff: Duration,
    last_error: Option<String>,
    /// Largest Ping nonce sent on this connection (shared with handles).
    last_nonce: Arc<AtomicU64>,
    /// What the port sent during this connection's handshake (the
    /// diagnosis when it never answers).
    hs_rx: crate::diagnose::HandshakeRx,
    hs_started: Instant,
}

/// Resolves when the subscriber has read far enough for a heartbeat.
async fn subscriber_read(sub: Option<&(mpsc::Sender<LinkItem>, Arc<Pace>)>) {
    match sub {
        Some((_, pace)) => pace.wake.notified().await,
        None => std::future::pending().await,
    }
}

/// Reads from the transport, or waits forever when there is none.
async fn read_some(io: Option<&mut BoxTransport>, buf: &mut [u8]) -> io::Result<usize> {
    match io {
        Some(io) => io.read(buf).await,
        None => std::future::pending().await,
    }
}

impl LinkTask {
    pub(super) fn new(
        connector: Connector,
        cfg: LinkConfig,
        clock: HostClock,
        status: watch::Sender<LinkStatus>,
        taps: broadcast::Sender<Tap>,
        shutdown: CancellationToken,
        last_nonce: Arc<AtomicU64>,
    ) -> Self {
        let now = Instant::now();
        LinkTask {
            connector,
            backoff: cfg.reconnect_backoff_start,
            cfg,
            clock,
            status,
            taps,
            shutdown,
            io: None,
            phase: Phase::Down { next: now },
            split: Splitter::new(),
            acc: RxAccounting::default(),
            next_seq: 1,
            hello: None,
            expect_hello: false,
            last_tick: None,
            last_ping_tick: None,
            last_ping_at: now,
            last_rx_at: now,
            ping_due: false,
            pending: BTreeMap::new(),
            tap: None,
            sub: None,
            ready: None,
            ever_up: false,
            attempts: 0,
            last_error: None,
            last_nonce,
            hs_rx: Default::default(),
            hs_started: now,
        }
    }

    pub(super) async fn run(
        mut self,
        mut requests: mpsc::UnboundedReceiver<Request>,
        ready: Option<oneshot::Sender<Result<Hello, LinkError>>>,
    ) {
        self.ready = ready;
        let shutdown = self.shutdown.clone();
        let mut chunk = [0u8; READ_CHUNK];
        while !matches!(self.phase, Phase::Closed) {
            if self.ping_due {
                self.ping_due = false;
                self.ping().await;
            }
            let deadline = tokio::time::Instant::from_std(self.next_deadline());
            let wake = tokio::select! {
                biased;
                _ = shutdown.cancelled() => Wake::Shutdown,
                r = requests.recv() => match r {
                    Some(r) => Wake::Request(r),
                    None => Wake::Shutdown,
                },
                // Small reads: a device that runs ahead of the host (the
                // virtual one at `--speed max`) is then paced frame by
                // frame, so the heartbeat reaches it evenly in device time.
                r = read_some(self.io.as_mut(), &mut chunk) => Wake::Read(r),
                _ = tokio::time::sleep_until(deadline) => Wake::Timer,
                _ = subscriber_read(self.sub.as_ref()) => Wake::SubscriberRead,
            };
            match wake {
                Wake::Shutdown => break,
                Wake::Request(r) => self.request(r).await,
                Wake::Read(Ok(0)) => self.lost("end of stream".into()),
                Wake::Read(Ok(n)) => {
                    if matches!(self.phase, Phase::Handshake { .. }) {
                        self.hs_rx.feed(&chunk[..n.min(READ_CHUNK)]);
                    }
                    self.split.extend(&chunk[..n.min(READ_CHUNK)]);
                    self.process();
                }
                Wake::Read(Err(e))
                    if matches!(
                        e.kind(),
                        io::ErrorKind::Interrupted | io::ErrorKind::WouldBlock
                    ) => {}
                Wake::Read(Err(e)) => self.lost(format!("read: {e}")),
                Wake::Timer => self.timers().await,
                Wake::SubscriberRead => self.ping_due |= self.heartbeat_due(),
            }
            self.publish();
        }
        self.close();
    }

    fn next_deadline(&self) -> Instant {
        let far = Instant::now() + Duration::from_secs(3600);
        let mut d = far;
        for p in self.pending.values() {
            d = d.min(p.deadline);
        }
        match self.phase {
            Phase::Down { next } => d = d.min(next),
            Phase::Handshake {
                hello_deadline: Some(h),
            } => d = d.min(h),
            _ => {}
        }
        if self.io.is_some() {
            if self.granting() {
                d = d.min(self.last_rx_at + self.cfg.silence_timeout);
            }
            // Lock step pings on ticks read only (a due floor left in the
            // past would win every `select!` and starve the others).
            if !self.cfg.lockstep {
                d = d.min(self.last_ping_at + self.cfg.ping_wall_floor);
            }
        }
        d
    }

    /// Whether the device is expected to send (lock step: a device nobody
    /// grants ticks to is quiet, not gone).
    fn granting(&self) -> bool {
        !self.cfg.lockstep || self.sub.is_some()
    }

    fn publish(&self) {
        let state = match self.phase {
            Phase::Up => LinkState::Up,
            Phase::Closed => LinkState::Closed,
            _ if self.ever_up => LinkState::Reconnecting,
            _ => LinkState::Connecting,
        };
        self.status.send_replace(LinkStatus {
            state,
            hello: self.hello,
            counters: self.acc.counters,
            last_error: self.last_error.clone(),
            reconnect_attempts: self.attempts,
        });
    }

    fn tap(&mut self, t: Tap) {
        if self.taps.receiver_count() > 0 {
            let copy = t.clone();
            if let Some(tap) = self.tap.as_mut() {
                tap(t);
            }
            self.taps.send(copy).ok();
        } else if let Some(tap) = self.tap.as_mut() {
            tap(t);
        }
    }

    fn emit(&mut self, event: LinkEvent) {
        match &event {
            LinkEvent::BadFrame { .. } => tracing::debug!(?event, "link"),
            _ => tracing::info!(?event, "link"),
        }
        let t = Tap::Event {
            host_time_ns: self.clock.now_ns(),
            event,
            counters: self.acc.counters,
        };
        self.tap(t);
    }

    fn forward(&mut self, item: LinkItem) {
        let Some((tx, pace)) = &self.sub else {
            return;
        };
        match tx.try_send(item) {
            Ok(()) => {}
            Err(TrySendError::Full(_)) => {
                tracing::warn!("link subscriber fell {SUBSCRIBER_QUEUE} frames behind; cut off");
                pace.overflowed.store(true, Ordering::Relaxed);
                self.sub = None;
            }
            Err(TrySendError::Closed(_)) => self.sub = None,
        }
    }

    async fn request(&mut self, r: Request) {
        match r {
            Request::Command {
                msg,
                retries,
                anchor,
                reply,
                written,
                then_grant,
            } => {
                if !matches!(self.phase, Phase::Up) {
                    let why = self.last_error.clone();
                    reply.send(Err(LinkError::NotConnected(why))).ok();
                    return;
                }
                if let Some(a) = anchor {
                    // Heartbeats already due, then the anchor: the device
                    // hands what follows to its core at the anchor's tick
                    // + lead.
                    if let Err(e) = self.lockstep_heartbeats(Some(a)).await {
                        reply.send(Err(e)).ok();
                        return;
                    }
                    let nonce = self.last_nonce().map_or(a, |n| n.max(a));
                    if let Err(e) = self.write_ping(nonce).await {
                        reply.send(Err(e)).ok();
                        return;
                    }
                }
                let seq = self.take_seq();
                if matches!(msg, HostMessage::Command(Command::Reset)) {
                    // The device restarts its counters and greets again.
                    self.expect_hello = true;
                }
                match self.write(seq, msg).await {
                    Err(e) => {
                        reply.send(Err(e)).ok();
                    }
                    Ok(()) => {
                        if let Some(w) = written {
                            w.send(()).ok();
                        }
                        if let Some(g) = then_grant {
                            self.write_ping(g).await.ok();
                        }
                        // Heartbeats held back behind the anchor go next.
                        self.ping_due |= anchor.is_some();
                        self.pending.insert(
                            seq,
                            Pending {
                                msg,
                                attempts_made: 1,
                                attempts: retries + 1,
                                deadline: Instant::now() + self.cfg.ack_timeout,
                                waiter: Waiter::Client(reply),
                            },
                        );
                    }
                }
            }
            Request::Attach { tap, frames, done } => {
                self.tap = tap;
                self.sub = frames;
                // Lock step: silence counts from when someone grants ticks.
                self.last_rx_at = Instant::now();
                done.send(self.acc.counters).ok();
            }
            Request::SetTap { tap, done } => {
                self.tap = tap;
                done.send(()).ok();
            }
            Request::Event(e) => self.emit(e),
        }
    }

    fn take_seq(&mut self) -> u16 {
        let s = self.next_seq;
        self.next_seq = self.next_seq.wrapping_add(1).max(1);
        s
    }

    /// Writes one frame; a failed write drains what is already readable and
    /// then marks the link lost.
    async fn write(&mut self, seq: u16, msg: HostMessage) -> Result<(), LinkError> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(seq, &msg, &mut buf).map_err(LinkError::Encode)?;
        let raw = Bytes::copy_from_slice(&buf[..n]);
        let Some(io) = self.io.as_mut() else {
            return Err(LinkError::NotConnected(None));
        };
        let res = tokio::time::timeout(WRITE_TIMEOUT, async {
            io.write_all(&raw).await?;
            io.flush().await
        })
        .await
        .unwrap_or_else(|_| Err(io::Error::new(io::ErrorKind::TimedOut, "write timed out")));
        if let Err(e) = res {
            // Keep what the device sent before the loss.
            let mut chunk = [0u8; READ_CHUNK];
            while let Some(io) = self.io.as_mut() {
                match io.read(&mut chunk).now_or_never() {
                    Some(Ok(n)) if n > 0 => {
                        self.split.extend(&chunk[..n]);
                        self.process();
                    }
                    _ => break,
                }
            }
            let why = format!("write: {e}");
            self.lost(why.clone());
            return Err(LinkError::Lost(why));
        }
        self.acc.counters.tx_frames += 1;
        self.acc.counters.tx_bytes += n as u64;
        let t = Tap::Tx {
            host_time_ns: self.clock.now_ns(),
            raw,
            seq,
            message: msg,
        };
        self.tap(t);
        Ok(())
    }

    fn last_nonce(&self) -> Option<u32> {
        let n = self.last_nonce.load(Ordering::Relaxed);
        (n != u64::MAX).then_some(n as u32)
    }

    /// One Ping; pings are not matched: their Acks are dropped as unknown.
    async fn write_ping(&mut self, nonce: u32) -> Result<(), LinkError> {
        let seq = self.take_seq();
        self.write(seq, HostMessage::Command(Command::Ping { nonce }))
            .await?;
        let n = self.last_nonce().map_or(nonce, |l| l.max(nonce));
        self.last_nonce.store(u64::from(n), Ordering::Relaxed);
        Ok(())
    }

    /// Lock step: a Ping for exactly each tick the subscriber read when a
    /// heartbeat fell due (the same on every run, however late this task
    /// gets to them). Written before any anchor, so the nonces on the wire
    /// never go back and the device hands each Ping to its core at the
    /// Ping's own tick + lead.
    /// `upto`: only those up to an anchor about to be written; the ones the
    /// subscriber read after deciding on it go after it.
    async fn lockstep_heartbeats(&mut self, upto: Option<u32>) -> Result<(), LinkError> {
        let due = self.sub.as_ref().map(|(_, p)| p.take_due(upto));
        for nonce in due.unwrap_or_default() {
            self.write_ping(nonce).await?;
            self.acc.counters.pings += 1;
            self.last_ping_at = Instant::now();
            if let Some((_, pace)) = &self.sub {
                pace.ping_tick.store(u64::from(nonce), Ordering::Relaxed);
            }
        }
        Ok(())
    }

    async fn ping(&mut self) {
        if self.io.is_none() {
            return;
        }
        if self.cfg.lockstep {
            self.lockstep_heartbeats(None).await.ok();
            return;
        }
        let nonce = self.pace_tick().unwrap_or(0);
        if self.write_ping(nonce).await.is_ok() {
            self.acc.counters.pings += 1;
            self.last_ping_at = Instant::now();
            self.last_ping_tick = self.pace_tick();
            if let Some((_, pace)) = &self.sub {
                pace.ping_tick.store(u64::from(nonce), Ordering::Relaxed);
            }
        }
    }

    /// The device tick the heartbeat follows: the last one the subscriber
    /// read when there is one, else the last one received.
    fn pace_tick(&self) -> Option<u32> {
        match &self.sub {
            Some((_, pace)) => pace.read_tick().filter(|_| self.last_tick.is_some()),
            None => self.last_tick,
        }
    }

    /// Handles every complete frame in the splitter (no I/O).
    fn process(&mut self) {
        loop {
            let item = self.split.next_frame();
            let host_time_ns = self.clock.now_ns();
            // Bytes of an over-long run: recorded like everything else.
            if let Some(raw) = self.split.take_garbage() {
                self.tap(Tap::Rx {
                    host_time_ns,
                    raw,
                    frame: None,
                });
            }
            let Some(item) = item else { break };
            match self.acc.account(item) {
                Ok((raw, frame)) => {
                    self.last_rx_at = Instant::now();
                    self.hs_rx.good_frames += 1;
                    self.tap(Tap::Rx {
                        host_time_ns,
                        raw: raw.clone(),
                        frame: Some(frame),
                    });
                    self.observe(&frame);
                    match frame.message {
                        DeviceMessage::Ack(a) => self.answer(a.seq, Answer::Ack),
                        DeviceMessage::Nack(n) => self.answer(n.seq, Answer::Nack(n.reason)),
                        message => {
                            if matches!(message, DeviceMessage::Telemetry(_)) {
                                self.ping_due |= self.heartbeat_due();
                            }
                            self.forward(LinkItem::Frame(RxFrame {
                                host_time_ns,
                                raw,
                                seq: frame.header.seq,
                                message,
                            }));
                        }
                    }
                    self.check_handshake();
                }
                Err((raw, error)) => {
                    let len = raw.as_ref().map(|r| r.len()).unwrap_or(0);
                    if let Some(raw) = raw {
                        self.tap(Tap::Rx {
                            host_time_ns,
                            raw,
                            frame: None,
                        });
                    }
                    if let FrameError::Version { got } = error {
                        if matches!(self.phase, Phase::Handshake { .. }) {
                            self.fail_handshake(LinkError::Incompatible(
                                sledge_protocol::Incompatible::Version {
                                    device: got,
                                    host: PROTOCOL_VERSION,
                                },
                            ));
                        }
                    }
                    self.emit(LinkEvent::BadFrame {
                        error: error.to_string(),
                        len,
                    });
                }
            }
            if self.io.is_none() {
                break;
            }
        }
    }

    fn heartbeat_due(&self) -> bool {
        if self.cfg.lockstep {
            // Only ticks a subscriber read; nothing on timers.
            return self.sub.as_ref().is_some_and(|(_, p)| p.any_due());
        }
        let by_ticks = match (self.pace_tick(), self.last_ping_tick) {
            (Some(now), Some(then)) => now.wrapping_sub(then) >= self.cfg.ping_every_ticks,
            (Some(_), None) => true,
            _ => false,
        };
        by_ticks || self.last_ping_at.elapsed() >= self.cfg.ping_wall_floor
    }

    /// Reset detection and heartbeat bookkeeping for a good frame.
    fn observe(&mut self, frame: &Frame<DeviceMessage>) {
        let in_handshake = matches!(self.phase, Phase::Handshake { .. });
        match &frame.message {
            DeviceMessage::Hello(h) => {
                if !self.expect_hello && !in_handshake {
                    self.device_reset("unexpected Hello".into());
                }
                self.hello = Some(*h);
                self.expect_hello = false;
                self.last_tick = None;
                self.last_ping_tick = None;
            }
            DeviceMessage::Telemetry(t) => {
                if let Some(last) = self.last_tick {
                    if t.tick < last && !self.expect_hello && !in_handshake {
                        self.device_reset(format!(
                            "device tick went back from {last} to {}",
                            t.tick
                        ));
                        self.last_ping_tick = None;
                    }
                }
                self.last_tick = Some(t.tick);
            }
            _ => {}
        }
    }

    fn device_reset(&mut self, reason: String) {
        self.acc.counters.device_resets += 1;
        self.emit(LinkEvent::DeviceReset {
            reason: reason.clone(),
        });
        self.forward(LinkItem::DeviceReset(reason));
    }

    fn answer(&mut self, seq: u16, answer: Answer) {
        let Some(p) = self.pending.remove(&seq) else {
            return; // a ping's Ack, or a late duplicate
        };
        if matches!(p.msg, HostMessage::Command(Command::Reset)) {
            self.last_tick = None;
            // Its ticks start again.
            self.last_nonce.store(u64::MAX, Ordering::Relaxed);
        }
        match p.waiter {
            Waiter::Client(tx) => {
                tx.send(Ok(answer)).ok();
            }
            Waiter::Handshake => match answer {
                Answer::Ack => {
                    // The answer's Hello follows its Ack; an earlier (boot)
                    // one is stale.
                    self.hello = None;
                    self.phase = Phase::Handshake {
                        hello_deadline: Some(Instant::now() + self.cfg.hello_timeout),
                    };
                }
                Answer::Nack(r) => self.fail_handshake(LinkError::HandshakeRefused(r)),
            },
        }
    }

    fn check_handshake(&mut self) {
        let Phase::Handshake {
            hello_deadline: Some(_),
        } = self.phase
        else {
            return;
        };
        let Some(h) = self.hello else {
            return;
        };
        if let Err(e) = h.check_compatible() {
            self.fail_handshake(e.into());
            return;
        }
        self.phase = Phase::Up;
        self.backoff = self.cfg.reconnect_backoff_start;
        self.last_error = None;
        self.last_ping_at = Instant::now();
        let reconnected = self.ever_up;
        if reconnected {
            self.acc.counters.reconnects += 1;
            let attempts = self.attempts;
            self.emit(LinkEvent::Reconnected { attempts });
        }
        self.ever_up = true;
        self.attempts = 0;
        // Published before `connect` returns (and before `Up` is heard),
        // so its receiver sees the Hello and the state.
        self.publish();
        if reconnected {
            self.forward(LinkItem::Up(h));
        }
        if let Some(r) = self.ready.take() {
            r.send(Ok(h)).ok();
        }
    }

    /// The handshake on a fresh transport failed: give up (first connect
    /// through `connect`) or try again later.
    fn fail_handshake(&mut self, e: LinkError) {
        self.io = None;
        self.pending
            .retain(|_, p| !matches!(p.waiter, Waiter::Handshake));
        if !self.ever_up {
            if let Some(r) = self.ready.take() {
                r.send(Err(e)).ok();
                self.phase = Phase::Closed;
                return;
            }
        }
        tracing::debug!(%e, "handshake failed");
        self.last_error = Some(e.to_string());
        self.schedule_attempt();
    }

    fn schedule_attempt(&mut self) {
        self.phase = Phase::Down {
            next: Instant::now() + self.backoff,
        };
        self.backoff = (self.backoff * 2).min(self.cfg.reconnect_backoff_max);
    }

    /// The transport is gone: report once, fail the waiters, reconnect.
    fn lost(&mut self, reason: String) {
        if self.io.take().is_none() {
            return;
        }
        if let Some(err) = self.split.finish() {
            self.acc.account(Err(err)).ok();
        }
        if !matches!(self.phase, Phase::Up) {
            self.fail_handshake(LinkError::Lost(reason));
            return;
        }
        self.emit(LinkEvent::Lost {
            reason: reason.clone(),
        });
        self.last_error = Some(reason.clone());
        self.split = Splitter::new();
        self.acc.seq.restart();
        self.last_tick = None;
        self.last_ping_tick = None;
        self.expect_hello = false;
        // The first attempt at once, then with backoff.
        self.backoff = self.cfg.reconnect_backoff_start;
        self.phase = Phase::Down {
            next: Instant::now(),
        };
        // The status says "down" before anyone hears of the loss, so a
        // runner that sees `Lost` and then asks `is_connected` waits for
        // the reconnect instead of sending its EmergencyStop into nothing.
        self.publish();
        self.fail_pending(|| LinkError::Lost(reason.clone()));
        self.forward(LinkItem::Lost(reason));
    }

    fn fail_pending(&mut self, err: impl Fn() -> LinkError) {
        for (_, p) in std::mem::take(&mut self.pending) {
            if let Waiter::Client(tx) = p.waiter {
                tx.send(Err(err())).ok();
            }
        }
    }

    async fn timers(&mut self) {
        let now = Instant::now();
        if let Phase::Down { next } = self.phase {
            if now >= next {
                self.open().await;
            }
            return;
        }
        let expired: Vec<u16> = self
            .pending
            .iter()
            .filter(|(_, p)| p.deadline <= now)
            .map(|(s, _)| *s)
            .collect();
        for seq in expired {
            self.retransmit(seq).await;
        }
        if let Phase::Handshake {
            hello_deadline: Some(d),
        } = self.phase
        {
            if now >= d {
                self.fail_handshake(LinkError::Timeout(self.cfg.hello_timeout, "Hello"));
                return;
            }
        }
        if self.io.is_some()
            && self.granting()
            && self.last_rx_at.elapsed() >= self.cfg.silence_timeout
        {
            self.lost(LinkError::Silent(self.cfg.silence_timeout).to_string());
            return;
        }
        if self.io.is_some()
            && !self.cfg.lockstep
            && self.last_ping_at.elapsed() >= self.cfg.ping_wall_floor
        {
            self.ping().await;
        }
    }

    async fn retransmit(&mut self, seq: u16) {
        let Some(p) = self.pending.get_mut(&seq) else {
            return;
        };
        if p.attempts_made >= p.attempts {
            let Some(p) = self.pending.remove(&seq) else {
                return;
            };
            let e = match p.waiter {
                Waiter::Handshake => LinkError::NoHandshake {
                    attempts: p.attempts,
                    diagnosis: crate::diagnose::diagnose(&self.hs_rx, self.hs_started.elapsed()),
                },
                Waiter::Client(_) => LinkError::NoAnswer {
                    what: format!("{:?}", p.msg),
                    seq,
                    attempts: p.attempts,
                },
            };
            match p.waiter {
                Waiter::Client(tx) => {
                    tx.send(Err(e)).ok();
                }
                Waiter::Handshake => self.fail_handshake(e),
            }
            return;
        }
        let attempt = p.attempts_made;
        p.attempts_made += 1;
        p.deadline = Instant::now() + self.cfg.ack_timeout;
        let msg = p.msg;
        self.acc.counters.retries += 1;
        self.emit(LinkEvent::Retry { seq, attempt });
        // A failed write marks the link lost, which fails this waiter.
        self.write(seq, msg).await.ok();
    }

    /// One attempt to open the transport and start the handshake.
    async fn open(&mut self) {
        self.attempts += 1;
        self.publish();
        let shutdown = self.shutdown.clone();
        let opened = tokio::select! {
            r = (self.connector)() => r,
            _ = shutdown.cancelled() => {
                self.phase = Phase::Closed;
                return;
            }
        };
        match opened {
            Ok(io) => {
                self.io = Some(io);
                self.hs_rx = Default::default();
                self.hs_started = Instant::now();
                self.split = Splitter::new();
                self.acc.seq.restart();
                // A fresh connection: a lock-stepped device waits for the
                // first Ping again.
                self.last_nonce.store(u64::MAX, Ordering::Relaxed);
                let now = Instant::now();
                self.last_rx_at = now;
                self.last_ping_at = now;
                self.phase = Phase::Handshake {
                    hello_deadline: None,
                };
                let seq = self.take_seq();
                let msg = HostMessage::Command(Command::GetInfo);
                if self.write(seq, msg).await.is_ok() {
                    self.pending.insert(
                        seq,
                        Pending {
                            msg,
                            attempts_made: 1,
                            attempts: self.cfg.retries + 1,
                            deadline: Instant::now() + self.cfg.ack_timeout,
                            waiter: Waiter::Handshake,
                        },
                    );
                }
            }
            Err(e) => {
                if !self.ever_up {
                    if let Some(r) = self.ready.take() {
                        r.send(Err(LinkError::Open(e))).ok();
                        self.phase = Phase::Closed;
                        return;
                    }
                }
                tracing::debug!(attempts = self.attempts, %e, "open failed");
                self.last_error = Some(e.to_string());
                self.schedule_attempt();
            }
        }
    }

    fn close(&mut self) {
        self.fail_pending(|| LinkError::ShutDown);
        if let Some(r) = self.ready.take() {
            r.send(Err(LinkError::ShutDown)).ok();
        }
        self.io = None;
        self.sub = None;
        self.tap = None;
        self.phase = Phase::Closed;
        self.publish();
    }
}
