//! MCAP recordings of a sweep's worst runs, so a failure opens in Foxglove
//! and replays (`sledge-bench replay`) like any run of the bench. The run is
//! made again in lock step with its wire bytes kept (the sweep itself keeps
//! none), then written through the bench's own recorder: the same channels,
//! run record and result as a PTY run. Host times are the device's
//! simulated time (there is no host clock in lock step).

use std::path::{Path, PathBuf};

use bytes::Bytes;
use sledge_protocol::{HostMessage, MAX_FRAME_LEN};

use crate::runner::{result_record, run_record, RunSettings};
use sledge_judge::plan::RunPlan;
use sledge_link::{decode_rx, Tap};
use sledge_record::{meta, run_file_name, RecordError, Recorder};

use super::{run_one, run_one_on_board, Outcome, SweepRun};

/// The `n` runs to record: errors, then fails, then infeasible runs, each
/// by how far their worst measurement went past its limit.
pub fn worst_runs(runs: &[SweepRun], n: usize) -> Vec<&SweepRun> {
    let severity = |r: &SweepRun| {
        r.measurements
            .iter()
            .filter_map(|m| m.high.filter(|h| *h > 0.0).map(|h| m.value / h))
            .filter(|x| x.is_finite())
            .fold(0.0, f64::max)
    };
    let mut bad: Vec<&SweepRun> = runs.iter().filter(|r| r.outcome != Outcome::Pass).collect();
    let rank = |o: Outcome| match o {
        Outcome::Error => 0,
        Outcome::Fail => 1,
        Outcome::Infeasible => 2,
        Outcome::Pass => 3,
    };
    bad.sort_by(|a, b| {
        rank(a.outcome)
            .cmp(&rank(b.outcome))
            .then(severity(b).total_cmp(&severity(a)))
            .then(a.index.cmp(&b.index))
    });
    bad.truncate(n);
    bad
}

/// Runs `plan` again with its bytes and records it under `dir`.
pub fn record_run(
    dir: &Path,
    plan: &RunPlan,
    campaign: Option<(String, Vec<u8>)>,
    board: Option<&Path>,
) -> Result<PathBuf, RecordError> {
    // Recorded on the device the sweep ran on: the image's own frames for
    // `sweep --board`.
    let (result, data, logs) = match board {
        None => {
            let (r, d, ls, _) = run_one(plan, true);
            (r, d, ls.map(|mut l| (l.rx_log.take(), l.tx_log.take())))
        }
        Some(elf) => {
            let (r, d, ls, _) = run_one_on_board(plan, elf, true);
            (r, d, ls.map(|mut l| (l.rx_log.take(), l.tx_log.take())))
        }
    };
    let now_ns = sledge_link::HostClock::default().now_ns();
    let path = run_file_name(dir, &plan.run_name, now_ns);
    let run_id = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let rec = Recorder::create(&path)?;
    let settings = RunSettings {
        out_dir: dir.to_path_buf(),
        port: match board {
            None => "in-process lock step (sledge-bench sweep)".into(),
            Some(elf) => format!(
                "in-process lock step, emulated board {} (sledge-bench sweep --board)",
                elf.display()
            ),
        },
        baud: sledge_virtual::DEFAULT_BAUD,
        virtual_seed: plan.plant_seed,
        campaign: campaign.clone(),
        live: None,
    };
    if let Some(h) = &data.hello {
        rec.set_period_us(h.control_period_us);
    }
    rec.metadata(
        meta::RUN,
        run_record(plan, data.hello.as_ref(), &settings, &run_id),
    );
    if let Some((name, bytes)) = campaign {
        rec.attach(&name, "application/toml", bytes);
    }
    let tap = rec.tap();
    if let Some((rx_log, tx_log)) = logs {
        let mut events: Vec<(u64, Tap)> = Vec::new();
        // The UART model cuts frames across periods: carry the unfinished
        // tail into the next chunk, a frame is stamped when it completes.
        let mut carry: Vec<u8> = Vec::new();
        for (t_us, bytes) in rx_log.unwrap_or_default() {
            carry.extend_from_slice(&bytes);
            let done = carry.iter().rposition(|b| *b == 0).map_or(0, |i| i + 1);
            let complete: Vec<u8> = carry.drain(..done).collect();
            for raw in complete.split_inclusive(|b| *b == 0) {
                if raw.len() <= 1 || raw.len() > MAX_FRAME_LEN {
                    continue;
                }
                events.push((
                    t_us,
                    Tap::Rx {
                        host_time_ns: t_us * 1_000,
                        raw: Bytes::copy_from_slice(raw),
                        frame: decode_rx(raw).ok(),
                    },
                ));
            }
        }
        for (t_us, bytes) in tx_log.unwrap_or_default() {
            let Ok(frame) = sledge_protocol::decode::<HostMessage>(&bytes) else {
                continue;
            };
            events.push((
                t_us,
                Tap::Tx {
                    host_time_ns: t_us * 1_000,
                    raw: Bytes::from(bytes),
                    seq: frame.header.seq,
                    message: frame.message,
                },
            ));
        }
        // Host frames first within a period: they were sent before the
        // period's output was read.
        events.sort_by_key(|(t, e)| (*t, matches!(e, Tap::Rx { .. })));
        for (_, e) in events {
            tap.tap(e);
        }
    }
    for o in &data.step_outcomes {
        tap.step(o);
    }
    rec.metadata(meta::RESULT, result_record(&result, &data, None));
    rec.finish()
}
