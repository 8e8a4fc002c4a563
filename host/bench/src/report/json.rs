//! `--json`: one document with every run and every measurement, typed, with
//! its JSON Schema generated from these types (`docs/report.schema.json`).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use sledge_plant::PlantOverrides;
use sledge_protocol::ControllerConfig;

use super::{iso8601, DeviceIdentity, ReportRun, Session, Tool};
use sledge_judge::eval::{Limits, Verdict};
use sledge_judge::plan::mode_name;

/// Version of the document layout; bumped on any incompatible change.
pub const SCHEMA_VERSION: u32 = 2;

/// Where the schema of [`Report`] is shipped, relative to the repository.
pub const SCHEMA_PATH: &str = "docs/report.schema.json";

/// A verdict: `pass` (exit 0), `fail` (1, the sledge missed a demand),
/// `error` (2, the bench could not judge).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum VerdictJson {
    Pass,
    Fail,
    Error,
}

impl From<Verdict> for VerdictJson {
    fn from(v: Verdict) -> Self {
        match v {
            Verdict::Pass => VerdictJson::Pass,
            Verdict::Fail => VerdictJson::Fail,
            Verdict::Error => VerdictJson::Error,
        }
    }
}

/// The whole `--json` document.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[schemars(title = "sledge-bench report")]
pub struct Report {
    /// Layout version of this document ([`SCHEMA_VERSION`]).
    pub schema_version: u32,
    pub tool: Tool,
    /// Host that ran the bench.
    pub hostname: String,
    /// Campaign name, or the sequence for a single run.
    pub suite: String,
    /// Wall-clock start of the session, ISO 8601 UTC.
    pub started: String,
    /// Wall-clock duration of the session, s.
    pub duration_s: f64,
    /// The worst verdict over all runs; `error` when the session stopped
    /// early or judged no run.
    pub verdict: VerdictJson,
    /// Process exit code: 0 pass, 1 fail, 2 error, 130 interrupted.
    pub exit_code: i32,
    /// Why the session ended before every planned run was judged.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The device every run was judged on, when they share one (kind,
    /// firmware, board id and port alike; the plant may differ per run,
    /// see each run's `device`). Absent when the runs differ or none
    /// reached a device.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device: Option<DeviceIdentity>,
    pub runs: Vec<RunJson>,
}

/// One judged run.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct RunJson {
    /// Run id (the recording's file stem), when recorded.
    pub run_id: Option<String>,
    pub run_name: String,
    pub sequence: String,
    /// `slow`, `fast` or `auto`.
    pub mode: String,
    pub controller: String,
    pub controller_config: ControllerConfig,
    pub repetition: u32,
    /// The device the run was judged on: kind, firmware build id and
    /// version, board id, protocol, port and USB identity, plant; absent
    /// when it never said `Hello`.
    pub device: Option<DeviceIdentity>,
    /// Seed of the virtual plant's noise, if the device is virtual.
    pub plant_seed: Option<u64>,
    /// Plant parameter variations of the run (`sledge_plant::PlantOverrides`:
    /// absolute values and `*_scale` factors by name); empty = the base plant.
    #[schemars(with = "std::collections::BTreeMap<String, f64>")]
    pub plant: PlantOverrides,
    pub verdict: VerdictJson,
    /// Why the bench could not judge (non-empty iff verdict is `error`).
    pub errors: Vec<String>,
    pub notes: Vec<String>,
    /// The device's claims the measurements contradict (not verdicts).
    pub findings: Vec<String>,
    /// Each move as measured from the track.
    pub moves: Vec<MoveJson>,
    pub limits: Limits,
    pub measurements: Vec<MeasurementJson>,
    /// The MCAP recording of the run.
    pub recording: Option<String>,
    /// The SVG speed plot of the run.
    pub plot: Option<String>,
    /// Wall-clock start of the run, ISO 8601 UTC.
    pub started: Option<String>,
    /// Wall-clock duration of the run, s.
    pub duration_s: Option<f64>,
    /// Device time covered by the run's telemetry, s.
    pub device_time_s: Option<f64>,
}

