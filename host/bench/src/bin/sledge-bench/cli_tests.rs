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

/// Every `sledge-bench` command line in a code block of the README or
/// `docs/*.md`, as a shell would split it (up to a comment, a pipe or a
/// redirection), with the file and line it came from. Synopsis lines
/// (`[ELF] [--driver a|b]`) are not commands.
fn documented_commands() -> Vec<(String, Vec<String>)> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut files = vec![root.join("README.md")];
    let mut docs: Vec<_> = std::fs::read_dir(root.join("docs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "md"))
        .collect();
    docs.sort();
    files.extend(docs);
    let mut out = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let mut in_code = false;
        let mut pending: Option<(usize, String)> = None;
        for (n, line) in text.lines().enumerate() {
            if line.trim_start().starts_with("```") {
                in_code = !in_code;
                continue;
            }
            if !in_code {
                continue;
            }
            let line = line.trim().trim_start_matches("$ ");
            let (at, joined) = match pending.take() {
                Some((at, mut s)) => {
                    s.push(' ');
                    s.push_str(line);
                    (at, s)
                }
                None if line.starts_with("sledge-bench ") => (n + 1, line.to_string()),
                None => continue,
            };
            if let Some(s) = joined.strip_suffix('\\') {
                pending = Some((at, s.to_string()));
                continue;
            }
            let mut cmd = joined.as_str();
            for cut in [" #", " |", " >", " &", ";"] {
                if let Some(i) = cmd.find(cut) {
                    cmd = &cmd[..i];
                }
            }
            if cmd.contains(" [") || cmd.contains('<') {
                continue;
            }
            let words = shlex::split(cmd).unwrap_or_else(|| panic!("{}:{at}: {cmd}", f.display()));
            let name = f.file_name().unwrap().to_string_lossy();
            out.push((format!("{name}:{at}: {cmd}"), words));
        }
    }
    out
}

/// Every command the README and the docs show is one the CLI takes: a
/// renamed flag or command fails here, naming the page and line.
#[test]
fn every_documented_command_parses() {
    let commands = documented_commands();
    assert!(commands.len() >= 40, "{} commands found", commands.len());
    let bad: Vec<String> = commands
        .iter()
        .filter_map(|(at, words)| {
            Cli::try_parse_from(words)
                .err()
                .map(|e| format!("{at}\n    {}", e.to_string().lines().next().unwrap_or("")))
        })
        .collect();
    assert!(
        bad.is_empty(),
        "documented commands the CLI refuses:\n{}",
        bad.join("\n")
    );
}

/// The README stays short and is the index: at most 300 lines, and it
/// links every page of `docs/`.
#[test]
fn the_readme_is_short_and_links_every_doc() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    assert!(
        readme.lines().count() <= 300,
        "{} lines",
        readme.lines().count()
    );
    let mut missing = Vec::new();
    for e in std::fs::read_dir(root.join("docs")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        if name.ends_with(".md") && !readme.contains(&format!("(docs/{name})")) {
            missing.push(name);
        }
    }
    assert!(
        missing.is_empty(),
        "not linked from the README: {missing:?}"
    );
}
