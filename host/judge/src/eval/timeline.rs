//! Events and telemetry sorted by tick, for range queries.

use sledge_protocol::{Event, Telemetry};

use super::{RunData, TruthSample};

/// Events and telemetry by tick, built once per evaluation.
pub(super) struct Timeline<'a> {
    pub(super) telemetry: Vec<&'a Telemetry>,
    pub(super) events: Vec<&'a Event>,
    pub(super) truth: Vec<&'a TruthSample>,
}

impl<'a> Timeline<'a> {
    pub(super) fn new(data: &'a RunData) -> Self {
        let mut telemetry: Vec<&Telemetry> = data.telemetry.iter().collect();
        if !telemetry.is_sorted_by_key(|t| t.tick) {
            telemetry.sort_by_key(|t| t.tick);
        }
        let mut events: Vec<&Event> = data.events.iter().collect();
        if !events.is_sorted_by_key(|e| e.tick) {
            events.sort_by_key(|e| e.tick);
        }
        let mut truth: Vec<&TruthSample> = data.truth.iter().collect();
        if !truth.is_sorted_by_key(|t| t.tick) {
            truth.sort_by_key(|t| t.tick);
        }
        Timeline {
            telemetry,
            events,
            truth,
        }
    }

    pub(super) fn telemetry_in(&self, from: u32, to: u32) -> &[&'a Telemetry] {
        let a = self.telemetry.partition_point(|t| t.tick < from);
        let b = self.telemetry.partition_point(|t| t.tick <= to);
        &self.telemetry[a..b.max(a)]
    }

    pub(super) fn truth_in(&self, from: u32, to: u32) -> &[&'a TruthSample] {
        let a = self.truth.partition_point(|t| t.tick < from);
        let b = self.truth.partition_point(|t| t.tick <= to);
        &self.truth[a..b.max(a)]
    }

    pub(super) fn events_in(&self, from: u32, to: u32) -> &[&'a Event] {
        let a = self.events.partition_point(|e| e.tick < from);
        let b = self.events.partition_point(|e| e.tick <= to);
        &self.events[a..b.max(a)]
    }

    /// Last sample at or before `tick`, else the first after it.
    pub(super) fn sample_at(&self, tick: u32) -> Option<&'a Telemetry> {
        let i = self.telemetry.partition_point(|t| t.tick <= tick);
        if i > 0 {
            Some(self.telemetry[i - 1])
        } else {
            self.telemetry.first().copied()
        }
    }
}