/// One move of a run, measured from the telemetry track (ticks are device
/// control periods).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct MoveJson {
    /// Index of the plan step.
    pub step: u32,
    pub from_slot: u8,
    pub to_slot: u8,
    pub started_tick: Option<u32>,
    /// When the firmware said `MoveFinished`.
    pub claimed_finished_tick: Option<u32>,
    /// When the measured position entered the slot band (interpolated).
    pub slot_reached_tick: Option<f64>,
    /// When the sledge came to rest, and where.
    pub rest_tick: Option<u32>,
    pub rest_position_m: Option<f64>,
    /// Contact with an end stop, if any.
    pub end_stop_tick: Option<u32>,
    /// Fastest possible travel at the 14 V supply (model), s.
    pub travel_time_bound_s: Option<f64>,
}

/// One measurement against its limits.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct MeasurementJson {
    pub name: String,
    /// `null` when the value is not a finite number.
    pub value: Option<f64>,
    pub unit: String,
    /// Lowest passing value (inclusive), if any.
    pub low: Option<f64>,
    /// Highest passing value (inclusive), if any.
    pub high: Option<f64>,
    pub verdict: VerdictJson,
    pub note: Option<String>,
}

fn finite(v: Option<f64>) -> Option<f64> {
    v.filter(|v| v.is_finite())
}

fn run_json(run: &ReportRun) -> RunJson {
    let r = &run.result;
    let c = &run.ctx;
    RunJson {
        run_id: c.run_id.clone(),
        run_name: r.plan.run_name.clone(),
        sequence: r.plan.sequence.name(),
        mode: mode_name(r.plan.mode).to_string(),
        controller: r.plan.controller_name.clone(),
        controller_config: r.plan.controller,
        repetition: r.plan.repetition,
        device: c.device.clone(),
        plant_seed: r.plan.plant_seed,
        plant: r.plan.plant.clone(),
        verdict: r.verdict.into(),
        errors: r.errors.clone(),
        notes: r.notes.clone(),
        findings: r.findings.clone(),
        moves: r
            .moves
            .iter()
            .map(|m| {
                let track = m.track.as_ref();
                MoveJson {
                    step: m.step,
                    from_slot: m.from_slot,
                    to_slot: m.to_slot,
                    started_tick: m.started_tick,
                    claimed_finished_tick: m.finished_tick,
                    slot_reached_tick: finite(track.and_then(|t| t.slot_reached).map(|c| c.tick)),
                    rest_tick: track.and_then(|t| t.rest).map(|r| r.tick),
                    rest_position_m: finite(track.and_then(|t| t.rest).map(|r| r.position_m)),
                    end_stop_tick: track.and_then(|t| t.end_stop).map(|c| c.tick),
                    travel_time_bound_s: finite(m.travel_time_bound_s),
                }
            })
            .collect(),
        limits: r.limits,
        measurements: r
            .measurements
            .iter()
            .map(|m| MeasurementJson {
                name: m.name.clone(),
                value: finite(Some(m.value)),
                unit: m.unit.clone(),
                low: finite(m.low),
                high: finite(m.high),
                verdict: m.verdict.into(),
                note: m.note.clone(),
            })
            .collect(),
        recording: c.recording.as_ref().map(|p| p.display().to_string()),
        plot: c.plot.as_ref().map(|p| p.display().to_string()),
        started: c.started_unix_ns.map(iso8601),
        duration_s: finite(c.wall_s),
        device_time_s: finite(c.device_s),
    }
}

/// The device all runs share, without the plant (which may vary by run).
fn common_device(runs: &[ReportRun]) -> Option<DeviceIdentity> {
    let strip = |d: &DeviceIdentity| DeviceIdentity {
        plant: None,
        ..d.clone()
    };
    let first = strip(runs.first()?.ctx.device.as_ref()?);
    runs.iter()
        .all(|r| r.ctx.device.as_ref().map(strip).as_ref() == Some(&first))
        .then_some(first)
}

