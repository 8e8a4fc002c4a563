//! What the device sends: the compact control and telemetry queues the
//! tick fills (RAM is 2 KB, and the tick must not build whole frames), and
//! the one draining path that turns them into frames on the main loop.
//! The lowest of the device's modules: the others raise events and queue
//! answers through it.

use sledge_protocol::{
    encode, encoded_len, Ack, Burst, ControllerKind, DeviceMessage, Event, EventKind, FaultKind,
    Flags, FrameError, Hello, Mode, ModeRequest, Nack, SledgeState, Telemetry, BURST_CHUNK,
    PROTOCOL_VERSION, SCHEMA_FINGERPRINT,
};

use super::{position_um, Device};
use crate::burst::{BurstSource, BurstState, NoBurst, Phase as BurstPhase};
use crate::fixed::speed_q4_to_um_s;
use crate::io::CONTROL_PERIOD_US;

/// Outgoing control messages are stored compactly (RAM is 2 KB).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Outgoing {
    Hello,
    Ack(u16),
    /// Ack of `Reset`: restarts the device's frame sequence at 0.
    RestartAck(u16),
    Nack(Nack),
    Event(Event),
}

/// An event the tick raised, kept compact (6 bytes, copied inline) until
/// the main loop's next `receive` / `poll_transmit` turns it into an
/// `Event` on the control queue: building and queueing a full `Event` in
/// the tick cost ~600 cycles, mostly `memcpy` of the 14-byte queue entry.
/// Nothing else is queued between, so the wire order is unchanged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct TickEvent {
    tick: u32,
    kind: Raised,
}

/// Events the tick can raise (the others come from commands only).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Raised {
    Homed,
    GlassOpened,
    GlassClosed,
    ModeChanged(Mode),
    Fault(FaultKind),
    /// The data is in `Device::finished` (one move finishes per command).
    MoveFinished,
}

/// Ring of compact tick events; ticks and kinds in separate arrays so
/// every index is a shift (a 6-byte element needs a multiply call).
#[derive(Debug)]
pub(super) struct RaisedQueue {
    ticks: [u32; RAISED_QUEUE],
    kinds: [Raised; RAISED_QUEUE],
    head: u8,
    len: u8,
}

impl RaisedQueue {
    pub(super) const EMPTY: RaisedQueue = RaisedQueue {
        ticks: [0; RAISED_QUEUE],
        kinds: [Raised::Homed; RAISED_QUEUE],
        head: 0,
        len: 0,
    };

    fn is_full(&self) -> bool {
        self.len as usize == RAISED_QUEUE
    }

    /// Appends; the caller makes room first (`is_full`).
    fn push(&mut self, e: TickEvent) {
        if self.is_full() {
            return;
        }
        let mut i = self.head + self.len;
        if i as usize >= RAISED_QUEUE {
            i -= RAISED_QUEUE as u8;
        }
        if let (Some(t), Some(k)) = (
            self.ticks.get_mut(i as usize),
            self.kinds.get_mut(i as usize),
        ) {
            *t = e.tick;
            *k = e.kind;
            self.len += 1;
        }
    }

    fn pop(&mut self) -> Option<TickEvent> {
        if self.len == 0 {
            return None;
        }
        let i = self.head as usize;
        let e = TickEvent {
            tick: *self.ticks.get(i)?,
            kind: *self.kinds.get(i)?,
        };
        self.head += 1;
        if self.head as usize >= RAISED_QUEUE {
            self.head = 0;
        }
        self.len -= 1;
        Some(e)
    }
}

pub(super) const CONTROL_QUEUE: usize = 16;
/// Compact tick events held for the main loop (RAM is 2 KB: 6 B each).
const RAISED_QUEUE: usize = 3;
pub(super) const TELEMETRY_QUEUE: usize = 2;

/// A telemetry sample as the tick takes it: raw core quantities, written
/// field by field into its queue slot (no `memcpy` of a built frame), and
/// converted to wire units in `poll_transmit` (main loop).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct TelemetrySample {
    tick: u32,
    position_counts: i32,
    speed_q4: i16,
    reference_q4: i16,
    current_ma: i16,
    voltage_mv: i16,
    pwm_counts: i16,
    mode: Mode,
    controller: ControllerKind,
    state: SledgeState,
    target_slot: u8,
    flags: u8,
}

