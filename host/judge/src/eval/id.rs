//! A measurement's name, read once: `kind[label]`, where a move's label is
//! `a->b` (`travel_time[1->6]`, `truth.arrival_speed[6->1]`) and run-wide
//! measurements have no label (`faults`). Reports and the sweeps read names
//! through this, never by splitting strings themselves.

/// What a measurement's name says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MeasurementId<'a> {
    /// The measurement kind, e.g. `travel_time` or `truth.travel_time`.
    pub kind: &'a str,
    /// What it is about (`1->6`), if anything.
    pub label: Option<&'a str>,
}

impl<'a> MeasurementId<'a> {
    pub fn parse(name: &'a str) -> Self {
        match name.split_once('[') {
            Some((kind, rest)) => MeasurementId {
                kind,
                label: Some(rest.strip_suffix(']').unwrap_or(rest)),
            },
            None => MeasurementId {
                kind: name,
                label: None,
            },
        }
    }

    /// The move's slots, `(from, to)`, when the label is one.
    pub fn slots(&self) -> Option<(u8, u8)> {
        let (a, b) = self.label?.split_once("->")?;
        Some((a.trim().parse().ok()?, b.trim().parse().ok()?))
    }
}

/// The name of a measurement of `kind` about `label`.
pub fn name(kind: &str, label: &str) -> String {
    format!("{kind}[{label}]")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_read_back_into_kind_label_and_slots() {
        let id = MeasurementId::parse("truth.travel_time[1->6]");
        assert_eq!(id.kind, "truth.travel_time");
        assert_eq!(id.label, Some("1->6"));
        assert_eq!(id.slots(), Some((1, 6)));
        let id = MeasurementId::parse("faults");
        assert_eq!((id.kind, id.label, id.slots()), ("faults", None, None));
        assert_eq!(MeasurementId::parse("settled[step 3]").slots(), None);
        assert_eq!(
            MeasurementId::parse(&name("oscillation", "6->1")).slots(),
            Some((6, 1))
        );
    }
}
