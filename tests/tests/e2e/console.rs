//! What a person reads, through the real binary: a campaign prints a line
//! per run (on stderr, as each ends) and the failed measurements of the
//! runs that did not pass; `-q` the counts alone, `--verbose` every table;
//! tables fit the terminal (or 100 columns, or `COLUMNS`) without breaking
//! words; colour codes only where asked: `--color`, `NO_COLOR`, and on a
//! terminal (a real pseudo-terminal here), and no bar's cursor codes
//! with `NO_COLOR` either.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};

use sledge_e2e::{bin, repo_root};

struct Out {
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

fn bench(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> Out {
    let mut c = Command::new(bin());
    c.args(args)
        .current_dir(dir)
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/console-e2e.sock")
        .env_remove("NO_COLOR")
        .env_remove("COLUMNS")
        .env_remove("SLEDGE_PORT")
        .env_remove("SLEDGE_DEVICE")
        .env_remove("SLEDGE_OUT");
    for (k, v) in env {
        c.env(k, v);
    }
    let o = c.output().unwrap();
    Out {
        code: o.status.code(),
        stdout: String::from_utf8_lossy(&o.stdout).into_owned(),
        stderr: String::from_utf8_lossy(&o.stderr).into_owned(),
    }
}

/// Everything the binary wrote to a pseudo-terminal as its stdout and
/// stderr (80 columns), and its exit code.
fn on_terminal(dir: &Path, args: &[&str], env: &[(&str, &str)]) -> (Option<i32>, String) {
    let size = nix::pty::Winsize {
        ws_row: 50,
        ws_col: 80,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    let pty = nix::pty::openpty(Some(&size), None).unwrap();
    let mut c = Command::new(bin());
    c.args(args)
        .current_dir(dir)
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/console-e2e.sock")
        .env_remove("NO_COLOR")
        .env_remove("COLUMNS")
        .stdin(Stdio::null())
        .stdout(Stdio::from(pty.slave.try_clone().unwrap()))
        .stderr(Stdio::from(pty.slave));
    for (k, v) in env {
        c.env(k, v);
    }
    let mut child = c.spawn().unwrap();
    // The parent's copies of the slave go with the command, so the read
    // below ends (EIO) when the child is done.
    drop(c);
    let mut master = std::fs::File::from(pty.master);
    let mut bytes = Vec::new();
    let _ = master.read_to_end(&mut bytes);
    let code = child.wait().unwrap().code();
    (code, String::from_utf8_lossy(&bytes).into_owned())
}

fn quick() -> String {
    repo_root()
        .join("campaigns/quick.toml")
        .display()
        .to_string()
}

/// Two runs of zn-pid on the full campaign's plant: fast travel passes,
/// slow travel fails (the cruise oscillates, arrives late).
fn pass_and_fail(dir: &Path) -> String {
    let path = dir.join("mixed.toml");
    std::fs::write(
        &path,
        "name = \"mixed\"\nsequences = [\"fast-travel\", \"slow-travel\"]\n\
         [[controller]]\npreset = \"zn-pid\"\n\
         [limits]\noscillation_settle_s = 0.1\nglass_slowdown_max_s = 0.2\n\
         [plant]\nseed = 2026\nadded_mass_g = 50\n",
    )
    .unwrap();
    path.display().to_string()
}

#[test]
fn a_campaign_prints_a_line_per_run_and_the_failures_measurements() {
    let dir = tempfile::tempdir().unwrap();
    let file = pass_and_fail(dir.path());
    let o = bench(dir.path(), &["run", "--campaign", &file], &[]);
    assert_eq!(o.code, Some(1), "{}{}", o.stdout, o.stderr);
    // stderr: one line per run as it ends, and where the files went.
    let lines: Vec<&str> = o.stderr.lines().collect();
    assert_eq!(lines.len(), 3, "{}", o.stderr);
    assert!(
        lines[0].starts_with("[1/2] mixed/fast-travel"),
        "{}",
        o.stderr
    );
    assert!(lines[0].ends_with(": pass"), "{}", o.stderr);
    assert!(
        lines[1].starts_with("[2/2] mixed/slow-travel"),
        "{}",
        o.stderr
    );
    assert!(lines[1].contains(": fail ("), "{}", o.stderr);
    assert!(
        lines[2].contains("2 recordings and their plots in"),
        "{}",
        o.stderr
    );
    // stdout: the failed run's failing measurements, not the passing run's.
    assert!(!o.stdout.contains("mixed/fast-travel"), "{}", o.stdout);
    assert!(o.stdout.contains("mixed/slow-travel"), "{}", o.stdout);
    assert!(o.stdout.contains("FAIL"), "{}", o.stdout);
    assert!(!o.stdout.contains("PASS"), "only failed rows: {}", o.stdout);
    assert!(
        o.stdout.contains("passing measurements not shown"),
        "{}",
        o.stdout
    );
    assert!(o
        .stdout
        .trim_end()
        .ends_with("1 passed, 1 failed, 0 errors"));

    // --verbose: both runs' whole tables, the summary table, every path.
    let v = bench(dir.path(), &["run", "--campaign", &file, "--verbose"], &[]);
    assert_eq!(v.code, Some(1));
    assert_eq!(v.stdout.matches("│ measurement").count(), 2, "{}", v.stdout);
    assert!(
        v.stdout.contains("PASS") && v.stdout.contains("│ run"),
        "{}",
        v.stdout
    );
    assert_eq!(v.stderr.matches("recording: ").count(), 2, "{}", v.stderr);
    assert!(
        v.stderr.contains("link: "),
        "the link's counters: {}",
        v.stderr
    );

    // -q: the counts, nothing on stderr.
    let q = bench(dir.path(), &["-q", "run", "--campaign", &file], &[]);
    assert_eq!(q.code, Some(1));
    assert_eq!(q.stdout, "1 passed, 1 failed, 0 errors\n");
    assert_eq!(q.stderr, "");
}

#[test]
fn a_single_run_still_prints_its_measurement_table() {
    let dir = tempfile::tempdir().unwrap();
    let o = bench(dir.path(), &["run", "fast-travel"], &[]);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    assert!(o.stdout.contains("│ measurement"), "{}", o.stdout);
    assert!(o.stdout.contains("travel_time[1->6]"), "{}", o.stdout);
    assert!(o
        .stdout
        .trim_end()
        .ends_with("1 passed, 0 failed, 0 errors"));
    assert_eq!(o.stderr.matches("recording: ").count(), 1, "{}", o.stderr);
}

/// Every line at most `width` characters, and the measurement names and
/// every word of a note whole on one line.
fn assert_fits(text: &str, width: usize) {
    for line in text.lines() {
        assert!(
            line.chars().count() <= width,
            "{} > {width}: {line:?}\n{text}",
            line.chars().count()
        );
    }
    for name in ["travel_time[1->6]", "arrival_speed[6->1]", "interpolated);"] {
        assert!(text.contains(name), "`{name}` broken:\n{text}");
    }
}

#[test]
fn tables_fit_100_columns_off_a_terminal_or_columns_without_breaking_words() {
    let dir = tempfile::tempdir().unwrap();
    let o = bench(dir.path(), &["run", "fast-travel"], &[]);
    assert_eq!(o.code, Some(0));
    assert_fits(&o.stdout, 100);
    let o = bench(dir.path(), &["run", "fast-travel"], &[("COLUMNS", "80")]);
    assert_fits(&o.stdout, 80);
    // At least 80 columns' worth of table: the width is used, not wasted
    // on one-letter columns.
    let widest = o.stdout.lines().map(|l| l.chars().count()).max();
    assert!(widest >= Some(70), "{widest:?}\n{}", o.stdout);
    // The sweep's tables too.
    let sweep = dir.path().join("s.toml");
    std::fs::write(
        &sweep,
        "name = \"s\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi-anti-windup\"\n\
         [sweep]\nsamples = 2\n[sweep.random]\nm_total = { uniform = [0.9, 1.1] }\n",
    )
    .unwrap();
    let out = dir.path().join("sweep-out");
    let s = bench(
        dir.path(),
        &[
            "sweep",
            sweep.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        &[],
    );
    assert_eq!(s.code, Some(0), "{}{}", s.stdout, s.stderr);
    // Every table line (the throughput line is a line of text).
    for line in s.stdout.lines().filter(|l| !l.contains("× real time")) {
        assert!(line.chars().count() <= 100, "{line:?}\n{}", s.stdout);
    }
    assert!(
        s.stdout.contains("controller") && s.stdout.contains("infeasible"),
        "{}",
        s.stdout
    );
}

#[test]
fn colour_codes_only_where_asked() {
    let dir = tempfile::tempdir().unwrap();
    let quick = quick();
    let args = vec!["run", "--campaign", quick.as_str()];
    // On a terminal: colour (the verdicts) and the bar.
    let (code, text) = on_terminal(dir.path(), &["run", "fast-travel"], &[]);
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains("\u{1b}[3"),
        "no colour on a terminal: {text:?}"
    );
    // NO_COLOR: not one escape code, on stdout or stderr (no bar either).
    for (extra, env) in [
        (&[][..], &[("NO_COLOR", "1")][..]),
        (&["--color", "never"][..], &[][..]),
    ] {
        let mut a: Vec<&str> = args.clone();
        a.extend_from_slice(extra);
        let (code, text) = on_terminal(dir.path(), &a, env);
        assert_eq!(code, Some(0), "{text}");
        assert!(!text.contains('\u{1b}'), "{extra:?} {env:?}: {text:?}");
        assert!(text.contains("[2/2] quick/"), "{text}");
    }
    // --color always: colour even into a pipe; NO_COLOR wins over auto.
    let o = bench(
        dir.path(),
        &["run", "fast-travel", "--color", "always"],
        &[],
    );
    assert!(o.stdout.contains("\u{1b}[3"), "{:?}", o.stdout);
    let o = bench(dir.path(), &["run", "fast-travel"], &[("RUST_LOG", "info")]);
    assert!(!o.stdout.contains('\u{1b}') && !o.stderr.contains('\u{1b}'));
}

/// The measure: the full campaign (144 runs, 26 of them failing)
/// in at most 300 lines, stdout and stderr together.
#[test]
fn the_full_campaign_prints_at_most_300_lines() {
    let dir = tempfile::tempdir().unwrap();
    let file = repo_root().join("campaigns/full.toml");
    let o = bench(
        dir.path(),
        &["run", "--campaign", file.to_str().unwrap()],
        &[],
    );
    assert!(matches!(o.code, Some(0 | 1)), "{}", o.stderr);
    let runs = o.stderr.lines().filter(|l| l.starts_with('[')).count();
    assert_eq!(runs, 144, "a line per run: {}", o.stderr);
    let lines = o.stdout.lines().count() + o.stderr.lines().count();
    assert!(lines <= 300, "{lines} lines:\n{}\n{}", o.stdout, o.stderr);
    assert!(o.stdout.contains(" passed, "), "{}", o.stdout);
}
