//! The daemon against a hostile neighbour and an impatient user, through
//! the real binary: where its socket lives, who it talks to, what it
//! refuses to delete, Ctrl-C through it, `status` while a board is busy.

use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use sledge_e2e::{bin, daemon, recordings, runs, wait_for, VirtualDevice};
use sledge_record::Recording;

fn stop(mut d: Child, socket: &Path) {
    Command::new(bin())
        .arg("stop")
        .env("SLEDGE_BENCH_SOCKET", socket)
        .output()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    while d.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            d.kill().ok();
            panic!("daemon did not stop");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The default socket without XDG_RUNTIME_DIR is in a private 0700
/// directory the daemon creates, never in the world-writable TMPDIR.
#[test]
fn without_xdg_runtime_dir_the_socket_is_in_a_private_directory() {
    let tmp = tempfile::tempdir().unwrap();
    // A world-writable TMPDIR, like /tmp.
    std::fs::set_permissions(tmp.path(), std::fs::Permissions::from_mode(0o1777)).unwrap();
    let out = tmp.path().join("rec");
    let uid = nix::unistd::geteuid().as_raw();
    let private = tmp.path().join(format!("sledge-bench-{uid}"));
    let socket = private.join("sledge-bench.sock");
    let mut d = Command::new(bin())
        .args(["daemon", "--port", "/dev/nonexistent-board", "--out"])
        .arg(&out)
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("SLEDGE_BENCH_SOCKET")
        .env("TMPDIR", tmp.path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for(&socket, "default socket");
    let m = std::fs::symlink_metadata(&private).unwrap();
    assert!(m.is_dir());
    assert_eq!(m.mode() & 0o777, 0o700, "private directory mode");
    assert_eq!(m.uid(), uid);
    let s = std::fs::metadata(&socket).unwrap();
    assert_eq!(s.mode() & 0o077, 0, "socket mode {:o}", s.mode());
    // The client finds it by the same rule.
    let status = Command::new(bin())
        .arg("status")
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("SLEDGE_BENCH_SOCKET")
        .env("TMPDIR", tmp.path())
        .output()
        .unwrap();
    assert_eq!(status.status.code(), Some(0), "{status:?}");
    let answer: serde_json::Value = serde_json::from_slice(&status.stdout).unwrap();
    assert_eq!(answer["answer"], "status");
    assert_eq!(answer["boards"][0]["connected"], false);
    d.kill().ok();
    d.wait().ok();

    // Asked for a socket directly in the world-writable directory: refused.
    let open = tmp.path().join("open.sock");
    let r = Command::new(bin())
        .args(["daemon", "--port", "/dev/nonexistent-board", "--socket"])
        .arg(&open)
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("lets other users replace"), "{err}");
    assert!(!open.exists());

    // A private directory someone made world-writable (or a symlink in
    // its place) is never used: said, and the daemon and the client meet
    // in `~/.cache/sledge-bench/` instead (R20).
    std::fs::remove_dir_all(&private).unwrap();
    std::os::unix::fs::symlink(tmp.path(), &private).unwrap();
    let home = tmp.path().join("home");
    let fallback = home.join(".cache/sledge-bench/sledge-bench.sock");
    let mut d = Command::new(bin())
        .args(["daemon", "--port", "/dev/nonexistent-board", "--out"])
        .arg(&out)
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("SLEDGE_BENCH_SOCKET")
        .env("TMPDIR", tmp.path())
        .env("HOME", &home)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for(&fallback, "fallback socket");
    let r = Command::new(bin())
        .arg("status")
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("SLEDGE_BENCH_SOCKET")
        .env("TMPDIR", tmp.path())
        .env("HOME", &home)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(0), "{err}");
    assert!(err.contains("not a directory"), "{err}");
    d.kill().ok();
    d.wait().ok();
    assert!(
        !tmp.path().join("sledge-bench.sock").exists(),
        "never through the symlink"
    );
}

