//! Why a run failed, as points in time: every failed measurement is traced
//! back to the tick(s) the judge found it at (the move's reversal ticks,
//! its end-stop contact, the samples outside the band, …), so the run plot
//! can mark it there and name it in the legend.

use sledge_judge::eval::{Measurement, MoveAnalysis, RunData, RunResult, Verdict};
use sledge_protocol::{EventKind, Telemetry};

/// The kinds of failure a plot marks, in legend order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum MarkKind {
    /// Samples outside the oscillation band (`oscillation`, `overshoot`).
    Band,
    /// Too fast into the slot window (`arrival_speed`).
    Arrival,
    /// Slot window reached too late (`travel_time`).
    TravelTime,
    /// Faster than the braking reference (`braking_excess`).
    Braking,
    /// Backed off before the slot (`reversals`).
    Reversal,
    /// Against an end stop (`end_stop_contact`).
    EndStop,
    /// Too far past the slot (`slot_overshoot`).
    SlotOvershoot,
    /// Not at rest where or when it should be (`rest_error`, `settled`, …).
    Rest,
    /// Clamps engaged too fast, or not refused (`clamp_*`).
    Clamp,
    /// A sledge fault (`device_faults`).
    Fault,
    /// Slowed down too late after the glass opened (`glass_slowdown_time`).
    Glass,
}

/// Which panel shows a mark.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Panel {
    Position,
    Speed,
}

impl MarkKind {
    pub fn panel(self) -> Panel {
        match self {
            MarkKind::Reversal | MarkKind::EndStop | MarkKind::SlotOvershoot | MarkKind::Rest => {
                Panel::Position
            }
            _ => Panel::Speed,
        }
    }

    /// The legend's words (limits from the run's own measurements).
    pub fn label(self, r: &RunResult) -> String {
        let limit = |kind: &str| {
            r.measurements
                .iter()
                .find(|m| m.id().kind == kind && m.verdict == Verdict::Fail)
                .and_then(|m| m.high.map(|h| format!("{h} {}", m.unit)))
                .unwrap_or_default()
        };
        match self {
            MarkKind::Band => format!("outside ±{} % band", r.limits.oscillation_max_percent),
            MarkKind::Arrival => {
                format!("arrival faster than {} m/s", r.limits.arrival_speed_max_m_s)
            }
            MarkKind::TravelTime => format!("travel time over {}", limit("travel_time")),
            MarkKind::Braking => "above the braking reference".into(),
            MarkKind::Reversal => "reversal before the slot".into(),
            MarkKind::EndStop => "end-stop contact".into(),
            MarkKind::SlotOvershoot => format!("past the slot by over {}", limit("slot_overshoot")),
            MarkKind::Rest => "not at rest on the slot".into(),
            MarkKind::Clamp => "clamp failure".into(),
            MarkKind::Fault => "device fault".into(),
            MarkKind::Glass => "slow-down after glass opened too late".into(),
        }
    }

    /// The class of its markers in the SVG.
    pub fn class(self) -> &'static str {
        match self {
            MarkKind::Band => "violation band",
            MarkKind::Arrival => "violation arrival",
            MarkKind::TravelTime => "violation travel-time",
            MarkKind::Braking => "violation braking",
            MarkKind::Reversal => "violation reversal",
            MarkKind::EndStop => "violation end-stop",
            MarkKind::SlotOvershoot => "violation slot-overshoot",
            MarkKind::Rest => "violation rest",
            MarkKind::Clamp => "violation clamp",
            MarkKind::Fault => "violation fault",
            MarkKind::Glass => "violation glass",
        }
    }
}

/// One failure at one tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Mark {
    pub kind: MarkKind,
    pub tick: u32,
}

