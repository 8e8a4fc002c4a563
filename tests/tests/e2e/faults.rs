//! The fault campaign: a real sequence against the virtual device over a
//! PTY while one fault is injected, for each fault class the bench must
//! survive. For each: the verdict (`error` where the bench could not judge,
//! never a false `pass`), the motor stopped, the counters, the recording
//! (readable by `replay`; at most about a second lost after `recover`).
//! Prints the fault → outcome table that docs/reliability.md
//! shows (`cargo test -p sledge-e2e -- faults:: --nocapture`).

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use sledge_e2e::{bench_on_port, bin, recordings, runs, VirtualDevice};
use sledge_record::Recording;

struct Row {
    fault: &'static str,
    verdict: String,
    exit: Option<i32>,
    motor: String,
    counters: String,
    recording: String,
}

fn signal(pid: u32, sig: nix::sys::signal::Signal) {
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid as i32), sig).unwrap();
}

fn bench_run(port: &str, out: &Path, sequence: &str) -> Command {
    bench_on_port(
        &["run", sequence, "--controller", "sf", "--json"],
        port,
        out,
    )
}

fn decode_tx(rec: &Recording) -> Vec<String> {
    rec.tx
        .iter()
        .filter_map(|m| sledge_protocol::decode::<sledge_protocol::HostMessage>(&m.data).ok())
        .map(|f| format!("{:?}", f.message))
        .collect()
}

fn counters(rec: &Recording) -> serde_json::Value {
    rec.metadata
        .get("result")
        .and_then(|r| r.get("link_counters_json"))
        .and_then(|c| serde_json::from_str(c).ok())
        .unwrap_or(serde_json::Value::Null)
}

fn short(c: &serde_json::Value) -> String {
    let g = |k: &str| c[k].as_u64().unwrap_or(0);
    format!(
        "crc {} framing {} lost {} reconnects {} resets {}",
        g("crc_errors"),
        g("framing_errors"),
        g("lost_frames"),
        g("reconnects"),
        g("device_resets")
    )
}

/// R19: `replay --events` recomputes the live link counters (the result
/// record's) from the recording: after an unplug (no "lost" frames for
/// the time the device was away), a reset (counted), garbage, a silence.
fn replay_recomputes(fault: &str, file: &Path, live: &serde_json::Value) {
    let rp = Command::new(bin())
        .args(["replay", file.to_str().unwrap(), "--events"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&rp.stderr);
    let line = err
        .lines()
        .find(|l| l.contains("(recomputed from the recorded frames)"))
        .unwrap_or_else(|| panic!("{fault}: no recomputed counters: {err}"));
    let numbers: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit())
        .filter(|w| !w.is_empty())
        .map(|w| w.parse().unwrap())
        .collect();
    let keys = [
        "rx_frames",
        "rx_bytes",
        "tx_frames",
        "crc_errors",
        "framing_errors",
        "lost_frames",
        "resyncs",
        "retries",
        "reconnects",
        "device_resets",
    ];
    let want: Vec<u64> = keys.iter().map(|k| live[*k].as_u64().unwrap()).collect();
    assert_eq!(
        numbers, want,
        "{fault}: replay's counters ({line}) are not the live ones ({live})"
    );
}

