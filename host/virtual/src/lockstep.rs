//! Lock step over a byte link: the virtual device's clock follows the
//! host's `Ping`s, and every host frame lands at a device tick the host
//! chose, so the same seed, plant and sequence give the same telemetry tick
//! for tick, whatever the host's scheduling, the machine load or `--speed`.
//!
//! The rule (no new frame kind, so old recordings and old hosts still work):
//! * a `Ping { nonce }` says "I have judged your frames up to tick `nonce`";
//!   the *anchor* is the largest nonce so far;
//! * the device runs at most to tick `anchor + LOCKSTEP_LEAD_TICKS`, never
//!   beyond (no wall-clock fallback while lock-stepped);
//! * a host frame is handed to the core once the core has run tick
//!   `anchor + LOCKSTEP_LEAD_TICKS`, with the anchor in force when the
//!   frame arrived: a host that sends `Ping(t)` right before a command
//!   decided at tick `t` has it applied between ticks `t + LEAD` and
//!   `t + LEAD + 1`, however late the bytes come;
//! * the lead is short (a real board gets a command a few ticks after the
//!   telemetry it answers), so the host grants ticks often
//!   ([`LOCKSTEP_GRANT_EVERY_TICKS`]); the core gets one of those Pings per
//!   [`CORE_PING_EVERY_TICKS`] (its move watchdog's heartbeat, as from a
//!   host that is not lock-stepped) and the rest only move the anchor, so
//!   they cost the UART no `Ack`;
//! * before the first Ping after a (re)connect the device does not tick: it
//!   hands over what the host sends at once and lets its UART empty the
//!   control queue (the handshake: `GetInfo`, its `Ack` and `Hello`), so a
//!   run starts at the same tick whenever the host connects.
//!
//! A host that keeps the rule (`sledge-bench` with `LinkConfig::lockstep`)
//! pings only with ticks it has read, and anchors every command at the tick
//! its wait condition was met; it then sees the same frames in the same
//! order on every run. The in-process lock step (`sweep::lockstep` in
//! `sledge-bench`) plays the same rule through this same [`Gate`], without
//! bytes for the Pings.

use std::collections::VecDeque;

use sledge_protocol::{decode, Command, HostMessage};

pub use sledge_protocol::lockstep::{
    CORE_PING_EVERY_TICKS, LOCKSTEP_GRANT_EVERY_TICKS, LOCKSTEP_LEAD_TICKS,
};

/// Host frames held until their tick (see the module doc).
#[derive(Debug, Default)]
pub struct Gate {
    /// Largest Ping nonce since the last (re)connect; `None` before one.
    anchor: Option<u32>,
    /// Bytes of a frame not yet closed by its `0x00`.
    partial: Vec<u8>,
    /// Whole frames and the core tick after which each is handed over
    /// (`None`: at once).
    queue: VecDeque<(Option<u32>, Vec<u8>)>,
    /// The last core tick seen, to notice a reboot (ticks start again).
    last_tick: u32,
    /// The core tick at the last (re)connect: a first Ping with a smaller
    /// nonce (a host that does not know where the clock is) anchors here,
    /// so the clock never holds for good.
    floor: u32,
    /// The anchor of the last Ping handed to the core.
    forwarded: Option<u32>,
}

impl Gate {
    pub fn new() -> Self {
        Gate::default()
    }

    /// A host (re)connected or went away at core tick `tick`: wait for its
    /// first Ping again. Frames not handed over yet belong to the old
    /// connection: dropped.
    pub fn restart(&mut self, tick: u32) {
        self.anchor = None;
        self.floor = tick;
        self.forwarded = None;
        self.partial.clear();
        self.queue.clear();
    }

    /// The core rebooted (its tick count starts again): the old anchor
    /// means nothing now; frames waiting for it go at once.
    fn rebooted(&mut self) {
        self.anchor = self.anchor.map(|_| 0);
        self.floor = 0;
        self.forwarded = None;
        for (at, _) in &mut self.queue {
            *at = None;
        }
    }

    /// Largest Ping nonce since the last (re)connect.
    pub fn anchor(&self) -> Option<u32> {
        self.anchor
    }

