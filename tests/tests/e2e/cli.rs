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
