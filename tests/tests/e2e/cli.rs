//! The command line under bad input, through the real binary: a misspelt
//! sequence, preset, speed or USB identity is a usage error (exit 2) that
//! names the accepted values, before anything is started or written; the
//! help lists what the bench reads from the environment; the log has no
//! colour codes when stderr is not a terminal.

use std::process::Command;

use sledge_e2e::bin;

struct Out {
    code: Option<i32>,
    stderr: String,
}

fn run_in(dir: &std::path::Path, args: &[&str]) -> Out {
    let o = Command::new(bin())
        .args(args)
        .current_dir(dir)
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/cli-e2e.sock")
        .output()
        .unwrap();
    Out {
        code: o.status.code(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

#[test]
fn misspelt_values_are_usage_errors_that_name_the_accepted_ones() {
    let dir = tempfile::tempdir().unwrap();
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["run", "fast-travle"],
            &["fast-travel", "slow-travel", "clamp-speed-check"],
        ),
        (
            &["run", "fast-travel", "--controller", "PI"],
            &["pi-anti-windup", "state-feedback", "zn-pid"],
        ),
        (
            &["run", "fast-travel", "--speed", "0"],
            &["positive number or `max`"],
        ),
        (
            &["run", "fast-travel", "--speed", "fast"],
            &["positive number or `max`"],
        ),
        (&["run", "fast-travel", "--device", "12:zz"], &["VID:PID"]),
        (&["run", "fast-travel", "--repeat", "0"], &["repeat"]),
        (
            &["identify", "--speed", "nan"],
            &["positive number or `max`"],
        ),
    ];
    for (args, wanted) in cases {
        let o = run_in(dir.path(), args);
        assert_eq!(o.code, Some(2), "{args:?}: {}", o.stderr);
        assert!(!o.stderr.contains("panicked"), "{args:?}: {}", o.stderr);
        for w in *wanted {
            assert!(o.stderr.contains(w), "{args:?}: `{w}` not in {}", o.stderr);
        }
    }
    // Nothing was started: no recordings folder, no stray files.
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert!(left.is_empty(), "usage errors wrote {left:?}");
}

#[test]
fn help_lists_the_environment_and_exit_codes() {
    let o = Command::new(bin()).arg("--help").output().unwrap();
    assert!(o.status.success());
    let help = String::from_utf8_lossy(&o.stdout);
    for w in [
        "SLEDGE_BENCH_SOCKET",
        "XDG_RUNTIME_DIR",
        "RUST_LOG",
        "SLEDGE_MCAP_ZSTD_LEVEL",
        "Exit codes",
    ] {
        assert!(help.contains(w), "`{w}` not in --help:\n{help}");
    }
}

#[test]
fn the_log_has_no_colour_codes_when_stderr_is_not_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    // The built-in virtual device logs its PTY at info level.
    let o = Command::new(bin())
        .args(["run", "fast-travel", "--out"])
        .arg(dir.path())
        .env("RUST_LOG", "info")
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/cli-e2e.sock")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains(" INFO "),
        "expected an info log line: {stderr}"
    );
    assert!(
        !stderr.contains('\u{1b}'),
        "ANSI escape in a piped log: {stderr:?}"
    );
}

