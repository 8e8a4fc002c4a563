//! The PTY server: a simulation on its own thread behind a pseudo-terminal,
//! paced against the wall clock.
//!
//! * `Speed::Factor(f)`: simulated time runs `f`× real time, whether or not
//!   a host is connected (the board does not stop when the cable is out).
//! * `Speed::Max`: as fast as the host keeps up, paced by the host's
//!   frames: the device runs at most [`MAX_MODE_LEAD`] periods (200 ms of
//!   device time) beyond the period in which the last host frame arrived
//!   (for a `Ping`: beyond the tick in its nonce, the last one the host
//!   read, as `sledge-bench` sends it, if that advanced), then waits (in
//!   `poll`) for host bytes, and stops while
//!   [`MAX_MODE_HIGH_WATER`] bytes are unread. A host that heartbeats per
//!   received tick therefore feeds the move watchdog (1 s) at least every
//!   ~50 device ticks, however its reads are scheduled. If no host frame
//!   arrives for [`MAX_MODE_GRACE`] of wall time (a silent host, or none
//!   connected) the clock goes on at [`MAX_MODE_FALLBACK_SPEED`]× real
//!   time until the next host frame, so the device never freezes.
//!
//! Device → host bytes are produced by the simulation's UART model at the
//! configured baud rate *in simulated time*, so per simulated second the
//! host sees exactly what a board would send. While nobody is connected the
//! bytes are dropped, like a UART sending into an unplugged cable.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use sledge_core::io::CONTROL_PERIOD_US;
use sledge_protocol::{Accumulator, Command, HostMessage};

use crate::board::Backend;
use crate::lockstep::Gate;
use crate::pty::{point_link, remove_link, Pty, ReadOutcome, Readiness};
use crate::{SimConfig, Speed, VirtualError};

/// A virtual device behind a PTY.
#[derive(Debug, Clone, Default)]
pub struct VirtualConfig {
    pub sim: SimConfig,
    pub speed: Speed,
    /// Stable symlink to the current slave (re-pointed after `unplug`).
    pub link: Option<PathBuf>,
    /// Follow the host's Pings tick for tick (see [`crate::lockstep`]):
    /// deterministic runs at any `speed`, for a host that keeps the rule.
    pub lockstep: bool,
}

#[derive(Debug)]
enum Control {
    Stop,
    Unplug(Duration),
    Garbage(usize),
    Reset,
}

#[derive(Debug, Default)]
struct Shared {
    path: Mutex<PathBuf>,
    generation: AtomicU64,
    sim_time_us: AtomicU64,
    bytes_written: AtomicU64,
    bytes_dropped: AtomicU64,
    connected: AtomicBool,
}

/// A running virtual device; dropping it stops the device.
#[derive(Debug)]
pub struct VirtualHandle {
    ctl: mpsc::Sender<Control>,
    shared: Arc<Shared>,
    link: Option<PathBuf>,
    thread: Option<JoinHandle<Result<(), VirtualError>>>,
}

impl VirtualHandle {
    /// Slave path of the current PTY (changes after `unplug`).
    pub fn path(&self) -> PathBuf {
        self.shared
            .path
            .lock()
            .map(|p| p.clone())
            .unwrap_or_default()
    }
    /// The stable symlink, if configured.
    pub fn link(&self) -> Option<&Path> {
        self.link.as_deref()
    }
    /// How many PTYs have been opened (1 at start, +1 per replug).
    pub fn generation(&self) -> u64 {
        self.shared.generation.load(Ordering::Acquire)
    }
    /// Simulated time, µs.
    pub fn sim_time_us(&self) -> u64 {
        self.shared.sim_time_us.load(Ordering::Acquire)
    }
    /// Bytes written to the host so far.
    pub fn bytes_written(&self) -> u64 {
        self.shared.bytes_written.load(Ordering::Acquire)
    }
    /// Bytes the device sent while no host was connected (or the host did
    /// not read for a long time).
    pub fn bytes_dropped(&self) -> u64 {
        self.shared.bytes_dropped.load(Ordering::Acquire)
    }
    /// Whether a host holds the slave open.
    pub fn connected(&self) -> bool {
        self.shared.connected.load(Ordering::Acquire)
    }
    /// Close the PTY for `duration` (the host sees EIO/EOF), then open a new
    /// one and re-point the link. The device keeps running, not reset.
    pub fn unplug(&self, duration: Duration) {
        let _ = self.ctl.send(Control::Unplug(duration));
    }
    /// Put `n` random bytes into the device → host stream.
    pub fn garbage(&self, n: usize) {
        let _ = self.ctl.send(Control::Garbage(n));
    }
    /// Reboot the device (new core, Hello again); the plant carries on.
    pub fn reset(&self) {
        let _ = self.ctl.send(Control::Reset);
    }
    /// Whether the device thread has ended (stopped, or failed: `stop` says).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }
    /// Stops the device and reports how its thread ended.
    pub fn stop(mut self) -> Result<(), VirtualError> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Result<(), VirtualError> {
        let _ = self.ctl.send(Control::Stop);
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| VirtualError::Thread("virtual device thread panicked".into()))?,
            None => Ok(()),
        }
    }
}

