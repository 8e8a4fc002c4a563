//! The bench under abuse: a daemon killed mid-run, garbage on the wire, a
//! cable pulled in the middle of a campaign.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use sledge_e2e::{bench_on_port, bin, recordings, runs, sledge, VirtualDevice};
use sledge_record::Recording;

#[test]
fn a_run_killed_with_sigkill_is_replayable_and_recoverable() {
    // Real time, so the run is still going when it is killed.
    let dev = VirtualDevice::start("1", &[]);
    let out_dir = tempfile::tempdir().unwrap();
    let mut child = bench_on_port(&["run", "slow-travel"], &dev.port(), out_dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Homing alone takes ~3.6 s of device time: kill well inside the run,
    // after at least two durable flushes.
    std::thread::sleep(Duration::from_millis(4_500));
    child.kill().unwrap(); // SIGKILL: no chance to finish the file
    child.wait().unwrap();

    let files = recordings(out_dir.path());
    assert_eq!(files.len(), 1, "{files:?}");
    let cut = Recording::open(&files[0]).unwrap();
    assert!(!cut.complete, "a killed run leaves no summary");
    assert!(
        cut.rx.len() > 500,
        "at most about a second may be lost; got {} frames",
        cut.rx.len()
    );

    let replay = sledge(&["replay", files[0].to_str().unwrap(), "--json"]);
    assert_eq!(replay.code, 2, "a cut run is an error: {}", replay.stderr);
    let r = runs(&replay.json());
    assert_eq!(r[0]["verdict"], "error");

    let fixed = out_dir.path().join("fixed.mcap");
    let rec = sledge(&[
        "recover",
        files[0].to_str().unwrap(),
        "--out",
        fixed.to_str().unwrap(),
    ]);
    assert_eq!(rec.code, 0, "{}", rec.stderr);
    let again = Recording::open(&fixed).unwrap();
    assert!(again.complete);
    assert_eq!(again.rx.len(), cut.rx.len());
    let replay2 = sledge(&["replay", fixed.to_str().unwrap(), "--json"]);
    // The judgement, not the per-invocation fields (start time, file path).
    let judged = |out: &sledge_e2e::Output| -> Vec<serde_json::Value> {
        runs(&out.json())
            .iter()
            .map(|r| {
                serde_json::json!([
                    r["verdict"],
                    r["errors"],
                    r["measurements"],
                    r["moves"],
                    r["findings"]
                ])
            })
            .collect()
    };
    assert_eq!(
        judged(&replay2),
        judged(&replay),
        "same verdicts before and after recover"
    );
}

#[test]
fn garbage_and_an_unplug_mid_campaign_are_survived_and_reported() {
    // Fast enough for a short test, slow enough to hit the runs mid-way.
    let mut dev = VirtualDevice::start("4", &[]);
    let out_dir = tempfile::tempdir().unwrap();
    let campaign = out_dir.path().join("abuse.toml");
    std::fs::write(
        &campaign,
        "name = \"abuse\"\nrepetitions = 3\nsequences = [\"fast-travel\"]\n\n[[controller]]\npreset = \"state-feedback\"\n",
    )
    .unwrap();
    let rec_dir = out_dir.path().join("rec");
    let campaign = campaign.to_str().unwrap();
    let child = bench_on_port(
        &["run", "--campaign", campaign, "--json"],
        &dev.port(),
        &rec_dir,
    )
    .spawn()
    .unwrap();
    // Garbage early in the first run, a 400 ms unplug early in the second
    // (its recording exists once it has started).
    std::thread::sleep(Duration::from_millis(400));
    dev.hook("garbage 300");
    let waiting = Instant::now();
    while count_mcap(&rec_dir) < 2 && waiting.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    dev.hook("unplug 400");
    let started = Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(started.elapsed() < Duration::from_secs(120));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let report: serde_json::Value =
        serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{e}: {stdout}\n{stderr}"));
    let r = runs(&report);
    assert_eq!(
        r.len(),
        3,
        "the campaign goes on after the unplug: {stderr}"
    );
    let verdicts: Vec<&str> = r.iter().map(|x| x["verdict"].as_str().unwrap()).collect();
    // The unplugged run is an error (not a fail), the later ones pass.
    assert!(verdicts.contains(&"error"), "{verdicts:?}\n{stderr}");
    assert_eq!(verdicts.last(), Some(&"pass"), "{verdicts:?}\n{stderr}");
    let err_run = r.iter().find(|x| x["verdict"] == "error").unwrap();
    let errors = err_run["errors"].to_string();
    assert!(
        errors.contains("link lost") || errors.contains("Silent") || errors.contains("no frame"),
        "{errors}"
    );

    // The recordings carry the link story: bad frames, loss, reconnect, stop.
    let files = recordings(&rec_dir);
    assert_eq!(files.len(), 3);
    let mut crc_or_framing = 0;
    let mut reconnects = 0;
    for f in &files {
        let rec = Recording::open(f).unwrap();
        assert!(rec.complete);
        assert!(
            rec.attachments
                .iter()
                .any(|(name, _, _)| name == "abuse.toml"),
            "campaign file attached"
        );
        let res = &rec.metadata["result"];
        let c: serde_json::Value = serde_json::from_str(&res["link_counters_json"]).unwrap();
        crc_or_framing += c["crc_errors"].as_u64().unwrap() + c["framing_errors"].as_u64().unwrap();
        reconnects += c["reconnects"].as_u64().unwrap();
        if c["reconnects"] == 0 {
            // Every received byte is in /raw/rx, over-long garbage too:
            // replay recomputes the live counters from it.
            let replayed = sledge_record::replay::load(f).unwrap().counters;
            let again = serde_json::to_value(replayed).unwrap();
            for k in [
                "rx_frames",
                "rx_bytes",
                "crc_errors",
                "framing_errors",
                "lost_frames",
                "resyncs",
            ] {
                assert_eq!(again[k], c[k], "{k}: replay {again} vs live {c}");
            }
        }
    }
    assert!(crc_or_framing > 0, "garbage must show up in the counters");
    assert!(reconnects >= 1, "the unplug must show up as a reconnect");
    // The motor was stopped once the device was back.
    let tx_stop = files.iter().any(|f| {
        Recording::open(f).unwrap().tx.iter().any(|m| {
            matches!(
                sledge_protocol_decode(&m.data),
                Some(s) if s.contains("EmergencyStop")
            )
        })
    });
    assert!(tx_stop, "an EmergencyStop must follow the link loss");
}

fn count_mcap(dir: &std::path::Path) -> usize {
    std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(Result::ok)
                .filter(|e| e.path().extension().is_some_and(|x| x == "mcap"))
                .count()
        })
        .unwrap_or(0)
}

