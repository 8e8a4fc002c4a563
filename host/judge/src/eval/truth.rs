//! Ground truth (virtual device only): the same measurements on what the
//! simulated plant really did, judged by the same limits, and how far the
//! telemetry's estimates are from it.
//!
//! A difference between the two beyond what the sensors can resolve is a
//! finding: either the estimator is worse than it claims or the bench
//! measures something else than it thinks.

use super::moves::count_m;
use super::track::{self, Geometry, Point, Rules, TrackMeasure};
use sledge_protocol::EventKind;

use super::{m_s, Judge, Measurement, MoveAnalysis};

/// What the encoder can resolve: one count (plus the µm rounding on the
/// wire), m.
fn position_accuracy_m() -> f64 {
    count_m() + 1e-6
}

/// The speed estimate's stated accuracy, m/s: exact to 0.03 % over its
/// window, whose centre lags the sample by about 2 ms
/// (`sledge_core::estimator`); at the 15 m/s² fast braking rate that lag is
/// 0.03 m/s.
pub(super) const SPEED_ACCURACY_M_S: f64 = 0.03;

/// Travel times agree within one control period.
const TIME_ACCURACY_TICKS: f64 = 1.0;

impl Judge<'_> {
    /// Measures the move on the truth too, judges it, and compares.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn truth_check(
        &mut self,
        label: &str,
        start_tick: u32,
        end_tick: u32,
        target_m: f64,
        travel_limit_s: f64,
        telemetry: &TrackMeasure,
        analysis: &mut MoveAnalysis,
    ) {
        let truth = self.timeline.truth_in(start_tick, end_tick);
        if truth.is_empty() {
            return;
        }
        let points: Vec<Point> = truth
            .iter()
            .map(|t| Point {
                tick: t.tick,
                position_m: t.position_m,
                speed_m_s: t.speed_m_s,
            })
            .collect();
        let geometry = Geometry::with_pitch_um(self.slot_pitch_um);
        let rules = Rules {
            slot_tolerance_m: self.limits.slot_tolerance_mm * 1e-3,
            // Noise-free: a micrometre is motion.
            still_m: 1e-6,
            still_ticks: (self.limits.rest_still_s / self.tick_s).round() as u32,
            stop_margin_m: 1e-5,
            reversal_m: 2.0 * count_m(),
        };
        let m = track::measure(&points, target_m, &geometry, &rules);
        // The plant says when it is on a stop: an arrival there, not the
        // stop the last move left it on.
        let mut m = m;
        if m.end_stop.is_none() {
            let off = truth
                .iter()
                .position(|t| !t.end_stop)
                .unwrap_or(truth.len());
            if let Some((i, t)) = truth.iter().enumerate().skip(off).find(|(_, t)| t.end_stop) {
                let before = if i > 0 {
                    truth[i - 1].speed_m_s.abs()
                } else {
                    0.0
                };
                m.end_stop = Some(track::Contact {
                    tick: t.tick,
                    position_m: t.position_m,
                    impact_speed_m_s: before.max(t.speed_m_s.abs()),
                });
            }
        }

        // Verdicts from the truth, same limits.
        let travel = m
            .slot_reached
            .map(|c| (c.tick - f64::from(start_tick)) * self.tick_s);
        self.measurements.push(Measurement::check(
            format!("truth.travel_time[{label}]"),
            travel.unwrap_or(f64::NAN),
            "s",
            None,
            Some(travel_limit_s),
        ));
        self.measurements.push(Measurement::check(
            format!("truth.arrival_speed[{label}]"),
            m.slot_reached.map_or(f64::NAN, |c| c.speed_m_s),
            "m/s",
            None,
            Some(self.limits.arrival_speed_max_m_s),
        ));
        let rest_err_mm = m.rest.map(|r| (r.position_m - target_m).abs() * 1e3);
        self.measurements.push(Measurement::check(
            format!("truth.rest_error[{label}]"),
            rest_err_mm.unwrap_or(f64::NAN),
            "mm",
            None,
            Some(self.limits.rest_error_max_mm),
        ));
        let contact = Measurement::check(
            format!("truth.end_stop_contact[{label}]"),
            f64::from(u8::from(m.end_stop.is_some())),
            "count",
            None,
            Some(0.0),
        );
        self.measurements.push(match m.end_stop {
            Some(c) => contact.with_note(format!(
                "the plant's sledge against the end stop at {:.2} mm, tick {}, impact speed {:.3} m/s",
                c.position_m * 1e3,
                c.tick,
                c.impact_speed_m_s
            )),
            None => contact,
        });

        // How good the telemetry's estimates were during the move.
        let tel = self.timeline.telemetry_in(start_tick, end_tick);
        let mut j = 0;
        let (mut speed_err, mut pos_err) = (0.0_f64, 0.0_f64);
        for t in tel {
            while j < truth.len() && truth[j].tick < t.tick {
                j += 1;
            }
            let Some(tr) = truth.get(j).filter(|tr| tr.tick == t.tick) else {
                continue;
            };
            speed_err = speed_err.max((m_s(t.speed_um_s) - tr.speed_m_s).abs());
            pos_err = pos_err.max((f64::from(t.position_um) * 1e-6 - tr.position_m).abs());
        }
        self.measurements.push(
            Measurement::check(
                format!("speed_estimate_error[{label}]"),
                speed_err,
                "m/s",
                None,
                None,
            )
            .with_note(format!(
                "largest |estimate - truth| at the same tick; stated accuracy {SPEED_ACCURACY_M_S} m/s plus the 2 ms lag at the acceleration of the moment"
            )),
        );
        self.measurements.push(
            Measurement::check(
                format!("encoder_position_error[{label}]"),
                pos_err * 1e3,
                "mm",
                None,
                None,
            )
            .with_note(
                "largest |telemetry position - truth| at the same tick (one count is 0.057 mm)",
            ),
        );

        // Telemetry and truth must tell the same story.
        let mut differ = Vec::new();
        match (telemetry.slot_reached, m.slot_reached) {
            (Some(a), Some(b)) => {
                if (a.tick - b.tick).abs() > TIME_ACCURACY_TICKS {
                    differ.push(format!(
                        "slot reached at tick {:.1} by telemetry, {:.1} in truth",
                        a.tick, b.tick
                    ));
                }
                if (a.speed_m_s - b.speed_m_s).abs() > SPEED_ACCURACY_M_S {
                    differ.push(format!(
                        "arrival speed {:.3} m/s by telemetry, {:.3} in truth",
                        a.speed_m_s, b.speed_m_s
                    ));
                }
            }
            (a, b) if a.is_some() != b.is_some() => differ.push(format!(
                "slot reached: telemetry {}, truth {}",
                a.is_some(),
                b.is_some()
            )),
            _ => {}
        }
        if let (Some(a), Some(b)) = (telemetry.rest, m.rest) {
            if (a.position_m - b.position_m).abs() > position_accuracy_m() {
                differ.push(format!(
                    "rest at {:.3} mm by telemetry, {:.3} mm in truth",
                    a.position_m * 1e3,
                    b.position_m * 1e3
                ));
            }
        }
        if telemetry.end_stop.is_some() != m.end_stop.is_some() {
            differ.push(format!(
                "end stop: telemetry {}, truth {}",
                telemetry.end_stop.is_some(),
                m.end_stop.is_some()
            ));
        }
        if !differ.is_empty() {
            self.findings.push(format!(
                "move {label}: telemetry and plant truth differ beyond the sensors' accuracy: {}",
                differ.join("; ")
            ));
        }
        analysis.truth = Some(m);
    }
}

