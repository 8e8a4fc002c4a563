//! Reliability round three, through the real binary: names that would
//! become paths or terminal output, files in the way, a source recovered
//! onto itself, a closed stdout or stderr, a parameter "file" that is the
//! environment.

use std::path::Path;
use std::process::{Command, Stdio};

use sledge_e2e::{bin, sledge};

fn campaign(dir: &Path, name: &str, body: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p
}

/// R13: a control character in a campaign name is refused by `check`
/// with its line, and nothing of it reaches the console.
#[test]
fn control_characters_in_names_are_refused_by_check() {
    let dir = tempfile::tempdir().unwrap();
    let f = campaign(
        dir.path(),
        "c.toml",
        "name = \"a\\u001b[2Jb\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi\"\n",
    );
    let o = sledge(&["check", f.to_str().unwrap()]);
    let err = &o.stderr;
    assert_eq!(o.code, 2, "{err}");
    assert!(err.contains("U+001B") && err.contains("c.toml:1"), "{err}");
    assert!(
        !err.contains('\u{1b}'),
        "no escape reaches the terminal: {err:?}"
    );
}

/// R2: a sweep's default folder comes from the campaign name, made one
/// safe path component; `/tmp/...` or `../..` never leave `sledge-sweeps/`.
/// A symlink planted in `--out` as the lock is not followed.
#[test]
fn a_sweep_never_writes_outside_its_folder() {
    let dir = tempfile::tempdir().unwrap();
    let victim = dir.path().join("victim");
    std::fs::create_dir(&victim).unwrap();
    let bait = victim.join("runs.csv");
    std::fs::write(&bait, "precious").unwrap();
    let work = dir.path().join("work");
    std::fs::create_dir(&work).unwrap();
    for name in [victim.display().to_string(), "../../victim".to_string()] {
        let f = campaign(
            &work,
            "s.toml",
            &format!(
                "name = \"{name}\"\nsequences = [\"fast-travel\"]\n[[controller]]\npreset = \"pi\"\n\
                 [sweep]\nseed = 1\nworst = 0\n[sweep.grid]\nm_total = [0.9, 1.1]\n"
            ),
        );
        let o = Command::new(bin())
            .current_dir(&work)
            .args(["sweep", f.to_str().unwrap()])
            .env("SLEDGE_BENCH_SOCKET", "/nonexistent/s.sock")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.code().is_some_and(|c| c <= 1), "{err}");
        assert_eq!(
            std::fs::read_to_string(&bait).unwrap(),
            "precious",
            "{name}: {err}"
        );
        let made: Vec<_> = std::fs::read_dir(work.join("sledge-sweeps"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(
            made.iter().all(|m| !m.contains('/') && !m.starts_with('.')),
            "{made:?}"
        );
    }
    // A planted lock symlink: followed, it would truncate the bait.
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    std::os::unix::fs::symlink(&bait, out.join(".sweep.lock")).unwrap();
    let f = work.join("s.toml");
    let o = Command::new(bin())
        .args(["sweep", f.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/s.sock")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "a planted lock is an error");
    assert_eq!(std::fs::read_to_string(&bait).unwrap(), "precious");
}

/// R9: `virtual --link` replaces a symlink, never a user's file.
#[test]
fn virtual_link_never_deletes_a_file() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("f");
    std::fs::write(&f, "x").unwrap();
    let o = Command::new(bin())
        .args(["virtual", "--link", f.to_str().unwrap()])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("not a symlink"), "{err}");
    assert_eq!(std::fs::read_to_string(&f).unwrap(), "x");
}

/// R15: `recover` never writes over its source, nor over an existing file
/// unless `--force`.
#[test]
fn recover_refuses_its_source_and_existing_files() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("r.mcap");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../recordings/fast-travel-zn-pid.mcap"),
        &src,
    )
    .unwrap();
    let before = std::fs::read(&src).unwrap();
    let same = dir.path().join(".").join("r.mcap");
    let o = sledge(&[
        "recover",
        src.to_str().unwrap(),
        "--out",
        same.to_str().unwrap(),
    ]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("is the recording itself"), "{}", o.stderr);
    assert_eq!(
        std::fs::read(&src).unwrap(),
        before,
        "the source is only read"
    );
    let other = dir.path().join("o.mcap");
    std::fs::write(&other, "mine").unwrap();
    let o = sledge(&[
        "recover",
        src.to_str().unwrap(),
        "--out",
        other.to_str().unwrap(),
    ]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(o.stderr.contains("--force"), "{}", o.stderr);
    assert_eq!(std::fs::read_to_string(&other).unwrap(), "mine");
    let o = sledge(&[
        "recover",
        src.to_str().unwrap(),
        "--out",
        other.to_str().unwrap(),
        "--force",
    ]);
    assert_eq!(o.code, 0, "{}", o.stderr);
    assert_ne!(std::fs::read(&other).unwrap(), b"mine");
}

/// R8: a parameter path that is not a parameter file never has its
/// contents echoed (here: the environment, with a secret in it).
#[test]
fn a_parameter_file_error_never_echoes_its_contents() {
    let o = Command::new(bin())
        .args(["design", "--params", "/proc/self/environ"])
        .env("CI_SECRET_TOKEN", "hunter2-do-not-print")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("hunter2"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("p.toml");
    std::fs::write(&f, "SECRET_KEY=abc123 not toml\n").unwrap();
    let o = sledge(&["design", "--params", f.to_str().unwrap()]);
    assert_eq!(o.code, 2, "{}", o.stderr);
    assert!(
        !o.stderr.contains("abc123") && o.stderr.contains("line 1"),
        "{}",
        o.stderr
    );
}

/// R10, R11: a closed stdout or stderr never panics a command.
#[test]
fn a_closed_stdout_or_stderr_never_panics() {
    for args in [
        &["params"][..],
        &["ports"],
        &["check", "../campaigns/quick.toml"],
    ] {
        let o = Command::new("bash")
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .arg("-c")
            .arg(format!(
                "\"$0\" {} | true; echo \"${{PIPESTATUS[0]}}\"",
                args.join(" ")
            ))
            .arg(bin())
            .output()
            .unwrap();
        let code = String::from_utf8_lossy(&o.stdout).trim().to_string();
        assert!(
            code == "0" || code == "141",
            "{args:?}: exit {code} (101 is a panic)"
        );
        assert!(
            !String::from_utf8_lossy(&o.stderr).contains("panicked"),
            "{args:?}"
        );
    }
    // stderr closed (not /dev/null: closed) while a run prints its
    // progress: the runs go on and the report is written.
    let dir = tempfile::tempdir().unwrap();
    let junit = dir.path().join("j.xml");
    let o = Command::new("bash")
        .arg("-c")
        .arg("exec \"$0\" run fast-travel --repeat 2 --junit \"$1\" --out \"$2\" 2>&- >/dev/null")
        .arg(bin())
        .arg(&junit)
        .arg(dir.path())
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/s.sock")
        .status()
        .unwrap();
    assert_eq!(o.code(), Some(0), "a closed stderr is not a panic (101)");
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(xml.contains("tests=\"2\""), "{xml}");
}
