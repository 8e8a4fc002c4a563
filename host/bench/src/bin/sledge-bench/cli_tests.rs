//! The CLI as clap sees it: every argument documented, names and values typed.

use crate::Cli;
use clap::{CommandFactory, Parser};

fn undocumented(cmd: &clap::Command, path: &str, out: &mut Vec<String>) {
    for a in cmd.get_arguments() {
        let builtin = matches!(a.get_id().as_str(), "help" | "version");
        if !builtin && a.get_help().is_none() && a.get_long_help().is_none() {
            out.push(format!("{path} {}", a.get_id()));
        }
    }
    for sub in cmd.get_subcommands() {
        if sub.get_about().is_none() && sub.get_name() != "help" {
            out.push(format!("{path} {} (no about)", sub.get_name()));
        }
        undocumented(sub, &format!("{path} {}", sub.get_name()), out);
    }
}

#[test]
fn every_argument_and_command_has_help() {
    Cli::command().debug_assert();
    let mut missing = Vec::new();
    undocumented(&Cli::command(), "sledge-bench", &mut missing);
    assert!(missing.is_empty(), "no help text: {missing:#?}");
}

#[test]
fn help_lists_the_environment_and_typed_values() {
    let help = Cli::command().render_long_help().to_string();
    for var in [
        "SLEDGE_BENCH_SOCKET",
        "XDG_RUNTIME_DIR",
        "RUST_LOG",
        "SLEDGE_MCAP_ZSTD_LEVEL",
    ] {
        assert!(help.contains(var), "{var} not in --help");
    }
    let Err(e) = Cli::try_parse_from(["sledge-bench", "run", "fast-travle"]) else {
        panic!("a misspelt sequence parsed")
    };
    assert!(e.to_string().contains("fast-travel"), "{e}");
    let Err(e) = Cli::try_parse_from(["sledge-bench", "run", "fast-travel", "--speed=-3"]) else {
        panic!("a negative speed parsed")
    };
    assert!(e.to_string().contains("positive number or `max`"), "{e}");
    let ok = Cli::try_parse_from(["sledge-bench", "run", "fast-travel", "--controller", "sf"]);
    assert!(ok.is_ok());
}