/// The whole report.
pub fn to_json(runs: &[ReportRun], session: &Session) -> Report {
    let results: Vec<_> = runs.iter().map(|r| r.result.clone()).collect();
    let verdict = session.verdict(&results);
    Report {
        schema_version: SCHEMA_VERSION,
        tool: session.tool.clone(),
        hostname: session.hostname.clone(),
        suite: session.suite.clone(),
        started: iso8601(session.started_unix_ns),
        duration_s: session.duration_s,
        verdict: verdict.into(),
        exit_code: session.exit_code(&results),
        error: session.stopped.clone(),
        device: common_device(runs),
        runs: runs.iter().map(run_json).collect(),
    }
}

/// Pretty-printed [`to_json`].
pub fn to_json_string(runs: &[ReportRun], session: &Session) -> String {
    // Plain data with string keys: serialising cannot fail.
    serde_json::to_string_pretty(&to_json(runs, session)).unwrap_or_default()
}

/// The JSON Schema of [`Report`] (what `docs/report.schema.json` holds).
pub fn report_schema() -> serde_json::Value {
    schemars::generate::SchemaSettings::draft2020_12()
        .into_generator()
        .into_root_schema_for::<Report>()
        .to_value()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::fixtures::{session, three_runs};
    use serde_json::Value;

    #[test]
    fn document_has_runs_measurements_limits_and_verdicts() {
        let runs = three_runs();
        let doc: Value = serde_json::from_str(&to_json_string(&runs, &session())).unwrap();
        assert_eq!(doc["schema_version"], SCHEMA_VERSION);
        assert_eq!(doc["tool"]["name"], "sledge-bench");
        assert_eq!(doc["verdict"], "error");
        assert_eq!(doc["exit_code"], 2);
        let list = doc["runs"].as_array().unwrap();
        assert_eq!(list.len(), 3);
        assert_eq!(list[0]["verdict"], "pass");
        assert_eq!(list[1]["verdict"], "fail");
        assert_eq!(list[2]["verdict"], "error");
        assert!(list[2]["errors"][0].as_str().unwrap().contains("link lost"));
        let osc = list[1]["measurements"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["name"] == "oscillation[1->6]")
            .unwrap();
        assert_eq!(osc["unit"], "%");
        assert_eq!(osc["high"], 10.0);
        assert_eq!(osc["low"], Value::Null);
        assert_eq!(osc["verdict"], "fail");
        assert!(osc["value"].as_f64().unwrap() > 20.0);
        let travel = &list[0]["measurements"][0];
        assert_eq!(travel["name"], "travel_time[1->6]");
        assert_eq!(travel["high"], 0.8);
        assert_eq!(
            list[0]["controller_config"],
            serde_json::to_value(sledge_core::presets::PI_ANTI_WINDUP).unwrap()
        );
        assert_eq!(list[0]["recording"], "rec/pass.mcap");
        assert_eq!(list[0]["started"], "2026-12-17T08:00:00.000Z");
        // What was tested, per run and for the session.
        assert_eq!(list[0]["device"]["kind"], "emulated-board");
        assert_eq!(list[0]["device"]["firmware_build_id"], "1a2b3c4d");
        assert_eq!(list[0]["device"]["plant"]["seed"], 7);
        assert_eq!(doc["device"]["board_id"], "000000f1");
        assert_eq!(doc["device"]["plant"], Value::Null);
        // Typed readers get the document back.
        let back: Report = serde_json::from_value(doc).unwrap();
        assert_eq!(back.runs.len(), 3);
    }

    /// `docs/report.schema.json` is generated from [`Report`]; regenerate it
    /// with `SLEDGE_WRITE_SCHEMA=1 cargo test -p sledge-bench --lib report_schema`.
    #[test]
    fn report_schema_in_docs_is_the_generated_one() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../..")
            .join(SCHEMA_PATH);
        let generated = serde_json::to_string_pretty(&report_schema()).unwrap() + "\n";
        if std::env::var_os("SLEDGE_WRITE_SCHEMA").is_some() {
            std::fs::write(&path, &generated).unwrap();
        }
        let shipped = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            shipped == generated,
            "{} is not the schema of the current types; regenerate it with \
             SLEDGE_WRITE_SCHEMA=1 cargo test -p sledge-bench --lib report_schema",
            path.display()
        );
    }
}
