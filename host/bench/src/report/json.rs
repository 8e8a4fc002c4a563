//! `--json`: one document with every run and every measurement.

use serde_json::{json, Value};

use super::overall;
use crate::eval::RunResult;
use crate::plan::mode_name;

fn number(v: Option<f64>) -> Value {
    // NaN / infinity are not JSON; null says "no value".
    match v {
        Some(v) if v.is_finite() => json!(v),
        _ => Value::Null,
    }
}

fn run_json(r: &RunResult) -> Value {
    json!({
        "run_name": r.plan.run_name,
        "sequence": r.plan.sequence.name(),
        "mode": mode_name(r.plan.mode),
        "controller": r.plan.controller_name,
        "controller_config": r.plan.controller,
        "repetition": r.plan.repetition,
        "plant_seed": r.plan.plant_seed,
        "plant": r.plan.plant,
        "verdict": r.verdict.as_str(),
        "errors": r.errors,
        "notes": r.notes,
        "findings": r.findings,
        "moves": r.moves.iter().map(|m| json!({
            "step": m.step,
            "from_slot": m.from_slot,
            "to_slot": m.to_slot,
            "started_tick": m.started_tick,
            "claimed_finished_tick": m.finished_tick,
            "slot_reached_tick": number(m.track.as_ref().and_then(|t| t.slot_reached).map(|c| c.tick)),
            "rest_tick": m.track.as_ref().and_then(|t| t.rest).map(|r| r.tick),
            "rest_position_m": number(m.track.as_ref().and_then(|t| t.rest).map(|r| r.position_m)),
            "end_stop_tick": m.track.as_ref().and_then(|t| t.end_stop).map(|c| c.tick),
            "travel_time_bound_s": number(m.travel_time_bound_s),
        })).collect::<Vec<_>>(),
        "limits": r.limits,
        "measurements": r.measurements.iter().map(|m| json!({
            "name": m.name,
            "value": number(Some(m.value)),
            "unit": m.unit,
            "low": number(m.low),
            "high": number(m.high),
            "verdict": m.verdict.as_str(),
            "note": m.note,
        })).collect::<Vec<_>>(),
    })
}

/// The whole report as a JSON value.
pub fn to_json(results: &[RunResult]) -> Value {
    let verdict = overall(results);
    json!({
        "verdict": verdict.as_str(),
        "exit_code": verdict.exit_code(),
        "runs": results.iter().map(run_json).collect::<Vec<_>>(),
    })
}

/// Pretty-printed [`to_json`].
pub fn to_json_string(results: &[RunResult]) -> String {
    // Serialising a `Value` cannot fail.
    serde_json::to_string_pretty(&to_json(results)).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::fixtures::three_runs;

    #[test]
    fn document_has_runs_measurements_limits_and_verdicts() {
        let runs: Vec<RunResult> = three_runs().into_iter().map(|r| r.0).collect();
        let doc: Value = serde_json::from_str(&to_json_string(&runs)).unwrap();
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
    }
}
