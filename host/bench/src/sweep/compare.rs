//! `sweep --board --compare`: every run on the shipped image and on the
//! host-compiled core, side by side. A run whose outcome differs is listed
//! with its reason: the measurements the two judged differently, with both
//! values, or the error one of them ended in.

use serde::Serialize;
use sledge_judge::eval::{Measurement, Verdict};

use super::{Judged, Outcome, SweepResult, SweepRun};

/// The host core's side of a run.
#[derive(Debug, Clone, Serialize)]
pub struct CoreSide {
    pub outcome: Outcome,
    pub verdict: Verdict,
    pub measurements: Vec<Measurement>,
    pub errors: Vec<String>,
}

impl CoreSide {
    pub fn of(j: Judged) -> Self {
        CoreSide {
            outcome: j.outcome,
            verdict: j.verdict,
            measurements: j.measurements,
            errors: j.errors,
        }
    }
}

/// A run whose outcome on the image is not the core's.
#[derive(Debug, Clone, Serialize)]
pub struct Difference {
    pub index: usize,
    pub run_name: String,
    pub board: Outcome,
    pub core: Outcome,
    /// Why, in one line.
    pub reason: String,
}

/// How many compared runs agree, of how many (`None`: no comparison).
pub fn agreement(r: &SweepResult) -> Option<(usize, usize)> {
    let compared: Vec<&SweepRun> = r.runs.iter().filter(|x| x.core.is_some()).collect();
    if compared.is_empty() {
        return None;
    }
    let agree = compared
        .iter()
        .filter(|x| x.core.as_ref().is_some_and(|c| c.outcome == x.outcome))
        .count();
    Some((agree, compared.len()))
}

/// Every run whose outcome differs, with its reason.
pub fn differences(r: &SweepResult) -> Vec<Difference> {
    r.runs
        .iter()
        .filter_map(|x| {
            let core = x.core.as_ref()?;
            (core.outcome != x.outcome).then(|| Difference {
                index: x.index,
                run_name: x.run_name.clone(),
                board: x.outcome,
                core: core.outcome,
                reason: reason(x, core),
            })
        })
        .collect()
}

fn fmt_value(m: &Measurement) -> String {
    let v = if m.value.is_finite() {
        format!("{:.4}", m.value)
            .trim_end_matches('0')
            .trim_end_matches('.')
            .to_string()
    } else {
        m.value.to_string()
    };
    format!("{v} {} ({})", m.unit, m.verdict.as_str()).replace("  ", " ")
}

fn reason(board: &SweepRun, core: &CoreSide) -> String {
    let mut parts: Vec<String> = Vec::new();
    for m in &board.measurements {
        match core.measurements.iter().find(|c| c.name == m.name) {
            Some(c) if c.verdict != m.verdict => parts.push(format!(
                "{}: image {} vs core {}",
                m.name,
                fmt_value(m),
                fmt_value(c)
            )),
            Some(_) => {}
            None if m.verdict != Verdict::Pass => parts.push(format!(
                "{}: image {}, not measured on the core",
                m.name,
                fmt_value(m)
            )),
            None => {}
        }
    }
    for c in &core.measurements {
        if c.verdict != Verdict::Pass && !board.measurements.iter().any(|m| m.name == c.name) {
            parts.push(format!(
                "{}: core {}, not measured on the image",
                c.name,
                fmt_value(c)
            ));
        }
    }
    for e in &board.errors {
        parts.push(format!("image: {e}"));
    }
    for e in &core.errors {
        parts.push(format!("core: {e}"));
    }
    if parts.is_empty() {
        // Same verdicts, different classification: a bound of the physics
        // explains the failures on one side only.
        parts.push(format!(
            "same measurements' verdicts; the physics explains {} on the image, {} on the core",
            board.outcome.as_str(),
            core.outcome.as_str()
        ));
    }
    parts.join("; ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(name: &str, value: f64, verdict: Verdict) -> Measurement {
        Measurement {
            name: name.into(),
            value,
            unit: "%".into(),
            low: None,
            high: Some(10.0),
            verdict,
            note: None,
        }
    }

    #[test]
    fn a_difference_names_the_measurements_judged_differently() {
        let board = vec![
            m("speed_oscillation[1->6]", 12.5, Verdict::Fail),
            m("overshoot[1->6]", 1.0, Verdict::Pass),
        ];
        let core = CoreSide {
            outcome: Outcome::Pass,
            verdict: Verdict::Pass,
            measurements: vec![
                m("speed_oscillation[1->6]", 8.25, Verdict::Pass),
                m("overshoot[1->6]", 1.0, Verdict::Pass),
            ],
            errors: vec![],
        };
        let run = SweepRun {
            index: 3,
            run_name: "s/p3/x".into(),
            controller: "pi".into(),
            sequence: "fast-travel".into(),
            mode: "fast",
            repetition: 1,
            seed: 0,
            plant: Default::default(),
            swept: vec![],
            outcome: Outcome::Fail,
            verdict: Verdict::Fail,
            bounds: vec![],
            measurements: board,
            errors: vec!["the device stopped: illegal instruction".into()],
            sim_s: 1.0,
            reproduce: String::new(),
            core: Some(core),
        };
        let text = reason(&run, run.core.as_ref().unwrap());
        assert!(
            text.contains("speed_oscillation[1->6]: image 12.5 % (fail) vs core 8.25 % (pass)"),
            "{text}"
        );
        assert!(!text.contains("overshoot"), "{text}");
        assert!(text.contains("image: the device stopped"), "{text}");
    }
}
