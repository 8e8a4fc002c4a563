//! Robustness sweeps: many plant variations, in process, on every core.

pub mod lockstep;
