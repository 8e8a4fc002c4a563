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

/// R6: at `--speed max` (a whole run in less than a second of wall time)
/// the disk fills (a 150 KiB file size limit): `recover` keeps all but the
/// last second of device time, not 0 messages.
#[test]
fn a_run_at_max_speed_cut_by_a_full_disk_keeps_all_but_the_last_second() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let mut c = Command::new(bin());
    c.args(["run", "fast-travel", "--speed", "max", "--json", "--out"])
        .arg(&out)
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/s.sock");
    let o = sledge_e2e::full_disk_at(&mut c, 150 * 1024)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stdout}\n{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let device_s = sledge_e2e::runs(&report)[0]["device_time_s"]
        .as_f64()
        .unwrap_or(0.0);
    let file = sledge_e2e::recordings(&out).remove(0);
    let fixed = dir.path().join("fixed.mcap");
    let r = sledge(&[
        "recover",
        file.to_str().unwrap(),
        "--out",
        fixed.to_str().unwrap(),
    ]);
    assert_eq!(r.code, 0, "{}", r.stderr);
    let rec = sledge_record::Recording::open(&fixed).unwrap();
    assert!(!rec.rx.is_empty(), "recover kept nothing: {}", r.stdout);
    // Lost: the bytes after the last whole record (the open chunk). At
    // the rate the kept chunks were written, that is at most about a
    // second of device time (a whole run before the fix).
    let (span_s, kept_bytes, lost_bytes) = cut_file_chunks(&file);
    assert!(span_s > 0.5, "kept {span_s:.2} s of a {device_s:.2} s run");
    let per_s = kept_bytes as f64 / span_s;
    assert!(
        (lost_bytes as f64) < 1.5 * per_s,
        "lost {lost_bytes} bytes after {span_s:.2} s kept ({per_s:.0} bytes per device second)"
    );
}

/// In a cut file: device seconds covered by the whole chunks with
/// messages (their headers' start and end times), their bytes, and the
/// bytes after the last whole record.
fn cut_file_chunks(file: &Path) -> (f64, u64, u64) {
    let buf = std::fs::read(file).unwrap();
    let (mut at, mut first, mut last, mut bytes) = (8usize, None, 0u64, 0u64);
    while at + 9 <= buf.len() {
        let len = u64::from_le_bytes(buf[at + 1..at + 9].try_into().unwrap());
        let end = (at as u64).saturating_add(9).saturating_add(len);
        if end > buf.len() as u64 {
            break;
        }
        if buf[at] == mcap::records::op::CHUNK {
            let u = |i: usize| u64::from_le_bytes(buf[at + i..at + i + 8].try_into().unwrap());
            if u(9) > 0 {
                first.get_or_insert(u(9));
                last = last.max(u(17));
                bytes += 9 + len;
            }
        }
        at = end as usize;
    }
    (
        last.saturating_sub(first.unwrap_or(last)) as f64 * 1e-9,
        bytes,
        (buf.len() - at) as u64,
    )
}

/// R14: 50 MB of zeros after the magic, and a sparse 20 GB file, are
/// scanned at once and refused with the damage named (44 s and a hang
/// before). The bound is a hang guard, not a speed target (the README
/// has the measured speed).
#[test]
fn zeroed_and_sparse_recordings_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let zeros = dir.path().join("z.mcap");
    let mut buf = b"\x89MCAP0\r\n".to_vec();
    buf.resize(buf.len() + 50_000_000, 0);
    std::fs::write(&zeros, &buf).unwrap();
    drop(buf);
    let sparse = dir.path().join("s.mcap");
    std::fs::write(&sparse, b"\x89MCAP0\r\n").unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&sparse)
        .unwrap()
        .set_len(20 << 30)
        .unwrap();
    for f in [&zeros, &sparse] {
        for cmd in ["replay", "recover"] {
            let started = std::time::Instant::now();
            let mut child = Command::new(bin())
                .args([cmd, f.to_str().unwrap()])
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            let code = loop {
                if let Some(s) = child.try_wait().unwrap() {
                    break s.code();
                }
                if started.elapsed() > std::time::Duration::from_secs(30) {
                    child.kill().ok();
                    panic!("{cmd} {}: still scanning after 30 s", f.display());
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            };
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            assert_eq!(code, Some(2), "{cmd} {}: {err}", f.display());
            assert!(
                err.contains("no run record") || err.contains("nothing to recover"),
                "{err}"
            );
        }
    }
    assert!(!dir.path().join("z.recovered.mcap.part").exists());
    assert!(!dir.path().join("s.recovered.mcap.part").exists());
}

