//! Per-move measurements: travel, arrival, cruise, glass slowdown.

use sledge_core::model::demands;
use sledge_protocol::{Event, EventKind, Mode, SimCommand, SledgeState, Telemetry};

use super::track::{self, Geometry, Point, Rules};
use super::{
    bench_caused, m_s, CruiseWindow, Judge, Measurement, MoveAnalysis, StepOutcome, Verdict,
    MAX_VIOLATIONS,
};
use crate::physics::Physics;
use crate::plan::{DuringAction, Step};

/// A sledge still moving this long after reaching the slot is judged as
/// not settling (a fail); with less data after the slot it cannot be judged.
const HUNTING_WATCH_S: f64 = 1.0;

/// How late a speed loop may follow the braking reference, periods: the
/// speed estimate lags about one period, the output acts one period after
/// the sample, and the motor current needs about one more (L_a/R_a plus
/// the mechanical response to a step of −14 V).
pub(super) const BRAKING_LAG_TICKS: usize = 3;

/// A move that did not complete: a fail of the sledge, with why.
fn not_completed(label: &str, why: impl Into<String>) -> Measurement {
    Measurement::check(
        format!("move_completed[{label}]"),
        0.0,
        "bool",
        Some(1.0),
        None,
    )
    .with_note(why)
}

/// The firmware's own account of a move (`MoveFinished`).
#[derive(Debug, Clone, Copy)]
pub(super) struct Claim {
    tick: u32,
    travel_s: f64,
    arrival_m_s: f64,
}

/// Encoder counts along the track, m (telemetry positions are whole counts).
pub(super) fn count_m() -> f64 {
    sledge_core::model::metres_per_count()
}

/// How telemetry positions are read: quantised to one encoder count.
pub(super) fn telemetry_rules(limits: &super::Limits, tick_s: f64) -> Rules {
    Rules {
        slot_tolerance_m: limits.slot_tolerance_mm * 1e-3,
        // One count of flicker is not motion.
        still_m: count_m() * 1.01,
        still_ticks: (limits.rest_still_s / tick_s).round() as u32,
        // Within two counts of the stop: against it (the homing reference is
        // itself rounded to a count).
        stop_margin_m: 2.0 * count_m(),
        reversal_m: 2.0 * count_m(),
    }
}

pub(super) fn telemetry_points(samples: &[&Telemetry]) -> Vec<Point> {
    samples
        .iter()
        .map(|t| Point {
            tick: t.tick,
            position_m: f64::from(t.position_um) * 1e-6,
            speed_m_s: m_s(t.speed_um_s),
        })
        .collect()
}

