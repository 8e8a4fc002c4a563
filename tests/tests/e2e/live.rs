//! The live view through the real binary: `sledge-bench run fast-travel
//! --speed 1 --live ADDR` streams to a Foxglove WebSocket client (the
//! protocol's reference client, `tests/js/live-client.mjs`), which
//! subscribes to telemetry and events and checks every message against the
//! schema the server advertised.

use std::process::{Command, Stdio};

use sledge_e2e::{bin, repo_root};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free loopback port")
}

#[test]
fn run_streams_telemetry_to_a_foxglove_websocket_client() {
    streams_to("foxglove.sdk.v1");
}

/// A client of the reference protocol library offers only its own name
/// for the v1 messages: it gets the telemetry too, and the run's stderr
/// has no ERROR line for it.
#[test]
fn a_client_that_speaks_only_foxglove_websocket_v1_gets_telemetry() {
    streams_to("foxglove.websocket.v1");
}

fn streams_to(subprotocol: &str) {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let run = Command::new(bin())
        .args([
            "run",
            "fast-travel",
            "--speed",
            "1",
            "--no-daemon",
            "--live",
            &addr,
        ])
        .arg("--out")
        .arg(dir.path())
        .env("SLEDGE_BENCH_SOCKET", "/nonexistent/sledge-bench-e2e.sock")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawning sledge-bench run --live");
    let client = Command::new("node")
        .arg(repo_root().join("tests/js/live-client.mjs"))
        .arg(format!("ws://{addr}"))
        .args(["30", "/telemetry", "/events", "/state"])
        .env("LIVE_SUBPROTOCOL", subprotocol)
        .current_dir(repo_root().join("tests/js"))
        .output()
        .expect("node (run `cargo xtask setup`)");
    let run_out = run.wait_with_output().expect("sledge-bench run");
    let status = run_out.status;
    let run_err = String::from_utf8_lossy(&run_out.stderr);
    assert!(!run_err.contains("ERROR"), "{subprotocol}: {run_err}");
    let stdout = String::from_utf8_lossy(&client.stdout);
    let summary: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap_or_else(|e| {
        panic!(
            "client output is not JSON ({e}): {stdout}\n{}",
            String::from_utf8_lossy(&client.stderr)
        )
    });
    assert!(status.success(), "run exited with {status}");
    assert_eq!(summary["problems"], serde_json::json!([]), "{summary}");
    assert!(summary["server"]
        .as_str()
        .unwrap()
        .starts_with("sledge-bench"));
    assert!(
        summary["capabilities"]
            .as_array()
            .unwrap()
            .contains(&"time".into()),
        "device time is broadcast: {summary}"
    );
    let tel = &summary["topics"]["/telemetry"];
    assert_eq!(tel["schema"], "sledge.Telemetry");
    assert_eq!(tel["encoding"], "json");
    assert!(tel["count"].as_u64().unwrap() >= 50, "{summary}");
    assert_eq!(summary["topics"]["/events"]["schema"], "foxglove.Log");
    // The message timestamps and the server time are the same device clock.
    let first: u64 = tel["first"].as_str().unwrap().parse().unwrap();
    let last: u64 = tel["last"].as_str().unwrap().parse().unwrap();
    assert!(last > first);
    let times: Vec<u64> = summary["times"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap().parse().unwrap())
        .collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "{times:?}");
    assert!(times
        .iter()
        .any(|&t| t >= first && t <= last + 1_000_000_000));
}

#[test]
fn a_live_address_in_use_is_a_clear_error() {
    let holder = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = holder.local_addr().unwrap().to_string();
    let dir = tempfile::tempdir().unwrap();
    let out = sledge_e2e::sledge(&[
        "run",
        "fast-travel",
        "--no-daemon",
        "--live",
        &addr,
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(out.code, 2, "{}", out.stderr);
    assert!(out.stderr.contains("live view on"), "{}", out.stderr);
    assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
}

/// `--live` at the default `--speed max` says the run will be over before
/// anyone watches it.
#[test]
fn live_at_max_speed_warns() {
    let dir = tempfile::tempdir().unwrap();
    let out = sledge_e2e::sledge(&[
        "run",
        "fast-travel",
        "-q",
        "--no-daemon",
        "--live",
        "127.0.0.1:0",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(out.code, 0, "{}", out.stderr);
    assert!(
        out.stderr.contains("--live at --speed max") && out.stderr.contains("--speed 1"),
        "{}",
        out.stderr
    );
}