/// R14: Ctrl-C (or SIGTERM) during `recover` exits 130 and leaves no
/// `.mcap.part`. The source: a reference recording's chunks repeated, cut
/// (no summary), so the recover runs long enough to be interrupted.
#[test]
fn an_interrupted_recover_leaves_no_part_file() {
    let dir = tempfile::tempdir().unwrap();
    let one = std::fs::read(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../recordings/fast-travel-zn-pid.mcap"),
    )
    .unwrap();
    // magic, header record, then the data section's records up to DATA_END.
    let rec_end =
        |at: usize| at + 9 + u64::from_le_bytes(one[at + 1..at + 9].try_into().unwrap()) as usize;
    let header_end = rec_end(8);
    let mut data_end = header_end;
    while one[data_end] != mcap::records::op::DATA_END {
        data_end = rec_end(data_end);
    }
    let mut big = one[..header_end].to_vec();
    for _ in 0..300 {
        big.extend_from_slice(&one[header_end..data_end]);
    }
    let src = dir.path().join("big.mcap");
    std::fs::write(&src, &big).unwrap();
    for sig in [
        nix::sys::signal::Signal::SIGINT,
        nix::sys::signal::Signal::SIGTERM,
    ] {
        let out = dir.path().join("out.mcap");
        let part = dir.path().join("out.mcap.part");
        let child = Command::new(bin())
            .args([
                "recover",
                src.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let started = std::time::Instant::now();
        while !part.exists() {
            assert!(
                started.elapsed() < std::time::Duration::from_secs(20),
                "no .part appeared"
            );
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(child.id() as i32), sig).unwrap();
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(130), "{sig}: {err}");
        assert!(!part.exists(), "{sig}: the .part is left behind");
        assert!(!out.exists(), "{sig}");
        assert!(err.contains("interrupted"), "{err}");
    }
}

/// R20: another local user made `$TMPDIR/sledge-bench-<uid>` first (or it
/// is open to others). The daemon says so and listens in
/// `~/.cache/sledge-bench/` instead, its clients find it there, and a plain
/// `run` (with or without a port) never fails because of it. Needs root
/// (to give the directory to another uid); skipped otherwise.
#[test]
fn a_socket_directory_taken_by_another_user_is_said_and_avoided() {
    let me = nix::unistd::geteuid().as_raw();
    if me != 0 {
        eprintln!("skipped: needs root to chown a directory to another uid");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let tmp = dir.path().join("tmp");
    let home = dir.path().join("home");
    std::fs::create_dir_all(&home).unwrap();
    let taken = tmp.join(format!("sledge-bench-{me}"));
    std::fs::create_dir_all(&taken).unwrap();
    std::os::unix::fs::chown(&taken, Some(65534), Some(65534)).unwrap();
    let env = |c: &mut Command| {
        c.env("TMPDIR", &tmp)
            .env("HOME", &home)
            .env_remove("XDG_RUNTIME_DIR")
            .env_remove("SLEDGE_BENCH_SOCKET");
    };
    // A plain run (the built-in device): never touches the socket.
    let out = dir.path().join("rec");
    let mut c = Command::new(bin());
    c.args(["run", "fast-travel", "--json", "--out"]).arg(&out);
    env(&mut c);
    let o = c.output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // The daemon: told, then listening in the fallback.
    let dev = sledge_e2e::VirtualDevice::start("max", &[]);
    let mut d = Command::new(bin());
    d.args(["daemon", "--port", &dev.port(), "--out"])
        .arg(dir.path().join("drec"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    env(&mut d);
    let daemon = d.spawn().unwrap();
    let sock = home.join(".cache/sledge-bench/sledge-bench.sock");
    sledge_e2e::wait_for(&sock, "the daemon's socket in the fallback");
    let mode = std::os::unix::fs::PermissionsExt::mode(
        &std::fs::metadata(sock.parent().unwrap())
            .unwrap()
            .permissions(),
    );
    assert_eq!(mode & 0o777, 0o700, "the fallback is private");
    // A client finds it there (and says why).
    let mut s = Command::new(bin());
    s.arg("status");
    env(&mut s);
    let o = s.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("owned by uid 65534") && err.contains(".cache/sledge-bench"),
        "{err}"
    );
    // A run on the daemon's port goes to the daemon (R3), through the fallback.
    let mut r = Command::new(bin());
    r.args([
        "run",
        "fast-travel",
        "--json",
        "--port",
        &dev.port(),
        "--out",
    ])
    .arg(&out);
    env(&mut r);
    let o = r.output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(daemon.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let o = daemon.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("owned by uid 65534"), "{err}");
    assert!(
        std::fs::read_dir(&taken).unwrap().next().is_none(),
        "nothing written into the other user's directory"
    );
    // Open to others (mode 0777, ours): the same, with the mode said.
    std::os::unix::fs::chown(&taken, Some(me), Some(me)).unwrap();
    std::fs::set_permissions(&taken, std::os::unix::fs::PermissionsExt::from_mode(0o777)).unwrap();
    let mut s = Command::new(bin());
    s.arg("status");
    env(&mut s);
    let o = s.output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("mode 777") && err.contains(".cache/sledge-bench"),
        "{err}"
    );
}

/// R17: 64 clients each sending a 64 MiB request line at once: the
/// daemon's request buffers share one budget (256 MiB), the clients past
/// it are told "busy", and the daemon's peak memory stays near the budget
/// (3.35 GB before).
#[test]
fn many_large_requests_stay_within_the_daemon_budget() {
    use std::io::{BufRead, Write};
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("d.sock");
    let mut daemon = sledge_e2e::daemon(
        "/dev/nonexistent-board",
        &socket,
        &dir.path().join("rec"),
        &[],
        Stdio::null(),
    );
    let chunk: std::sync::Arc<Vec<u8>> = std::sync::Arc::new(vec![b' '; 1 << 20]);
    let clients: Vec<_> = (0..64)
        .map(|_| {
            let (socket, chunk) = (socket.clone(), chunk.clone());
            std::thread::spawn(move || {
                let mut s = std::os::unix::net::UnixStream::connect(&socket).unwrap();
                let reader = s.try_clone().unwrap();
                for _ in 0..63 {
                    if s.write_all(&chunk).is_err() {
                        break;
                    }
                }
                let mut line = String::new();
                std::io::BufReader::new(reader).read_line(&mut line).ok();
                line
            })
        })
        .collect();
    // The refused ones are answered at once; the ones within the budget
    // wait for their line's end (never: no newline) until the request
    // timeout (10 s) drops them.
    let answers: Vec<String> = clients.into_iter().filter_map(|c| c.join().ok()).collect();
    let busy = answers.iter().filter(|a| a.contains("busy")).count();
    let status = std::fs::read_to_string(format!("/proc/{}/status", daemon.id())).unwrap();
    let peak_kb: u64 = status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap();
    daemon.kill().ok();
    daemon.wait().ok();
    eprintln!(
        "daemon peak {} MB, {busy} of 64 clients told busy",
        peak_kb / 1024
    );
    assert!(busy >= 32, "{busy} busy: {answers:?}");
    assert!(
        peak_kb < 700 * 1024,
        "daemon peak {} MB with a 256 MiB budget",
        peak_kb / 1024
    );
}

/// R7: a small campaign within the run limit (100 variants × 11 plant keys
/// × 10,000 repetitions = 1,000,000 runs) whose plans would take about a
/// gigabyte: under `ulimit -v 2000000`, `check`, `run` and `sweep` refuse
/// it with exit 2 and the figures, before making the plans (no abort, 134).
#[test]
fn a_campaign_over_the_memory_budget_is_refused_before_expanding() {
    use std::os::unix::process::CommandExt;
    let dir = tempfile::tempdir().unwrap();
    let keys = [
        "r_a",
        "l_a",
        "k_t",
        "k_e",
        "r_m",
        "m_sledge",
        "f_static",
        "f_coulomb",
        "supply",
        "diode_drop",
        "g",
    ];
    let mut text = String::from(
        "name = \"big\"\nrepetitions = 10000\nsequences = [\"fast-travel\"]\n\
         [[controller]]\npreset = \"pi\"\n",
    );
    for v in 0..100 {
        text += &format!("[[variant]]\nname = \"v{v}\"\n");
        for k in keys {
            text += &format!("{k} = {}\n", 1.0 + 0.001 * f64::from(v));
        }
    }
    let f = campaign(dir.path(), "big.toml", &text);
    for args in [
        &["check", f.to_str().unwrap()][..],
        &["run", "--campaign", f.to_str().unwrap(), "--json"],
        &["sweep", f.to_str().unwrap()],
    ] {
        let mut c = Command::new(bin());
        c.args(args)
            .current_dir(dir.path())
            .env("SLEDGE_BENCH_SOCKET", "/nonexistent/s.sock")
            .env_remove("SLEDGE_MEMORY_BUDGET_MB");
        // SAFETY: only setrlimit between fork and exec.
        unsafe {
            c.pre_exec(|| {
                nix::sys::resource::setrlimit(
                    nix::sys::resource::Resource::RLIMIT_AS,
                    2_000_000 * 1024,
                    2_000_000 * 1024,
                )
                .map_err(std::io::Error::from)
            });
        }
        let o = c.output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains("1000000 runs") && err.contains("budget of 512 MiB"),
            "{args:?}: {err}"
        );
    }
    // A larger budget, asked for: `check` passes, without making the plans.
    let o = Command::new(bin())
        .args(["check", f.to_str().unwrap()])
        .env("SLEDGE_MEMORY_BUDGET_MB", "4096")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stdout).contains("1000000 runs"));
}