impl Judge<'_> {
    /// The device says it is homed; on the virtual bench the plant says
    /// whether the sledge was against the end stop then. A homing that took
    /// a sledge held by stiction (or gravity) for the stop puts every later
    /// position off by the distance: fail it here, where it happened.
    pub(super) fn homing_truth(&mut self) {
        let homed: Vec<u32> = self
            .timeline
            .events
            .iter()
            .filter(|e| e.kind == EventKind::Homed)
            .map(|e| e.tick)
            .collect();
        for tick in homed {
            // Truth may start later (it is switched on after the handshake,
            // and a held sledge "homes" in 0.1 s): the motor is off after
            // homing, so the first sample before any move tells the same.
            let Some(t) = self.timeline.truth_in(tick, u32::MAX).first().copied() else {
                continue;
            };
            let moved = self
                .timeline
                .events_in(tick, t.tick)
                .iter()
                .any(|e| matches!(e.kind, EventKind::MoveStarted { .. }));
            if moved {
                continue;
            }
            let m = Measurement::check(
                "truth.homed_at_end_stop".to_string(),
                f64::from(u8::from(t.end_stop)),
                "bool",
                Some(1.0),
                None,
            );
            let note = if t.end_stop {
                format!("tick {tick} (truth at tick {})", t.tick)
            } else {
                format!(
                    "tick {tick}: the sledge was {:.2} mm from slot 1 at {:.3} m/s (truth at tick {}), not against the end stop",
                    t.position_m * 1e3,
                    t.speed_m_s,
                    t.tick
                )
            };
            self.measurements.push(m.with_note(note));
        }
    }
}
