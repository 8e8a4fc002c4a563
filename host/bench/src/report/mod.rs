//! Reports of judged runs: terminal table with progress, JSON, JUnit XML,
//! SVG speed plots, and the process exit code.

pub(crate) mod chart;
mod identity;
mod json;
mod junit;
mod marks;
mod plot;
mod progress;
mod table;

pub use identity::{
    kind_name, merged_properties, usb_of, DeviceIdentity, PlantSettings, UsbIdentity,
};
pub use json::{report_schema, to_json, to_json_string, Report, SCHEMA_PATH, SCHEMA_VERSION};
pub use junit::{junit_bench_error, to_junit, JUnitError};
pub use plot::{plot_file_name, speed_plot_svg, write_plot};
pub use progress::Progress;
pub use table::{
    counts_line, device_header, failed_measurements_table, measurements_table, summary_table,
};

use std::path::PathBuf;

/// Host version and git revision, for reports and the run record.
pub fn host_version() -> (String, String) {
    (
        env!("CARGO_PKG_VERSION").to_string(),
        env!("SLEDGE_GIT_REV").to_string(),
    )
}

use sledge_judge::eval::{RunData, RunResult, Verdict};

/// The program that wrote a report.
#[derive(
    Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize, schemars::JsonSchema,
)]
pub struct Tool {
    pub name: String,
    pub version: String,
    /// Git revision the binary was built from (`unknown` outside a checkout).
    pub git_revision: String,
}

impl Tool {
    pub fn this() -> Tool {
        let (version, git_revision) = host_version();
        Tool {
            name: "sledge-bench".into(),
            version,
            git_revision,
        }
    }
}

/// One bench session (a `run` or `replay` command): what the reports say
/// about all runs together.
#[derive(Debug, Clone)]
pub struct Session {
    /// Campaign name, or the sequence of a single run.
    pub suite: String,
    pub started_unix_ns: u64,
    pub duration_s: f64,
    pub hostname: String,
    pub tool: Tool,
    /// Why the session ended before every planned run was judged (a run
    /// that could not record, a cancelled job, a signal): an error.
    pub stopped: Option<String>,
    /// Ctrl-C or SIGTERM ended it: exit 130 once the reports are out.
    pub interrupted: bool,
}

impl Session {
    /// The session's verdict: the worst run's, but never a pass when it
    /// stopped early or judged no run at all.
    pub fn verdict(&self, results: &[RunResult]) -> Verdict {
        let v = overall(results);
        if self.stopped.is_some() || results.is_empty() {
            Verdict::worst([v, Verdict::Error])
        } else {
            v
        }
    }

    /// The process's exit code for these runs (what every report says).
    pub fn exit_code(&self, results: &[RunResult]) -> i32 {
        if self.interrupted {
            130
        } else {
            self.verdict(results).exit_code()
        }
    }

    /// A session named `suite` that started at `started_unix_ns` and ends now.
    pub fn ending_now(suite: &str, started_unix_ns: u64) -> Session {
        let now = sledge_link::HostClock::default().now_ns();
        Session {
            suite: suite.into(),
            started_unix_ns,
            duration_s: now.saturating_sub(started_unix_ns) as f64 / 1e9,
            hostname: hostname(),
            tool: Tool::this(),
            stopped: None,
            interrupted: false,
        }
    }
}

/// This machine's name (kernel hostname), `localhost` if unreadable.
pub fn hostname() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "localhost".into())
}

/// Where a run's evidence is and how long it took.
#[derive(Debug, Clone, Default)]
pub struct RunContext {
    /// The recording's file stem.
    pub run_id: Option<String>,
    pub recording: Option<PathBuf>,
    pub plot: Option<PathBuf>,
    pub started_unix_ns: Option<u64>,
    /// Wall-clock duration, s.
    pub wall_s: Option<f64>,
    /// Device time covered by the telemetry, s.
    pub device_s: Option<f64>,
    /// The device the run was judged on (none if it never said `Hello`).
    pub device: Option<DeviceIdentity>,
}

impl RunContext {
    /// The device time the run's telemetry covers.
    pub fn device_time_s(result: &RunResult, data: &RunData) -> Option<f64> {
        let first = data.telemetry.first()?.tick;
        let last = data.telemetry.last()?.tick;
        Some(f64::from(last.wrapping_sub(first)) * result.tick_s)
    }
}

