//! sledge-judge: what a run should do and whether the sledge did it.
//!
//! Pure: no tokio, no clap, no I/O beyond reading a campaign or limits
//! file. Modules, bottom to top (each uses only those above it here):
//! - [`limits`]: B&O's requirements and the bench's tolerances;
//! - [`plan`]: a run as a list of steps;
//! - [`sequences`]: built-in and written sequences as steps;
//! - [`sweep_spec`]: a campaign's `[sweep]` table;
//! - `controller_spec`: a campaign's `[[controller]]` table;
//! - [`campaign`]: a campaign file, expanded into plans;
//! - [`physics`]: what a plant allows any controller;
//! - [`eval`]: the evaluator, from recorded data to a verdict;
//! - [`feasibility`]: which failed demands the physics rules out;
//! - [`collector`]: frames in, run data out (live, lock step and replay);
//! - [`steps`]: the one executor of a plan's steps, over any transport.

#![forbid(unsafe_code)]

pub mod campaign;
pub mod collector;
mod controller_spec;
pub mod eval;
pub mod feasibility;
pub mod limits;
pub mod physics;
pub mod plan;
pub mod sequences;
pub mod steps;
pub mod sweep_spec;
