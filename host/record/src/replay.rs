//! Re-judging a recording: the raw device frames go through the same
//! decoder and [`Collector`] as a live run, the plan comes from the run
//! record, and the evaluator is the same function.

use std::path::{Path, PathBuf};
use std::time::Duration;

use sledge_protocol::Hello;

use crate::{meta, RecordError, Recording};
use sledge_judge::collector::Collector;
use sledge_judge::eval::{RunData, StepOutcome};
use sledge_judge::plan::RunPlan;
use sledge_link::{LinkCounters, RxAccounting, Splitter};

/// Keys of the run and result records that replay reads.
pub mod keys {
    pub const HELLO: &str = "hello_json";
    pub const BENCH_ERROR: &str = "bench_error";
    pub const VERDICT: &str = "verdict";
    pub const COUNTERS: &str = "link_counters_json";
    pub const RESULT: &str = "result_json";
}

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("{path}: run record field `{key}` is unreadable: {why}")]
    BadRunRecord {
        path: PathBuf,
        key: &'static str,
        why: String,
    },
    #[error("writing to {port}: {why}")]
    Write { port: String, why: String },
}

/// A recording turned back into the evaluator's input.
#[derive(Debug)]
pub struct Replayed {
    pub path: PathBuf,
    pub plan: RunPlan,
    pub data: RunData,
    /// Recomputed from the recorded raw frames.
    pub counters: LinkCounters,
    /// The verdict the live run printed, if the result record survived.
    pub recorded_verdict: Option<String>,
    pub complete: bool,
    pub truncated: Option<String>,
    pub recording: Recording,
}

fn field<T: serde::de::DeserializeOwned>(
    rec: &Recording,
    map: &std::collections::BTreeMap<String, String>,
    key: &'static str,
) -> Result<Option<T>, ReplayError> {
    match map.get(key) {
        None => Ok(None),
        Some(text) => serde_json::from_str(text)
            .map(Some)
            .map_err(|e| ReplayError::BadRunRecord {
                path: rec.path.clone(),
                key,
                why: e.to_string(),
            }),
    }
}

/// Rebuilds `RunData` from the bytes of `recording`.
pub fn rebuild(recording: &Recording) -> Result<(RunPlan, RunData, LinkCounters), ReplayError> {
    let run = recording.run_record()?;
    let plan: RunPlan =
        field(recording, run, meta::PLAN_KEY)?.ok_or_else(|| ReplayError::BadRunRecord {
            path: recording.path.clone(),
            key: meta::PLAN_KEY,
            why: "missing".into(),
        })?;
    let hello: Option<Hello> = field(recording, run, keys::HELLO)?;
    let mut col = Collector::new(hello);
    let (_, counters) = recount(recording, |frame| col.push(frame));
    let mut data = col.data;
    for s in &recording.steps {
        match crate::schemas::parse_step(s) {
            Ok(o) => data.step_outcomes.push(o),
            Err(e) => {
                return Err(ReplayError::BadRunRecord {
                    path: recording.path.clone(),
                    key: "/steps",
                    why: e.to_string(),
                })
            }
        }
    }
    let result = recording.metadata.get(meta::RESULT);
    data.bench_error = match result {
        Some(r) => r.get(keys::BENCH_ERROR).filter(|e| !e.is_empty()).cloned(),
        // Why the file ends early is printed by the CLI; the verdict text
        // stays the same before and after `recover`.
        None => Some("recording cut short: the run did not finish (no result record)".into()),
    };
    while data.step_outcomes.len() < plan.steps.len() {
        data.step_outcomes
            .push(StepOutcome::not_sent(data.step_outcomes.len() as u32));
    }
    Ok((plan, data, counters))
}