impl Judge<'_> {
    /// The simulation commands in effect at step `index`: the plan's setup
    /// and earlier simulation steps (added mass, layout angle).
    fn sims_until(&self, index: u32) -> Vec<SimCommand> {
        self.plan
            .sim_setup
            .iter()
            .chain(
                self.plan
                    .steps
                    .iter()
                    .take(index as usize)
                    .filter_map(|s| match s {
                        Step::Sim(c) => Some(c),
                        _ => None,
                    }),
            )
            .copied()
            .collect()
    }

    /// The firmware's `MoveFinished`, reported beside the measurements and
    /// cross-checked against them; never judged.
    fn claims(
        &mut self,
        label: &str,
        claim: Claim,
        travel_s: Option<f64>,
        reached: Option<track::Crossing>,
    ) {
        self.measurements.push(
            Measurement::check(
                format!("claimed_travel_time[{label}]"),
                claim.travel_s,
                "s",
                None,
                None,
            )
            .with_note("the firmware's MoveFinished (raised when it brakes to coast onto the slot); not judged"),
        );
        self.measurements.push(
            Measurement::check(
                format!("claimed_arrival_speed[{label}]"),
                claim.arrival_m_s,
                "m/s",
                None,
                None,
            )
            .with_note("the firmware's MoveFinished speed estimate; not judged"),
        );
        if let (Some(t), Some(c)) = (travel_s, reached) {
            let dt = t - claim.travel_s;
            let dv = c.speed_m_s - claim.arrival_m_s;
            if dt.abs() > self.limits.claim_time_margin_s
                || dv.abs() > self.limits.claim_speed_margin_m_s
            {
                self.findings.push(format!(
                    "move {label}: the firmware claims {:.3} s at {:.3} m/s (tick {}), the telemetry shows {t:.3} s at {:.3} m/s (margins {} s, {} m/s)",
                    claim.travel_s, claim.arrival_m_s, claim.tick, c.speed_m_s,
                    self.limits.claim_time_margin_s, self.limits.claim_speed_margin_m_s
                ));
            }
        }
    }

    /// Where the move's measurements end: the next move's start (the runner
    /// starts it only once the sledge is at rest) or the end of the data.
    fn move_window_end(&self, start_tick: u32) -> u32 {
        self.timeline
            .events
            .iter()
            .find(|e| e.tick > start_tick && matches!(e.kind, EventKind::MoveStarted { .. }))
            .map_or(u32::MAX, |e| e.tick.saturating_sub(1))
    }

    /// Travel, arrival, rest, end stops, reversals, from the telemetry; the
    /// firmware's claim beside them.
    #[allow(clippy::too_many_arguments)]
    fn measured(
        &mut self,
        index: u32,
        label: &str,
        to_slot: u8,
        start_tick: u32,
        slow: bool,
        claim: Option<Claim>,
        analysis: &mut MoveAnalysis,
    ) {
        let geometry = Geometry::with_pitch_um(self.slot_pitch_um);
        let rules = telemetry_rules(self.limits, self.tick_s);
        let target_m = geometry.slot_m(to_slot);
        let end = self.move_window_end(start_tick);
        let points = telemetry_points(self.timeline.telemetry_in(start_tick, end));
        let m = track::measure(&points, target_m, &geometry, &rules);
        let tol_mm = self.limits.slot_tolerance_mm;

        // Travel time and arrival speed at the slot band.
        let limit = if slow {
            self.limits.slow_travel_max_s
        } else {
            self.limits.fast_travel_max_s
        };
        let mode_note = if slow {
            "slow-mode limit"
        } else {
            "fast-mode limit"
        };
        let travel_s = m
            .slot_reached
            .map(|c| (c.tick - f64::from(start_tick)) * self.tick_s);
        let name = format!("travel_time[{label}]");
        self.measurements.push(match travel_s {
            Some(t) => Measurement::check(name, t, "s", None, Some(limit)).with_note(format!(
                "MoveStarted to within {tol_mm} mm of the slot (measured position, interpolated); {mode_note}"
            )),
            None => Measurement::check(name, f64::NAN, "s", None, Some(limit))
                .with_note(format!("never within {tol_mm} mm of the slot")),
        });
        let name = format!("arrival_speed[{label}]");
        let high = Some(self.limits.arrival_speed_max_m_s);
        self.measurements.push(match m.slot_reached {
            Some(c) => Measurement::check(name, c.speed_m_s, "m/s", None, high).with_note(format!(
                "measured speed on entering the {tol_mm} mm slot band"
            )),
            None => Measurement::check(name, f64::NAN, "m/s", None, high)
                .with_note("the slot was never reached"),
        });

        // What physics allows this plant: the plan's plant settings (a
        // sweep's or `--plant`'s; none for a board: the paper's plant), its
        // setup and earlier simulation steps.
        let phys = Physics::of(&self.plant, &self.sims_until(index));
        let distance = target_m - points.first().map_or(target_m, |p| p.position_m);
        let dir = distance.signum();
        let bound = track::travel_time_bound_s(
            (distance.abs() - tol_mm * 1e-3).max(0.0),
            phys.force_per_volt_n * phys.supply_v - phys.f_coulomb_n + dir * phys.gravity_n,
            phys.drag_n_per_m_s,
            phys.mass_kg,
        );
        analysis.travel_time_bound_s = Some(bound);
        self.measurements.push(
            Measurement::check(
                format!("travel_time_bound[{label}]"),
                bound,
                "s",
                None,
                None,
            )
            .with_note(
                "shortest time the plant's supply allows for this distance (model, eq. 10 + 16)",
            ),
        );
        if let Some(t) = travel_s {
            if t + self.tick_s < bound {
                self.errors.push(format!(
                    "move {label}: measured travel time {t:.3} s is below the physical bound {bound:.3} s: the bench's data or geometry is wrong"
                ));
            }
        }

        // The firmware's claim, beside the measurement.
        match claim {
            Some(claim) => self.claims(label, claim, travel_s, m.slot_reached),
            None => self.findings.push(format!(
                "move {label}: the firmware never claimed it (no MoveFinished); judged from the telemetry alone"
            )),
        }
        if m.slot_reached.is_none() {
            // The sledge never arrived: a fail of the sledge, with where it
            // ended up.
            let last = points.last();
            let why = match (last, m.rest) {
                (Some(_), Some(r)) if !m.rest_too_short => format!(
                    "never arrived: at rest {:+.2} mm from slot {to_slot} (+ = past it){}",
                    (r.position_m - target_m) * 1e3 * dir,
                    if m.end_stop.is_some() { ", against an end stop" } else { "" },
                ),
                (Some(p), _) => format!(
                    "never arrived: still moving at {:.3} m/s, {:+.2} mm from slot {to_slot}, when the data ends (tick {})",
                    p.speed_m_s.abs(),
                    (p.position_m - target_m) * 1e3 * dir,
                    p.tick
                ),
                (None, _) => "never arrived: no telemetry".into(),
            };
            self.measurements.push(not_completed(label, why));
            self.never_arrived.push(index);
        }

        // Rest.
        match m.rest {
            Some(rest) if !m.rest_too_short => {
                let err_mm = (rest.position_m - target_m) * 1e3;
                self.measurements.push(
                    Measurement::check(
                        format!("rest_error[{label}]"),
                        err_mm.abs(),
                        "mm",
                        None,
                        Some(self.limits.rest_error_max_mm),
                    )
                    .with_note(format!(
                        "at rest {:+.2} mm from the slot (+ = past it)",
                        err_mm * dir
                    )),
                );
                let window_mm = self.limits.slot_tolerance_mm;
                if err_mm.abs() > window_mm {
                    self.findings.push(format!(
                        "move {label}: at rest {:+.2} mm from the slot, outside the firmware's {window_mm} mm slot window (+ = past it)",
                        err_mm * dir
                    ));
                }
                self.measurements.push(
                    Measurement::check(
                        format!("time_to_rest[{label}]"),
                        f64::from(rest.tick.wrapping_sub(start_tick)) * self.tick_s,
                        "s",
                        None,
                        None,
                    )
                    .with_note(format!(
                        "MoveStarted to the position holding within one encoder count for {} s",
                        self.limits.rest_still_s
                    )),
                );
            }
            _ => {
                // Watched long enough after reaching the slot and still
                // moving: the sledge hunts, which is the controller's doing,
                // not something the bench could not judge.
                let watched_s = match (m.slot_reached, points.last()) {
                    (Some(c), Some(last)) => (f64::from(last.tick) - c.tick) * self.tick_s,
                    _ => 0.0,
                };
                if m.slot_reached.is_none() {
                    // Never arrived: `move_completed` says where it was.
                } else if watched_s >= HUNTING_WATCH_S {
                    self.measurements.push(
                        Measurement::check(format!("settled[{label}]"), 0.0, "bool", Some(1.0), None)
                            .with_note(format!(
                                "still moving {watched_s:.2} s after reaching the slot: never within one encoder count for {} s (hunting)",
                                self.limits.rest_still_s
                            )),
                    );
                } else {
                    self.errors.push(format!(
                        "move {label}: the sledge was not seen at rest before the next move or the end of the data ({watched_s:.2} s of data after it reached the slot)"
                    ));
                }
            }
        }
        self.measurements.push(Measurement::check(
            format!("slot_overshoot[{label}]"),
            m.overshoot_m * 1e3,
            "mm",
            None,
            Some(self.limits.slot_overshoot_max_mm),
        ));
        let contact = Measurement::check(
            format!("end_stop_contact[{label}]"),
            f64::from(u8::from(m.end_stop.is_some())),
            "count",
            None,
            Some(0.0),
        );
        self.measurements.push(match m.end_stop {
            Some(c) => contact.with_note(format!(
                "against the end stop at {:.2} mm, tick {}, impact speed {:.3} m/s",
                c.position_m * 1e3,
                c.tick,
                c.impact_speed_m_s
            )),
            None => contact,
        });
        let reversals = Measurement::check(
            format!("reversals[{label}]"),
            m.reversal_ticks.len() as f64,
            "count",
            None,
            Some(0.0),
        );
        self.measurements.push(if m.reversal_ticks.is_empty() {
            reversals
        } else {
            reversals.with_note(format!(
                "backed off more than two encoder counts before the slot at ticks {:?}",
                m.reversal_ticks
            ))
        });
        self.truth_check(label, start_tick, end, target_m, limit, &m, analysis);
        analysis.track = Some(m);
    }

    /// Braking and approach: the speed must stay under the reference
    /// (plus the band) as it comes down to the slot.
    fn braking(&mut self, label: &str, samples: &[&Telemetry], analysis: &mut MoveAnalysis) {
        let mut worst: Option<(f64, u32)> = None;
        for (i, t) in samples.iter().enumerate() {
            // Reference 0 while approaching: the motor is shorted and the
            // sledge coasts onto the slot; nothing to follow.
            if !matches!(
                t.state,
                SledgeState::Decelerating | SledgeState::Approaching
            ) || t.speed_setpoint_um_s == 0
            {
                continue;
            }
            let cruise = match t.mode {
                Mode::Slow => demands::SLOW_SPEED_M_S,
                Mode::Fast => demands::FAST_SPEED_M_S,
            };
            // The envelope: the highest reference of the last
            // `BRAKING_LAG_TICKS` periods (the loop follows it that late).
            let envelope = samples[i.saturating_sub(BRAKING_LAG_TICKS)..=i]
                .iter()
                .map(|s| m_s(s.speed_setpoint_um_s).abs())
                .fold(0.0, f64::max);
            let excess = (m_s(t.speed_um_s).abs() - envelope) / cruise;
            if worst.is_none_or(|(w, _)| excess > w) {
                worst = Some((excess, t.tick));
            }
        }
        let _ = analysis;
        if let Some((w, tick)) = worst {
            self.measurements.push(
                Measurement::check(
                    format!("braking_excess[{label}]"),
                    (w * 100.0).max(0.0),
                    "%",
                    None,
                    Some(self.limits.braking_excess_max_percent),
                )
                .with_note(format!(
                    "largest speed above the braking reference of the last {BRAKING_LAG_TICKS} periods, % of cruise (tick {tick})"
                )),
            );
        }
    }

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
                travel_time_ms,
            } if slot == to_slot => Some((e.tick, arrival_speed_um_s, travel_time_ms)),
            _ => None,
        });
        let mut analysis = MoveAnalysis {
            step: index,
            from_slot: from_slot.unwrap_or(0),
            to_slot,
            started_tick: Some(start_event.tick),
            finished_tick: finish.map(|f| f.0),
            arrival_speed_m_s: finish.map(|f| m_s(f.1).abs()),
            track: None,
            travel_time_bound_s: None,
            truth: None,
            cruise: Vec::new(),
            violation_ticks: Vec::new(),
        };
        let Some((finish_tick, arrival_um_s, claimed_ms)) = finish else {
            let bench_fault = after_start.iter().find_map(|e| match e.kind {
                EventKind::Fault { kind } if bench_caused(kind) => Some(kind),
                _ => None,
            });
            if let Some(kind) = bench_fault {
                self.errors.push(format!(
                    "move {label}: stopped by a {kind:?} fault the bench caused"
                ));
            } else if self.faulted {
                self.measurements
                    .push(not_completed(&label, "device faulted during the move"));
            } else {
                // No claim of arrival: what the sledge did decides, up to
                // the next move or the end of the step.
                let end = self
                    .move_window_end(start_event.tick)
                    .min(outcome.end_tick.unwrap_or(u32::MAX));
                let samples = timeline.telemetry_in(start_event.tick, end);
                let slow = start_mode == Mode::Slow
                    || timeline
                        .events_in(start_event.tick, end)
                        .iter()
                        .any(|e| e.kind == EventKind::ModeChanged { mode: Mode::Slow });
                let last = samples.last().map_or(start_event.tick, |t| t.tick);
                if self.telemetry_complete(&label, samples, start_event.tick, last) {
                    self.measured(
                        index,
                        &label,
                        to_slot,
                        start_event.tick,
                        slow,
                        None,
                        &mut analysis,
                    );
                    if outcome.timed_out {
                        self.notes.push(format!(
                            "move {label}: the step timed out; the motor was stopped and the move judged as it is"
                        ));
                    }
                }
            }
            self.moves.push(analysis);
            return;
        };
        let window_events = timeline.events_in(start_event.tick, finish_tick);

        // The slowest mode in effect sets the travel limit.
        let slow = start_mode == Mode::Slow
            || window_events
                .iter()
                .any(|e| e.kind == EventKind::ModeChanged { mode: Mode::Slow });
        let claim = Some(Claim {
            tick: finish_tick,
            travel_s: f64::from(claimed_ms) * 1e-3,
            arrival_m_s: m_s(arrival_um_s).abs(),
        });
        let samples = timeline.telemetry_in(start_event.tick, finish_tick);
        if !self.telemetry_complete(&label, samples, start_event.tick, finish_tick) {
            self.moves.push(analysis);
            return;
        }
        self.measured(
            index,
            &label,
            to_slot,
            start_event.tick,
            slow,
            claim,
            &mut analysis,
        );
        self.braking(&label, samples, &mut analysis);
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
