//! `/events` as Foxglove's log panel shows it: the device's events in
//! plain text (`Homed`, `MoveStarted from_slot=1 to_slot=6 mode=Fast`),
//! not JSON-quoted strings (`"\"Homed\""`), read back from a recording
//! the real binary made.

use sledge_e2e::{recordings, sledge};

#[test]
fn events_are_plain_text() {
    let dir = tempfile::tempdir().unwrap();
    let out = sledge(&[
        "run",
        "fast-travel",
        "-q",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert_eq!(out.code, 0, "{}", out.stderr);
    let rec = recordings(dir.path());
    let bytes = std::fs::read(&rec[0]).unwrap();
    let mut texts = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/events" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            texts.push(v["message"].as_str().unwrap_or_default().to_string());
        }
    }
    assert!(texts.iter().any(|t| t == "Homed"), "{texts:#?}");
    assert!(
        texts.iter().any(|t| t.starts_with("MoveStarted ")
            && t.contains("from_slot=1")
            && t.contains("to_slot=6")),
        "{texts:#?}"
    );
    // The runner's steps too: `step 3: MoveTo slot=6 …`.
    assert!(
        texts
            .iter()
            .any(|t| t.starts_with("step 3: MoveTo ") && t.contains("slot=6")),
        "{texts:#?}"
    );
    for t in &texts {
        assert!(!t.starts_with('"') && !t.contains("\\\""), "quoted: {t:?}");
        assert!(!t.contains('{'), "JSON in {t:?}");
    }
}