impl Drop for VirtualHandle {
    fn drop(&mut self) {
        let _ = self.shutdown();
    }
}

/// Starts a virtual device on a PTY in this process.
pub fn spawn_pty(config: VirtualConfig) -> Result<VirtualHandle, VirtualError> {
    spawn_pty_with(config, |_| {})
}

/// As [`spawn_pty`], calling `on_open` with every new slave path.
pub(crate) fn spawn_pty_with(
    config: VirtualConfig,
    on_open: impl Fn(&Path) + Send + 'static,
) -> Result<VirtualHandle, VirtualError> {
    if let Speed::Factor(f) = config.speed {
        if !(f.is_finite() && f > 0.0) {
            return Err(VirtualError::Config(format!(
                "speed factor {f} must be positive"
            )));
        }
    }
    if config.lockstep && config.sim.board_image.is_some() {
        return Err(VirtualError::Config(
            "lock step needs the host-compiled core, not the emulated board".into(),
        ));
    }
    // Built here so a missing or broken image fails the start.
    let backend = Backend::new(&config.sim)?;
    let shared = Arc::new(Shared::default());
    let pty = open_pty(&config, &shared, &on_open)?;
    let (ctl, rx) = mpsc::channel();
    let link = config.link.clone();
    let thread_shared = shared.clone();
    let thread = std::thread::Builder::new()
        .name("sledge-virtual".into())
        .spawn(move || {
            let link = config.link.clone();
            let result =
                Server::new(config, thread_shared, rx, Box::new(on_open), pty, backend).run();
            if let Some(l) = link {
                remove_link(&l);
            }
            if let Err(e) = &result {
                tracing::error!("virtual device stopped: {e}");
            }
            result
        })
        .map_err(|e| VirtualError::Thread(e.to_string()))?;
    Ok(VirtualHandle {
        ctl,
        shared,
        link,
        thread: Some(thread),
    })
}

fn open_pty(
    config: &VirtualConfig,
    shared: &Shared,
    on_open: &dyn Fn(&Path),
) -> Result<Pty, VirtualError> {
    let pty = Pty::open()?;
    if let Some(link) = &config.link {
        point_link(link, pty.slave_path())?;
    }
    if let Ok(mut p) = shared.path.lock() {
        *p = pty.slave_path().to_path_buf();
    }
    shared.generation.fetch_add(1, Ordering::AcqRel);
    tracing::info!(path = %pty.slave_path().display(), "virtual device on PTY");
    on_open(pty.slave_path());
    Ok(pty)
}

/// Host-side bytes we keep for a host that does not read before dropping
/// (a real serial driver's buffer is of this order).
const TX_QUEUE_MAX: usize = 64 * 1024;
/// In `Max` mode the simulation waits while this much is unread.
pub const MAX_MODE_HIGH_WATER: usize = 4 * 1024;
/// In `Max` mode the device runs at most this many periods (200 ms) past the
/// period in which the last host frame arrived: well inside the core's 1 s
/// move watchdog, and twice the host's 25-tick heartbeat, so a host that
/// keeps up never waits for it.
pub const MAX_MODE_LEAD: u64 = 50;
/// In `Max` mode, wall time without a host frame after which the clock no
/// longer waits for the host.
pub const MAX_MODE_GRACE: Duration = Duration::from_millis(100);
/// In `Max` mode, simulated seconds per wall second while the host is
/// silent (after [`MAX_MODE_GRACE`]) or not connected.
pub const MAX_MODE_FALLBACK_SPEED: f64 = 2.0;
/// Most periods run per loop in `Max` mode (0.1 s simulated).
const MAX_MODE_BATCH: u64 = 25;
/// Largest lag (periods) we catch up on before giving up on real time.
const MAX_CATCH_UP: u64 = 2_500;
/// Longest sleep while waiting for something to do.
const IDLE_MS: u16 = 20;