    /// Bytes from the host, split into frames and tagged.
    pub fn push(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.partial.push(b);
            if b != 0 {
                // A frame is at most MAX_FRAME_LEN; a longer run is garbage
                // the core's own decoder will reject: pass it on in pieces.
                if self.partial.len() < 4 * sledge_protocol::MAX_FRAME_LEN {
                    continue;
                }
            }
            let frame = std::mem::take(&mut self.partial);
            if b == 0 {
                let ping = match decode::<HostMessage>(&frame) {
                    Ok(f) => match f.message {
                        HostMessage::Command(Command::Ping { nonce }) => Some(nonce),
                        _ => None,
                    },
                    Err(_) => None,
                };
                if let Some(n) = ping {
                    if !self.ping(n) {
                        continue;
                    }
                }
            }
            self.enqueue(frame);
        }
    }

    /// A `Ping { nonce }` from the host: moves the anchor; returns whether
    /// the core is to get it too (then [`Gate::enqueue`] it), one per
    /// [`CORE_PING_EVERY_TICKS`].
    pub fn ping(&mut self, nonce: u32) -> bool {
        let a = self.anchor.map_or(nonce.max(self.floor), |a| a.max(nonce));
        self.anchor = Some(a);
        let to_core = self
            .forwarded
            .is_none_or(|f| a >= f.saturating_add(CORE_PING_EVERY_TICKS));
        if to_core {
            self.forwarded = Some(a);
        }
        to_core
    }

    /// A whole host frame, handed over at the anchor in force now + lead.
    pub fn enqueue(&mut self, frame: Vec<u8>) {
        let at = self.anchor.map(|a| a.saturating_add(LOCKSTEP_LEAD_TICKS));
        self.queue.push_back((at, frame));
    }

    /// Frames due now that the core has run tick `tick`, in order.
    pub fn due(&mut self, tick: u32) -> Vec<Vec<u8>> {
        if tick < self.last_tick {
            self.rebooted();
        }
        self.last_tick = tick;
        let mut out = Vec::new();
        while let Some((at, _)) = self.queue.front() {
            if at.is_some_and(|at| at > tick) {
                break;
            }
            if let Some((_, f)) = self.queue.pop_front() {
                out.push(f);
            }
        }
        out
    }

    /// Whether the core may run its next tick (`tick` is the last one run).
    pub fn may_run(&self, tick: u32) -> bool {
        self.anchor
            .is_some_and(|a| tick < a.saturating_add(LOCKSTEP_LEAD_TICKS))
    }

    /// Whether the host has anchored the clock since it connected.
    pub fn started(&self) -> bool {
        self.anchor.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use sledge_protocol::{encode, MAX_FRAME_LEN};

    fn frame(seq: u16, msg: HostMessage) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(seq, &msg, &mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn ping(seq: u16, nonce: u32) -> Vec<u8> {
        frame(seq, HostMessage::Command(Command::Ping { nonce }))
    }

    #[test]
    fn before_the_first_ping_frames_pass_at_once_and_the_clock_holds() {
        let mut g = Gate::new();
        assert!(!g.may_run(0));
        let info = frame(1, HostMessage::Command(Command::GetInfo));
        g.push(&info);
        assert_eq!(g.due(0), vec![info]);
        assert!(!g.may_run(0), "no Ping yet: no tick");
    }

    #[test]
    fn a_command_lands_lead_ticks_after_its_anchor_whenever_it_arrives() {
        let stop = frame(3, HostMessage::Command(Command::EmergencyStop));
        for arrives_at in [0u32, 3, LOCKSTEP_LEAD_TICKS - 1] {
            let mut g = Gate::new();
            g.push(&ping(1, 0));
            // The clock runs to the lead and no further.
            let mut tick = 0;
            while tick < arrives_at {
                assert!(g.may_run(tick));
                assert!(g.due(tick).is_empty());
                tick += 1;
            }
            let mut bytes = ping(2, 0);
            bytes.extend_from_slice(&stop);
            // Split anywhere: the tags follow frames, not reads.
            let (a, b) = bytes.split_at(bytes.len() / 2);
            g.push(a);
            g.push(b);
            let mut handed = Vec::new();
            while g.may_run(tick) {
                tick += 1;
                for f in g.due(tick) {
                    handed.push((tick, f));
                }
            }
            assert_eq!(tick, LOCKSTEP_LEAD_TICKS, "held at the lead");
            let at: Vec<u32> = handed.iter().map(|(t, _)| *t).collect();
            // The second Ping only confirms the anchor: not the core's.
            assert_eq!(at, vec![LOCKSTEP_LEAD_TICKS; 2], "arrived at {arrives_at}");
            assert_eq!(handed[0].1, ping(1, 0));
            assert_eq!(handed[1].1, stop);
        }
    }

    #[test]
    fn the_anchor_never_goes_back_and_a_reboot_releases_waiting_frames() {
        let mut g = Gate::new();
        g.push(&ping(1, 100));
        g.push(&ping(2, 40));
        assert_eq!(g.anchor(), Some(100));
        let stop = frame(3, HostMessage::Command(Command::EmergencyStop));
        g.push(&stop);
        assert!(g.due(100 + LOCKSTEP_LEAD_TICKS - 1).is_empty());
        // The core rebooted (tick 1 < 107): nothing waits for tick 108.
        let out = g.due(1);
        assert_eq!(out, vec![ping(1, 100), stop]);
        g.restart(300);
        assert!(!g.started());
        // After a reconnect a Ping behind the clock anchors at the clock.
        g.push(&ping(4, 0));
        assert_eq!(g.anchor(), Some(300));
        assert!(g.may_run(300));
    }

    #[test]
    fn the_core_gets_one_ping_per_heartbeat_and_the_rest_only_move_the_anchor() {
        let mut g = Gate::new();
        let mut handed = Vec::new();
        let mut tick = 0;
        for (seq, nonce) in (0..=60)
            .step_by(LOCKSTEP_GRANT_EVERY_TICKS as usize)
            .enumerate()
        {
            g.push(&ping(seq as u16, nonce));
            assert_eq!(g.anchor(), Some(nonce));
            while g.may_run(tick) {
                tick += 1;
                handed.extend(g.due(tick));
            }
            assert_eq!(tick, nonce + LOCKSTEP_LEAD_TICKS, "held at the lead");
        }
        let nonces: Vec<u32> = handed
            .iter()
            .map(|f| match decode::<HostMessage>(f).unwrap().message {
                HostMessage::Command(Command::Ping { nonce }) => nonce,
                m => panic!("{m:?}"),
            })
            .collect();
        assert_eq!(nonces, vec![0, 26, 52]);
        // A reconnect starts the heartbeat again.
        g.restart(tick);
        assert!(g.ping(0));
        assert!(!g.ping(tick + 1));
    }
}
