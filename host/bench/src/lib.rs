//! sledge-bench: the bench itself, on top of the judge (`sledge_judge`),
//! the link (`sledge_link`) and the recorder (`sledge_record`): the runner
//! over a link, the daemon, the sweeps, the reports, and identify / design
//! / validate. The `sledge-bench` binary (`src/bin/sledge-bench`) is one
//! `cmd/` module per subcommand on top of this.

#![forbid(unsafe_code)]

pub mod budget;
pub mod console;
pub mod daemon;
pub mod flash;
pub mod ident_cmd;
pub mod model_cmd;
pub mod probe;
pub mod report;
pub mod robust;
pub mod runner;
pub mod sweep;
pub mod validate_cmd;
