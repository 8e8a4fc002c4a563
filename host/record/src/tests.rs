use super::*;
use bytes::Bytes;
use sledge_link::Tap;
use sledge_protocol::{
    decode, encode, ControllerKind, DeviceMessage, Flags, Mode, SledgeState, Telemetry,
    MAX_FRAME_LEN,
};
use std::collections::BTreeMap;

fn frame(seq: u16, tick: u32) -> (Bytes, DeviceMessage) {
    let msg = DeviceMessage::Telemetry(Telemetry {
        tick,
        position_um: tick as i32 * 100,
        speed_um_s: 800_000,
        speed_setpoint_um_s: 800_000,
        current_ma: 900,
        voltage_mv: 12_000,
        duty_permille: 850,
        mode: Mode::Fast,
        controller: ControllerKind::PiAntiWindup,
        state: SledgeState::Cruising,
        target_slot: 6,
        flags: Flags(Flags::HOMED),
    });
    let mut buf = [0u8; MAX_FRAME_LEN];
    let n = encode(seq, &msg, &mut buf).unwrap();
    (Bytes::copy_from_slice(&buf[..n]), msg)
}

fn write_run(path: &std::path::Path, frames: u32) -> Vec<Bytes> {
    let rec = Recorder::create(path).unwrap();
    let mut run = BTreeMap::new();
    run.insert("run_id".to_string(), "test-1".to_string());
    rec.metadata(meta::RUN, run);
    rec.attach(
        "campaign.toml",
        "application/toml",
        b"[campaign]\n".to_vec(),
    );
    let tap = rec.tap();
    let mut sent = vec![];
    for i in 0..frames {
        let (raw, _) = frame(i as u16, i);
        let f = decode::<DeviceMessage>(&raw).unwrap();
        tap.tap(Tap::Rx {
            host_time_ns: 1_000_000_000 + u64::from(i) * 4_000_000,
            raw: raw.clone(),
            frame: Some(f),
        });
        sent.push(raw);
    }
    let mut result = BTreeMap::new();
    result.insert("verdict".to_string(), "pass".to_string());
    rec.metadata(meta::RESULT, result);
    rec.finish().unwrap();
    sent
}

#[test]
fn recording_round_trips_raw_frames_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let sent = write_run(&path, 500);
    let rec = Recording::open(&path).unwrap();
    assert!(rec.complete);
    assert!(rec.truncated.is_none());
    assert_eq!(rec.rx.len(), 500);
    for (a, b) in rec.rx.iter().zip(&sent) {
        assert_eq!(&a.data[..], &b[..]);
    }
    assert_eq!(rec.rx[3].sequence, 3);
    // log_time is device time (tick 3 = 12 ms after tick 0), publish_time
    // the host receipt time.
    assert_eq!(rec.rx[3].log_time - rec.rx[0].log_time, 12_000_000);
    assert_eq!(rec.rx[3].publish_time, 1_012_000_000);
    assert_eq!(rec.run_record().unwrap()["run_id"], "test-1");
    assert_eq!(rec.metadata[meta::RESULT]["verdict"], "pass");
    assert_eq!(rec.attachments.len(), 1);
    assert_eq!(rec.attachments[0].0, "campaign.toml");
}

#[test]
fn a_file_cut_anywhere_still_opens_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let sent = write_run(&path, 3000);
    let full = std::fs::read(&path).unwrap();
    let mut best = 0;
    // Cut at many points, as a SIGKILL would.
    for frac in [0.2, 0.5, 0.8, 0.95, 0.999] {
        let cut = (full.len() as f64 * frac) as usize;
        let cut_path = dir.path().join(format!("cut-{cut}.mcap"));
        std::fs::write(&cut_path, &full[..cut]).unwrap();
        let rec = Recording::open(&cut_path).unwrap();
        assert!(!rec.complete);
        assert!(rec.truncated.is_some());
        // Whatever was read is an exact prefix of what was written.
        for (a, b) in rec.rx.iter().zip(&sent) {
            assert_eq!(&a.data[..], &b[..]);
        }
        assert!(rec.rx.len() >= best, "more file, fewer frames?");
        best = rec.rx.len();
        assert!(rec.run_record().is_ok(), "run record is written first");

        let out = dir.path().join(format!("cut-{cut}.recovered.mcap"));
        let report = recover(&cut_path, &out).unwrap();
        let again = Recording::open(&out).unwrap();
        assert!(again.complete, "recovered file is complete");
        assert_eq!(again.rx.len(), rec.rx.len());
        assert!(report.messages >= rec.rx.len() as u64);
        assert_eq!(again.run_record().unwrap()["run_id"], "test-1");
        assert!(again.metadata.contains_key("recovered"));
    }
}

