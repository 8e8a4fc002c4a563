//! End-to-end tests: the real `sledge-bench` binary against the virtual
//! device (or the emulated board) over a pseudo-terminal. One test binary
//! with a module per area, so the workspace links it once
//! (`cargo test -p sledge-e2e -- faults::` runs one area).

mod board;
mod cli;
mod console;
mod daemon;
mod determinism;
mod diagnostics;
mod events;
mod faults;
mod files;
mod flash;
mod formats;
mod hostile;
mod identity;
mod live;
mod model;
mod reference;
mod remote;
mod reports;
mod robustness;
mod sequences;
mod sweep;
mod variations;
mod verdicts;
