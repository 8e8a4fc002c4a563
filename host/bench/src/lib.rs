//! sledge-bench: the host side of the sledge hardware-in-the-loop bench.
//!
//! I/O half: [`ports`], [`link`], `record`, `runner`, `replay`, `daemon`.
//! Judging half: `plan`, `eval`, `report`, `campaign`.

pub mod daemon;
pub mod ident_cmd;
pub mod model_cmd;
pub mod report;
pub mod runner;
pub mod sweep;
pub mod validate_cmd;
