//! `sweep --board`: a sweep's runs on the shipped MSP430 image, emulated
//! instruction by instruction with the plant at its pins (`BoardSim`),
//! driven by the same lock-step host side as the host-compiled core. The
//! image is where fixed-point, timing and interrupt bugs live; this is how
//! a sweep sees them.

use std::path::Path;

use sledge_protocol::{Accumulator, DeviceMessage};
use sledge_virtual::board::BoardSim;
use sledge_virtual::SimConfig;

use super::lockstep::Device;

/// The emulated board as a lock-step [`Device`]: its UART bytes decoded as
/// they leave it, the core's tick read from its telemetry (the image keeps
/// it in RAM, not at an address the bench should know).
pub struct Board {
    sim: BoardSim,
    decoder: Accumulator,
    /// Bytes since the last `take_output`, when the run keeps them.
    raw: Option<Vec<u8>>,
    values: Vec<DeviceMessage>,
    tick: u32,
}

impl Board {
    /// The image `elf` on a board with the plant of `config`.
    pub fn new(config: SimConfig, elf: &Path, keep_bytes: bool) -> Result<Self, String> {
        let sim = BoardSim::new(config, elf).map_err(|e| e.to_string())?;
        Ok(Board {
            sim,
            decoder: Accumulator::new(),
            raw: keep_bytes.then(Vec::new),
            values: Vec::new(),
            tick: 0,
        })
    }

    pub fn board(&self) -> &BoardSim {
        &self.sim
    }

    fn drain(&mut self) {
        let out = self.sim.take_output();
        if out.is_empty() {
            return;
        }
        for f in self.decoder.feed::<DeviceMessage>(&out).flatten() {
            if let DeviceMessage::Telemetry(t) = &f.message {
                self.tick = t.tick;
            }
            self.values.push(f.message);
        }
        if let Some(raw) = &mut self.raw {
            raw.extend_from_slice(&out);
        }
    }
}

impl Device for Board {
    fn step_period(&mut self) -> Result<(), String> {
        let r = self.sim.step_period().map_err(|e| e.to_string());
        self.drain();
        r
    }

    fn core_tick(&self) -> u32 {
        self.tick
    }

    fn receive(&mut self, bytes: &[u8]) {
        self.sim.receive(bytes);
    }

    fn take_output(&mut self) -> Vec<u8> {
        self.values.clear();
        self.raw.as_mut().map(std::mem::take).unwrap_or_default()
    }

    fn take_values_into(&mut self, into: &mut Vec<DeviceMessage>) {
        into.append(&mut self.values);
        if let Some(raw) = &mut self.raw {
            raw.clear();
        }
    }

    fn time_us(&self) -> u64 {
        self.sim.time_us()
    }

    /// The image boots and talks by itself; its clock does not wait.
    fn transmit_now(&mut self) {
        self.drain();
    }
}
