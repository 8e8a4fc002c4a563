//! Per-move measurements: travel, arrival, cruise, glass slowdown.

use sledge_core::model::demands;
use sledge_protocol::{Event, EventKind, Mode, SimCommand, SledgeState, Telemetry};

use super::{
    bench_caused, m_s, CruiseWindow, Judge, Measurement, MoveAnalysis, StepOutcome, Verdict,
    MAX_VIOLATIONS,
};
use crate::plan::{DuringAction, Step};

impl Judge<'_> {
    pub(super) fn move_label(from: Option<u8>, to: u8) -> String {
        match from {
            Some(from) => format!("{from}->{to}"),
            None => format!("?->{to}"),
        }
    }

    pub(super) fn judge_move(
        &mut self,
        index: u32,
        from_slot: Option<u8>,
        to_slot: u8,
        outcome: &StepOutcome,
    ) {
        let (from, to) = Self::window(outcome);
        let timeline = self.timeline;
        let events = timeline.events_in(from, to);
        let started = events.iter().position(
            |e| matches!(e.kind, EventKind::MoveStarted { to_slot: t, .. } if t == to_slot),
        );
        let (start_event, from_slot, start_mode) = match started {
            Some(i) => match events[i].kind {
                EventKind::MoveStarted {
                    from_slot, mode, ..
                } => (events[i], Some(from_slot), mode),
                _ => unreachable!("position matched MoveStarted"),
            },
            None => {
                let label = Self::move_label(from_slot, to_slot);
                if self.faulted {
                    self.notes
                        .push(format!("move {label}: not started, device faulted"));
                } else {
                    self.errors
                        .push(format!("move {label} (step {index}): no MoveStarted event"));
                }
                return;
            }
        };
        let label = Self::move_label(from_slot, to_slot);
        let after_start = &events[started.unwrap_or(0)..];
        let finish = after_start.iter().find_map(|e| match e.kind {
            EventKind::MoveFinished {
                slot,
                arrival_speed_um_s,
                ..
            } if slot == to_slot => Some((e.tick, arrival_speed_um_s)),
            _ => None,
        });
        let mut analysis = MoveAnalysis {
            step: index,
            from_slot: from_slot.unwrap_or(0),
            to_slot,
            started_tick: Some(start_event.tick),
            finished_tick: finish.map(|f| f.0),
            arrival_speed_m_s: finish.map(|f| m_s(f.1).abs()),
            cruise: Vec::new(),
            violation_ticks: Vec::new(),
        };
        let Some((finish_tick, arrival_um_s)) = finish else {
            let bench_fault = after_start.iter().find_map(|e| match e.kind {
                EventKind::Fault { kind } if bench_caused(kind) => Some(kind),
                _ => None,
            });
            if let Some(kind) = bench_fault {
                self.errors.push(format!(
                    "move {label}: stopped by a {kind:?} fault the bench caused"
                ));
            } else if self.faulted {
                self.measurements.push(
                    Measurement::check(
                        format!("move_completed[{label}]"),
                        0.0,
                        "bool",
                        Some(1.0),
                        None,
                    )
                    .with_note("device faulted during the move"),
                );
            } else {
                let why = if outcome.timed_out {
                    " (timed out)"
                } else {
                    ""
                };
                self.errors
                    .push(format!("move {label}: no MoveFinished event{why}"));
            }
            self.moves.push(analysis);
            return;
        };
        let window_events = timeline.events_in(start_event.tick, finish_tick);

        // Travel time against the slowest mode in effect.
        let slow = start_mode == Mode::Slow
            || window_events
                .iter()
                .any(|e| e.kind == EventKind::ModeChanged { mode: Mode::Slow });
        let travel_s = f64::from(finish_tick.wrapping_sub(start_event.tick)) * self.tick_s;
        let limit = if slow {
            self.limits.slow_travel_max_s
        } else {
            self.limits.fast_travel_max_s
        };
        self.measurements.push(
            Measurement::check(
                format!("travel_time[{label}]"),
                travel_s,
                "s",
                None,
                Some(limit),
            )
            .with_note(if slow {
                "slow-mode limit"
            } else {
                "fast-mode limit"
            }),
        );
        self.measurements.push(Measurement::check(
            format!("arrival_speed[{label}]"),
            m_s(arrival_um_s).abs(),
            "m/s",
            None,
            Some(self.limits.arrival_speed_max_m_s),
        ));

        let samples = timeline.telemetry_in(start_event.tick, finish_tick);
        if !self.telemetry_complete(&label, samples, start_event.tick, finish_tick) {
            self.moves.push(analysis);
            return;
        }
        self.cruise(&label, from_slot, to_slot, samples, &mut analysis);

        // Glass opened during this move?
        if let Some(during) = self.during_of(index) {
            if let DuringAction::Sim(SimCommand::SetGlass { open: true }) = during.action {
                self.glass_slowdown(
                    &label,
                    samples,
                    window_events,
                    finish_tick,
                    outcome.end_tick.unwrap_or(u32::MAX),
                );
            }
        }
        self.during_clamp(index, &label, outcome, start_event.tick, finish_tick);
        self.moves.push(analysis);
    }

    pub(super) fn during_of(&self, index: u32) -> Option<crate::plan::During> {
        match self.plan.steps.get(index as usize) {
            Some(Step::MoveTo { during, .. }) => *during,
            _ => None,
        }
    }

    /// Errors (and returns false) when telemetry has a gap in the move.
    pub(super) fn telemetry_complete(
        &mut self,
        label: &str,
        samples: &[&Telemetry],
        start: u32,
        end: u32,
    ) -> bool {
        if samples.is_empty() {
            self.errors.push(format!("move {label}: no telemetry"));
            return false;
        }
        let mut largest = samples[0].tick.saturating_sub(start);
        for pair in samples.windows(2) {
            largest = largest.max(pair[1].tick - pair[0].tick);
        }
        largest = largest.max(end.saturating_sub(samples[samples.len() - 1].tick));
        let gap_s = f64::from(largest) * self.tick_s;
        if gap_s > self.limits.telemetry_gap_max_s {
            self.errors.push(format!(
                "move {label}: telemetry gap of {:.0} ms (limit {:.0} ms)",
                gap_s * 1e3,
                self.limits.telemetry_gap_max_s * 1e3
            ));
            return false;
        }
        true
    }

    pub(super) fn cruise(
        &mut self,
        label: &str,
        from_slot: Option<u8>,
        to_slot: u8,
        samples: &[&Telemetry],
        analysis: &mut MoveAnalysis,
    ) {
        let settle_ticks = (self.limits.oscillation_settle_s / self.tick_s).round() as u32;
        let band = self.limits.oscillation_max_percent / 100.0;
        let mut worst_osc: Option<f64> = None;
        let mut worst_overshoot: Option<f64> = None;
        let mut worst_drop: Option<f64> = None;
        let mut windows = 0;
        let mut short_windows = 0;
        let mut i = 0;
        while i < samples.len() {
            let first = samples[i];
            if first.state != SledgeState::Cruising || first.speed_setpoint_um_s == 0 {
                i += 1;
                continue;
            }
            let reference = first.speed_setpoint_um_s;
            let tolerance = (i64::from(reference).abs() / 100).max(1);
            let mut j = i;
            while j < samples.len()
                && samples[j].state == SledgeState::Cruising
                && (i64::from(samples[j].speed_setpoint_um_s) - i64::from(reference)).abs()
                    <= tolerance
            {
                j += 1;
            }
            let window = &samples[i..j];
            let ref_abs = f64::from(reference).abs();
            let sign = f64::from(reference.signum());
            // Approach direction: the last different reference before the
            // window (a ramp may end on the cruise value a sample early).
            let from_above = samples[..i]
                .iter()
                .rev()
                .map(|t| t.speed_setpoint_um_s)
                .find(|r| (i64::from(*r) - i64::from(reference)).abs() > tolerance)
                .is_some_and(|r| f64::from(r) * sign > ref_abs);
            let mut overshoot: f64 = 0.0;
            let mut osc: Option<f64> = None;
            let judged_from = first.tick.saturating_add(settle_ticks);
            for t in window {
                let ahead = (f64::from(t.speed_um_s) - f64::from(reference)) * sign;
                let beyond = if from_above { -ahead } else { ahead };
                overshoot = overshoot.max(beyond / ref_abs);
                if t.tick >= judged_from {
                    let dev = ahead.abs() / ref_abs;
                    osc = Some(osc.map_or(dev, |o: f64| o.max(dev)));
                    if dev > band && analysis.violation_ticks.len() < MAX_VIOLATIONS {
                        analysis.violation_ticks.push(t.tick);
                    }
                }
            }
            analysis.cruise.push(CruiseWindow {
                start_tick: first.tick,
                judged_from_tick: judged_from,
                end_tick: window[window.len() - 1].tick,
                reference_m_s: m_s(reference),
            });
            windows += 1;
            // The paper's overshoot is a step-response criterion: reaching
            // cruise from below. A drop to a slower cruise (the glass opened)
            // is reported, and judged by the oscillation after settling.
            let worst = if from_above {
                &mut worst_drop
            } else {
                &mut worst_overshoot
            };
            *worst = Some(worst.map_or(overshoot, |w: f64| w.max(overshoot)));
            match osc {
                Some(o) => worst_osc = Some(worst_osc.map_or(o, |w: f64| w.max(o))),
                None => short_windows += 1,
            }
            i = j;
        }
        let distance = from_slot.map(|f| f.abs_diff(to_slot));
        if windows == 0 {
            let msg = format!("move {label}: no cruise phase in telemetry");
            if distance.is_none_or(|d| d >= 3) {
                self.errors.push(msg);
            } else {
                self.notes.push(format!("{msg} (short move)"));
            }
            return;
        }
        if let Some(o) = worst_overshoot {
            self.measurements.push(Measurement::check(
                format!("overshoot[{label}]"),
                o * 100.0,
                "%",
                None,
                Some(self.limits.overshoot_max_percent),
            ));
        }
        if let Some(d) = worst_drop {
            self.measurements.push(
                Measurement::check(
                    format!("drop_undershoot[{label}]"),
                    d * 100.0,
                    "%",
                    None,
                    None,
                )
                .with_note("below the new cruise speed after a drop to a slower mode; informative"),
            );
        }
        match worst_osc {
            Some(o) => self.measurements.push(Measurement::check(
                format!("oscillation[{label}]"),
                o * 100.0,
                "%",
                None,
                Some(self.limits.oscillation_max_percent),
            )),
            None => self.notes.push(format!(
                "move {label}: {short_windows} cruise window(s) shorter than the settle time; oscillation not judged"
            )),
        }
    }

    pub(super) fn glass_slowdown(
        &mut self,
        label: &str,
        samples: &[&Telemetry],
        events: &[&Event],
        finish_tick: u32,
        step_end: u32,
    ) {
        let Some(opened) = events.iter().find(|e| e.kind == EventKind::GlassOpened) else {
            let later = self
                .timeline
                .events_in(finish_tick, step_end)
                .iter()
                .find(|e| e.kind == EventKind::GlassOpened)
                .map(|e| e.tick);
            self.errors.push(match later {
                Some(tick) => format!(
                    "move {label}: the device opened the glass only at tick {tick}, after arriving at {finish_tick}: slowdown not tested"
                ),
                None => format!("move {label}: glass opened but no GlassOpened event"),
            });
            return;
        };
        let slow_band_m_s =
            demands::SLOW_SPEED_M_S * (1.0 + self.limits.oscillation_max_percent / 100.0);
        let name = format!("glass_slowdown_time[{label}]");
        let high = Some(self.limits.glass_slowdown_max_s);
        let slowed = samples
            .iter()
            .find(|t| t.tick >= opened.tick && m_s(t.speed_um_s).abs() <= slow_band_m_s);
        let m = match slowed {
            Some(t) => Measurement::check(
                name,
                f64::from(t.tick - opened.tick) * self.tick_s,
                "s",
                None,
                high,
            ),
            None => Measurement::check(
                name,
                f64::from(finish_tick.saturating_sub(opened.tick)) * self.tick_s,
                "s",
                None,
                high,
            )
            .with_note("never slowed to the slow speed before arrival"),
        };
        // A slowdown that only happens at arrival is not a slowdown.
        let m = if slowed.is_none() {
            Measurement {
                verdict: Verdict::Fail,
                ..m
            }
        } else {
            m
        };
        self.measurements.push(m);
    }
}
