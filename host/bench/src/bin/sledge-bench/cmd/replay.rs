//! `sledge-bench replay`: a recording judged again from its raw frames.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use sledge_link::{HostClock, DEFAULT_BAUD};
use sledge_record::replay;

use crate::session::{finish_results, rejudged, Reports};

/// Re-judge a recording from its raw frames.
#[derive(clap::Args, Debug)]
pub struct ReplayArgs {
    /// MCAP recording (as `run` or the daemon wrote it).
    pub file: PathBuf,
    /// Judge against these limits (TOML) instead of the recorded ones.
    #[arg(long)]
    pub limits: Option<PathBuf>,
    /// Print the result as JSON on stdout (docs/report.schema.json).
    #[arg(long)]
    pub json: bool,
    /// Re-stream the device→host bytes to this port at the original pace.
    #[arg(long)]
    pub to: Option<String>,
    /// Baud rate of the `--to` port.
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    pub baud: u32,
    /// Also print the device events with their ticks (stderr).
    #[arg(long)]
    pub events: bool,
}

impl ReplayArgs {
    pub async fn run(self) -> Result<i32> {
        let ReplayArgs {
            file,
            limits,
            json,
            to,
            baud,
            events,
        } = self;
        replay_cmd(&file, limits.as_deref(), json, to, baud, events).await
    }
}

async fn replay_cmd(
    file: &Path,
    limits: Option<&Path>,
    json: bool,
    to: Option<String>,
    baud: u32,
    events: bool,
) -> Result<i32> {
    let r = replay::load(file)?;
    if events {
        for e in &r.data.events {
            sledge_bench::note!("{:>8} {:?}", e.tick, e.kind);
        }
        for (i, o) in r.data.step_outcomes.iter().enumerate() {
            sledge_bench::note!("step {i}: {:?} -> {o:?}", r.plan.steps.get(i));
        }
        if let Some(e) = &r.data.bench_error {
            sledge_bench::note!("bench error: {e}");
        }
        sledge_bench::note!(
            "{} (recomputed from the recorded frames)",
            r.counters.summary()
        );
        let mut sent = std::collections::BTreeMap::<String, usize>::new();
        for m in &r.recording.tx {
            let name = match sledge_protocol::decode::<sledge_protocol::HostMessage>(&m.data) {
                Ok(f) => format!("{:?}", f.message)
                    .split(['(', ' ', '{'])
                    .take(2)
                    .collect::<Vec<_>>()
                    .join(" "),
                Err(e) => format!("undecodable: {e}"),
            };
            *sent.entry(name).or_default() += 1;
        }
        sledge_bench::note!("sent: {sent:?}");
    }
    if let Some(why) = &r.truncated {
        sledge_bench::note!(
            "note: {} is cut short ({why}); judged up to its end",
            file.display()
        );
    }
    if let Some(port) = to {
        let mut out = tokio_serial::SerialStream::open(&tokio_serial::new(&port, baud))
            .with_context(|| format!("cannot open {port} to re-stream"))?;
        let n = replay::restream(&r.recording, &mut out, &port).await?;
        sledge_bench::note!("re-streamed {n} bytes to {port}");
    }
    let limits = match limits {
        Some(p) => sledge_judge::eval::Limits::load(p)?,
        None => r.plan.limits,
    };
    let started = HostClock::default().now_ns();
    let result = sledge_judge::eval::evaluate(&r.plan, &r.data, &limits);
    let reports = Reports {
        json,
        junit: None,
        suite: r.plan.sequence.name(),
        started,
        plots: false,
    };
    // Judged again here: no new recording, no plot.
    let run = r.recording.metadata.get(sledge_record::meta::RUN);
    let mut judged = rejudged(result, r.data, file);
    // The port the recording was made on, as its run record says.
    if let (Some(d), Some(run)) = (judged.0.ctx.device.as_mut(), run) {
        d.port = run.get("port").filter(|p| !p.is_empty()).cloned();
        d.baud = run.get("baud").and_then(|b| b.parse().ok());
    }
    finish_results(vec![judged], &reports, None)
}