fn sledge_protocol_decode(raw: &[u8]) -> Option<String> {
    sledge_protocol::decode::<sledge_protocol::HostMessage>(raw)
        .ok()
        .map(|f| format!("{:?}", f.message))
}

#[test]
fn ctrl_c_stops_the_motor_and_finishes_the_recording() {
    let dev = VirtualDevice::start("1", &[]);
    let out_dir = tempfile::tempdir().unwrap();
    let child = bench_on_port(&["run", "slow-travel"], &dev.port(), out_dir.path())
        .spawn()
        .unwrap();
    // Into the first move (homing takes about 3.6 s).
    std::thread::sleep(Duration::from_millis(5_000));
    let pid = child.id().to_string();
    let status = Command::new("kill").args(["-INT", &pid]).status().unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(130),
        "interrupted: 130 after the stop"
    );
    let files = recordings(out_dir.path());
    assert_eq!(files.len(), 1);
    let rec = Recording::open(&files[0]).unwrap();
    assert!(rec.complete, "SIGINT finishes the file");
    assert!(rec.metadata["result"]["bench_error"].contains("cancelled"));
    let stopped = rec
        .tx
        .iter()
        .any(|m| sledge_protocol_decode(&m.data).is_some_and(|s| s.contains("EmergencyStop")));
    assert!(stopped, "EmergencyStop sent on Ctrl-C");
}

