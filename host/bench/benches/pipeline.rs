//! Throughput of the recording and replay paths on an hour of 250 Hz
//! telemetry (900,000 frames): decode + MCAP write, then replay + re-judge.
//!
//! `cargo bench -p sledge-bench --bench pipeline` prints the figures and the
//! record pipeline's frames/s next to a baseline measured in the same run:
//! the `mcap` crate alone writing the same raw frames, one message each,
//! same options (zstd level, chunking, indexes). Targets: the pipeline at
//! 0.35 of the baseline or more; the hour re-judged from its recording in under
//! a second.
//!
//! Baseline and pipeline run alternately `ROUNDS` times and the median ratio
//! is the figure: on a shared 2-core machine one pass of each is mostly noise
//! from the neighbours. The ratio is given per wall second (what a user waits
//! for) and per process CPU second (all threads: decode, writer, zstd workers;
//! steadier under load).

use std::collections::BTreeMap;
use std::time::Instant;

use bytes::Bytes;
use sledge_judge::eval::synth::{run_data, SynthConfig};
use sledge_judge::eval::{evaluate, RunData};
use sledge_judge::plan::{controller_preset, RunPlan, SequenceKind, Step};
use sledge_judge::sequences::plan_for;
use sledge_link::{RxAccounting, Splitter, Tap};
use sledge_protocol::{encode, DeviceMessage, ModeRequest, MAX_FRAME_LEN};
use sledge_record::replay;
use sledge_record::{meta, Recorder};

const HOUR_FRAMES: usize = 3_600 * 250;
const ROUNDS: usize = 3;

/// Wall and CPU seconds of one pass over `frames` frames.
#[derive(Clone, Copy)]
struct Pass {
    frames: u64,
    wall_s: f64,
    cpu_s: f64,
}

impl Pass {
    fn fps(&self) -> f64 {
        self.frames as f64 / self.wall_s
    }
    fn fps_cpu(&self) -> f64 {
        self.frames as f64 / self.cpu_s
    }
}

/// Process CPU time (user + system, every thread), s.
fn cpu_s() -> f64 {
    use nix::sys::resource::{getrusage, UsageWho};
    let Ok(u) = getrusage(UsageWho::RUSAGE_SELF) else {
        return f64::NAN;
    };
    let s = |t: nix::sys::time::TimeVal| t.tv_sec() as f64 + t.tv_usec() as f64 * 1e-6;
    s(u.user_time()) + s(u.system_time())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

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
/// alone, one message each, with the recorder's write options.
fn baseline(stream: &[u8], path: &std::path::Path) -> Pass {
    let c0 = cpu_s();
    let t0 = Instant::now();
    let file = std::fs::File::create(path).expect("baseline file");
    let mut w = sledge_record::write_options()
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
    let pass = Pass {
        frames: n,
        wall_s: t0.elapsed().as_secs_f64(),
        cpu_s: cpu_s() - c0,
    };
    let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    println!(
        "baseline: mcap crate alone, {n} raw frames one message each in {:.2} s ({:.2} CPU s): {:.0} frames/s, {:.0} per CPU s, file {:.1} MB",
        pass.wall_s,
        pass.cpu_s,
        pass.fps(),
        pass.fps_cpu(),
        size as f64 / 1e6
    );
    pass
}

/// Decode + record: split, check and decode every frame, hand it to the
/// recorder thread, which writes raw + JSON channels; `finish` waits for all.
fn record(plan: &RunPlan, data: &RunData, stream: &[u8], path: &std::path::Path) -> Pass {
    let c0 = cpu_s();
    let t0 = Instant::now();
    let rec = Recorder::create(path).expect("recorder");
    let mut run = BTreeMap::new();
    run.insert(
        meta::PLAN_KEY.to_string(),
        serde_json::to_string(plan).expect("plan json"),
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
    let pass = Pass {
        frames: acc.counters.rx_frames,
        wall_s: t0.elapsed().as_secs_f64(),
        cpu_s: cpu_s() - c0,
    };
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    println!(
        "record: {} frames ({} telemetry = {:.0} s at 250 Hz) decoded and written in {:.2} s ({:.2} CPU s): {:.0} frames/s, {:.0} per CPU s, file {:.1} MB ({:.1} bytes/frame)",
        pass.frames,
        data.telemetry.len(),
        data.telemetry.len() as f64 / 250.0,
        pass.wall_s,
        pass.cpu_s,
        pass.fps(),
        pass.fps_cpu(),
        size as f64 / 1e6,
        size as f64 / pass.frames as f64
    );
    pass
}

fn main() {
    let (plan, data) = hour();
    let stream = wire(&data);
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("hour.mcap");
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    for round in 1..=ROUNDS {
        println!("round {round} of {ROUNDS}");
        let base = baseline(&stream, &dir.path().join("baseline.mcap"));
        // The recorder never overwrites a recording.
        std::fs::remove_file(&path).ok();
        let rec = record(&plan, &data, &stream, &path);
        wall.push(rec.fps() / base.fps());
        cpu.push(rec.fps_cpu() / base.fps_cpu());
    }
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|r| format!("{r:.3}"))
            .collect::<Vec<_>>()
            .join(", ")
    };
    println!(
        "record pipeline / baseline: {:.3} per wall s (median of {ROUNDS}: {}), {:.3} per CPU s ({}) (target >= 0.35)",
        median(wall.clone()),
        fmt(&wall),
        median(cpu.clone()),
        fmt(&cpu)
    );

    // Replay + re-judge: read the file, re-decode /raw/rx, rebuild RunData,
    // evaluate with the same function as a live run.
    let t_open = Instant::now();
    let opened = sledge_record::Recording::open(&path).expect("open");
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