struct Server {
    config: VirtualConfig,
    shared: Arc<Shared>,
    rx: mpsc::Receiver<Control>,
    on_open: Box<dyn Fn(&Path) + Send>,
    sim: Backend,
    pty: Option<Pty>,
    replug_at: Option<Instant>,
    tx: VecDeque<u8>,
    connected: bool,
    base_wall: Instant,
    base_periods: u64,
    lagging: bool,
    /// `Max` mode: period and wall time of the last host frame (or of the
    /// last connect / disconnect).
    host_periods: u64,
    host_wall: Instant,
    /// Host frames, decoded for the `Max` mode pacing only.
    host_decoder: Accumulator,
    /// `sim.periods()` when the core last booted (its tick 0).
    core_base_periods: u64,
    /// The last Ping nonce used as an anchor, in periods.
    ping_anchor: Option<u64>,
    /// Lock step: host frames held until their tick.
    gate: Option<Gate>,
}

impl Server {
    fn new(
        config: VirtualConfig,
        shared: Arc<Shared>,
        rx: mpsc::Receiver<Control>,
        on_open: Box<dyn Fn(&Path) + Send>,
        pty: Pty,
        sim: Backend,
    ) -> Self {
        let gate = config.lockstep.then(Gate::new);
        Self {
            config,
            shared,
            rx,
            on_open,
            sim,
            pty: Some(pty),
            replug_at: None,
            tx: VecDeque::new(),
            connected: false,
            base_wall: Instant::now(),
            base_periods: 0,
            lagging: false,
            host_periods: 0,
            host_wall: Instant::now(),
            host_decoder: Accumulator::new(),
            core_base_periods: 0,
            ping_anchor: None,
            gate,
        }
    }

    fn run(mut self) -> Result<(), VirtualError> {
        let mut pending: Option<Control> = None;
        loop {
            // Controls.
            loop {
                let c = match pending.take() {
                    Some(c) => c,
                    None => match self.rx.try_recv() {
                        Ok(c) => c,
                        Err(TryRecvError::Empty) => break,
                        Err(TryRecvError::Disconnected) => return Ok(()),
                    },
                };
                if !self.control(c)? {
                    return Ok(());
                }
            }
            self.replug()?;
            self.poll_connection()?;
            self.read_input()?;

            let due = self.periods_due();
            if self.gate.is_some() {
                self.lockstep_periods(due)?;
            } else {
                for _ in 0..due {
                    self.sim.step_period()?;
                }
            }
            self.shared
                .sim_time_us
                .store(self.sim.time_us(), Ordering::Release);
            let out = self.sim.take_output();
            if self.connected {
                self.tx.extend(out);
                let excess = self.tx.len().saturating_sub(TX_QUEUE_MAX);
                if excess > 0 {
                    self.tx.drain(..excess);
                    self.shared
                        .bytes_dropped
                        .fetch_add(excess as u64, Ordering::AcqRel);
                }
            } else {
                self.shared
                    .bytes_dropped
                    .fetch_add(out.len() as u64, Ordering::AcqRel);
            }
            self.write_output()?;

            // Wait for the next thing to do.
            let timeout_ms = self.timeout_ms();
            match (&self.pty, self.connected) {
                (Some(pty), true) => {
                    if timeout_ms > 0 || !self.tx.is_empty() {
                        pty.wait(!self.tx.is_empty(), timeout_ms)?;
                    }
                }
                _ => match self
                    .rx
                    .recv_timeout(Duration::from_millis(u64::from(timeout_ms.max(1))))
                {
                    Ok(c) => pending = Some(c),
                    Err(RecvTimeoutError::Timeout) => {}
                    Err(RecvTimeoutError::Disconnected) => return Ok(()),
                },
            }
        }
    }

    /// Handles one control; `false` means stop.
    fn control(&mut self, c: Control) -> Result<bool, VirtualError> {
        match c {
            Control::Stop => return Ok(false),
            Control::Unplug(d) => {
                tracing::info!(ms = d.as_millis() as u64, "unplug");
                // The link first: a host that sees the hangup must not find
                // it still there.
                if let Some(l) = &self.config.link {
                    remove_link(l);
                }
                self.pty = None;
                self.set_connected(false);
                self.replug_at = Some(Instant::now() + d);
            }
            Control::Garbage(n) => self.sim.inject_garbage(n),
            Control::Reset => {
                tracing::info!("device reset");
                self.sim.reset_device()?;
                self.core_base_periods = self.sim.periods();
            }
        }
        Ok(true)
    }