/// `daemon --socket PATH` deletes only a stale socket of its own user.
#[test]
fn the_daemon_never_deletes_a_file_in_the_way() {
    let dir = tempfile::tempdir().unwrap();
    let precious = dir.path().join("thesis.tex");
    std::fs::write(&precious, "years of work").unwrap();
    let r = Command::new(bin())
        .args(["daemon", "--port", "/dev/nonexistent-board", "--socket"])
        .arg(&precious)
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("not a socket"), "{err}");
    assert_eq!(std::fs::read_to_string(&precious).unwrap(), "years of work");
}

/// Copies the binary where another user can run it.
fn shared_binary(dir: &Path) -> PathBuf {
    let b = dir.join("sledge-bench");
    std::fs::copy(bin(), &b).unwrap();
    std::fs::set_permissions(&b, std::fs::Permissions::from_mode(0o755)).unwrap();
    b
}

/// Another local user binds the socket path first: the client refuses it
/// (no forged PASS, no plans sent), whether the socket file or only the
/// serving process belongs to that user. Needs root to be another user.
#[test]
fn a_daemon_of_another_user_is_refused() {
    if !nix::unistd::geteuid().is_root() {
        eprintln!("SKIPPED: impersonating another user needs root (the unit tests in daemon/socket.rs cover the checks)");
        return;
    }
    let base = tempfile::tempdir().unwrap();
    std::fs::set_permissions(base.path(), std::fs::Permissions::from_mode(0o755)).unwrap();
    let evil = base.path().join("evil");
    std::fs::create_dir(&evil).unwrap();
    std::fs::set_permissions(&evil, std::fs::Permissions::from_mode(0o700)).unwrap();
    nix::unistd::chown(&evil, Some(65534.into()), Some(65534.into())).unwrap();
    let socket = evil.join("sledge-bench.sock");
    let b = shared_binary(base.path());
    let mut impostor = Command::new("setpriv")
        .args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(&b)
        .args(["daemon", "--port", "/dev/nonexistent-board", "--socket"])
        .arg(&socket)
        .arg("--out")
        .arg(evil.join("rec"))
        .env_remove("XDG_RUNTIME_DIR")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for(&socket, "impostor socket");
    let run = || {
        Command::new(bin())
            .args([
                "run",
                "fast-travel",
                "--port",
                "/dev/ttyUSB-nonexistent",
                "--json",
            ])
            .env("SLEDGE_BENCH_SOCKET", &socket)
            .output()
            .unwrap()
    };
    let r = run();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("owned by uid 65534"), "{err}");
    assert!(!String::from_utf8_lossy(&r.stdout).contains("pass"));

    // The file made ours, the process still not: SO_PEERCRED catches it.
    nix::unistd::chown(&socket, Some(0.into()), Some(0.into())).unwrap();
    let r = run();
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert!(err.contains("served by uid 65534"), "{err}");
    impostor.kill().ok();
    impostor.wait().ok();
}