impl TelemetrySample {
    fn telemetry(&self) -> Telemetry {
        let p = self.pwm_counts;
        Telemetry {
            tick: self.tick,
            position_um: position_um(self.position_counts),
            speed_um_s: speed_q4_to_um_s(self.speed_q4),
            speed_setpoint_um_s: speed_q4_to_um_s(self.reference_q4),
            current_ma: self.current_ma,
            voltage_mv: self.voltage_mv,
            // ‰ of the 400-count period: |pwm| ≤ 400, all in i16: (4p + p) / 2.
            duty_permille: ((p << 2) + p) >> 1,
            mode: self.mode,
            controller: self.controller,
            state: self.state,
            target_slot: self.target_slot,
            flags: Flags(self.flags),
        }
    }
}

/// The telemetry queue: two slots, the oldest dropped when full.
#[derive(Debug)]
pub(super) struct TelemetryQueue {
    slots: [TelemetrySample; TELEMETRY_QUEUE],
    head: u8,
    len: u8,
}

const _: () = assert!(TELEMETRY_QUEUE == 2, "TelemetryQueue indexes with `& 1`");

impl TelemetryQueue {
    /// A constant, so the device literal copies it from flash in place.
    pub(super) const EMPTY: TelemetryQueue = TelemetryQueue {
        slots: [TelemetrySample {
            tick: 0,
            position_counts: 0,
            speed_q4: 0,
            reference_q4: 0,
            current_ma: 0,
            voltage_mv: 0,
            pwm_counts: 0,
            mode: Mode::Fast,
            controller: ControllerKind::OpenLoop,
            state: SledgeState::Homing,
            target_slot: 0,
            flags: 0,
        }; TELEMETRY_QUEUE],
        head: 0,
        len: 0,
    };

    fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// The slot for a new sample; `true` if the oldest was dropped for it.
    fn slot(&mut self) -> (&mut TelemetrySample, bool) {
        let dropped = self.len as usize == TELEMETRY_QUEUE;
        if dropped {
            self.head ^= 1;
        } else {
            self.len += 1;
        }
        // Two slots: a branch, not an index multiply.
        let [a, b] = &mut self.slots;
        (
            (if (self.head + self.len - 1) & 1 == 0 {
                a
            } else {
                b
            }),
            dropped,
        )
    }
    fn pop(&mut self) -> Option<TelemetrySample> {
        if self.len == 0 {
            return None;
        }
        let t = if self.head & 1 == 0 {
            self.slots[0]
        } else {
            self.slots[1]
        };
        self.head ^= 1;
        self.len -= 1;
        Some(t)
    }
    /// Undoes the last `pop` (its slot is untouched until the next `slot`).
    fn unpop(&mut self) {
        self.head ^= 1;
        self.len += 1;
    }
}

impl Device {
    pub(super) fn emit_telemetry(&mut self) {
        if self.telemetry_divider == 0 {
            return;
        }
        self.telemetry_phase += 1;
        if self.telemetry_phase < self.telemetry_divider {
            return;
        }
        self.telemetry_phase = 0;
        // The flags as plain bit arithmetic (no branch per flag).
        let flags = ((self.glass_open == Some(true)) as u8 * Flags::GLASS_OPEN)
            | (self.clamps as u8 * Flags::CLAMPS_ENGAGED)
            | ((self.saturated && self.is_moving()) as u8 * Flags::SATURATED)
            | (self.fault.is_some() as u8 * Flags::FAULT)
            | (self.homed as u8 * Flags::HOMED)
            | ((self.mode_request == ModeRequest::Auto) as u8 * Flags::MODE_AUTO);
        let target_slot = self.mv.as_ref().map_or(self.slot_held, |m| m.to_slot);
        let controller = self.controller.kind();
        let (tick, position_counts, speed_q4, reference_q4) = (
            self.tick,
            self.position_counts,
            self.speed_q4,
            self.reference_q4,
        );
        let (current_ma, voltage_mv, pwm_counts) = (
            self.current_ma,
            self.last_voltage_mv,
            self.last_out.pwm_counts,
        );
        let (mode, state) = (self.mode, self.state);
        let (t, dropped) = self.telemetry_q.slot();
        t.tick = tick;
        t.position_counts = position_counts;
        t.speed_q4 = speed_q4;
        t.reference_q4 = reference_q4;
        t.current_ma = current_ma;
        t.voltage_mv = voltage_mv;
        t.pwm_counts = pwm_counts;
        t.mode = mode;
        t.controller = controller;
        t.state = state;
        t.target_slot = target_slot;
        t.flags = flags;
        if dropped {
            self.stats.telemetry_dropped = self.stats.telemetry_dropped.wrapping_add(1);
        }
    }

    /// Next whole wire frame (trailing 0x00 included) into `out`; `None` if
    /// nothing is pending or `out` is smaller than the frame (use
    /// `sledge_protocol::MAX_FRAME_LEN`). Control messages go before
    /// telemetry.
    ///
    /// The first call after construction returns `Some(1)` with a single
    /// `0x00` (if anything is queued): a frame delimiter that closes any
    /// partial frame a reboot left on the line, so the boot `Hello` arrives
    /// whole. Every receiver ignores the empty frame.
    pub fn poll_transmit(&mut self, out: &mut [u8]) -> Option<usize> {
        self.poll_into(&mut Wire(out), &NoBurst)
    }