/// A judged run with its context: what the reports are made of.
#[derive(Debug, Clone)]
pub struct ReportRun {
    pub result: RunResult,
    pub ctx: RunContext,
}

/// The devices of the runs (those that said `Hello`).
pub fn devices(runs: &[ReportRun]) -> Vec<&DeviceIdentity> {
    runs.iter().filter_map(|r| r.ctx.device.as_ref()).collect()
}

/// `2026-12-17T08:57:52.872Z`.
pub fn iso8601(unix_ns: u64) -> String {
    sledge_record::iso8601_utc(unix_ns)
}

/// The worst verdict over all runs (`Pass` for none).
pub fn overall(results: &[RunResult]) -> Verdict {
    Verdict::worst(results.iter().map(|r| r.verdict))
}

/// Exit code for a set of runs: pass 0, fail 1, error 2.
pub fn exit_code(results: &[RunResult]) -> i32 {
    overall(results).exit_code()
}

/// Names of the measurements that did not pass, or the errors, in one line.
pub(crate) fn problems(result: &RunResult) -> String {
    if !result.errors.is_empty() {
        return result.errors.join("; ");
    }
    result
        .failed_measurements()
        .map(|m| format!("{} = {:.3} {}", m.name, m.value, m.unit))
        .collect::<Vec<_>>()
        .join("; ")
}

#[cfg(test)]
pub(crate) mod fixtures {
    use sledge_judge::eval::synth::{run_data, SynthConfig};
    use sledge_judge::eval::{evaluate, Limits, RunData, RunResult};
    use sledge_judge::plan::controller_preset;
    use sledge_judge::sequences::builtin;

    /// The three runs of [`three_results`] with a context.
    pub fn three_runs() -> Vec<super::ReportRun> {
        let names = ["pass", "fail", "error"];
        three_results()
            .into_iter()
            .zip(names)
            .map(|((result, data), name)| super::ReportRun {
                ctx: super::RunContext {
                    run_id: Some(name.into()),
                    recording: Some(format!("rec/{name}.mcap").into()),
                    plot: Some(format!("rec/{name}.svg").into()),
                    started_unix_ns: Some(1_797_494_400_000_000_000),
                    wall_s: Some(1.5),
                    device_s: super::RunContext::device_time_s(&result, &data),
                    device: Some(super::identity::tests::emulated()),
                },
                result,
            })
            .collect()
    }

    pub fn session() -> super::Session {
        super::Session {
            suite: "campaign quick".into(),
            // 2026-12-17T08:00:00Z
            started_unix_ns: 1_797_494_400_000_000_000,
            duration_s: 4.5,
            hostname: "bench-host".into(),
            tool: super::Tool::this(),
            stopped: None,
            interrupted: false,
        }
    }

    /// A passing, a failing (25 % oscillation) and an erroring run.
    pub fn three_results() -> Vec<(RunResult, RunData)> {
        let c = controller_preset("pi-anti-windup").unwrap();
        let pass = builtin("fast-travel", "pi-anti-windup", c)
            .unwrap()
            .remove(0);
        let mut fail = builtin("slow-travel", "pi-anti-windup", c)
            .unwrap()
            .remove(0);
        fail.run_name = "oscillating".into();
        let mut error = pass.clone();
        error.run_name = "lost-link".into();
        let configs = [
            SynthConfig::default(),
            SynthConfig {
                oscillation_fraction: 0.25,
                ..SynthConfig::default()
            },
            SynthConfig::default(),
        ];
        [pass, fail, error]
            .into_iter()
            .zip(configs)
            .map(|(plan, cfg)| {
                let mut data = run_data(&plan, cfg);
                if plan.run_name == "lost-link" {
                    data.bench_error = Some("link lost <after> 3 retries".into());
                }
                (evaluate(&plan, &data, &Limits::default()), data)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_follow_the_worst_run() {
        let runs: Vec<RunResult> = fixtures::three_results().into_iter().map(|r| r.0).collect();
        assert_eq!(
            runs.iter().map(|r| r.verdict).collect::<Vec<_>>(),
            [Verdict::Pass, Verdict::Fail, Verdict::Error]
        );
        assert_eq!(exit_code(&runs[..1]), 0);
        assert_eq!(exit_code(&runs[..2]), 1);
        assert_eq!(exit_code(&runs), 2);
        assert_eq!(exit_code(&[]), 0);
        assert!(problems(&runs[1]).contains("oscillation"));
        assert!(problems(&runs[2]).contains("link lost"));
    }
}