    fn replug(&mut self) -> Result<(), VirtualError> {
        if self.pty.is_none() && self.replug_at.is_some_and(|t| Instant::now() >= t) {
            self.pty = Some(open_pty(&self.config, &self.shared, &*self.on_open)?);
            self.replug_at = None;
        }
        Ok(())
    }

    fn set_connected(&mut self, c: bool) {
        if c != self.connected {
            tracing::info!(connected = c, "host");
            self.connected = c;
            self.shared.connected.store(c, Ordering::Release);
            if !c {
                self.shared
                    .bytes_dropped
                    .fetch_add(self.tx.len() as u64, Ordering::AcqRel);
                self.tx.clear();
            }
            if matches!(self.config.speed, Speed::Max) {
                self.rebase();
            }
            let tick = self.core_tick();
            if let Some(g) = &mut self.gate {
                g.restart(tick);
            }
        }
    }

    /// Lock step: up to `due` periods (the pace), each only while the gate
    /// allows, handing host frames to the core at their tick. Before the
    /// host's first Ping the clock holds and the UART empties the control
    /// queue (the handshake), so every run starts from the same tick.
    fn lockstep_periods(&mut self, due: u64) -> Result<(), VirtualError> {
        let Backend::Core(sim) = &mut self.sim else {
            return Err(VirtualError::Config(
                "lock step needs the host-compiled core, not the emulated board".into(),
            ));
        };
        let Some(gate) = self.gate.as_mut() else {
            return Ok(());
        };
        let mut tick = sim.device().tick_count();
        for f in gate.due(tick) {
            sim.receive(&f);
        }
        if !gate.started() {
            if self.connected {
                sim.transmit_now();
            }
            return Ok(());
        }
        let mut ran = 0;
        while ran < due && gate.may_run(tick) {
            sim.step_period();
            ran += 1;
            tick = sim.device().tick_count();
            for f in gate.due(tick) {
                sim.receive(&f);
            }
        }
        if ran < due {
            // Waiting for the host is not lagging behind the clock.
            self.rebase_factor();
        }
        Ok(())
    }

    /// The core's tick count (lock step: the host-compiled core only).
    fn core_tick(&self) -> u32 {
        match &self.sim {
            Backend::Core(s) => s.device().tick_count(),
            Backend::Board(_) => 0,
        }
    }

    fn rebase_factor(&mut self) {
        if matches!(self.config.speed, Speed::Factor(_)) {
            self.base_wall = Instant::now();
            self.base_periods = self.sim.periods();
        }
    }

    /// Lock step: whether the gate lets the clock run now.
    fn lockstep_may_run(&self) -> bool {
        self.gate
            .as_ref()
            .is_none_or(|g| g.may_run(self.core_tick()))
    }

    fn rebase(&mut self) {
        self.base_wall = Instant::now();
        self.base_periods = self.sim.periods();
        self.host_wall = self.base_wall;
        self.host_periods = self.base_periods;
    }

    fn poll_connection(&mut self) -> Result<(), VirtualError> {
        let c = match &self.pty {
            Some(p) => matches!(p.wait(false, 0)?, Readiness::Connected { .. }),
            None => false,
        };
        self.set_connected(c);
        Ok(())
    }

    fn read_input(&mut self) -> Result<(), VirtualError> {
        if !self.connected {
            return Ok(());
        }
        let mut buf = [0u8; 4096];
        loop {
            let Some(pty) = &self.pty else { return Ok(()) };
            match pty.read(&mut buf)? {
                ReadOutcome::Data(n) => match &mut self.gate {
                    Some(g) => g.push(&buf[..n]),
                    None => {
                        self.sim.receive(&buf[..n]);
                        self.host_frames(n, &buf);
                    }
                },
                ReadOutcome::Empty => return Ok(()),
                ReadOutcome::Hangup => {
                    self.set_connected(false);
                    return Ok(());
                }
            }
        }
    }

    /// `Max` mode pacing: every host frame moves the anchor the clock may
    /// run [`MAX_MODE_LEAD`] periods past to the period it arrived in; a
    /// `Ping` whose nonce is a tick already sent and later than the last
    /// such nonce (`sledge-bench` pings with the last tick it has read)
    /// moves it to that tick instead, so the device also stays within the
    /// lead of what the host has read, not only of what it sent. (A host
    /// whose nonces do not advance is paced by arrival: never frozen.)
    fn host_frames(&mut self, n: usize, buf: &[u8]) {
        let now = self.sim.periods();
        let base = self.core_base_periods;
        for frame in self.host_decoder.feed::<HostMessage>(&buf[..n]) {
            let Ok(frame) = frame else { continue };
            self.host_wall = Instant::now();
            self.host_periods = match frame.message {
                HostMessage::Command(Command::Ping { nonce })
                    if base + u64::from(nonce) <= now
                        && self.ping_anchor.is_none_or(|a| base + u64::from(nonce) > a) =>
                {
                    let read = base + u64::from(nonce);
                    self.ping_anchor = Some(read);
                    read
                }
                _ => now,
            };
        }
    }