/// The live link's counters, recomputed from the recording (R19): the
/// recorded bytes are split again, as the live link split them (good
/// frames, damaged frames and the pieces of over-long runs), the sent
/// frames counted, and the `/link` events, in their place among the
/// frames, do what they did live: a loss ends the half frame and restarts
/// the sequence numbering (the frames the device did not send while
/// unplugged are not "lost"), a reconnect, a device reset (told by the
/// link's own rules: an unexpected `Hello`, the tick going back) and a
/// retry are counted. Every good device frame goes to `frame`, in order.
/// The second value: the `/link` events that could not be read.
pub fn recount(
    recording: &Recording,
    mut frame: impl FnMut(&sledge_protocol::DeviceMessage),
) -> (usize, LinkCounters) {
    let mut acc = RxAccounting::default();
    let mut split = Splitter::new();
    let mut unread = 0;
    let mut marks = recording.link.iter().peekable();
    let mut apply = |acc: &mut RxAccounting, split: &mut Splitter, data: &[u8]| {
        let kind = serde_json::from_slice::<serde_json::Value>(data)
            .ok()
            .and_then(|v| v["event"]["event"].as_str().map(str::to_owned));
        match kind.as_deref() {
            Some("lost") => {
                if let Some(err) = split.finish() {
                    acc.account(Err(err)).ok();
                }
                *split = Splitter::new();
                acc.seq.restart();
            }
            Some("reconnected") => acc.counters.reconnects += 1,
            Some("device_reset") => acc.counters.device_resets += 1,
            Some("retry") => acc.counters.retries += 1,
            Some(_) => {}
            None => unread += 1,
        }
    };
    for (i, raw) in recording.rx.iter().enumerate() {
        while let Some(m) = marks.next_if(|m| m.rx_before <= i) {
            apply(&mut acc, &mut split, &m.data);
        }
        split.extend(&raw.data);
        while let Some(item) = split.next_frame() {
            if let Ok((_, f)) = acc.account(item) {
                frame(&f.message);
            }
        }
    }
    for m in marks {
        apply(&mut acc, &mut split, &m.data);
    }
    for m in &recording.tx {
        acc.counters.tx_frames += 1;
        acc.counters.tx_bytes += m.data.len() as u64;
        if let Ok(f) = sledge_protocol::decode::<sledge_protocol::HostMessage>(&m.data) {
            if matches!(
                f.message,
                sledge_protocol::HostMessage::Command(sledge_protocol::Command::Ping { .. })
            ) {
                acc.counters.pings += 1;
            }
        }
    }
    (unread, acc.counters)
}

/// Opens and rebuilds a recording (complete or cut short).
pub fn load(path: &Path) -> Result<Replayed, ReplayError> {
    let recording = Recording::open(path)?;
    let (plan, data, counters) = rebuild(&recording)?;
    Ok(Replayed {
        path: path.to_path_buf(),
        plan,
        data,
        counters,
        recorded_verdict: recording
            .metadata
            .get(meta::RESULT)
            .and_then(|r| r.get(keys::VERDICT).cloned()),
        complete: recording.complete,
        truncated: recording.truncated.clone(),
        recording,
    })
}

/// Writes the recorded device→host bytes to `out` (a port the caller
/// opened, named `port` in errors) at the original pace (host receive
/// times), e.g. to feed another host tool.
pub async fn restream<W: tokio::io::AsyncWrite + Unpin>(
    recording: &Recording,
    out: &mut W,
    port: &str,
) -> Result<u64, ReplayError> {
    use tokio::io::AsyncWriteExt;
    let write_err = |e: std::io::Error| ReplayError::Write {
        port: port.into(),
        why: e.to_string(),
    };
    let start = tokio::time::Instant::now();
    let t0 = recording.rx.first().map(|m| m.log_time).unwrap_or(0);
    let mut bytes = 0u64;
    for m in &recording.rx {
        let due = start + Duration::from_nanos(m.log_time.saturating_sub(t0));
        tokio::time::sleep_until(due).await;
        out.write_all(&m.data).await.map_err(write_err)?;
        bytes += m.data.len() as u64;
    }
    out.flush().await.map_err(write_err)?;
    Ok(bytes)
}
