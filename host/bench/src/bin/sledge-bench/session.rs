//! What the reports of a command say about the whole session: verdicts,
//! exit code, JUnit, JSON or tables, plots beside their recordings.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use sledge_bench::console::{self, Verbosity};
use sledge_bench::report;
use sledge_bench::report::{ReportRun, RunContext, Session};
use sledge_bench::runner::RunOutcome;
use sledge_judge::eval::{RunData, RunResult, StepOutcome, Verdict};
use sledge_judge::plan::RunPlan;

use crate::stdout::out;

/// What the reports of a command say about the whole session.
pub struct Reports {
    pub json: bool,
    pub junit: Option<PathBuf>,
    /// Campaign name, or the sequence.
    pub suite: String,
    pub started: u64,
    /// New recordings: plot each beside its file and name both (not replay).
    pub plots: bool,
}

/// Reports the runs; `stopped` says why later runs did not start (a bench
/// error: exit 2 whatever the verdicts).
pub fn finish_results(runs: Vec<Judged>, reports: &Reports, stopped: Option<&str>) -> Result<i32> {
    let mut session = Session::ending_now(&reports.suite, reports.started);
    session.stopped = stopped.map(str::to_string);
    session.interrupted = crate::signals::interrupted();
    let results: Vec<RunResult> = runs.iter().map(|(r, _)| r.result.clone()).collect();
    // The exit code is the one every report states.
    let code = session.exit_code(&results);
    emit_report(runs, reports, &session)?;
    if let Some(why) = stopped {
        sledge_bench::note!("error: {why}");
    }
    Ok(code)
}

/// A judged run with its context, and the data for its plot.
pub type Judged = (ReportRun, Option<RunData>);

/// `Ran` with what the reports say about it.
pub fn judged(o: RunOutcome) -> Judged {
    let ctx = RunContext {
        run_id: o.recording.as_deref().and_then(run_id),
        device_s: RunContext::device_time_s(&o.result, &o.data),
        recording: o.recording,
        plot: None,
        started_unix_ns: Some(o.started_unix_ns),
        wall_s: Some(o.wall_s),
        device: o.device,
    };
    (
        ReportRun {
            result: o.result,
            ctx,
        },
        Some(o.data),
    )
}

/// A recording judged again: no run of this process, the file its record.
pub fn rejudged(result: RunResult, data: RunData, recording: &Path) -> Judged {
    let ctx = RunContext {
        run_id: run_id(recording),
        device_s: RunContext::device_time_s(&result, &data),
        recording: Some(recording.to_path_buf()),
        device: data.hello.as_ref().map(report::DeviceIdentity::from_hello),
        ..RunContext::default()
    };
    (ReportRun { result, ctx }, Some(data))
}

pub fn run_id(recording: &Path) -> Option<String> {
    recording
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
}

/// The suite the reports name: the campaign's name (its file stem when it
/// cannot be read), or the sequence.
pub fn suite_name(
    sequence: Option<&str>,
    campaign: Option<&Path>,
    loaded: Option<&sledge_judge::campaign::Campaign>,
) -> String {
    match (campaign, sequence) {
        (Some(path), _) => loaded.map(|c| c.name.clone()).unwrap_or_else(|| {
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "campaign".into())
        }),
        (None, Some(seq)) => seq.to_string(),
        (None, None) => "sledge-bench".into(),
    }
}

/// The judged result of a plan that never ran: `error`, every step unsent.
pub fn error_run(plan: &RunPlan, why: &str) -> Judged {
    let data = RunData {
        bench_error: Some(why.to_string()),
        step_outcomes: (0..plan.steps.len() as u32)
            .map(StepOutcome::not_sent)
            .collect(),
        ..RunData::default()
    };
    let mut result = sledge_judge::eval::evaluate(plan, &data, &plan.limits);
    // Nothing ran, so nothing was measured (no "0 faults: pass" row).
    result.measurements.clear();
    (
        ReportRun {
            result,
            ctx: RunContext::default(),
        },
        None,
    )
}

/// A JUnit report with one error case when not even the plans could be made.
pub fn write_junit_error(path: Option<&Path>, suite: &str, started: u64, why: &str) {
    let Some(path) = path else { return };
    let xml = report::junit_bench_error(suite, why, &Session::ending_now(suite, started));
    if let Err(e) = xml.map_err(anyhow::Error::from).and_then(|x| {
        std::fs::write(path, x).with_context(|| format!("writing {}", path.display()))
    }) {
        sledge_bench::note!("error: JUnit report: {e:#}");
    }
}