/// Ctrl-C on a run that goes through the daemon: the daemon stops the
/// motor, finishes the recording and the client reports an error; `status`
/// answers at once meanwhile and says the board is busy.
#[test]
fn ctrl_c_through_the_daemon_stops_the_run_and_status_stays_responsive() {
    let dev = VirtualDevice::start("1", &[]);
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("d.sock");
    let out = dir.path().join("rec");
    let d = daemon(&dev.port(), &socket, &out, &[], Stdio::piped());
    let client = Command::new(bin())
        .args([
            "run",
            "slow-travel",
            "--daemon",
            "--repeat",
            "3",
            "--json",
            "--out",
        ])
        .arg(&out)
        .env("SLEDGE_BENCH_SOCKET", &socket)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Into the first move (homing takes about 3.6 s at 1x).
    std::thread::sleep(Duration::from_millis(4_500));
    let asked = Instant::now();
    let status = Command::new(bin())
        .arg("status")
        .env("SLEDGE_BENCH_SOCKET", &socket)
        .output()
        .unwrap();
    let took = asked.elapsed();
    let s: serde_json::Value = serde_json::from_slice(&status.stdout).unwrap();
    assert_eq!(s["boards"][0]["busy"], true, "{s}");
    assert_eq!(s["boards"][0]["connected"], true, "{s}");
    assert!(took < Duration::from_secs(2), "status took {took:?}");

    let interrupted = Instant::now();
    let st = Command::new("kill")
        .args(["-INT", &client.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let done = client.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&done.stdout);
    let stderr = String::from_utf8_lossy(&done.stderr);
    assert!(interrupted.elapsed() < Duration::from_secs(10), "{stderr}");
    // Its own Ctrl-C: 130, after the stop and the report (which says so).
    assert_eq!(done.status.code(), Some(130), "{stdout}\n{stderr}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(report["exit_code"], 130, "{stdout}");
    assert_eq!(report["verdict"], "error", "{stdout}");
    let r = runs(&report);
    assert_eq!(r.len(), 1, "the later repetitions are not run: {stdout}");
    assert_eq!(r[0]["verdict"], "error");
    let files: Vec<_> = recordings(&out)
        .into_iter()
        .filter(|f| !f.to_string_lossy().contains("continuous"))
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let rec = Recording::open(&files[0]).unwrap();
    assert!(rec.metadata["result"]["bench_error"].contains("cancelled"));
    let stopped = rec.tx.iter().any(|m| {
        sledge_protocol::decode::<sledge_protocol::HostMessage>(&m.data).is_ok_and(|f| {
            matches!(
                f.message,
                sledge_protocol::HostMessage::Command(sledge_protocol::Command::EmergencyStop)
            )
        })
    });
    assert!(stopped, "EmergencyStop sent when the client went away");
    stop(d, &socket);
}

/// CPU seconds `pid` has used (user + system), from /proc.
fn cpu_s(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // Fields after the command name (which may hold spaces) in parentheses.
    let rest = &stat[stat.rfind(')').unwrap() + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks: f64 = f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap();
    let hz = nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK)
        .unwrap()
        .unwrap() as f64;
    ticks / hz
}

/// At its file-descriptor limit the daemon backs off instead of spinning
/// on `accept` (it did: 100 % CPU), and serves again once clients leave.
#[test]
fn at_the_fd_limit_the_daemon_backs_off_and_recovers() {
    use std::os::unix::net::UnixStream;
    use std::os::unix::process::CommandExt;
    let dev = VirtualDevice::start("1", &[]);
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("d.sock");
    let mut cmd = Command::new(bin());
    cmd.args(["daemon", "--port", &dev.port(), "--socket"])
        .arg(&socket)
        .arg("--out")
        .arg(dir.path().join("rec"))
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    // Room for the runtime, the port and a recording, not for 64 clients.
    // SAFETY: between fork and exec only async-signal-safe calls.
    unsafe {
        cmd.pre_exec(|| {
            nix::sys::resource::setrlimit(nix::sys::resource::Resource::RLIMIT_NOFILE, 48, 48)
                .map_err(std::io::Error::from)
        });
    }
    let d = cmd.spawn().unwrap();
    wait_for(&socket, "daemon socket");
    std::thread::sleep(Duration::from_millis(500));

    // Connect more clients than it has descriptors for, and stay silent.
    let held: Vec<UnixStream> = (0..80)
        .filter_map(|_| UnixStream::connect(&socket).ok())
        .collect();
    assert!(held.len() >= 60, "only {} connections", held.len());
    std::thread::sleep(Duration::from_millis(500));
    let before = cpu_s(d.id());
    std::thread::sleep(Duration::from_secs(3));
    let used = cpu_s(d.id()) - before;
    assert!(
        used < 0.75,
        "the daemon used {used:.2} CPU s in 3 s at its fd limit (spinning on accept)"
    );

    drop(held);
    // Served again: `status` answers (the silent clients time out or close).
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let st = Command::new(bin())
            .arg("status")
            .env("SLEDGE_BENCH_SOCKET", &socket)
            .output()
            .unwrap();
        if st.status.success() {
            let text = String::from_utf8_lossy(&st.stdout);
            assert!(text.contains("boards"), "{text}");
            break;
        }
        assert!(
            Instant::now() < deadline,
            "daemon never served again: {}",
            String::from_utf8_lossy(&st.stderr)
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    stop(d, &socket);
}

/// R3: with a daemon attached to a board, a plain `run` (no port) still
/// uses the built-in virtual device and writes into its own `--out`; the
/// daemon drives its board only when asked (`--daemon`), and then the
/// client gets its recordings in the folder it named, by absolute path.
#[test]
fn a_plain_run_never_goes_to_a_daemon_and_daemon_runs_honour_out() {
    let dev = VirtualDevice::start("3", &[]);
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("d.sock");
    let daemon_out = dir.path().join("daemon-rec");
    let d = daemon(&dev.port(), &socket, &daemon_out, &[], Stdio::null());
    let run = |extra: &[&str], out: &Path| {
        Command::new(bin())
            .args(["run", "fast-travel", "--json", "--out"])
            .arg(out)
            .args(extra)
            .env("SLEDGE_BENCH_SOCKET", &socket)
            .output()
            .unwrap()
    };
    let mine = dir.path().join("mine");
    let r = run(&[], &mine);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert_eq!(r.status.code(), Some(0), "{stdout}");
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let rec = runs(&report)[0]["recording"].as_str().unwrap().to_string();
    assert!(Path::new(&rec).is_absolute(), "{rec}");
    assert!(Path::new(&rec).starts_with(&mine), "{rec}");
    let on_board = |dir: &Path| {
        recordings(dir)
            .into_iter()
            .filter(|f| !f.to_string_lossy().contains("continuous"))
            .count()
    };
    assert_eq!(
        on_board(&daemon_out),
        0,
        "the daemon's board was not driven"
    );

    let asked = dir.path().join("asked");
    let r = run(&["--daemon"], &asked);
    let stdout = String::from_utf8_lossy(&r.stdout);
    assert_eq!(r.status.code(), Some(0), "{stdout}");
    assert_eq!(
        on_board(&daemon_out),
        1,
        "--daemon drives the daemon's board"
    );
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let rec = runs(&report)[0]["recording"].as_str().unwrap().to_string();
    assert!(
        Path::new(&rec).starts_with(&asked),
        "copied into --out: {rec}"
    );
    assert!(Recording::open(Path::new(&rec)).unwrap().complete);
    stop(d, &socket);
}

/// R1: clients queued at a daemon that is stopped (SIGTERM) before their
/// jobs start are told so: never `pass`, never exit 0, never 0 runs judged
/// as a success.
#[test]
fn queued_jobs_cancelled_by_a_stopping_daemon_are_errors_not_passes() {
    let dev = VirtualDevice::start("4", &[]);
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("d.sock");
    let out = dir.path().join("rec");
    let d = daemon(&dev.port(), &socket, &out, &[], Stdio::null());
    let clients: Vec<Child> = (0..3)
        .map(|_| {
            Command::new(bin())
                .args([
                    "run",
                    "slow-travel",
                    "--repeat",
                    "2",
                    "--daemon",
                    "--json",
                    "--out",
                ])
                .arg(&out)
                .env("SLEDGE_BENCH_SOCKET", &socket)
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    std::thread::sleep(Duration::from_millis(1_500));
    let pid = d.id().to_string();
    assert!(Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap()
        .success());
    let mut errors = 0;
    for c in clients {
        let done = c.wait_with_output().unwrap();
        let stdout = String::from_utf8_lossy(&done.stdout);
        let stderr = String::from_utf8_lossy(&done.stderr);
        let report: Option<serde_json::Value> = serde_json::from_str(&stdout).ok();
        let passed = report.as_ref().is_some_and(|r| r["verdict"] == "pass");
        if passed {
            // Only a job that ran whole may pass.
            let r = report.as_ref().unwrap();
            assert_eq!(runs(r).len(), 2, "a pass with runs missing: {stdout}");
            assert_eq!(done.status.code(), Some(0), "{stdout}");
        } else {
            errors += 1;
            assert_ne!(done.status.code(), Some(0), "{stdout}\n{stderr}");
        }
        if let Some(r) = &report {
            assert_eq!(
                r["exit_code"].as_i64(),
                done.status.code().map(i64::from),
                "the report and the process agree: {stdout}"
            );
        }
    }
    // The daemon stopped 1.5 s into the first slow job: the queued ones at
    // least were not run.
    assert!(errors >= 2, "{errors} clients told of their cancelled jobs");
    let mut d = d;
    d.wait().unwrap();
}
