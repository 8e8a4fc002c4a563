//! Speed against time as a small hand-written SVG: measured speed, the
//! reference, the ± oscillation band over each judged cruise window, the
//! arrival/clamp speed lines, and the violations.
//!
//! Hand-written rather than plotters: no font or bitmap stack to build, and
//! the element classes (`speed`, `reference`, `band`, `violation`,
//! `arrival`) make the output testable.

use std::fmt::Write as _;
use std::path::Path;

use sledge_protocol::EventKind;

use sledge_judge::eval::{RunData, RunResult, Verdict};

const WIDTH: f64 = 1000.0;
const HEIGHT: f64 = 420.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 50.0;

struct Axes {
    t0: u32,
    t_span_s: f64,
    tick_s: f64,
    v_min: f64,
    v_max: f64,
}

impl Axes {
    fn x(&self, tick: u32) -> f64 {
        let t = f64::from(tick.saturating_sub(self.t0)) * self.tick_s;
        LEFT + t / self.t_span_s * (WIDTH - LEFT - RIGHT)
    }
    fn y(&self, v_m_s: f64) -> f64 {
        let f = (v_m_s - self.v_min) / (self.v_max - self.v_min);
        HEIGHT - BOTTOM - f * (HEIGHT - TOP - BOTTOM)
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A "nice" axis step (1, 2 or 5 × 10^n) giving about `n` divisions.
fn nice_step(span: f64, n: f64) -> f64 {
    let raw = (span / n).max(1e-9);
    let mag = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag)
}

/// Min/max per pixel column, so an hour of samples keeps its extremes in
/// about 2 × width points.
fn decimated(points: impl Iterator<Item = (f64, f64)>) -> String {
    let mut out = String::new();
    let mut column: Option<(i64, f64, f64, f64, f64)> = None; // col, first_x, min, max, last
    let flush = |c: (i64, f64, f64, f64, f64), out: &mut String| {
        let (_, x, lo, hi, _) = c;
        let _ = write!(out, "{x:.1},{lo:.1} {x:.1},{hi:.1} ");
    };
    for (x, y) in points {
        let col = x.floor() as i64;
        match &mut column {
            Some(c) if c.0 == col => {
                c.2 = c.2.min(y);
                c.3 = c.3.max(y);
                c.4 = y;
            }
            _ => {
                if let Some(c) = column.take() {
                    flush(c, &mut out);
                }
                column = Some((col, x, y, y, y));
            }
        }
    }
    if let Some(c) = column {
        flush(c, &mut out);
    }
    out
}

/// The plot for one run; `data` is the data `result` was judged from.
pub fn speed_plot_svg(result: &RunResult, data: &RunData) -> String {
    let mut telemetry: Vec<_> = data.telemetry.iter().collect();
    telemetry.sort_by_key(|t| t.tick);
    let band = result.limits.oscillation_max_percent / 100.0;
    let arrival = result.limits.arrival_speed_max_m_s;
    // Show the judged moves (not homing and idle time) with a margin.
    let margin_ticks = (0.25 / result.tick_s) as u32;
    let first = result.moves.iter().filter_map(|m| m.started_tick).min();
    let last = result
        .moves
        .iter()
        .filter_map(|m| m.finished_tick.or(m.started_tick))
        .max();
    if let (Some(a), Some(b)) = (first, last) {
        let (a, b) = (
            a.saturating_sub(margin_ticks),
            b.saturating_add(margin_ticks),
        );
        telemetry.retain(|t| (a..=b).contains(&t.tick));
    }
    let (t0, t1) = match (telemetry.first(), telemetry.last()) {
        (Some(a), Some(b)) => (a.tick, b.tick),
        _ => (0, 1),
    };
    let mut v_min = -arrival;
    let mut v_max = arrival;
    for t in &telemetry {
        for v in [t.speed_um_s, t.speed_setpoint_um_s] {
            let v = f64::from(v) / 1e6;
            v_min = v_min.min(v);
            v_max = v_max.max(v);
        }
    }
    let pad = (v_max - v_min) * 0.08;
    let axes = Axes {
        t0,
        t_span_s: (f64::from(t1.saturating_sub(t0)) * result.tick_s).max(1e-3),
        tick_s: result.tick_s,
        v_min: v_min - pad,
        v_max: v_max + pad,
    };

    let mut svg = String::new();
    let _ = writeln!(
        svg,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif" font-size="12">"#
    );
    let colour = match result.verdict {
        Verdict::Pass => "#1a7f37",
        Verdict::Fail => "#cf222e",
        Verdict::Error => "#9a6700",
    };
    let _ = writeln!(
        svg,
        r#"<rect width="100%" height="100%" fill="white"/><text x="{LEFT}" y="22" font-size="15">{} — <tspan fill="{colour}" font-weight="bold">{}</tspan></text>"#,
        escape(&result.plan.run_name),
        result.verdict.as_str().to_uppercase()
    );

    // Oscillation band over every judged cruise window (settling part lighter).
    for m in &result.moves {
        for w in &m.cruise {
            let (lo, hi) = {
                let a = w.reference_m_s * (1.0 - band);
                let b = w.reference_m_s * (1.0 + band);
                (a.min(b), a.max(b))
            };
            let y = axes.y(hi);
            let h = axes.y(lo) - y;
            let xs = axes.x(w.start_tick);
            let xj = axes.x(w.judged_from_tick.min(w.end_tick));
            let xe = axes.x(w.end_tick);
            let _ = writeln!(
                svg,
                r##"<rect class="band settle" x="{xs:.1}" y="{y:.1}" width="{:.1}" height="{h:.1}" fill="#2da44e" fill-opacity="0.07"/><rect class="band" x="{xj:.1}" y="{y:.1}" width="{:.1}" height="{h:.1}" fill="#2da44e" fill-opacity="0.18"/>"##,
                xj - xs,
                xe - xj
            );
        }
    }

    // Axes and grid.
    let v_step = nice_step(axes.v_max - axes.v_min, 8.0);
    let mut v = (axes.v_min / v_step).ceil() * v_step;
    while v <= axes.v_max {
        let y = axes.y(v);
        let _ = writeln!(
            svg,
            r##"<line x1="{LEFT}" x2="{:.1}" y1="{y:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{v:.2}</text>"##,
            WIDTH - RIGHT,
            LEFT - 6.0,
            y + 4.0
        );
        v += v_step;
    }
    let t_step = nice_step(axes.t_span_s, 10.0);
    let mut t = 0.0;
    while t <= axes.t_span_s + 1e-9 {
        let x = LEFT + t / axes.t_span_s * (WIDTH - LEFT - RIGHT);
        let _ = writeln!(
            svg,
            r##"<line x1="{x:.1}" x2="{x:.1}" y1="{TOP}" y2="{:.1}" stroke="#eee"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{t:.2}</text>"##,
            HEIGHT - BOTTOM,
            HEIGHT - BOTTOM + 16.0
        );
        t += t_step;
    }
    let _ = writeln!(
        svg,
        r##"<rect x="{LEFT}" y="{TOP}" width="{:.1}" height="{:.1}" fill="none" stroke="#444"/><text x="{:.1}" y="{:.1}" text-anchor="middle">time [s]</text><text transform="translate(16 {:.1}) rotate(-90)" text-anchor="middle">speed [m/s]</text>"##,
        WIDTH - LEFT - RIGHT,
        HEIGHT - TOP - BOTTOM,
        (LEFT + WIDTH - RIGHT) / 2.0,
        HEIGHT - 12.0,
        (TOP + HEIGHT - BOTTOM) / 2.0
    );

    // Arrival / clamp limit, both directions.
    for v in [arrival, -arrival] {
        let y = axes.y(v);
        let _ = writeln!(
            svg,
            r##"<line class="arrival" x1="{LEFT}" x2="{:.1}" y1="{y:.1}" y2="{y:.1}" stroke="#cf222e" stroke-dasharray="6 4"/>"##,
            WIDTH - RIGHT
        );
    }

    let reference = decimated(telemetry.iter().map(|t| {
        (
            axes.x(t.tick),
            axes.y(f64::from(t.speed_setpoint_um_s) / 1e6),
        )
    }));
    let speed = decimated(
        telemetry
            .iter()
            .map(|t| (axes.x(t.tick), axes.y(f64::from(t.speed_um_s) / 1e6))),
    );
    let _ = writeln!(
        svg,
        r##"<polyline class="reference" fill="none" stroke="#888" stroke-dasharray="4 3" points="{reference}"/>"##
    );
    let _ = writeln!(
        svg,
        r##"<polyline class="speed" fill="none" stroke="#0969da" stroke-width="1.2" points="{speed}"/>"##
    );

    // Violations: samples outside the band, arrivals above the limit.
    let speed_at = |tick: u32| {
        let i = telemetry.partition_point(|t| t.tick < tick);
        telemetry
            .get(i)
            .map(|t| f64::from(t.speed_um_s) / 1e6)
            .unwrap_or(0.0)
    };
    for m in &result.moves {
        for &tick in &m.violation_ticks {
            let _ = writeln!(
                svg,
                r##"<circle class="violation" cx="{:.1}" cy="{:.1}" r="2.5" fill="#cf222e"/>"##,
                axes.x(tick),
                axes.y(speed_at(tick))
            );
        }
        let sign = if m.to_slot < m.from_slot { -1.0 } else { 1.0 };
        // Measured: where the sledge entered the slot window, and its rest.
        if let Some(c) = m.track.as_ref().and_then(|t| t.slot_reached) {
            let v = c.speed_m_s;
            let bad = v > arrival;
            let tick = c.tick.round().clamp(0.0, f64::from(u32::MAX)) as u32;
            let _ = writeln!(
                svg,
                r##"<circle class="{}" cx="{:.1}" cy="{:.1}" r="4" fill="none" stroke="{}" stroke-width="2"><title>slot {} reached (measured): {v:.3} m/s</title></circle>"##,
                if bad {
                    "violation arrival-point slot-crossing"
                } else {
                    "arrival-point slot-crossing"
                },
                axes.x(tick),
                axes.y(sign * v),
                if bad { "#cf222e" } else { "#1a7f37" },
                m.to_slot
            );
        }
        if let Some(rest) = m.track.as_ref().and_then(|t| t.rest) {
            let slot_m = f64::from(m.to_slot.saturating_sub(1)) * sledge_core::model::SLOT_PITCH_M;
            let _ = writeln!(
                svg,
                r##"<rect class="rest-point" x="{:.1}" y="{:.1}" width="7" height="7" fill="#0969da"><title>at rest, {:+.2} mm from slot {}</title></rect>"##,
                axes.x(rest.tick) - 3.5,
                axes.y(0.0) - 3.5,
                (rest.position_m - slot_m) * 1e3 * sign,
                m.to_slot
            );
        }
        // The firmware's claim, for comparison (not a measurement).
        if let (Some(tick), Some(v)) = (m.finished_tick, m.arrival_speed_m_s) {
            let _ = writeln!(
                svg,
                r##"<circle class="claimed-arrival" cx="{:.1}" cy="{:.1}" r="3" fill="none" stroke="#8c959f" stroke-width="1"><title>firmware's MoveFinished at slot {}: {v:.3} m/s</title></circle>"##,
                axes.x(tick),
                axes.y(sign * v),
                m.to_slot
            );
        }
    }

    // Events worth seeing on the time axis.
    let (shown_from, shown_to) = (t0, t1);
    let mut row = 0;
    for e in &data.events {
        let label = match e.kind {
            EventKind::GlassOpened => "glass opened".to_string(),
            EventKind::GlassClosed => "glass closed".to_string(),
            EventKind::ClampRefused { speed_um_s } => {
                format!(
                    "clamp refused at {:.3} m/s",
                    f64::from(speed_um_s).abs() / 1e6
                )
            }
            EventKind::ModeChanged { mode } => format!("mode {mode:?}"),
            EventKind::Fault { kind } => format!("fault {kind:?}"),
            _ => continue,
        };
        if !(shown_from..=shown_to).contains(&e.tick) {
            continue;
        }
        let x = axes.x(e.tick);
        // Stagger labels so events at the same time stay readable.
        let label_y = TOP + 12.0 + 12.0 * f64::from(row % 4);
        row += 1;
        let _ = writeln!(
            svg,
            r##"<g class="event"><line x1="{x:.1}" x2="{x:.1}" y1="{TOP}" y2="{:.1}" stroke="#8250df" stroke-dasharray="2 3"/><text x="{:.1}" y="{:.1}" fill="#8250df" font-size="10">{}</text></g>"##,
            HEIGHT - BOTTOM,
            x + 3.0,
            label_y,
            escape(&label)
        );
    }

    // Legend.
    let lx = WIDTH - RIGHT - 330.0;
    let _ = writeln!(
        svg,
        r##"<g class="legend" transform="translate({lx} 12)"><line x1="0" x2="20" y1="0" y2="0" stroke="#0969da"/><text x="24" y="4">speed</text><line x1="70" x2="90" y1="0" y2="0" stroke="#888" stroke-dasharray="4 3"/><text x="94" y="4">reference</text><rect x="160" y="-5" width="20" height="10" fill="#2da44e" fill-opacity="0.18"/><text x="184" y="4">±{:.0} %</text><line x1="230" x2="250" y1="0" y2="0" stroke="#cf222e" stroke-dasharray="6 4"/><text x="254" y="4">{arrival} m/s</text></g>"##,
        band * 100.0
    );
    svg.push_str("</svg>\n");
    svg
}

/// File name for a run's plot: the run name with anything odd replaced.
pub fn plot_file_name(result: &RunResult) -> String {
    let name: String = result
        .plan
        .run_name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    format!("{name}.svg")
}

/// Writes the plot into `dir` and returns its path.
pub fn write_plot(
    dir: &Path,
    result: &RunResult,
    data: &RunData,
) -> std::io::Result<std::path::PathBuf> {
    std::fs::create_dir_all(dir)?;
    let path = dir.join(plot_file_name(result));
    std::fs::write(&path, speed_plot_svg(result, data))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::fixtures::three_results;

    fn attr_points(svg: &str, class: &str) -> usize {
        let start = svg
            .find(&format!(r#"class="{class}""#))
            .unwrap_or_else(|| panic!("no {class}"));
        let rest = &svg[start..];
        let p = rest.find("points=\"").unwrap() + 8;
        let end = rest[p..].find('"').unwrap();
        rest[p..p + end].split_whitespace().count()
    }

    /// Parses the SVG as XML (end names checked, every attribute parsed)
    /// and returns the class attribute of every element that has one.
    fn xml_classes(svg: &str) -> Vec<String> {
        use quick_xml::events::Event;
        let mut reader = quick_xml::Reader::from_str(svg);
        let mut classes = Vec::new();
        let mut root = None;
        loop {
            match reader.read_event().expect("well-formed XML") {
                Event::Start(e) | Event::Empty(e) => {
                    root.get_or_insert_with(|| e.name().as_ref().to_vec());
                    for a in e.attributes() {
                        let a = a.expect("well-formed attribute");
                        if a.key.as_ref() == b"class" {
                            classes.push(String::from_utf8(a.value.to_vec()).unwrap());
                        }
                    }
                }
                Event::Eof => break,
                _ => {}
            }
        }
        assert_eq!(root.as_deref(), Some(&b"svg"[..]));
        classes
    }

    #[test]
    fn plot_is_an_svg_with_the_series_and_the_envelope() {
        let (pass, mut data) = three_results().remove(0);
        // Idle time before the judged moves is not plotted.
        let mut idle = data.telemetry[0];
        idle.tick = 0;
        idle.speed_um_s = -2_000_000;
        data.telemetry.insert(0, idle);
        let svg = speed_plot_svg(&pass, &data);
        assert!(!svg.contains(">-1."), "idle sample widened the axis");
        assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\""));
        assert!(svg.trim_end().ends_with("</svg>"));
        assert!(attr_points(&svg, "speed") > 100);
        assert!(attr_points(&svg, "reference") > 100);
        // One judged band per cruise window (two moves).
        assert_eq!(svg.matches(r#"class="band""#).count(), 2);
        assert_eq!(svg.matches(r#"class="arrival""#).count(), 2);
        assert_eq!(
            svg.matches(r#"class="arrival-point slot-crossing""#)
                .count(),
            2
        );
        assert_eq!(svg.matches(r#"class="rest-point""#).count(), 2);
        assert_eq!(svg.matches(r#"class="claimed-arrival""#).count(), 2);
        assert!(!svg.contains(r#"class="violation"#));
        let classes = xml_classes(&svg);
        for class in [
            "speed",
            "reference",
            "band",
            "arrival",
            "arrival-point",
            "slot-crossing",
            "rest-point",
            "claimed-arrival",
            "legend",
        ] {
            assert!(
                classes
                    .iter()
                    .any(|c| c.split_whitespace().any(|w| w == class)),
                "{class}: {classes:?}"
            );
        }
    }

    #[test]
    fn violations_are_marked_and_points_decimated() {
        let (fail, data) = three_results().remove(1);
        let svg = speed_plot_svg(&fail, &data);
        assert!(svg.matches(r#"class="violation""#).count() > 10);
        assert!(
            xml_classes(&svg)
                .iter()
                .filter(|c| *c == "violation")
                .count()
                > 10
        );
        // ~3.5 s × 2 moves at 250 Hz, but at most two points per pixel column.
        assert!(data.telemetry.len() > 1500);
        assert!(attr_points(&svg, "speed") <= 2 * 1000);
    }

    #[test]
    fn glass_opening_is_marked_on_the_time_axis() {
        use sledge_judge::eval::synth::{run_data, SynthConfig};
        use sledge_judge::eval::{evaluate, Limits};
        let c = sledge_judge::plan::controller_preset("pi").unwrap();
        let plan = sledge_judge::sequences::builtin("glass-open-during-fast", "pi", c)
            .unwrap()
            .remove(0);
        let data = run_data(&plan, SynthConfig::default());
        let r = evaluate(&plan, &data, &Limits::default());
        let svg = speed_plot_svg(&r, &data);
        assert!(svg.contains(">glass opened</text>"), "{svg}");
        assert!(xml_classes(&svg).iter().any(|c| c == "event"));
        assert!(svg.contains(">mode Slow</text>"));
        // Fast and slow cruise windows both get a band.
        assert_eq!(svg.matches(r#"class="band""#).count(), 2);
    }

    #[test]
    fn empty_data_still_gives_an_svg() {
        let (r, _) = three_results().remove(2);
        let svg = speed_plot_svg(&r, &RunData::default());
        xml_classes(&svg);
        assert!(!svg.contains("NaN"));
    }

    #[test]
    fn file_name_is_safe() {
        let (mut r, data) = three_results().remove(0);
        r.plan.run_name = "a/b c".into();
        assert_eq!(plot_file_name(&r), "a_b_c.svg");
        let dir = std::env::temp_dir().join(format!("sledge-plot-{}", std::process::id()));
        let path = write_plot(&dir, &r, &data).unwrap();
        assert!(std::fs::read_to_string(&path)
            .unwrap()
            .contains("class=\"speed\""));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