    /// [`Device::poll_transmit`] on a board that captures bursts
    /// (`DeviceConfig::burst_capture`): a burst's `Burst` frames are
    /// encoded from `burst`'s samples, after the control queue and before
    /// telemetry. Without samples (`NoBurst`) a burst is dropped.
    pub fn poll_transmit_from(
        &mut self,
        out: &mut [u8],
        burst: &impl BurstSource,
    ) -> Option<usize> {
        self.poll_into(&mut Wire(out), burst)
    }

    /// [`Device::poll_transmit`] for an in-process host (the sweeps' lock
    /// step): the same frame, sequence number and order, handed over as
    /// the message and its wire length (`sledge_protocol::encoded_len`)
    /// instead of bytes the host would only decode again. The boot
    /// delimiter is `(1, None)`.
    pub fn poll_transmit_value(&mut self) -> Option<(usize, Option<DeviceMessage>)> {
        self.poll_transmit_value_from(&NoBurst)
    }

    /// [`Device::poll_transmit_value`] with a burst's samples (see
    /// [`Device::poll_transmit_from`]).
    pub fn poll_transmit_value_from(
        &mut self,
        burst: &impl BurstSource,
    ) -> Option<(usize, Option<DeviceMessage>)> {
        let mut sink = Measure(None);
        let n = self.poll_into(&mut sink, burst)?;
        Some((n, sink.0))
    }

    /// The one queue-draining path behind both: what goes next, and its
    /// sequence number, do not depend on the sink.
    #[inline(always)]
    fn poll_into(&mut self, sink: &mut impl Sink, burst: &impl BurstSource) -> Option<usize> {
        self.flush_raised();
        let queued = self.hello_due || !self.tx.is_empty();
        if self.boot_delimiter && (queued || !self.telemetry_q.is_empty()) {
            let n = sink.delimiter()?;
            self.boot_delimiter = false;
            return Some(n);
        }
        let was_due = self.hello_due;
        self.hello_due = false;
        let next = if was_due {
            Some(Outgoing::Hello)
        } else {
            self.tx.pop_front()
        };
        if let Some(o) = next {
            if let Outgoing::RestartAck(_) = o {
                self.tx_seq = 0;
            }
            let msg = self.materialise(o);
            match sink.frame(self.tx_seq, &msg) {
                Ok(n) => {
                    self.tx_seq = self.tx_seq.wrapping_add(1);
                    return Some(n);
                }
                Err(_) => {
                    // Put back where it came from.
                    if was_due {
                        self.hello_due = true;
                    } else {
                        let _ = self.tx.push_front(o);
                    }
                    return None;
                }
            }
        }
        if let BurstPhase::Sending(first) = self.burst.phase {
            // A board with no samples ends the burst; telemetry goes on.
            if let Some((first_sample_ns, interval_ns)) = burst.timing() {
                return self.transmit_burst(sink, burst, first, first_sample_ns, interval_ns);
            }
            self.burst = BurstState::OFF;
        }
        if let Some(t) = self.telemetry_q.pop() {
            let msg = DeviceMessage::Telemetry(t.telemetry());
            match sink.frame(self.tx_seq, &msg) {
                Ok(n) => {
                    self.tx_seq = self.tx_seq.wrapping_add(1);
                    return Some(n);
                }
                Err(_) => {
                    self.telemetry_q.unpop();
                    return None;
                }
            }
        }
        None
    }

    /// The burst chunk starting at sample `first`. Out of line: its
    /// message stays off the stack of the other frames' path.
    #[inline(never)]
    fn transmit_burst(
        &mut self,
        sink: &mut impl Sink,
        burst: &impl BurstSource,
        first: u8,
        first_sample_ns: i32,
        interval_ns: u32,
    ) -> Option<usize> {
        let mut current_ma = [0i16; BURST_CHUNK as usize];
        for (k, c) in (0u8..).zip(current_ma.iter_mut()) {
            *c = burst.current_ma(first + k);
        }
        let msg = DeviceMessage::Burst(Burst {
            tick: self.burst.tick,
            voltage_mv: self.burst.voltage_mv,
            first_sample_ns,
            interval_ns,
            first_index: first,
            current_ma,
        });
        match sink.frame(self.tx_seq, &msg) {
            Ok(n) => {
                self.tx_seq = self.tx_seq.wrapping_add(1);
                self.burst.phase = BurstState::after(first);
                Some(n)
            }
            Err(_) => None,
        }
    }

