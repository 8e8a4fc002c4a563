//! What the bench writes opens in the tools users run: recordings in
//! Foxglove's TypeScript reader (indexed path) and Python's `mcap` reader,
//! every JSON message valid against its channel's schema, one device time
//! base per file.

use std::path::{Path, PathBuf};

use sledge_e2e::{foxglove_read, python_read, recordings, repo_root, sledge};
use sledge_protocol::{decode, DeviceMessage};
use sledge_record::Recording;

/// A fresh fast-travel run at `--speed max` into `dir`; its recording.
fn fresh_run(dir: &Path) -> PathBuf {
    let out = sledge(&[
        "run",
        "fast-travel",
        "--speed",
        "max",
        "--no-daemon",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(out.code, 0, "{}\n{}", out.stdout, out.stderr);
    let files = recordings(dir);
    assert_eq!(files.len(), 1, "{files:?}");
    files[0].clone()
}

/// Counts per topic of the two readers agree, and with the summary (each
/// reader checks that itself).
fn same_counts(fox: &serde_json::Value, py: &serde_json::Value) {
    let counts = |v: &serde_json::Value| -> Vec<(String, u64)> {
        let mut c: Vec<(String, u64)> = v["topics"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(t, x)| (t.clone(), x["count"].as_u64().unwrap()))
            .collect();
        c.sort();
        c
    };
    assert_eq!(counts(fox), counts(py), "{}", fox["file"]);
}

#[test]
fn fresh_recovered_and_reference_recordings_open_in_foxglove_and_python() {
    let dir = tempfile::tempdir().unwrap();
    let fresh = fresh_run(dir.path());

    // `recover` of a complete file, and of one cut in the middle of a chunk.
    let recovered = dir.path().join("full.recovered.mcap");
    let out = sledge(&[
        "recover",
        fresh.to_str().unwrap(),
        "--out",
        recovered.to_str().unwrap(),
    ]);
    assert_eq!(out.code, 0, "{}", out.stderr);
    let bytes = std::fs::read(&fresh).unwrap();
    let cut = dir.path().join("cut.mcap");
    // A third: inside the data section (indexes and summary follow it).
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let cut_recovered = dir.path().join("cut.recovered.mcap");
    let out = sledge(&[
        "recover",
        cut.to_str().unwrap(),
        "--out",
        cut_recovered.to_str().unwrap(),
    ]);
    assert_eq!(out.code, 0, "{}", out.stderr);

    let mut files = vec![fresh.clone(), recovered, cut_recovered];
    let reference = recordings(&repo_root().join("recordings"));
    assert!(reference.len() >= 7, "{reference:?}");
    files.extend(reference);

    let fox = foxglove_read(&files);
    let py = python_read(&files);
    for (i, (f, p)) in fox.iter().zip(&py).enumerate() {
        same_counts(f, p);
        if i == 2 {
            // The cut file keeps only its whole chunks (about one per
            // second of wall time): it may have lost every message.
            continue;
        }
        for topic in [
            "/raw/rx",
            "/raw/tx",
            "/telemetry",
            "/events",
            "/steps",
            "/commands",
            // Every virtual run: the plant's sim-only ground truth.
            "/plant/truth",
        ] {
            assert!(
                f["topics"][topic]["count"].as_u64().unwrap_or(0) > 0,
                "{}: no {topic}",
                f["file"]
            );
        }
        assert_eq!(f["topics"]["/events"]["schema"], "foxglove.Log");
        assert_eq!(f["topics"]["/plant/truth"]["schema"], "sledge.PlantTruth");
        assert!(f["metadata"]["run"]["time_base"]
            .as_str()
            .is_some_and(|t| t.starts_with("device")));
    }
    // The fresh file: everything that was written is read back.
    let rec = Recording::open(&fresh).unwrap();
    assert_eq!(fox[0]["topics"]["/raw/rx"]["count"], rec.rx.len() as u64);
    let fox_meta = &fox[0]["metadata"];
    assert!(fox_meta["foxglove"]["deviceName"]
        .as_str()
        .is_some_and(|n| n.starts_with("sledge-virtual-")));
    assert_eq!(
        fox_meta["foxglove"]["key"].as_str(),
        fox_meta["run"]["run_id"].as_str()
    );
    // The cut file lost its tail.
    let whole = fox[1]["messages"].as_u64().unwrap();
    let part = fox[2]["messages"].as_u64().unwrap();
    assert!(part < whole, "{part} of {whole}");
}

#[test]
fn log_time_is_device_time_at_max_speed() {
    let dir = tempfile::tempdir().unwrap();
    let fresh = fresh_run(dir.path());
    let rec = Recording::open(&fresh).unwrap();
    // Every telemetry frame's log_time is its tick on one device clock.
    let ticks: Vec<(u32, u64, u64)> = rec
        .rx
        .iter()
        .filter_map(|m| match decode::<DeviceMessage>(&m.data).ok()?.message {
            DeviceMessage::Telemetry(t) => Some((t.tick, m.log_time, m.publish_time)),
            _ => None,
        })
        .collect();
    assert!(
        ticks.len() > 500,
        "{} telemetry of {} frames",
        ticks.len(),
        rec.rx.len()
    );
    let (tick0, log0, host0) = ticks[0];
    for &(tick, log, _) in &ticks {
        assert_eq!(
            log - log0,
            u64::from(tick - tick0) * 4_000_000,
            "telemetry log_time is tick × 4 ms from the first frame"
        );
    }
    let (tick1, _, host1) = *ticks.last().unwrap();
    let device_ns = u64::from(tick1 - tick0) * 4_000_000;
    // publish_time keeps the host receipt time: at max speed the host saw
    // the run in less wall time than the device lived it.
    assert!(
        host1 - host0 < device_ns,
        "{} vs {device_ns}",
        host1 - host0
    );

    // The whole file (every channel, host messages included) spans the
    // device time of the run within 1 %, and no channel goes back (the
    // Foxglove reader checks that per channel).
    let fox = foxglove_read(std::slice::from_ref(&fresh));
    let start: u64 = fox[0]["message_start_time"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    let end: u64 = fox[0]["message_end_time"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap();
    let span = (end - start) as f64;
    assert!(
        (span - device_ns as f64).abs() <= 0.01 * device_ns as f64,
        "file spans {span} ns, the device {device_ns} ns"
    );
}