#[test]
fn the_daemon_records_continuously_and_runs_requests() {
    let dev = VirtualDevice::start("5", &[]);
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("daemon.sock");
    let out = dir.path().join("rec");
    let mut daemon = sledge_e2e::daemon(
        &dev.port(),
        &socket,
        &out,
        &["--rotate-s", "1"],
        Stdio::null(),
    );
    // Idle time is recorded, in files rotated every second.
    std::thread::sleep(Duration::from_millis(2_500));
    let run = Command::new(bin())
        .args([
            "run",
            "fast-travel",
            "--controller",
            "sf",
            "--json",
            "--out",
        ])
        .arg(&out)
        .env("SLEDGE_BENCH_SOCKET", &socket)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    let report: serde_json::Value = serde_json::from_str(&stdout)
        .unwrap_or_else(|e| panic!("{e}: {stdout}{}", String::from_utf8_lossy(&run.stderr)));
    assert_eq!(runs(&report).len(), 1);
    assert_ne!(runs(&report)[0]["verdict"], "error", "{stdout}");
    let ask = |op: &str| {
        Command::new(bin())
            .arg(op)
            .env("SLEDGE_BENCH_SOCKET", &socket)
            .output()
            .unwrap()
    };
    let status = ask("status");
    let status_json: serde_json::Value = serde_json::from_slice(&status.stdout).unwrap();
    assert_eq!(status_json["answer"], "status");
    assert_eq!(status_json["boards"][0]["connected"], true, "{status_json}");
    assert!(
        status_json["boards"][0]["counters"]["rx_frames"]
            .as_u64()
            .unwrap()
            > 0
    );
    let stop = ask("stop");
    assert_eq!(stop.status.code(), Some(0));
    let _ = daemon.wait();
    let files = recordings(&out);
    let continuous = files
        .iter()
        .filter(|f| f.to_string_lossy().contains("continuous"))
        .count();
    let runs_recorded = files
        .iter()
        .filter(|f| f.to_string_lossy().contains("fast-travel"))
        .count();
    assert!(continuous >= 2, "rotated continuous files: {files:?}");
    assert_eq!(runs_recorded, 1, "{files:?}");
    for f in &files {
        assert!(Recording::open(f).unwrap().complete, "{}", f.display());
    }
}

#[test]
fn a_board_reset_mid_run_is_detected_recorded_and_an_error() {
    let mut dev = VirtualDevice::start("4", &[]);
    let out_dir = tempfile::tempdir().unwrap();
    let child = bench_on_port(
        &["run", "slow-travel", "--json"],
        &dev.port(),
        out_dir.path(),
    )
    .spawn()
    .unwrap();
    // After homing (~0.9 s at 4x), in the first slow move.
    std::thread::sleep(Duration::from_millis(2_000));
    dev.hook("reset");
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(2), "{stdout}");
    let r = runs(&serde_json::from_str(&stdout).unwrap());
    assert_eq!(r[0]["verdict"], "error");
    assert!(
        r[0]["errors"].to_string().contains("reset"),
        "{}",
        r[0]["errors"]
    );
    let files = recordings(out_dir.path());
    let rec = Recording::open(&files[0]).unwrap();
    let c: serde_json::Value =
        serde_json::from_str(&rec.metadata["result"]["link_counters_json"]).unwrap();
    assert!(c["device_resets"].as_u64().unwrap() >= 1, "{c}");
}

/// Ctrl-C while the link is down and reconnecting: the bench leaves at
/// once (it used to finish the 15 s reconnect first); a second Ctrl-C
/// is not swallowed.
#[test]
fn ctrl_c_during_a_reconnect_ends_the_run_at_once() {
    let mut dev = VirtualDevice::start("2", &[]);
    let out_dir = tempfile::tempdir().unwrap();
    let child = bench_on_port(
        &["run", "slow-travel", "--repeat", "3"],
        &dev.port(),
        out_dir.path(),
    )
    .spawn()
    .unwrap();
    std::thread::sleep(Duration::from_millis(2_500));
    // Unplugged for longer than the whole test.
    dev.hook("unplug 60000");
    // The bench notices the silence (1.5 s) and starts reconnecting.
    std::thread::sleep(Duration::from_millis(3_000));
    let pid = child.id().to_string();
    let interrupted = Instant::now();
    assert!(Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .unwrap()
        .success());
    let out = child.wait_with_output().unwrap();
    let took = interrupted.elapsed();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        took < Duration::from_secs(3),
        "exit {took:?} after Ctrl-C: {stderr}"
    );
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("stopping"), "{stderr}");
    // The run is recorded and says why it stopped.
    let files = recordings(out_dir.path());
    assert!(
        !files.is_empty() && files.len() < 3,
        "later repetitions not started: {files:?}"
    );
    let rec = Recording::open(files.last().unwrap()).unwrap();
    assert!(rec.complete);
}