    fn write_output(&mut self) -> Result<(), VirtualError> {
        while self.connected && !self.tx.is_empty() {
            let Some(pty) = &self.pty else { return Ok(()) };
            let (a, _) = self.tx.as_slices();
            match pty.write(a) {
                Ok(0) => return Ok(()),
                Ok(n) => {
                    self.tx.drain(..n);
                    self.shared
                        .bytes_written
                        .fetch_add(n as u64, Ordering::AcqRel);
                }
                Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => self.set_connected(false),
                Err(e) => return Err(e.into()),
            }
        }
        Ok(())
    }

    fn period_s(&self) -> f64 {
        f64::from(CONTROL_PERIOD_US) * 1e-6
    }

    fn periods_due(&mut self) -> u64 {
        match self.config.speed {
            Speed::Factor(f) => {
                let elapsed = self.base_wall.elapsed().as_secs_f64();
                let target = self.base_periods + (elapsed * f / self.period_s()) as u64;
                let due = target.saturating_sub(self.sim.periods());
                if due > MAX_CATCH_UP {
                    if !self.lagging {
                        tracing::warn!(speed = f, "cannot keep up with the requested speed");
                        self.lagging = true;
                    }
                    self.rebase();
                    return MAX_CATCH_UP;
                }
                due
            }
            Speed::Max if self.gate.is_some() => {
                if self.connected && self.tx.len() < MAX_MODE_HIGH_WATER {
                    MAX_MODE_BATCH
                } else {
                    0
                }
            }
            Speed::Max => self
                .max_mode_target()
                .saturating_sub(self.sim.periods())
                .min(MAX_MODE_BATCH),
        }
    }

    /// `Max` mode: the period the clock may run to now (see the module doc).
    fn max_mode_target(&self) -> u64 {
        let lead_end = self.host_periods + MAX_MODE_LEAD;
        let paced = if self.connected && self.tx.len() < MAX_MODE_HIGH_WATER {
            lead_end
        } else {
            0
        };
        let silent = self.host_wall.elapsed().saturating_sub(MAX_MODE_GRACE);
        let fallback = if silent.is_zero() {
            0
        } else {
            lead_end + (silent.as_secs_f64() * MAX_MODE_FALLBACK_SPEED / self.period_s()) as u64
        };
        paced.max(fallback)
    }

    /// `Max` mode: wall time until the fallback clock grants the next period.
    fn max_mode_fallback_wait_s(&self) -> f64 {
        let lead_end = self.host_periods + MAX_MODE_LEAD;
        let beyond = (self.sim.periods() + 1).saturating_sub(lead_end) as f64;
        let at = MAX_MODE_GRACE.as_secs_f64() + beyond * self.period_s() / MAX_MODE_FALLBACK_SPEED;
        at - self.host_wall.elapsed().as_secs_f64()
    }

    fn timeout_ms(&self) -> u16 {
        let replug_ms = self
            .replug_at
            .map(|t| t.saturating_duration_since(Instant::now()).as_millis() as u64);
        let ms = match self.config.speed {
            Speed::Factor(f) => {
                let next =
                    (self.sim.periods() + 1 - self.base_periods) as f64 * self.period_s() / f;
                let wait = next - self.base_wall.elapsed().as_secs_f64();
                (wait * 1e3).ceil().clamp(0.0, f64::from(IDLE_MS)) as u64
            }
            Speed::Max if self.gate.is_some() => {
                // Host bytes (or room to write) wake the wait earlier.
                if self.lockstep_may_run() && self.tx.len() < MAX_MODE_HIGH_WATER {
                    0
                } else {
                    u64::from(IDLE_MS)
                }
            }
            Speed::Max => {
                if self.max_mode_target() > self.sim.periods() {
                    0
                } else {
                    // Host bytes (or room to write) wake the wait earlier.
                    (self.max_mode_fallback_wait_s() * 1e3)
                        .ceil()
                        .clamp(1.0, f64::from(IDLE_MS)) as u64
                }
            }
        };
        replug_ms.map_or(ms, |r| ms.min(r)).min(u64::from(IDLE_MS)) as u16
    }
}