#[test]
fn garbage_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("junk.mcap");
    std::fs::write(&path, b"definitely not mcap").unwrap();
    let err = Recording::open(&path).unwrap_err();
    assert!(matches!(err, RecordError::NotMcap { .. }), "{err}");
    let missing = dir.path().join("missing.mcap");
    assert!(matches!(
        Recording::open(&missing),
        Err(RecordError::Io { .. })
    ));
}

#[test]
fn file_names_are_sortable_and_safe() {
    let p = run_file_name(
        std::path::Path::new("out"),
        "fast/travel pi",
        1_765_670_400_123_000_000,
    );
    assert_eq!(
        p,
        std::path::Path::new("out/20251214T000000.123Z-fast_travel_pi.mcap")
    );
}

/// Every message path of the shipped Foxglove layout names a topic of the
/// file and a field of that topic's schema (as Foxglove resolves it).
#[test]
fn foxglove_layout_paths_exist_in_the_schemas() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    // A virtual-bench run: telemetry and the plant's truth beside it.
    let rec = Recorder::create(&path).unwrap();
    let tap = rec.tap();
    for i in 0..20u32 {
        let (raw, _) = frame(i as u16, i);
        let truth = DeviceMessage::Truth(sledge_protocol::PlantTruth {
            tick: i,
            position_um: i as i32 * 100,
            speed_um_s: 790_000,
            current_ma: 880,
            end_stop: false,
        });
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = encode(0, &truth, &mut buf).unwrap();
        for raw in [raw, Bytes::copy_from_slice(&buf[..n])] {
            let f = decode::<DeviceMessage>(&raw).unwrap();
            tap.tap(Tap::Rx {
                host_time_ns: 1_000_000_000 + u64::from(i) * 4_000_000,
                raw,
                frame: Some(f),
            });
        }
    }
    rec.finish().unwrap();
    let buf = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&buf).unwrap().unwrap();
    let schemas: BTreeMap<String, serde_json::Value> = summary
        .channels
        .values()
        .filter_map(|c| {
            let s = c.schema.as_ref()?;
            Some((c.topic.clone(), serde_json::from_slice(&s.data).unwrap()))
        })
        .collect();
    let layout: serde_json::Value =
        serde_json::from_str(include_str!("../../../docs/foxglove-layout.json")).unwrap();
    let mut paths = Vec::new();
    for (id, cfg) in layout["configById"].as_object().unwrap() {
        for p in cfg["paths"].as_array().into_iter().flatten() {
            paths.push((id.clone(), p["value"].as_str().unwrap().to_string()));
        }
        if let Some(t) = cfg["topicPath"].as_str() {
            assert!(schemas.contains_key(t), "{id}: no topic {t}");
        }
        if let Some(t) = cfg["topicToRender"].as_str() {
            assert!(schemas.contains_key(t), "{id}: no topic {t}");
            assert_eq!(schemas[t]["title"], "foxglove.Log");
        }
    }
    assert!(paths.len() >= 11, "{paths:?}");
    // Position has its own panel; current and voltage their own axes; the
    // truth overlays the measurements.
    let panel = |id: &str| -> Vec<&str> {
        layout["configById"][id]["paths"]
            .as_array()
            .unwrap_or_else(|| panic!("no panel {id}"))
            .iter()
            .map(|p| p["value"].as_str().unwrap())
            .collect()
    };
    assert!(panel("Plot!position").contains(&"/plant/truth.position_m"));
    assert!(panel("Plot!speed").contains(&"/plant/truth.speed_m_s"));
    assert_eq!(panel("Plot!voltage"), ["/telemetry.voltage_v"]);
    assert!(!panel("Plot!current").contains(&"/telemetry.voltage_v"));
    let shown = layout["layout"].to_string();
    for id in layout["configById"].as_object().unwrap().keys() {
        assert!(
            shown.contains(&format!("\"{id}\"")),
            "{id} is not in the layout"
        );
    }
    for (id, p) in paths {
        // `/limits/envelope.upper_m_s`: the topic, then fields.
        let (topic, fields) = p.split_once('.').unwrap();
        let mut s = schemas
            .get(topic)
            .unwrap_or_else(|| panic!("{id}: no topic {topic}"));
        for f in fields.split('.') {
            s = &s["properties"][f];
            assert!(!s.is_null(), "{id}: {p}: no field {f}");
        }
        // State Transitions shows booleans too; Plot only numbers.
        let kinds: &[&str] = if id.starts_with("StateTransitions!") {
            &["number", "integer", "string", "boolean"]
        } else {
            &["number", "integer", "string"]
        };
        assert!(
            kinds.contains(&s["type"].as_str().unwrap_or("")),
            "{id}: {p} is not a plottable value: {s}"
        );
    }
}