/// Waits for `child`, at most `limit`.
fn wait(child: Child, limit: Duration) -> std::process::Output {
    let id = child.id();
    let started = Instant::now();
    let waiter = std::thread::spawn(move || child.wait_with_output().unwrap());
    while !waiter.is_finished() {
        if started.elapsed() > limit {
            signal(id, nix::sys::signal::Signal::SIGKILL);
            panic!("bench did not finish within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    waiter.join().unwrap()
}

/// One live run with a fault injected by `inject` after `after`.
fn live_case(
    fault: &'static str,
    sequence: &str,
    after: Duration,
    inject: impl FnOnce(&mut VirtualDevice, u32),
) -> (Row, Recording) {
    // 2x: homing ~1.8 s, then each slow move ~1.7 s of wall time.
    let mut dev = VirtualDevice::start("2", &[]);
    let out = tempfile::tempdir().unwrap();
    let child = bench_run(&dev.port(), out.path(), sequence)
        .spawn()
        .unwrap();
    std::thread::sleep(after);
    inject(&mut dev, child.id());
    let o = wait(child, Duration::from_secs(90));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    let report: serde_json::Value = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("{fault}: {e}: {stdout}\n{stderr}"));
    let r = runs(&report);
    let verdict = r[0]["verdict"].as_str().unwrap_or("?").to_string();
    let files = recordings(out.path());
    assert_eq!(files.len(), 1, "{fault}");
    let rec = Recording::open(&files[0]).unwrap();
    assert!(rec.complete, "{fault}: the bench finished its recording");
    // Replay judges the recording to the live verdict.
    let rp = Command::new(bin())
        .args(["replay", files[0].to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    let replayed: serde_json::Value = serde_json::from_slice(&rp.stdout).unwrap();
    assert_eq!(
        runs(&replayed)[0]["verdict"],
        r[0]["verdict"],
        "{fault}: replay"
    );
    let c = counters(&rec);
    replay_recomputes(fault, &files[0], &c);
    let tx = decode_tx(&rec);
    let stopped = tx.iter().any(|m| m.contains("EmergencyStop"));
    let row = Row {
        fault,
        verdict,
        exit: o.status.code(),
        motor: if stopped {
            "EmergencyStop sent".into()
        } else {
            "run ended at rest".into()
        },
        counters: short(&c),
        recording: "complete, replays to the same verdict".into(),
    };
    (row, rec)
}

/// The bench (or daemon) killed with SIGKILL mid-run: the file is cut;
/// `recover` keeps all but the last second.
fn killed_case(fault: &'static str, via_daemon: bool) -> Row {
    let dev = VirtualDevice::start("2", &[]);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("rec");
    let socket = dir.path().join("d.sock");
    let mut daemon = None;
    let victim = if via_daemon {
        let d = sledge_e2e::daemon(&dev.port(), &socket, &out, &[], Stdio::null());
        daemon = Some(d);
        let client = Command::new(bin())
            .args(["run", "slow-travel", "--daemon", "--json", "--out"])
            .arg(&out)
            .env("SLEDGE_BENCH_SOCKET", &socket)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        (client, daemon.as_ref().map(|d| d.id()).unwrap())
    } else {
        let c = bench_run(&dev.port(), &out, "slow-travel").spawn().unwrap();
        let id = c.id();
        (c, id)
    };
    std::thread::sleep(Duration::from_millis(4_000));
    let killed_at = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    signal(victim.1, nix::sys::signal::Signal::SIGKILL);
    let o = wait(victim.0, Duration::from_secs(30));
    if let Some(mut d) = daemon {
        d.wait().ok();
    }
    let mut files: Vec<PathBuf> = recordings(&out)
        .into_iter()
        .filter(|f| !f.to_string_lossy().contains("continuous"))
        .collect();
    assert_eq!(files.len(), 1, "{fault}: {files:?}");
    let file = files.remove(0);
    let cut = Recording::open(&file).unwrap();
    assert!(!cut.complete, "{fault}: killed, so cut short");
    let fixed = dir.path().join("fixed.mcap");
    let rv = Command::new(bin())
        .arg("recover")
        .arg(&file)
        .arg("--out")
        .arg(&fixed)
        .output()
        .unwrap();
    assert_eq!(rv.status.code(), Some(0), "{fault}: {rv:?}");
    let rec = Recording::open(&fixed).unwrap();
    assert!(rec.complete);
    let last = rec.rx.last().map(|m| m.log_time).unwrap_or(0);
    let lost_s = killed_at.saturating_sub(last) as f64 * 1e-9;
    // At most a second (the flush interval) plus scheduling slack.
    assert!(lost_s <= 1.5, "{fault}: {lost_s:.2} s lost after recover");
    let rp = Command::new(bin())
        .args(["replay", fixed.to_str().unwrap(), "--json"])
        .output()
        .unwrap();
    let replayed: serde_json::Value = serde_json::from_slice(&rp.stdout).unwrap();
    let verdict = runs(&replayed)[0]["verdict"]
        .as_str()
        .unwrap_or("?")
        .to_string();
    assert_eq!(verdict, "error", "{fault}: a cut run is not judged");
    if via_daemon {
        // The client gets no answer: an error, not a verdict.
        assert_eq!(o.status.code(), Some(2), "{fault}");
    }
    Row {
        fault,
        verdict: format!("{verdict} (replay of the recovered file)"),
        exit: o.status.code(),
        motor: "device move watchdog (no heartbeat)".into(),
        counters: "-".into(),
        recording: format!("cut; recover lost {lost_s:.2} s"),
    }
}

#[test]
fn fault_campaign() {
    let mut rows = vec![];

    let (row, rec) = live_case(
        "garbage on the line (2,000 random bytes)",
        "fast-travel",
        Duration::from_millis(300),
        |d, _| d.hook("garbage 2000"),
    );
    let c = counters(&rec);
    assert!(c["crc_errors"].as_u64().unwrap() + c["framing_errors"].as_u64().unwrap() > 0);
    rows.push(row);

    let (row, rec) = live_case(
        "unplug / replug (400 ms)",
        "slow-travel",
        Duration::from_millis(2_500),
        |d, _| d.hook("unplug 400"),
    );
    assert_eq!(row.verdict, "error");
    let c = counters(&rec);
    assert!(
        c["reconnects"].as_u64().unwrap() >= 1,
        "{c} {:?}",
        rec.metadata.get("result")
    );
    assert!(row.motor.contains("EmergencyStop"));
    rows.push(row);

    let (row, rec) = live_case(
        "board reset",
        "slow-travel",
        Duration::from_millis(2_500),
        |d, _| d.hook("reset"),
    );
    assert_eq!(row.verdict, "error");
    assert!(counters(&rec)["device_resets"].as_u64().unwrap() >= 1);
    assert!(row.motor.contains("EmergencyStop"));
    rows.push(row);

    let (row, _) = live_case(
        "host silent 2 s (bench SIGSTOP)",
        "slow-travel",
        Duration::from_millis(2_500),
        |_, pid| {
            signal(pid, nix::sys::signal::Signal::SIGSTOP);
            std::thread::sleep(Duration::from_millis(2_000));
            signal(pid, nix::sys::signal::Signal::SIGCONT);
        },
    );
    assert_ne!(row.verdict, "pass", "the device stopped itself: no pass");
    rows.push(row);

    let (row, rec) = live_case(
        "frozen device 3 s (SIGSTOP)",
        "slow-travel",
        Duration::from_millis(2_500),
        |d, _| {
            let pid = d.pid();
            signal(pid, nix::sys::signal::Signal::SIGSTOP);
            std::thread::sleep(Duration::from_millis(3_000));
            signal(pid, nix::sys::signal::Signal::SIGCONT);
        },
    );
    assert_eq!(row.verdict, "error");
    // Back after the freeze: reconnected, then the motor stopped.
    assert!(counters(&rec)["reconnects"].as_u64().unwrap() >= 1);
    assert!(row.motor.contains("EmergencyStop"), "{}", row.motor);
    rows.push(row);

    // Full disk: the recording's file size limit (EFBIG, as ENOSPC).
    {
        let dev = VirtualDevice::start("4", &[]);
        let out = tempfile::tempdir().unwrap();
        let mut c = bench_run(&dev.port(), out.path(), "slow-travel");
        // About a third of a slow-travel recording (~550 KB at zstd 3 with
        // the plant's truth): the cut falls mid-run, after a few of the
        // writer's once-a-second chunks are on disk.
        const LIMIT: u64 = 192 * 1024;
        sledge_e2e::full_disk_at(&mut c, LIMIT);
        let o = wait(c.spawn().unwrap(), Duration::from_secs(60));
        let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let r = runs(&report);
        assert_eq!(r[0]["verdict"], "error");
        assert_eq!(o.status.code(), Some(2));
        let file = recordings(out.path()).remove(0);
        let rec = Recording::open(&file).unwrap();
        // What was synced before the disk filled is kept and readable.
        assert!(
            !rec.rx.is_empty(),
            "nothing readable before the cut at {LIMIT} bytes"
        );
        rows.push(Row {
            fault: "full disk mid-run (file size limit)",
            verdict: "error".into(),
            exit: o.status.code(),
            motor: "run stopped at once, EmergencyStop (not in the full file)".into(),
            counters: "-".into(),
            recording: format!("cut at the limit; {} frames readable", rec.rx.len()),
        });
    }

    rows.push(killed_case("kill -9 of the bench", false));
    rows.push(killed_case("kill -9 of the daemon", true));

    println!("\n| fault | verdict | exit | motor | link counters | recording |");
    println!("|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {} | {} | {} | {} |",
            r.fault,
            r.verdict,
            r.exit
                .map(|c| c.to_string())
                .unwrap_or_else(|| "killed".into()),
            r.motor,
            r.counters,
            r.recording
        );
    }
}
