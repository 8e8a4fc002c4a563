//! The virtual sledge device: the real control core (`sledge-core`) driving
//! the simulated bench (`sledge-plant`) behind a byte transport.
//!
//! * [`Simulation`]: in-process, simulated clock, for tests and batch runs.
//! * [`spawn_pty`] / [`serve`]: a pseudo-terminal the host opens like the
//!   board's serial port, paced in real time (or faster, see [`Speed`]).
//! * [`spawn_duplex`]: the same over a `tokio::io::DuplexStream`.
//!
//! See `README.md` in this crate for the test hooks and the CLI.
#![forbid(unsafe_code)]

pub mod board;
mod cli;
mod duplex;
pub mod lockstep;
mod pty;
mod server;
mod sim;

pub use cli::{serve, Speed, VirtualArgs};
pub use duplex::spawn_duplex;
pub use lockstep::{Gate, CORE_PING_EVERY_TICKS, LOCKSTEP_GRANT_EVERY_TICKS, LOCKSTEP_LEAD_TICKS};
pub use server::{
    spawn_pty, VirtualConfig, VirtualHandle, MAX_MODE_FALLBACK_SPEED, MAX_MODE_GRACE,
    MAX_MODE_HIGH_WATER, MAX_MODE_LEAD,
};
pub use sim::{
    build_id, firmware_version, EncoderView, SimConfig, Simulation, Truth, DEFAULT_BAUD,
    DEFAULT_COMPUTE_DELAY_US,
};

use std::path::PathBuf;

/// Why the virtual device could not start or keep serving.
#[derive(Debug, thiserror::Error)]
pub enum VirtualError {
    #[error("pseudo-terminal: {0} failed: {1}")]
    Pty(&'static str, #[source] nix::Error),
    #[error("symlink {0}: {1}")]
    Link(PathBuf, #[source] std::io::Error),
    #[error("pseudo-terminal I/O: {0}")]
    Io(#[from] std::io::Error),
    #[error("virtual device thread: {0}")]
    Thread(String),
    #[error("invalid setting: {0}")]
    Config(String),
    #[error("emulated board: {0}")]
    Board(String),
}