/// Every failure of `r` at its tick(s), and the failed measurements with
/// no tick to mark (as `name = value unit`).
pub fn marks(r: &RunResult, data: &RunData) -> (Vec<Mark>, Vec<String>) {
    let mut out = Vec::new();
    let mut untimed = Vec::new();
    let mut telemetry: Vec<&Telemetry> = data.telemetry.iter().collect();
    telemetry.sort_by_key(|t| t.tick);
    for m in r.measurements.iter().filter(|m| m.verdict == Verdict::Fail) {
        let before = out.len();
        let id = m.id();
        let moves: Vec<&MoveAnalysis> = r
            .moves
            .iter()
            .filter(|mv| id.label == Some(format!("{}->{}", mv.from_slot, mv.to_slot).as_str()))
            .collect();
        let mut push = |kind: MarkKind, tick: u32| out.push(Mark { kind, tick });
        let events = |pred: &dyn Fn(&EventKind) -> bool| -> Vec<u32> {
            data.events
                .iter()
                .filter(|e| pred(&e.kind))
                .map(|e| e.tick)
                .collect()
        };
        match id.kind {
            "oscillation" | "overshoot" | "drop_undershoot" => {
                for mv in &moves {
                    for &t in &mv.violation_ticks {
                        push(MarkKind::Band, t);
                    }
                }
            }
            "arrival_speed" | "travel_time" => {
                let kind = if id.kind == "travel_time" {
                    MarkKind::TravelTime
                } else {
                    MarkKind::Arrival
                };
                for mv in &moves {
                    if let Some(c) = mv.track.as_ref().and_then(|t| t.slot_reached) {
                        push(kind, c.tick.round().clamp(0.0, f64::from(u32::MAX)) as u32);
                    }
                }
            }
            "reversals" => {
                for mv in &moves {
                    for &t in mv.track.iter().flat_map(|t| &t.reversal_ticks) {
                        push(MarkKind::Reversal, t);
                    }
                }
            }
            "end_stop_contact" => {
                for mv in &moves {
                    if let Some(c) = mv.track.as_ref().and_then(|t| t.end_stop) {
                        push(MarkKind::EndStop, c.tick);
                    }
                }
            }
            "slot_overshoot" => {
                for mv in &moves {
                    if let Some(t) = furthest(r, mv, &telemetry) {
                        push(MarkKind::SlotOvershoot, t);
                    }
                }
            }
            "rest_error" | "time_to_rest" | "settled" | "move_completed" => {
                for mv in &moves {
                    let tick = mv
                        .track
                        .as_ref()
                        .and_then(|t| t.rest.map(|r| r.tick))
                        .or_else(|| end_of(r, mv, &telemetry));
                    if let Some(t) = tick {
                        push(MarkKind::Rest, t);
                    }
                }
            }
            "braking_excess" => {
                if let Some(t) = note_tick(m) {
                    push(MarkKind::Braking, t);
                }
            }
            "clamp_engage_speed" | "clamp_engaged" | "clamp_refused" => {
                let ticks = events(&|k| {
                    matches!(
                        k,
                        EventKind::ClampEngaged { .. } | EventKind::ClampRefused { .. }
                    )
                });
                let window = moves.first().map(|mv| window_of(r, mv, &telemetry));
                for t in ticks {
                    if window.is_none_or(|(a, b)| (a..=b).contains(&t)) {
                        push(MarkKind::Clamp, t);
                    }
                }
            }
            "device_faults" => {
                for t in events(&|k| matches!(k, EventKind::Fault { .. })) {
                    push(MarkKind::Fault, t);
                }
            }
            "glass_slowdown_time" => {
                let window = moves.first().map(|mv| window_of(r, mv, &telemetry));
                for t in events(&|k| matches!(k, EventKind::GlassOpened)) {
                    if window.is_none_or(|(a, b)| (a..=b).contains(&t)) {
                        push(MarkKind::Glass, t);
                    }
                }
            }
            _ => {}
        }
        if out.len() == before {
            untimed.push(format!("{} = {:.4} {}", m.name, m.value, m.unit));
        }
    }
    out.sort_by_key(|m| (m.kind, m.tick));
    out.dedup();
    (out, untimed)
}

/// The N of a note's "(tick N)".
fn note_tick(m: &Measurement) -> Option<u32> {
    let note = m.note.as_deref()?;
    let (_, rest) = note.split_once("tick ")?;
    rest.split(|c: char| !c.is_ascii_digit())
        .next()?
        .parse()
        .ok()
}

/// The ticks of a move: from its start to the next move's start (or the data's end).
fn window_of(r: &RunResult, mv: &MoveAnalysis, telemetry: &[&Telemetry]) -> (u32, u32) {
    let start = mv.started_tick.unwrap_or(0);
    let end = end_of(r, mv, telemetry).unwrap_or(u32::MAX);
    (start, end)
}

fn end_of(r: &RunResult, mv: &MoveAnalysis, telemetry: &[&Telemetry]) -> Option<u32> {
    let start = mv.started_tick?;
    r.moves
        .iter()
        .filter_map(|m| m.started_tick)
        .filter(|t| *t > start)
        .min()
        .or_else(|| telemetry.last().map(|t| t.tick))
}

/// The tick the move went furthest in its direction (its overshoot's peak).
fn furthest(r: &RunResult, mv: &MoveAnalysis, telemetry: &[&Telemetry]) -> Option<u32> {
    let (a, b) = window_of(r, mv, telemetry);
    let dir = if mv.to_slot < mv.from_slot { -1 } else { 1 };
    telemetry
        .iter()
        .filter(|t| (a..=b).contains(&t.tick))
        .max_by_key(|t| i64::from(t.position_um) * dir)
        .map(|t| t.tick)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sledge_judge::eval::synth::{run_data, SynthConfig};
    use sledge_judge::eval::{evaluate, Limits};

    pub(crate) fn judged(sequence: &str, cfg: SynthConfig) -> (RunResult, RunData) {
        let c = sledge_judge::plan::controller_preset("pi-anti-windup").unwrap();
        let plan = sledge_judge::sequences::builtin(sequence, "pi-anti-windup", c)
            .unwrap()
            .remove(0);
        let data = run_data(&plan, cfg);
        (evaluate(&plan, &data, &Limits::default()), data)
    }

    #[test]
    fn a_reversal_is_marked_at_its_tick() {
        let (r, data) = judged(
            "slow-travel",
            SynthConfig {
                back_off_m: 0.5e-3,
                ..SynthConfig::default()
            },
        );
        assert_eq!(r.verdict, Verdict::Fail);
        let (marks, untimed) = marks(&r, &data);
        let reversal_ticks: Vec<u32> = r
            .moves
            .iter()
            .flat_map(|m| m.track.iter().flat_map(|t| t.reversal_ticks.clone()))
            .collect();
        assert!(!reversal_ticks.is_empty());
        for t in reversal_ticks {
            assert!(
                marks.contains(&Mark {
                    kind: MarkKind::Reversal,
                    tick: t
                }),
                "{marks:?}"
            );
        }
        assert!(untimed.is_empty(), "{untimed:?}");
    }

    #[test]
    fn a_passing_run_has_no_marks() {
        let (r, data) = judged("fast-travel", SynthConfig::default());
        assert_eq!(r.verdict, Verdict::Pass);
        assert_eq!(marks(&r, &data), (vec![], vec![]));
    }
}