/// A file of small chunks, like a long run's (one chunk per second).
fn write_chunked(path: &std::path::Path, frames: u32) -> Vec<Bytes> {
    let file = std::fs::File::create(path).unwrap();
    let mut w = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(4096))
        .create(std::io::BufWriter::new(file))
        .unwrap();
    let ch = w
        .add_channel(0, topics::RAW_RX, "sledge-wire", &BTreeMap::new())
        .unwrap();
    let mut run = BTreeMap::new();
    run.insert("run_id".to_string(), "chunked".to_string());
    w.write_metadata(&mcap::records::Metadata {
        name: meta::RUN.into(),
        metadata: run,
    })
    .unwrap();
    let mut sent = vec![];
    for i in 0..frames {
        let (raw, _) = frame(i as u16, i);
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: i,
                log_time: u64::from(i),
                publish_time: u64::from(i),
            },
            &raw,
        )
        .unwrap();
        sent.push(raw);
    }
    w.finish().unwrap();
    sent
}

/// Offsets of the top-level chunk records.
fn chunk_offsets(buf: &[u8]) -> Vec<usize> {
    let mut at = 8;
    let mut out = vec![];
    while at + 9 <= buf.len() {
        let len = u64::from_le_bytes(buf[at + 1..at + 9].try_into().unwrap()) as usize;
        if buf[at] == mcap::records::op::CHUNK {
            out.push(at);
        }
        if buf[at] == mcap::records::op::FOOTER {
            break;
        }
        at += 9 + len;
    }
    out
}

#[test]
fn a_damaged_chunk_is_skipped_and_the_later_ones_are_kept() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("chunked.mcap");
    let sent = write_chunked(&path, 4000);
    let full = std::fs::read(&path).unwrap();
    let chunks = chunk_offsets(&full);
    assert!(chunks.len() >= 7, "{} chunks", chunks.len());
    let per_chunk = sent.len() / chunks.len();
    for (what, at) in [
        ("payload", chunks[3] + 200),
        // The length field: the walk must resync at the next chunk.
        ("length", chunks[3] + 2),
    ] {
        let mut bad = full.clone();
        for b in &mut bad[at..at + 64] {
            *b ^= 0x5A;
        }
        let damaged = dir.path().join(format!("damaged-{what}.mcap"));
        std::fs::write(&damaged, &bad).unwrap();
        let rec = Recording::open(&damaged).unwrap();
        assert!(!rec.complete, "{what}");
        assert!(
            rec.truncated.as_deref().unwrap_or("").contains("byte"),
            "{what}"
        );
        // Only the damaged chunk is lost (it may spill into the next one
        // for a damaged length).
        let lost = sent.len() - rec.rx.len();
        assert!(
            lost > 0 && lost <= 2 * per_chunk + 1,
            "{what}: lost {lost} of {}",
            sent.len()
        );
        // The last frame survives, and what is kept is what was sent.
        assert_eq!(&rec.rx.last().unwrap().data[..], &sent.last().unwrap()[..]);
        for m in &rec.rx {
            assert_eq!(&m.data[..], &sent[m.sequence as usize][..], "{what}");
        }
        let out = dir.path().join(format!("damaged-{what}.recovered.mcap"));
        let report = recover(&damaged, &out).unwrap();
        assert_eq!(report.messages as usize, rec.rx.len());
        let again = Recording::open(&out).unwrap();
        assert!(again.complete);
        assert_eq!(again.rx.len(), rec.rx.len());
    }
}

#[test]
fn recover_refuses_a_file_with_nothing_in_it_and_non_regular_files() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("magic-only.mcap");
    std::fs::write(&empty, b"\x89MCAP0\r\n").unwrap();
    let out = dir.path().join("out.mcap");
    let err = recover(&empty, &out).unwrap_err();
    assert!(err.to_string().contains("nothing to recover"), "{err}");
    assert!(!out.exists());
    assert!(!dir.path().join("out.mcap.part").exists());
    for special in ["/dev/zero", "/dev/null"] {
        let err = Recording::open(std::path::Path::new(special)).unwrap_err();
        assert!(err.to_string().contains("not a regular file"), "{err}");
    }
}