/// The evaluator's report: SVG plots beside their recordings and JUnit
/// first (they must exist even if nobody reads stdout), then tables (or
/// JSON) on stdout.
pub fn emit_report(runs: Vec<Judged>, reports: &Reports, session: &Session) -> Result<()> {
    let mut runs_out = Vec::with_capacity(runs.len());
    for (mut run, data) in runs {
        if let (true, Some(d), Some(rec)) = (reports.plots, &data, &run.ctx.recording) {
            match write_plot_beside(rec, &run.result, d) {
                Ok(p) => run.ctx.plot = Some(p),
                Err(e) => {
                    sledge_bench::note!("warning: plot for {}: {e}", run.result.plan.run_name)
                }
            }
        }
        runs_out.push(run);
    }
    let runs = runs_out;
    if let Some(path) = &reports.junit {
        let xml = report::to_junit(&runs, session)?;
        std::fs::write(path, xml).with_context(|| format!("writing {}", path.display()))?;
    }
    if reports.json {
        out(&format!("{}\n", report::to_json_string(&runs, session)))?;
    } else {
        if !console::quiet() {
            // What was tested: device kind, build id, board, port.
            out(&report::device_header(&runs))?;
        }
        let results: Vec<RunResult> = runs.iter().map(|r| r.result.clone()).collect();
        out(&text_report(
            &results,
            console::verbosity(),
            console::color_stdout(),
        ))?;
    }
    // Paths on stderr so stdout stays a clean report (or clean JSON): every
    // one for a single run or with --verbose, else where they all went.
    let many = runs.len() > 1;
    if console::quiet() {
        // The counts alone.
    } else if many && !console::verbose() {
        let recorded = runs.iter().filter(|r| r.ctx.recording.is_some()).count();
        let folder = runs
            .iter()
            .find_map(|r| r.ctx.recording.as_deref().and_then(Path::parent));
        if let (true, Some(dir)) = (reports.plots && recorded > 0, folder) {
            sledge_bench::note!(
                "{recorded} recordings and their plots in {} (--verbose names each)",
                dir.display()
            );
        }
    } else {
        for run in runs.iter().filter(|_| reports.plots) {
            if let Some(p) = &run.ctx.recording {
                sledge_bench::note!("recording: {}", p.display());
            }
        }
        for run in &runs {
            if let Some(p) = &run.ctx.plot {
                sledge_bench::note!("plot: {}", p.display());
            }
        }
    }
    Ok(())
}

/// Campaign runs that did not pass whose failed measurements are tabled by
/// default; the others get a line each.
const FAILURE_TABLES: usize = 3;

/// What stdout says about judged runs. One run: its measurement table and
/// the counts. Several (a campaign): the failed measurements of the first
/// runs that did not pass, a line for each later one, and the counts (each
/// run has had its line on stderr as it finished). `-q`: the counts;
/// `--verbose`: every table and the summary table (a row per run).
/// Nothing judged: nothing (the error says why, not "0 passed, 0 failed,
/// 0 errors").
pub fn text_report(results: &[RunResult], verbosity: Verbosity, color: bool) -> String {
    let mut text = String::new();
    if results.is_empty() {
        return text;
    }
    let many = results.len() > 1;
    match verbosity {
        Verbosity::Quiet => {}
        Verbosity::Verbose => {
            for r in results {
                text += &format!("{}\n", report::measurements_table(r, color));
            }
        }
        Verbosity::Normal if !many => {
            text += &format!("{}\n", report::measurements_table(&results[0], color));
        }
        Verbosity::Normal => {
            let failed: Vec<&RunResult> = results
                .iter()
                .filter(|r| r.verdict != Verdict::Pass)
                .collect();
            for r in failed.iter().take(FAILURE_TABLES) {
                text += &format!("{}\n", report::failed_measurements_table(r, color));
            }
            if failed.len() > FAILURE_TABLES {
                text += &format!(
                    "{} more runs did not pass (--verbose shows their tables):\n",
                    failed.len() - FAILURE_TABLES
                );
                for r in &failed[FAILURE_TABLES..] {
                    let n = r.failed_measurements().count();
                    let why = match (r.errors.first(), n) {
                        (Some(e), _) => e.clone(),
                        (None, 1) => "1 measurement failed".into(),
                        (None, n) => format!("{n} measurements failed"),
                    };
                    text += &format!("  {}: {} ({why})\n", r.plan.run_name, r.verdict.as_str());
                }
                text += "\n";
            }
        }
    }
    if verbosity == Verbosity::Verbose {
        text += &format!("{}\n", report::summary_table(results, color));
    } else {
        text += &format!("{}\n", report::counts_line(results));
    }
    text
}

/// `RECORDING.svg`, created exclusively (a recording's name is unique).
pub fn write_plot_beside(recording: &Path, r: &RunResult, d: &RunData) -> std::io::Result<PathBuf> {
    use std::io::Write;
    let path = recording.with_extension("svg");
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&path)?;
    f.write_all(report::speed_plot_svg(r, d).as_bytes())?;
    Ok(path)
}
