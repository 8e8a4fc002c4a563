//! Throughput of the recording and replay paths on an hour of 250 Hz
//! telemetry (900,000 frames): decode + MCAP write, then replay + re-judge.
//!
//! `cargo bench -p sledge-bench --bench pipeline` prints the figures and the
//! record pipeline's frames/s next to a baseline measured in the same run:
//! the `mcap` crate alone writing the same raw frames, one message each,
//! same options (zstd level, chunking, indexes). Targets: the pipeline at
//! 0.35 of the baseline or more; the hour re-judged from its recording in under
//! a second.

use std::collections::BTreeMap;
use std::time::Instant;

use bytes::Bytes;
use sledge_bench::eval::synth::{run_data, SynthConfig};
use sledge_bench::eval::{evaluate, RunData};
use sledge_bench::link::{RxAccounting, Splitter, Tap};
use sledge_bench::plan::{controller_preset, plan_for, RunPlan, SequenceKind, Step};
use sledge_bench::record::{meta, Recorder};
use sledge_bench::replay;
use sledge_protocol::{encode, DeviceMessage, ModeRequest, MAX_FRAME_LEN};

const HOUR_FRAMES: usize = 3_600 * 250;

/// An hour of synthetic fast-travel repetitions.
fn hour() -> (RunPlan, RunData) {
    let controller = controller_preset("pi-anti-windup").expect("preset");
    let mut plan = plan_for(
        SequenceKind::FastTravel,
        ModeRequest::Fast,
        "pi-anti-windup",
        controller,
        1,
    )
    .expect("plan");
    let body: Vec<Step> = plan.steps[3..].to_vec();
    let mut data = run_data(&plan, SynthConfig::default());
    while data.telemetry.len() < HOUR_FRAMES {
        let reps = (HOUR_FRAMES / data.telemetry.len().max(1)).max(1);
        for _ in 0..reps {
            plan.steps.extend_from_slice(&body);
        }
        data = run_data(&plan, SynthConfig::default());
    }
    (plan, data)
}

/// The device → host byte stream for `data`: telemetry and events by tick.
fn wire(data: &RunData) -> Vec<u8> {
    let mut out = Vec::with_capacity(data.telemetry.len() * 24);
    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut seq = 0u16;
    let mut events = data.events.iter().peekable();
    for t in &data.telemetry {
        while let Some(e) = events.next_if(|e| e.tick <= t.tick) {
            seq = seq.wrapping_add(1);
            let n = encode(seq, &DeviceMessage::Event(*e), &mut buf).expect("encode");
            out.extend_from_slice(&buf[..n]);
        }
        seq = seq.wrapping_add(1);
        let n = encode(seq, &DeviceMessage::Telemetry(*t), &mut buf).expect("encode");
        out.extend_from_slice(&buf[..n]);
    }
    out
}

/// The baseline: the raw frames of `stream` written by the `mcap` crate
/// alone, one message each, with the recorder's write options. Frames/s.
fn baseline(stream: &[u8], path: &std::path::Path) -> f64 {
    let t0 = Instant::now();
    let file = std::fs::File::create(path).expect("baseline file");
    let mut w = sledge_bench::record::write_options()
        .create(std::io::BufWriter::with_capacity(256 * 1024, file))
        .expect("baseline writer");
    let ch = w
        .add_channel(0, "/raw/rx", "sledge-frame", &BTreeMap::new())
        .expect("channel");
    let mut split = Splitter::new();
    let mut n = 0u64;
    let mut t_ns = 1_700_000_000_000_000_000u64;
    for chunk in stream.chunks(4096) {
        split.extend(chunk);
        while let Some(Ok(raw)) = split.next_frame() {
            t_ns += 4_000_000;
            w.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: ch,
                    sequence: n as u32,
                    log_time: t_ns,
                    publish_time: t_ns,
                },
                &raw,
            )
            .expect("write");
            n += 1;
        }
    }
    w.finish().expect("finish");
    drop(w);
    let s = t0.elapsed().as_secs_f64();
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    println!(
        "baseline: mcap crate alone, {n} raw frames one message each in {s:.2} s: {:.0} frames/s, file {:.1} MB",
        n as f64 / s,
        size as f64 / 1e6
    );
    n as f64 / s
}

fn main() {
    let (plan, data) = hour();
    let stream = wire(&data);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("hour.mcap");
    let base_fps = baseline(&stream, &dir.path().join("baseline.mcap"));

    // Decode + record: split, check and decode every frame, hand it to the
    // recorder thread, which writes raw + JSON channels; `finish` waits for all.
    let t0 = Instant::now();
    let rec = Recorder::create(&path).expect("recorder");
    let mut run = BTreeMap::new();
    run.insert(
        meta::PLAN_KEY.to_string(),
        serde_json::to_string(&plan).expect("plan json"),
    );
    rec.metadata(meta::RUN, run);
    let tap = rec.tap();
    let mut split = Splitter::new();
    let mut acc = RxAccounting::default();
    let mut host_ns = 1_700_000_000_000_000_000u64;
    for chunk in stream.chunks(4096) {
        split.extend(chunk);
        while let Some(item) = split.next_frame() {
            if let Ok((raw, frame)) = acc.account(item) {
                host_ns += 4_000_000;
                tap.tap(Tap::Rx {
                    host_time_ns: host_ns,
                    raw: Bytes::clone(&raw),
                    frame: Some(frame),
                });
            }
        }
    }
    for o in &data.step_outcomes {
        tap.step(o);
    }
    let mut result = BTreeMap::new();
    result.insert("verdict".to_string(), "pass".to_string());
    rec.metadata(meta::RESULT, result);
    let path = rec.finish().expect("finish");
    let write_s = t0.elapsed().as_secs_f64();
    let frames = acc.counters.rx_frames;
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    println!(
        "record: {frames} frames ({} telemetry = {:.0} s at 250 Hz) decoded and written in {:.2} s: {:.0} frames/s, file {:.1} MB ({:.1} bytes/frame)",
        data.telemetry.len(),
        data.telemetry.len() as f64 / 250.0,
        write_s,
        frames as f64 / write_s,
        size as f64 / 1e6,
        size as f64 / frames as f64
    );
    let fps = frames as f64 / write_s;
    println!(
        "record pipeline / baseline: {:.3} (target >= 0.35)",
        fps / base_fps
    );

    // Replay + re-judge: read the file, re-decode /raw/rx, rebuild RunData,
    // evaluate with the same function as a live run.
    let t_open = Instant::now();
    let opened = sledge_bench::record::Recording::open(&path).expect("open");
    println!(
        "replay: opening alone (read, decompress, pick /raw/rx) {:.2} s for {} frames",
        t_open.elapsed().as_secs_f64(),
        opened.rx.len()
    );
    drop(opened);
    let t1 = Instant::now();
    let r = replay::load(&path).expect("replay");
    let t_read = t1.elapsed().as_secs_f64();
    let verdict = evaluate(&r.plan, &r.data, &r.plan.limits);
    let replay_s = t1.elapsed().as_secs_f64();
    assert_eq!(
        r.data.telemetry.len(),
        data.telemetry.len(),
        "replay lost frames"
    );
    println!(
        "replay: {} frames read + re-decoded in {:.2} s, re-judged in {:.2} s total: {:.0} frames/s, {} measurements, verdict {}",
        r.recording.rx.len(),
        t_read,
        replay_s,
        r.recording.rx.len() as f64 / replay_s,
        verdict.measurements.len(),
        verdict.verdict.as_str()
    );
}
