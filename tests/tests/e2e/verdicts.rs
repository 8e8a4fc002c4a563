//! `/verdicts` in every recording: each measurement's name, value, limits,
//! unit and verdict, then the run's verdict, as the JSON report has them;
//! read back by the bench's reader and by Foxglove's own (schema-checked).

use sledge_e2e::{foxglove_read, recordings, runs, sledge};

#[test]
fn every_recording_has_the_verdicts_of_its_report() {
    let dir = tempfile::tempdir().unwrap();
    // ZN PID fails slow travel: failing verdicts, not only passes.
    let out = sledge(&[
        "run",
        "slow-travel",
        "--controller",
        "pid",
        "--out",
        dir.path().to_str().unwrap(),
        "--json",
    ]);
    let r = runs(&out.json());
    assert_eq!(r.len(), 1);
    let files = recordings(dir.path());
    assert_eq!(files.len(), 1);
    let bytes = std::fs::read(&files[0]).unwrap();
    let msgs: Vec<serde_json::Value> = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/verdicts")
        .map(|m| serde_json::from_slice(&m.data).unwrap())
        .collect();
    let ms = r[0]["measurements"].as_array().unwrap();
    assert_eq!(msgs.len(), ms.len() + 1, "{msgs:?}");
    for (m, v) in ms.iter().zip(&msgs) {
        assert_eq!(v["kind"], "measurement");
        assert_eq!(v["name"], m["name"]);
        assert_eq!(v["unit"], m["unit"]);
        assert_eq!(v["verdict"], m["verdict"]);
        assert_eq!(v["has_high"], !m["high"].is_null());
        if let Some(x) = m["value"].as_f64() {
            assert!((v["value"].as_f64().unwrap() - x).abs() <= 1e-9 * x.abs().max(1.0));
        }
    }
    let last = msgs.last().unwrap();
    assert_eq!(last["kind"], "run");
    assert_eq!(last["verdict"], r[0]["verdict"]);
    assert!(
        ms.iter().any(|m| m["verdict"] == "fail"),
        "the fixture should fail a measurement"
    );
    // Foxglove's reader: the channel, each message valid against its schema.
    let read = foxglove_read(&files);
    let topics = &read[0]["topics"];
    assert_eq!(
        topics["/verdicts"]["count"].as_u64(),
        Some(msgs.len() as u64),
        "Foxglove's reader: {topics}"
    );
}
