//! One MCAP file per run: raw frames both ways (the source of truth for
//! replay), decoded telemetry/state/events as JSON for Foxglove, link
//! diagnostics, the speed reference and the requirement envelope, run and
//! result metadata. Reading tolerates files cut short by a killed daemon.
//!
//! Modules, bottom to top: [`json`] and [`schemas`] (the message types),
//! `channels` (what every file and the live view carry), [`live`] (the
//! Foxglove WebSocket view), `writer` and `reader`, then [`replay`] (a file
//! back to the judge's run data).

#![forbid(unsafe_code)]

mod channels;
pub mod json;
pub mod live;
mod live_front;
mod reader;
pub mod replay;
pub mod schemas;
mod writer;

use std::path::{Path, PathBuf};

pub use channels::{json_channel_specs, ChannelSpec};
pub use reader::{recover, recover_until, LinkMark, Recording, RecoverReport, Stop};
pub use writer::{Recorder, RecorderTap, FLUSH_INTERVAL};

/// Topic names; the raw ones are what replay reads.
pub mod topics {
    pub const RAW_RX: &str = "/raw/rx";
    pub const RAW_TX: &str = "/raw/tx";
    pub const TELEMETRY: &str = "/telemetry";
    pub const STATE: &str = "/state";
    pub const EVENTS: &str = "/events";
    pub const LINK: &str = "/link";
    pub const COMMANDS: &str = "/commands";
    pub const ENVELOPE: &str = "/limits/envelope";
    /// The runner's outcome of each plan step, as JSON.
    pub const STEPS: &str = "/steps";
    /// Sim-only ground truth of the virtual plant (a board never sends it).
    pub const PLANT_TRUTH: &str = "/plant/truth";
    /// Current bursts (`Command::CaptureBurst`), one message per sample.
    pub const BURST: &str = "/burst";
    /// Each measurement's value, limits and verdict, then the run's.
    pub const VERDICTS: &str = "/verdicts";
}

/// Default zstd level of the chunks; `SLEDGE_MCAP_ZSTD_LEVEL` overrides it
/// (the reference recordings use 19). Level 9 cost ~7× the CPU of 3 for
/// ~9 % smaller files.
pub const ZSTD_LEVEL: u32 = 3;

/// Options shared by the recorder and `recover`. Message indexes on:
/// Foxglove's indexed reader (`McapIndexedReader.readMessages`) refuses a
/// chunk index without them.
pub fn write_options() -> mcap::WriteOptions {
    let level = std::env::var("SLEDGE_MCAP_ZSTD_LEVEL")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|l| (1..=22).contains(l))
        .unwrap_or(ZSTD_LEVEL);
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(level)
        .emit_message_indexes(true)
        .profile("sledge-bench")
}

/// Metadata record names.
pub mod meta {
    /// Written at start: run id, plan, controller, device, host, port.
    pub const RUN: &str = "run";
    /// Written at the end: verdicts and counters.
    pub const RESULT: &str = "result";
    /// Key in `run` holding the whole `RunPlan` as JSON.
    pub const PLAN_KEY: &str = "plan_json";
    /// Key in `run` naming the time base of `log_time`.
    pub const TIME_BASE_KEY: &str = "time_base";
    /// What [`TIME_BASE_KEY`] says.
    pub const TIME_BASE: &str = "device: log_time = device tick x control period, anchored at the \
        run's wall-clock start (re-anchored after a device reset or reconnect); host-originated messages carry the \
        device time of the last frame received before them; host wall-clock times are in \
        receipt_time / sent_time / host_time fields and in publish_time of /raw/rx and /raw/tx";
    /// The record Foxglove's data platform reads on import (device, key).
    pub const FOXGLOVE: &str = "foxglove";

    /// The `foxglove` record: `deviceName` (created on import if new, letters,
    /// digits, `-` only) and `key` (the run id, so a re-upload is not
    /// imported twice).
    pub fn foxglove(
        hello: Option<&sledge_protocol::Hello>,
        run_id: &str,
    ) -> std::collections::BTreeMap<String, String> {
        let mut m = std::collections::BTreeMap::new();
        if let Some(h) = hello {
            let kind = match h.device_kind {
                sledge_protocol::DeviceKind::Virtual => "virtual",
                sledge_protocol::DeviceKind::Board => "board",
                sledge_protocol::DeviceKind::EmulatedBoard => "emulated-board",
            };
            m.insert(
                "deviceName".into(),
                format!("sledge-{kind}-{:08x}", h.device_id),
            );
        }
        m.insert("key".into(), run_id.into());
        m
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("mcap: {}", mcap_text(.0))]
    Mcap(#[from] mcap::McapError),
    #[error("json: {0}")]
    Json(String),
    #[error("the recording writer thread stopped")]
    WriterGone,
    #[error("{path}: not an MCAP file ({why})")]
    NotMcap { path: PathBuf, why: String },
    #[error("{path}: no run record (metadata `run` with the plan) found")]
    NoRunRecord { path: PathBuf },
    #[error("interrupted")]
    Interrupted,
}

/// The MCAP error with its I/O cause ("No space left on device").
fn mcap_text(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => format!("{e}: {io}"),
        other => other.to_string(),
    }
}

impl RecordError {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        RecordError::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// `DIR/<utc timestamp>-<run name>.mcap`, safe for any run name.
pub fn run_file_name(dir: &Path, run_name: &str, unix_ns: u64) -> PathBuf {
    let safe = file_component(run_name);
    let secs = unix_ns / 1_000_000_000;
    let (y, mo, d, h, mi, s) = civil(secs);
    let ms = (unix_ns / 1_000_000) % 1000;
    dir.join(format!(
        "{y:04}{mo:02}{d:02}T{h:02}{mi:02}{s:02}.{ms:03}Z-{safe}.mcap"
    ))
}

/// Longest name part a file or folder gets from a user's name (ext4 takes
/// 255 bytes; the timestamp and extension need the rest).
pub const MAX_COMPONENT_CHARS: usize = 120;

/// A name (campaign, run, variant) as one safe path component: ASCII
/// letters, digits, `-` and `_`, everything else `_` (so no separator, no
/// leading dot, no control character), at most [`MAX_COMPONENT_CHARS`];
/// never empty.
pub fn file_component(name: &str) -> String {
    let safe: String = name
        .chars()
        .take(MAX_COMPONENT_CHARS)
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    if safe.is_empty() {
        "unnamed".into()
    } else {
        safe
    }
}

/// ISO 8601 UTC with milliseconds: `2026-12-17T08:57:52.872Z`.
pub fn iso8601_utc(unix_ns: u64) -> String {
    let (y, mo, d, h, mi, s) = civil(unix_ns / 1_000_000_000);
    let ms = (unix_ns / 1_000_000) % 1000;
    format!("{y:04}-{mo:02}-{d:02}T{h:02}:{mi:02}:{s:02}.{ms:03}Z")
}

/// Unix seconds to UTC calendar fields (Howard Hinnant's days-from-civil inverse).
fn civil(secs: u64) -> (i64, u32, u32, u32, u32, u32) {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (
        y,
        m,
        d,
        (rem / 3600) as u32,
        ((rem % 3600) / 60) as u32,
        (rem % 60) as u32,
    )
}

#[cfg(test)]
mod tests;
