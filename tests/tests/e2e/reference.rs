//! The reference recordings in `recordings/` (see its README) replay to the
//! verdict recorded in them, through the real binary.

use std::path::PathBuf;

use sledge_e2e::{recordings, runs, sledge};
use sledge_record::Recording;

fn reference_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../recordings")
}

#[test]
fn every_reference_recording_replays_to_its_recorded_verdict() {
    let files = recordings(&reference_dir());
    assert!(files.len() >= 4, "reference recordings missing: {files:?}");
    for f in &files {
        let rec = Recording::open(f).unwrap();
        assert!(rec.complete, "{}", f.display());
        assert!(rec.rx.len() > 1000, "{}: full-rate telemetry", f.display());
        let recorded = &rec.metadata["result"];
        let live: serde_json::Value = serde_json::from_str(&recorded["result_json"]).unwrap();

        let out = sledge(&["replay", f.to_str().unwrap(), "--json"]);
        let replayed = runs(&out.json());
        assert_eq!(replayed.len(), 1);
        assert_eq!(
            replayed[0]["verdict"].as_str(),
            Some(recorded["verdict"].as_str()),
            "{}: {}",
            f.display(),
            out.stdout
        );
        let names = |v: &serde_json::Value| -> Vec<String> {
            v.as_array()
                .map(|a| {
                    a.iter()
                        .map(|m| m["name"].as_str().unwrap_or("").to_string())
                        .collect()
                })
                .unwrap_or_default()
        };
        assert_eq!(
            names(&replayed[0]["measurements"]),
            names(&live["measurements"]),
            "{}: same measurements as live",
            f.display()
        );
        let code = match recorded["verdict"].as_str() {
            "pass" => 0,
            "fail" => 1,
            _ => 2,
        };
        assert_eq!(out.code, code, "{}", f.display());
    }
}

#[test]
fn replay_can_rejudge_against_other_limits() {
    let f = reference_dir().join("slow-travel-pi-anti-windup.mcap");
    let dir = tempfile::tempdir().unwrap();
    let limits = dir.path().join("strict.toml");
    // A demand nobody meets: slot 1 -> 6 in 10 ms.
    std::fs::write(&limits, "slow_travel_max_s = 0.01\n").unwrap();
    let out = sledge(&[
        "replay",
        f.to_str().unwrap(),
        "--limits",
        limits.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(out.code, 1, "{}\n{}", out.stdout, out.stderr);
    assert_eq!(runs(&out.json())[0]["verdict"], "fail");
}

#[test]
fn replay_of_garbage_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("junk.mcap");
    std::fs::write(&f, b"not an mcap file at all").unwrap();
    let out = sledge(&["replay", f.to_str().unwrap()]);
    assert_eq!(out.code, 2);
    assert!(out.stderr.contains("not an MCAP file"), "{}", out.stderr);
}

#[test]
fn replay_to_a_port_restreams_the_device_bytes() {
    use nix::pty::openpty;
    use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
    use std::io::Read;
    use std::os::fd::AsFd;

    let f = reference_dir().join("fast-travel-state-feedback.mcap");
    let rec = Recording::open(&f).unwrap();
    let expected: Vec<u8> = rec.rx.iter().flat_map(|m| m.data.iter().copied()).collect();

    let pty = openpty(None, None).unwrap();
    let mut t = tcgetattr(&pty.slave).unwrap();
    cfmakeraw(&mut t);
    tcsetattr(&pty.slave, SetArg::TCSANOW, &t).unwrap();
    let slave = nix::unistd::ttyname(pty.slave.as_fd()).unwrap();
    let mut master = std::fs::File::from(pty.master);
    let reader = std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = [0u8; 4096];
        while got.len() < expected.len() {
            match master.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => got.extend_from_slice(&buf[..n]),
            }
        }
        (got, expected)
    });
    let out = sledge(&[
        "replay",
        f.to_str().unwrap(),
        "--to",
        slave.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(out.code, 0, "{}", out.stderr);
    drop(pty.slave);
    let (got, expected) = reader.join().unwrap();
    assert_eq!(
        got.len(),
        expected.len(),
        "every recorded device byte re-sent"
    );
    assert!(got == expected, "byte for byte");
}