    fn materialise(&self, o: Outgoing) -> DeviceMessage {
        match o {
            Outgoing::Hello => DeviceMessage::Hello(self.hello()),
            Outgoing::Ack(seq) | Outgoing::RestartAck(seq) => DeviceMessage::Ack(Ack { seq }),
            Outgoing::Nack(n) => DeviceMessage::Nack(n),
            Outgoing::Event(e) => DeviceMessage::Event(e),
        }
    }

    /// The `Hello` this device sends.
    pub fn hello(&self) -> Hello {
        Hello {
            protocol_version: PROTOCOL_VERSION,
            schema_fingerprint: SCHEMA_FINGERPRINT,
            firmware_version: self.identity.firmware_version,
            build_id: self.identity.build_id,
            device_id: self.identity.device_id,
            device_kind: self.identity.device_kind,
            control_period_us: CONTROL_PERIOD_US,
            telemetry_rate_hz: self.config.telemetry_rate_hz,
            mode_request: self.mode_request,
            controller: self.controller.config(),
            slot_pitch_um: self.config.slot_pitch_um,
            watchdog_ms: self.config.watchdog_ms,
        }
    }

    pub(super) fn push(&mut self, o: Outgoing) {
        let full = self.hello_due && self.tx.len() + 1 >= CONTROL_QUEUE;
        if full || self.tx.push_back(o).is_err() {
            self.stats.control_dropped = self.stats.control_dropped.wrapping_add(1);
        }
    }

    /// An event from code the tick shares with commands: compact in the
    /// tick (and from the board), a full `Event` while a command runs.
    #[inline(always)]
    pub(super) fn raise(&mut self, r: Raised) {
        if self.deferring || self.raised.is_full() {
            self.raise_slow(r);
        } else {
            self.raised.push(TickEvent {
                tick: self.tick,
                kind: r,
            });
        }
    }

    #[inline(never)]
    fn raise_slow(&mut self, r: Raised) {
        if self.deferring {
            let kind = self.expand(r);
            self.event(kind);
        } else {
            self.flush_raised();
            self.raised.push(TickEvent {
                tick: self.tick,
                kind: r,
            });
        }
    }

    fn expand(&self, r: Raised) -> EventKind {
        match r {
            Raised::Homed => EventKind::Homed,
            Raised::GlassOpened => EventKind::GlassOpened,
            Raised::GlassClosed => EventKind::GlassClosed,
            Raised::ModeChanged(mode) => EventKind::ModeChanged { mode },
            Raised::Fault(kind) => EventKind::Fault { kind },
            Raised::MoveFinished => EventKind::MoveFinished {
                slot: self.finished.0,
                travel_time_ms: self.finished.1,
                arrival_speed_um_s: self.finished.2,
            },
        }
    }

    /// Tick events onto the control queue, in order (main loop side). Out
    /// of line: its frame stays off the `receive` → `Controller::new` path.
    #[inline(never)]
    pub(super) fn flush_raised(&mut self) {
        while let Some(e) = self.raised.pop() {
            let kind = self.expand(e.kind);
            self.push(Outgoing::Event(Event { tick: e.tick, kind }));
        }
    }

    pub(super) fn event(&mut self, kind: EventKind) {
        let e = Event {
            tick: self.tick,
            kind,
        };
        // While a command runs, behind its answer's place (see `handle`).
        self.push(Outgoing::Event(e));
    }
}

/// Where [`Device::poll_into`] puts the next frame.
trait Sink {
    /// The boot delimiter (`0x00` alone); `None` if it does not fit.
    fn delimiter(&mut self) -> Option<usize>;
    /// One frame; its wire length.
    fn frame(&mut self, seq: u16, msg: &DeviceMessage) -> Result<usize, FrameError>;
}

/// The bytes on the wire (the firmware, the PTY device).
struct Wire<'a>(&'a mut [u8]);

impl Sink for Wire<'_> {
    #[inline(always)]
    fn delimiter(&mut self) -> Option<usize> {
        *self.0.first_mut()? = 0;
        Some(1)
    }

    #[inline(always)]
    fn frame(&mut self, seq: u16, msg: &DeviceMessage) -> Result<usize, FrameError> {
        encode(seq, msg, self.0)
    }
}

/// The message as a value and the length it would have on the wire.
struct Measure(Option<DeviceMessage>);

impl Sink for Measure {
    fn delimiter(&mut self) -> Option<usize> {
        Some(1)
    }

    fn frame(&mut self, seq: u16, msg: &DeviceMessage) -> Result<usize, FrameError> {
        self.0 = Some(*msg);
        Ok(encoded_len(seq, msg))
    }
}