/// `(start, end)` log times of every chunk in a complete file.
fn chunk_spans(buf: &[u8]) -> Vec<(u64, u64)> {
    chunk_offsets(buf)
        .into_iter()
        .map(|at| {
            let u = |i: usize| u64::from_le_bytes(buf[at + i..at + i + 8].try_into().unwrap());
            (u(9), u(17))
        })
        .collect()
}

/// R6: a run written faster than real time (as at `--speed max`, where a
/// whole run takes less than a second of wall time) is still cut into
/// chunks of at most a second of device time, so a file cut anywhere
/// loses at most the last second.
#[test]
fn chunks_span_at_most_a_second_of_device_time_at_any_speed() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fast.mcap");
    // 3000 frames x 4 ms = 12 s of device time, written at once.
    let sent = write_run(&path, 3000);
    let full = std::fs::read(&path).unwrap();
    let spans = chunk_spans(&full);
    assert!(spans.len() >= 12, "{} chunks for 12 s", spans.len());
    for (s, e) in &spans {
        assert!(
            e - s < super::writer::CHUNK_SPAN_NS,
            "chunk spans {} ns",
            e - s
        );
    }
    // Cut in the middle of the last chunk (a crash, a full disk): all but
    // that last second is kept.
    let last = *chunk_offsets(&full).last().unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &full[..last + 100]).unwrap();
    let out = dir.path().join("cut.recovered.mcap");
    recover(&cut, &out).unwrap();
    let rec = Recording::open(&out).unwrap();
    assert!(
        rec.rx.len() + 250 >= sent.len(),
        "kept {} of {} frames",
        rec.rx.len(),
        sent.len()
    );
}

/// R14: zeros, holes and junk full of chunk opcodes are skipped in blocks,
/// not a byte at a time (the count of reads is the complexity; the speed
/// is in the README).
#[test]
fn the_damage_scan_reads_blocks_not_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let magic = b"\x89MCAP0\r\n";
    // 50 MB of zeros, written (not a hole).
    let zeros = dir.path().join("zeros.mcap");
    let mut buf = magic.to_vec();
    buf.resize(magic.len() + 50_000_000, 0);
    std::fs::write(&zeros, &buf).unwrap();
    let (reads, damage) = super::reader::scan_reads(&zeros);
    assert!(reads <= 50, "{reads} reads for 50 MB");
    assert_eq!(damage.len(), 1, "{damage:?}");
    // A sparse 20 GB file: the hole is skipped without reading it.
    let sparse = dir.path().join("sparse.mcap");
    std::fs::write(&sparse, magic).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&sparse)
        .unwrap()
        .set_len(20 << 30)
        .unwrap();
    let (reads, _) = super::reader::scan_reads(&sparse);
    assert!(reads <= 1, "{reads} reads for a 20 GB hole");
    // 8 MB of chunk opcodes: every byte a candidate, checked in the block.
    let junk = dir.path().join("junk.mcap");
    let mut buf = magic.to_vec();
    buf.resize(magic.len() + 8_000_000, mcap::records::op::CHUNK);
    std::fs::write(&junk, &buf).unwrap();
    let (reads, _) = super::reader::scan_reads(&junk);
    assert!(reads <= 8 + 8, "{reads} reads for 8 MB of 0x06");
    // And a real file after the damage is still found.
    let good = dir.path().join("good.mcap");
    let sent = write_chunked(&good, 2000);
    let mut buf = magic.to_vec();
    buf.resize(magic.len() + 3_000_000, 0);
    buf.extend_from_slice(&std::fs::read(&good).unwrap()[magic.len()..]);
    let mixed = dir.path().join("mixed.mcap");
    std::fs::write(&mixed, &buf).unwrap();
    let rec = Recording::open(&mixed).unwrap();
    assert_eq!(rec.rx.len(), sent.len(), "{:?}", rec.truncated);
}

/// R14: an interrupted `recover` removes its `.mcap.part`.
#[test]
fn an_interrupted_recover_leaves_no_part_file() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("run.mcap");
    write_run(&src, 500);
    let out = dir.path().join("out.mcap");
    let stop = Stop::default();
    stop.set();
    let err = recover_until(&src, &out, &stop).unwrap_err();
    assert!(matches!(err, RecordError::Interrupted), "{err}");
    assert!(!out.exists());
    assert!(!dir.path().join("out.mcap.part").exists());
}