/// `sledge-bench ARGS` in `dir` with `env`, the bench's own variables
/// cleared first.
fn bench_env(
    dir: &std::path::Path,
    args: &[&str],
    env: &[(&str, &str)],
) -> (Option<i32>, String, String) {
    let mut c = Command::new(bin());
    c.args(args)
        .current_dir(dir)
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/cli-e2e.sock");
    for v in [
        "SLEDGE_PORT",
        "SLEDGE_DEVICE",
        "SLEDGE_OUT",
        "SLEDGE_FIRMWARE",
        "RUST_LOG",
    ] {
        c.env_remove(v);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    let o = c.output().unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn completions_for_bash_load_into_bash_and_the_other_shells_print_theirs() {
    let dir = tempfile::tempdir().unwrap();
    let (code, script, err) = bench_env(dir.path(), &["completions", "bash"], &[]);
    assert_eq!(code, Some(0), "{err}");
    let path = dir.path().join("sledge-bench.bash");
    std::fs::write(&path, &script).unwrap();
    // Sourced into bash, it registers a completion for the command, and
    // that completion offers the subcommands.
    let o = Command::new("bash")
        .arg("-c")
        .arg(format!(
            "source {}; complete -p sledge-bench && \
             COMP_WORDS=(sledge-bench ru); COMP_CWORD=1; COMP_LINE='sledge-bench ru'; COMP_POINT=15; \
             _sledge__bench sledge-bench ru sledge-bench; echo \"${{COMPREPLY[@]}}\"",
            path.display()
        ))
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(said.contains("-F _sledge__bench sledge-bench"), "{said}");
    assert!(said.contains("run"), "no `run` offered: {said}");
    for (shell, mark) in [
        ("zsh", "#compdef sledge-bench"),
        ("fish", "complete -c sledge-bench"),
    ] {
        let (code, script, err) = bench_env(dir.path(), &["completions", shell], &[]);
        assert_eq!(code, Some(0), "{shell}: {err}");
        assert!(script.contains(mark), "{shell}: {script}");
    }
    let (code, _, err) = bench_env(dir.path(), &["completions", "tcsh"], &[]);
    assert_eq!(code, Some(2));
    assert!(err.contains("bash") && err.contains("zsh"), "{err}");
}

#[test]
fn man_prints_the_page_and_writes_one_per_command() {
    let dir = tempfile::tempdir().unwrap();
    let (code, page, err) = bench_env(dir.path(), &["man"], &[]);
    assert_eq!(code, Some(0), "{err}");
    assert!(page.contains(".TH sledge-bench 1"), "{page}");
    assert!(
        page.contains(".SH NAME") && page.contains(".SH SUBCOMMANDS"),
        "{page}"
    );
    assert!(page.contains("completions"), "{page}");
    let pages = dir.path().join("man1");
    let (code, _, err) = bench_env(
        dir.path(),
        &["man", "--out-dir", pages.to_str().unwrap()],
        &[],
    );
    assert_eq!(code, Some(0), "{err}");
    for p in [
        "sledge-bench.1",
        "sledge-bench-run.1",
        "sledge-bench-sweep.1",
    ] {
        let text = std::fs::read_to_string(pages.join(p)).unwrap_or_default();
        assert!(text.contains(".TH"), "{p}: {text}");
    }
    let run = std::fs::read_to_string(pages.join("sledge-bench-run.1")).unwrap();
    assert!(
        run.contains("SLEDGE_PORT"),
        "the run page names its variables: {run}"
    );
}

#[test]
fn port_device_and_out_come_from_the_environment_and_the_command_line_wins() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("from-env");
    let (code, _, err) = bench_env(
        dir.path(),
        &["run", "fast-travel", "-q"],
        &[("SLEDGE_OUT", rec.to_str().unwrap())],
    );
    assert_eq!(code, Some(0), "{err}");
    assert_eq!(sledge_e2e::recordings(&rec).len(), 1, "SLEDGE_OUT not used");
    // SLEDGE_PORT: the bench opens that port.
    let (code, _, err) = bench_env(
        dir.path(),
        &["run", "fast-travel"],
        &[("SLEDGE_PORT", "/nonexistent/env-port")],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("/nonexistent/env-port"), "{err}");
    // --device on the command line over SLEDGE_PORT (no conflict).
    let (code, _, err) = bench_env(
        dir.path(),
        &["run", "fast-travel", "--device", "0403:6001:NOPE"],
        &[("SLEDGE_PORT", "/nonexistent/env-port")],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("0403:6001") && !err.contains("env-port"),
        "{err}"
    );
    // A bad SLEDGE_DEVICE is a usage error that names it.
    let (code, _, err) = bench_env(
        dir.path(),
        &["run", "fast-travel"],
        &[("SLEDGE_DEVICE", "zz")],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("VID:PID"), "{err}");
    // --board runs the emulated board, not SLEDGE_PORT's.
    let (code, _, err) = bench_env(
        dir.path(),
        &["run", "fast-travel", "--board", "/nonexistent/fw.elf"],
        &[("SLEDGE_PORT", "/nonexistent/env-port")],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("/nonexistent/fw.elf") && !err.contains("does not go with a port"),
        "{err}"
    );
    // Both on the command line: one board, named twice.
    let (code, _, err) = bench_env(
        dir.path(),
        &[
            "run",
            "fast-travel",
            "--port",
            "/dev/a",
            "--device",
            "0403:6001",
        ],
        &[],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("--port") && err.contains("--device"), "{err}");
}

#[test]
fn the_firmware_image_is_looked_for_in_order_and_the_error_lists_each_place() {
    // A folder outside any workspace: no build output to find.
    let dir = tempfile::tempdir().unwrap();
    let (code, stdout, err) = bench_env(dir.path(), &["run", "fast-travel", "--board"], &[]);
    assert_eq!(code, Some(2), "{stdout}{err}");
    assert!(err.contains("no MSP430 image"), "{err}");
    assert!(
        err.contains("firmware/mcu/target/msp430-none-elf/release/sledge-firmware"),
        "{err}"
    );
    assert!(err.contains("next to the binary"), "{err}");
    assert!(
        err.contains("cargo xtask firmware") && err.contains("SLEDGE_FIRMWARE"),
        "{err}"
    );
    // SLEDGE_FIRMWARE names a file that is not there: said, not skipped.
    let (code, _, err) = bench_env(
        dir.path(),
        &["virtual", "--board"],
        &[("SLEDGE_FIRMWARE", "/nonexistent/env.elf")],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("/nonexistent/env.elf") && err.contains("SLEDGE_FIRMWARE"),
        "{err}"
    );
    // SLEDGE_FIRMWARE names a file: that is the image (not an ELF here,
    // so the emulator's loader refuses it by name).
    let fake = dir.path().join("fake.elf");
    std::fs::write(&fake, "not an elf").unwrap();
    let (code, _, err) = bench_env(
        dir.path(),
        &["identify", "--board", "--yes"],
        &[("SLEDGE_FIRMWARE", fake.to_str().unwrap())],
    );
    assert_eq!(code, Some(2), "{err}");
    assert!(!err.contains("no MSP430 image"), "{err}");
}

#[test]
fn help_speaks_the_users_words_and_says_linux_only() {
    let dir = tempfile::tempdir().unwrap();
    let (_, top, _) = bench_env(dir.path(), &["--help"], &[]);
    for w in [
        "SLEDGE_PORT",
        "SLEDGE_DEVICE",
        "SLEDGE_OUT",
        "SLEDGE_FIRMWARE",
        "NO_COLOR",
        "Linux only",
        "--color",
    ] {
        assert!(top.contains(w), "`{w}` not in --help:\n{top}");
    }
    let subs = [
        "run",
        "sweep",
        "ports",
        "check",
        "replay",
        "recover",
        "virtual",
        "daemon",
        "design",
        "identify",
        "validate",
        "params",
        "completions",
        "man",
    ];
    for sub in subs {
        let (code, help, err) = bench_env(dir.path(), &[sub, "--help"], &[]);
        assert_eq!(code, Some(0), "{sub}: {err}");
        for source in [".rs`", ".rs ", "::", "default_socket", "README.md"] {
            assert!(
                !help.contains(source),
                "{sub} --help names `{source}`:\n{help}"
            );
        }
    }
}

#[test]
fn check_prints_plain_text_with_the_sweeps_run_count() {
    let dir = tempfile::tempdir().unwrap();
    let root = sledge_e2e::repo_root();
    let (code, out, err) = bench_env(
        dir.path(),
        &[
            "check",
            root.join("campaigns/sweep-mass-friction.toml")
                .to_str()
                .unwrap(),
        ],
        &[],
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(
        out.contains("campaign `sweep-mass-friction`: 600 runs"),
        "{out}"
    );
    assert!(out.contains("50 plant points"), "{out}");
    let (code, out, err) = bench_env(
        dir.path(),
        &["check", root.join("campaigns/full.toml").to_str().unwrap()],
        &[],
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(out.contains("campaign `full`: 144 runs"), "{out}");
    assert!(
        out.contains("pi-soft: pi-anti-windup, kp_uv_per_mm_s = 115000, ti_us = 34400"),
        "{out}"
    );
    for debug in ["{", "}", "Some(", "PiAntiWindup", "Pid "] {
        assert!(!out.contains(debug), "Rust Debug `{debug}` in:\n{out}");
    }
}

#[test]
fn rust_log_sledge_bench_info_logs_the_runs() {
    let dir = tempfile::tempdir().unwrap();
    let (code, _, err) = bench_env(
        dir.path(),
        &["run", "fast-travel", "-q"],
        &[("RUST_LOG", "sledge_bench=info")],
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("INFO sledge_bench") && err.contains("run judged"),
        "{err}"
    );
    let (code, _, err) = bench_env(dir.path(), &["params"], &[("RUST_LOG", "sledge_bench=[")]);
    assert_eq!(code, Some(0));
    assert!(
        err.contains("RUST_LOG") && err.contains("not a filter"),
        "{err}"
    );
}

#[test]
fn json_on_bad_input_is_an_error_document() {
    let dir = tempfile::tempdir().unwrap();
    for args in [
        &["run", "--campaign", "missing.toml", "--json"][..],
        &["run", "fast-travle", "--json"][..],
        &["sweep", "missing.toml", "--json"][..],
    ] {
        let (code, out, err) = bench_env(dir.path(), args, &[]);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        let doc: serde_json::Value = serde_json::from_str(&out)
            .unwrap_or_else(|e| panic!("{args:?}: not JSON ({e}): {out:?}"));
        assert_eq!(doc["verdict"], "error", "{doc}");
        assert_eq!(doc["exit_code"], 2, "{doc}");
        assert_eq!(doc["runs"], serde_json::json!([]), "{doc}");
        let why = doc["error"].as_str().unwrap_or_default();
        assert!(
            why.contains("missing.toml") || why.contains("fast-travle"),
            "{doc}"
        );
        // The person at the terminal reads it on stderr as well.
        assert!(err.contains("error"), "{args:?}: {err}");
    }
}

#[test]
fn errors_are_said_once_and_a_bench_error_counts_no_runs() {
    let dir = tempfile::tempdir().unwrap();
    let (code, out, err) = bench_env(dir.path(), &["run", "--campaign", "missing.toml"], &[]);
    assert_eq!(code, Some(2));
    assert_eq!(err.matches("os error 2").count(), 1, "{err}");
    assert_eq!(err.matches("No such file").count(), 1, "{err}");
    assert!(out.is_empty(), "{out}");
    // Nothing could be recorded: no run was judged, so no "0 passed".
    let file = dir.path().join("a-file");
    std::fs::write(&file, "").unwrap();
    let (code, out, err) = bench_env(
        dir.path(),
        &[
            "run",
            "fast-travel",
            "--out",
            file.join("sub").to_str().unwrap(),
        ],
        &[],
    );
    assert_eq!(code, Some(2), "{out}{err}");
    assert!(err.contains("cannot record"), "{err}");
    assert!(!out.contains("0 passed, 0 failed, 0 errors"), "{out}");
}
