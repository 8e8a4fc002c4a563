//! Clamp verdicts: requests at rest, requests mid-move, and every
//! engagement in the run.

use sledge_protocol::{EventKind, Flags, NackReason};

use super::{m_s, Judge, Measurement, Reply, StepOutcome, Verdict};
use crate::plan::{ClampExpectation, DuringAction, Step};

impl Judge<'_> {
    pub(super) fn during_clamp(
        &mut self,
        index: u32,
        label: &str,
        outcome: &StepOutcome,
        start: u32,
        finish: u32,
    ) {
        let Some(during) = self.during_of(index) else {
            return;
        };
        if during.action != DuringAction::Clamp {
            return;
        }
        let Some(recorded) = outcome.during else {
            self.errors
                .push(format!("move {label}: mid-move clamp request not recorded"));
            return;
        };
        // What the device did with the request, from its own events: the
        // host's tick only says when the request was sent, and a device
        // running faster than real time may act on it much later.
        let sent_tick = recorded.tick.unwrap_or(start);
        let after = self
            .timeline
            .events_in(sent_tick, outcome.end_tick.unwrap_or(u32::MAX));
        let refused_event = after.iter().find_map(|e| match e.kind {
            EventKind::ClampRefused { speed_um_s } => Some(m_s(speed_um_s).abs()),
            _ => None,
        });
        let engaged = after.iter().find_map(|e| match e.kind {
            EventKind::ClampEngaged { speed_um_s } => Some((e.tick, m_s(speed_um_s).abs())),
            _ => None,
        });
        let sent_speed = self
            .timeline
            .sample_at(sent_tick)
            .map(|t| m_s(t.speed_um_s).abs());
        let limit = self.limits.clamp_speed_max_m_s;
        let name = format!("clamp_refused[{label}]");
        let refused = |note: String| {
            Measurement::check(name.clone(), 1.0, "bool", Some(1.0), None).with_note(note)
        };
        match recorded.reply {
            Reply::NoReply | Reply::NotSent => self
                .errors
                .push(format!("move {label}: mid-move clamp request unanswered")),
            Reply::Nack(reason) => {
                let speed = match reason {
                    NackReason::SpeedTooHigh { speed_um_s } => Some(m_s(speed_um_s).abs()),
                    _ => refused_event.or(sent_speed),
                };
                let speed = speed.map_or_else(|| "?".to_string(), |v| format!("{v:.3}"));
                let m = refused(format!("refused ({reason:?}) at {speed} m/s"));
                self.measurements.push(m);
            }
            Reply::Ack => match engaged {
                Some((tick, speed)) if speed >= limit => self.measurements.push(
                    Measurement::check(name.clone(), 0.0, "bool", Some(1.0), None).with_note(
                        format!("clamps engaged at {speed:.3} m/s (tick {tick})"),
                    ),
                ),
                Some((tick, speed)) => self.errors.push(format!(
                    "{name}: the device acted on the request at tick {tick} (move finished at {finish}), engaging at {speed:.3} m/s, below {limit} m/s: refusal not tested"
                )),
                None => match refused_event {
                    Some(speed) => {
                        let m = refused(format!("ClampRefused at {speed:.3} m/s"));
                        self.measurements.push(m);
                    }
                    None => self.errors.push(format!(
                        "{name}: acknowledged, but neither ClampEngaged nor ClampRefused followed"
                    )),
                },
            },
        }
    }

    pub(super) fn judge_clamp(
        &mut self,
        index: u32,
        expect: ClampExpectation,
        outcome: &StepOutcome,
    ) {
        let at = self
            .slot
            .map_or_else(|| "slot ?".to_string(), |s| format!("slot {s}"));
        let (from, to) = Self::window(outcome);
        let events = self.timeline.events_in(from, to);
        let engaged = events.iter().find_map(|e| match e.kind {
            EventKind::ClampEngaged { speed_um_s } => Some(speed_um_s),
            _ => None,
        });
        let refused_speed = events.iter().find_map(|e| match e.kind {
            EventKind::ClampRefused { speed_um_s } => Some(speed_um_s),
            _ => None,
        });
        let limit = self.limits.clamp_speed_max_m_s;
        match (expect, outcome.reply) {
            (_, Reply::NoReply | Reply::NotSent) | (_, Reply::Nack(NackReason::Faulted { .. })) => {
                let step = Step::Clamp {
                    expect,
                    timeout_ms: 0,
                };
                self.reply_error(index, &step, outcome.reply);
            }
            (ClampExpectation::Engage, Reply::Ack) => match (engaged, refused_speed) {
                (Some(speed), _) => self.measurements.push(Measurement::check(
                    format!("clamp_engage_speed[{at}]"),
                    m_s(speed).abs(),
                    "m/s",
                    None,
                    Some(limit),
                )),
                (None, Some(speed)) => self.measurements.push(
                    Measurement::check(
                        format!("clamp_engaged[{at}]"),
                        0.0,
                        "bool",
                        Some(1.0),
                        None,
                    )
                    .with_note(format!("refused at {:.3} m/s", m_s(speed).abs())),
                ),
                (None, None) => {
                    // Already clamped (no new event): the telemetry flag tells.
                    let flagged = self
                        .timeline
                        .telemetry_in(from, to)
                        .iter()
                        .find(|t| t.flags.contains(Flags::CLAMPS_ENGAGED))
                        .copied();
                    match flagged {
                        Some(t) => self.measurements.push(
                            Measurement::check(
                                format!("clamp_engage_speed[{at}]"),
                                m_s(t.speed_um_s).abs(),
                                "m/s",
                                None,
                                Some(limit),
                            )
                            .with_note("from telemetry (no ClampEngaged event)"),
                        ),
                        None => self.errors.push(format!(
                            "clamp at {at} (step {index}): acknowledged but no ClampEngaged event"
                        )),
                    }
                }
            },
            (ClampExpectation::Engage, Reply::Nack(reason)) => self.measurements.push(
                Measurement::check(format!("clamp_engaged[{at}]"), 0.0, "bool", Some(1.0), None)
                    .with_note(format!("refused: {reason:?}")),
            ),
            (ClampExpectation::Refuse, reply) => {
                let refused = matches!(reply, Reply::Nack(_)) || refused_speed.is_some();
                self.measurements.push(
                    Measurement::check(
                        format!("clamp_refused[{at}]"),
                        if refused && engaged.is_none() {
                            1.0
                        } else {
                            0.0
                        },
                        "bool",
                        Some(1.0),
                        None,
                    )
                    .with_note(format!("reply {reply:?}")),
                );
            }
        }
    }

    /// Safety: every `ClampEngaged` in the run must be below the clamp limit,
    /// whatever step it came from (clamp steps already measured theirs).
    pub(super) fn clamp_engagements(&mut self) {
        let limit = self.limits.clamp_speed_max_m_s;
        let fast: Vec<u32> = self
            .timeline
            .events
            .iter()
            .filter_map(|e| match e.kind {
                EventKind::ClampEngaged { speed_um_s } if m_s(speed_um_s).abs() >= limit => {
                    Some(e.tick)
                }
                _ => None,
            })
            .collect();
        let already = self
            .measurements
            .iter()
            .any(|m| m.name.starts_with("clamp_engage_speed") && m.verdict == Verdict::Fail);
        if !fast.is_empty() && !already {
            self.measurements.push(
                Measurement::check(
                    "clamp_engaged_above_limit".to_string(),
                    fast.len() as f64,
                    "count",
                    None,
                    Some(0.0),
                )
                .with_note(format!("at ticks {fast:?}")),
            );
        }
    }
}
