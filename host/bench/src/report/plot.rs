//! One run's plot (SVG, through plotters): position, speed, current and
//! voltage against time, on numeric axes with units. The speed panel has
//! the reference, the ± oscillation band over each judged cruise window,
//! the arrival/clamp speed limits, the slot crossings and rests, and the
//! events; every failure is marked at its tick ([`super::marks`]) and
//! named in its panel's legend.
//!
//! Element groups carry classes (`position`, `speed`, `reference`, `band`,
//! `arrival`, `current`, `voltage`, `event`, `legend`, `violation …`), so
//! the output is testable.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use sledge_protocol::{EventKind, Telemetry};

use sledge_judge::eval::{RunData, RunResult, Verdict};

use super::chart::{self, decimate, Axis, Figure, Svg, Tags, Ticked};
use super::marks::{marks, Mark, MarkKind, Panel as On};

const WIDTH: u32 = 1240;
/// Right of the panels: their legends.
const LEGEND_W: u32 = 250;
const HEIGHT: u32 = 1040;
const HEADER: u32 = 56;
const COLUMNS: u32 = 900;

type Chart<'a> = ChartContext<'a, Svg, Cartesian2d<Ticked, Ticked>>;
type Draw = Result<(), DrawingAreaErrorKind<std::io::Error>>;

/// The telemetry shown and its time axis.
struct View<'a> {
    result: &'a RunResult,
    telemetry: Vec<&'a Telemetry>,
    t0: u32,
    tick_s: f64,
    time: Axis,
}

impl View<'_> {
    fn t(&self, tick: u32) -> f64 {
        f64::from(tick.wrapping_sub(self.t0)) * self.tick_s
    }
    fn shows(&self, tick: u32) -> bool {
        let (Some(a), Some(b)) = (self.telemetry.first(), self.telemetry.last()) else {
            return false;
        };
        (a.tick..=b.tick).contains(&tick)
    }
    /// The sample at (or just after) `tick`.
    fn at(&self, tick: u32) -> Option<&Telemetry> {
        let i = self.telemetry.partition_point(|t| t.tick < tick);
        self.telemetry.get(i).or(self.telemetry.last()).copied()
    }
    fn series(&self, f: impl Fn(&Telemetry) -> f64) -> Vec<(f64, f64)> {
        let pts: Vec<(f64, f64)> = self
            .telemetry
            .iter()
            .map(|t| (self.t(t.tick), f(t)))
            .collect();
        decimate(&pts, self.time.lo, self.time.hi, COLUMNS)
    }
    fn span(&self, f: impl Fn(&Telemetry) -> f64) -> (f64, f64) {
        self.telemetry
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| {
                let v = f(t);
                (lo.min(v), hi.max(v))
            })
    }
}

fn position_mm(t: &Telemetry) -> f64 {
    f64::from(t.position_um) / 1e3
}
fn speed_m_s(t: &Telemetry) -> f64 {
    f64::from(t.speed_um_s) / 1e6
}
fn reference_m_s(t: &Telemetry) -> f64 {
    f64::from(t.speed_setpoint_um_s) / 1e6
}
fn current_a(t: &Telemetry) -> f64 {
    f64::from(t.current_ma) / 1e3
}
fn voltage_v(t: &Telemetry) -> f64 {
    f64::from(t.voltage_mv) / 1e3
}

/// The judged moves (not homing and idle time) with a margin.
fn view<'a>(result: &'a RunResult, data: &'a RunData) -> View<'a> {
    let mut telemetry: Vec<&Telemetry> = data.telemetry.iter().collect();
    telemetry.sort_by_key(|t| t.tick);
    let margin_ticks = (0.25 / result.tick_s) as u32;
    let first = result.moves.iter().filter_map(|m| m.started_tick).min();
    let last = result
        .moves
        .iter()
        .filter_map(|m| {
            let rest = m.track.as_ref().and_then(|t| t.rest.map(|r| r.tick));
            [m.finished_tick, m.started_tick, rest]
                .into_iter()
                .flatten()
                .max()
        })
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
    let span = (f64::from(t1.saturating_sub(t0)) * result.tick_s).max(1e-3);
    View {
        result,
        telemetry,
        t0,
        tick_s: result.tick_s,
        time: Axis::from(0.0, span, 12.0),
    }
}

/// What a legend entry looks like.
#[derive(Clone, Copy)]
enum Glyph {
    Line(ShapeStyle),
    Dashed(ShapeStyle),
    Patch(RGBAColor),
    Dot(ShapeStyle, u32),
    Triangle(ShapeStyle),
    Cross(ShapeStyle),
}

/// A chart and the entries of its legend (drawn beside it).
struct Panel<'a> {
    c: Chart<'a>,
    legend: Vec<(String, Glyph)>,
}

impl Panel<'_> {
    fn entry(&mut self, label: impl Into<String>, g: Glyph) {
        self.legend.push((label.into(), g));
    }
}

/// One panel: numeric axes with units, light grid.
fn panel<'a>(
    area: &'a DrawingArea<Svg, Shift>,
    tags: &Tags,
    time: &Axis,
    y: &Axis,
    y_desc: &str,
    bottom: bool,
) -> Result<Panel<'a>, DrawingAreaErrorKind<std::io::Error>> {
    let mut c = ChartBuilder::on(area)
        .margin_left(10)
        .margin_right(10)
        .margin_top(8)
        .x_label_area_size(if bottom { 44 } else { 24 })
        .y_label_area_size(72)
        .build_cartesian_2d(time.coord(), y.coord())?;
    tags.set("axis");
    let (fx, fy) = (|v: &f64| time.label(*v), |v: &f64| y.label(*v));
    let mut mesh = c.configure_mesh();
    mesh.x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .y_desc(y_desc)
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .bold_line_style(RGBColor(0xe4, 0xe4, 0xe4));
    if bottom {
        mesh.x_desc("time [s]");
    }
    mesh.draw()?;
    tags.clear();
    Ok(Panel { c, legend: vec![] })
}

/// The legend of a panel, in the strip beside it (hiding no data).
fn legend(area: &DrawingArea<Svg, Shift>, tags: &Tags, entries: &[(String, Glyph)]) -> Draw {
    tags.set("legend");
    for (i, (label, g)) in entries.iter().enumerate() {
        let (x, y) = (6, 16 + 19 * i as i32);
        match *g {
            Glyph::Line(st) => area.draw(&PathElement::new(vec![(x, y), (x + 20, y)], st))?,
            Glyph::Dashed(st) => {
                area.draw(&PathElement::new(vec![(x, y), (x + 8, y)], st))?;
                area.draw(&PathElement::new(vec![(x + 12, y), (x + 20, y)], st))?;
            }
            Glyph::Patch(c) => {
                area.draw(&Rectangle::new([(x, y - 5), (x + 20, y + 5)], c.filled()))?
            }
            Glyph::Dot(st, r) => area.draw(&Circle::new((x + 10, y), r, st))?,
            Glyph::Triangle(st) => area.draw(&TriangleMarker::new((x + 10, y), 7, st))?,
            Glyph::Cross(st) => area.draw(&Cross::new((x + 10, y), 6, st))?,
        }
        area.draw(&Text::new(
            label.clone(),
            (x + 28, y),
            ("sans-serif", 14)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    tags.clear();
    Ok(())
}

fn line(
    p: &mut Panel,
    tags: &Tags,
    class: &str,
    pts: Vec<(f64, f64)>,
    style: ShapeStyle,
    dashed: bool,
    label: &str,
) -> Draw {
    tags.set(class);
    if dashed {
        p.c.draw_series(DashedLineSeries::new(pts, 5, 4, style))?;
    } else {
        p.c.draw_series(LineSeries::new(pts, style))?;
    }
    if !label.is_empty() {
        let g = if dashed {
            Glyph::Dashed(style)
        } else {
            Glyph::Line(style)
        };
        p.entry(label, g);
    }
    tags.clear();
    Ok(())
}

/// The markers of one kind of failure, with its legend entry.
fn draw_marks(
    p: &mut Panel,
    tags: &Tags,
    kind: MarkKind,
    pts: &[(f64, f64)],
    label: String,
) -> Draw {
    tags.set(kind.class());
    // Kinds sharing a shape differ in colour (all Okabe–Ito).
    let bad = match kind {
        MarkKind::TravelTime | MarkKind::Braking | MarkKind::Glass => chart::ORANGE,
        MarkKind::SlotOvershoot | MarkKind::Rest => chart::PURPLE,
        MarkKind::Clamp | MarkKind::Fault => chart::DARK,
        _ => chart::VERMILLION,
    };
    let glyph = match kind {
        MarkKind::Band => {
            p.c.draw_series(pts.iter().map(|&x| Circle::new(x, 2, bad.filled())))?;
            Glyph::Dot(bad.filled(), 3)
        }
        MarkKind::Reversal | MarkKind::Braking => {
            p.c.draw_series(pts.iter().map(|&x| TriangleMarker::new(x, 7, bad.filled())))?;
            Glyph::Triangle(bad.filled())
        }
        MarkKind::EndStop | MarkKind::Clamp | MarkKind::Fault => {
            p.c.draw_series(pts.iter().map(|&x| Cross::new(x, 6, bad.stroke_width(3))))?;
            Glyph::Cross(bad.stroke_width(3))
        }
        _ => {
            p.c.draw_series(pts.iter().map(|&x| Circle::new(x, 6, bad.stroke_width(2))))?;
            Glyph::Dot(bad.stroke_width(2), 6)
        }
    };
    p.entry(format!("{label} (×{})", pts.len()), glyph);
    tags.clear();
    Ok(())
}

/// The marks shown on `panel`, at `value` of the sample at their tick.
fn panel_marks(
    p: &mut Panel,
    tags: &Tags,
    v: &View,
    all: &[Mark],
    on: On,
    value: fn(&Telemetry) -> f64,
    y: &Axis,
) -> Draw {
    let mut kinds: Vec<MarkKind> = all
        .iter()
        .map(|m| m.kind)
        .filter(|k| k.panel() == on)
        .collect();
    kinds.dedup();
    for kind in kinds {
        let ticks: Vec<u32> = all
            .iter()
            .filter(|m| m.kind == kind && v.shows(m.tick))
            .map(|m| m.tick)
            .collect();
        if kind != MarkKind::Band {
            // A light line through the panel at each one, easy to find.
            tags.set("violation-tick");
            for &t in &ticks {
                let x = v.t(t);
                p.c.draw_series(std::iter::once(PathElement::new(
                    vec![(x, y.lo), (x, y.hi)],
                    chart::VERMILLION.mix(0.35),
                )))?;
            }
        }
        let pts: Vec<(f64, f64)> = ticks
            .iter()
            .filter_map(|&t| v.at(t).map(|s| (v.t(t), value(s))))
            .collect();
        draw_marks(p, tags, kind, &pts, kind.label(v.result))?;
    }
    Ok(())
}

fn header(area: &DrawingArea<Svg, Shift>, tags: &Tags, r: &RunResult, untimed: &[String]) -> Draw {
    let colour = match r.verdict {
        Verdict::Pass => chart::GREEN,
        Verdict::Fail => chart::VERMILLION,
        Verdict::Error => chart::PURPLE,
    };
    tags.set("title");
    area.draw(&Text::new(
        r.plan.run_name.clone(),
        (82, 10),
        ("sans-serif", 19),
    ))?;
    let w = (r.plan.run_name.chars().count() as i32) * 9 + 100;
    area.draw(&Text::new(
        r.verdict.as_str().to_uppercase(),
        (w, 10),
        ("sans-serif", 19)
            .into_font()
            .style(FontStyle::Bold)
            .color(&colour),
    ))?;
    let mut notes: Vec<String> = r.errors.clone();
    if !untimed.is_empty() {
        notes.push(format!("failed (no tick to mark): {}", untimed.join("; ")));
    }
    tags.set("notes");
    for (i, n) in notes.iter().take(2).enumerate() {
        area.draw(&Text::new(
            n.clone(),
            (82, 32 + 14 * i as i32),
            ("sans-serif", 14).into_font().color(&chart::DARK),
        ))?;
    }
    tags.clear();
    Ok(())
}

fn draw(fig: &Figure, r: &RunResult, data: &RunData) -> Draw {
    let tags = &fig.tags;
    let v = view(r, data);
    let (all, untimed) = marks(r, data);
    let (head, body) = fig.root.split_vertically(HEADER);
    header(&head, tags, r, &untimed)?;
    let rows = body.split_evenly((4, 1));
    let areas: Vec<_> = rows
        .iter()
        .map(|a| a.split_horizontally(WIDTH - LEGEND_W))
        .collect();
    let band = r.limits.oscillation_max_percent / 100.0;
    let arrival = r.limits.arrival_speed_max_m_s;

    // Position, with the slots.
    let (lo, hi) = v.span(position_mm);
    let pos = Axis::nice(lo, hi, 6.0);
    let mut c = panel(&areas[0].0, tags, &v.time, &pos, "position [mm]", false)?;
    let pitch_mm = sledge_core::model::SLOT_PITCH_M * 1e3;
    tags.set("slot");
    for n in 0..sledge_core::model::SLOT_COUNT {
        let y = f64::from(n) * pitch_mm;
        if (pos.lo..=pos.hi).contains(&y) {
            c.c.draw_series(DashedLineSeries::new(
                [(v.time.lo, y), (v.time.hi, y)],
                2,
                4,
                chart::GREY.into(),
            ))?;
        }
    }
    line(
        &mut c,
        tags,
        "position",
        v.series(position_mm),
        chart::BLUE.stroke_width(2),
        false,
        "position",
    )?;
    panel_marks(&mut c, tags, &v, &all, On::Position, position_mm, &pos)?;
    legend(&areas[0].1, tags, &c.legend)?;

    // Speed: reference, band, limits, crossings, events, failures.
    let (mut lo, mut hi) = v.span(speed_m_s);
    let (rlo, rhi) = v.span(reference_m_s);
    lo = lo.min(rlo).min(-arrival);
    hi = hi.max(rhi).max(arrival);
    let speed = Axis::nice(lo, hi, 8.0);
    let mut c = panel(&areas[1].0, tags, &v.time, &speed, "speed [m/s]", false)?;
    for m in &r.moves {
        for w in &m.cruise {
            let (a, b) = (
                w.reference_m_s * (1.0 - band),
                w.reference_m_s * (1.0 + band),
            );
            let (blo, bhi) = (a.min(b), a.max(b));
            let (xs, xj, xe) = (
                v.t(w.start_tick),
                v.t(w.judged_from_tick.min(w.end_tick)),
                v.t(w.end_tick),
            );
            tags.set("band settle");
            c.c.draw_series(std::iter::once(Rectangle::new(
                [(xs, blo), (xj, bhi)],
                chart::GREEN.mix(0.07).filled(),
            )))?;
            tags.set("band");
            c.c.draw_series(std::iter::once(Rectangle::new(
                [(xj, blo), (xe, bhi)],
                chart::GREEN.mix(0.2).filled(),
            )))?;
        }
    }
    if r.moves.iter().any(|m| !m.cruise.is_empty()) {
        c.entry(
            format!("±{} % band", r.limits.oscillation_max_percent),
            Glyph::Patch(chart::GREEN.mix(0.3)),
        );
    }
    for (k, s) in [arrival, -arrival].into_iter().enumerate() {
        let label = if k == 0 {
            format!("±{arrival} m/s arrival limit")
        } else {
            String::new()
        };
        line(
            &mut c,
            tags,
            "arrival",
            vec![(v.time.lo, s), (v.time.hi, s)],
            chart::ORANGE.stroke_width(1),
            true,
            &label,
        )?;
    }
    line(
        &mut c,
        tags,
        "reference",
        v.series(reference_m_s),
        chart::DARK.mix(0.6).stroke_width(1),
        true,
        "reference",
    )?;
    line(
        &mut c,
        tags,
        "speed",
        v.series(speed_m_s),
        chart::BLUE.stroke_width(1),
        false,
        "speed",
    )?;
    crossings(&mut c, tags, &v, r)?;
    events(&mut c, tags, &v, data, &speed)?;
    panel_marks(&mut c, tags, &v, &all, On::Speed, speed_m_s, &speed)?;
    legend(&areas[1].1, tags, &c.legend)?;

    // Current and voltage.
    for (i, (f, desc, class, colour)) in [
        (
            current_a as fn(&Telemetry) -> f64,
            "current [A]",
            "current",
            chart::VERMILLION,
        ),
        (voltage_v, "voltage [V]", "voltage", chart::GREEN),
    ]
    .into_iter()
    .enumerate()
    {
        let (lo, hi) = v.span(f);
        let y = Axis::nice(lo.min(0.0), hi.max(0.0), 6.0);
        let mut c = panel(&areas[2 + i].0, tags, &v.time, &y, desc, i == 1)?;
        line(
            &mut c,
            tags,
            class,
            v.series(f),
            colour.stroke_width(1),
            false,
            class,
        )?;
        legend(&areas[2 + i].1, tags, &c.legend)?;
    }
    Ok(())
}

/// Where each move entered the slot window (measured), its rest, and the
/// firmware's claimed arrival for comparison.
fn crossings(p: &mut Panel, tags: &Tags, v: &View, r: &RunResult) -> Draw {
    let arrival = r.limits.arrival_speed_max_m_s;
    let (mut reached, mut rests, mut claims) = (vec![], vec![], vec![]);
    for m in &r.moves {
        let sign = if m.to_slot < m.from_slot { -1.0 } else { 1.0 };
        if let Some(x) = m.track.as_ref().and_then(|t| t.slot_reached) {
            if x.speed_m_s <= arrival {
                let tick = x.tick.round().clamp(0.0, f64::from(u32::MAX)) as u32;
                reached.push((v.t(tick), sign * x.speed_m_s));
            }
        }
        if let Some(rest) = m.track.as_ref().and_then(|t| t.rest) {
            rests.push((v.t(rest.tick), 0.0));
        }
        if let (Some(tick), Some(s)) = (m.finished_tick, m.arrival_speed_m_s) {
            claims.push((v.t(tick), sign * s));
        }
    }
    let ok = chart::GREEN.stroke_width(2);
    let grey = chart::GREY.stroke_width(1);
    let blue = chart::BLUE.filled();
    tags.set("arrival-point slot-crossing");
    if !reached.is_empty() {
        p.c.draw_series(reached.iter().map(|&x| Circle::new(x, 5, ok)))?;
        p.entry("slot reached (measured)", Glyph::Dot(ok, 5));
    }
    tags.set("rest-point");
    if !rests.is_empty() {
        p.c.draw_series(rests.iter().map(|&x| TriangleMarker::new(x, 5, blue)))?;
        p.entry("at rest", Glyph::Triangle(blue));
    }
    tags.set("claimed-arrival");
    if !claims.is_empty() {
        p.c.draw_series(claims.iter().map(|&x| Circle::new(x, 3, grey)))?;
        p.entry("firmware's MoveFinished", Glyph::Dot(grey, 3));
    }
    tags.clear();
    Ok(())
}

/// Events worth seeing on the time axis, labels staggered.
fn events(p: &mut Panel, tags: &Tags, v: &View, data: &RunData, y: &Axis) -> Draw {
    let mut row = 0;
    tags.set("event");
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
            EventKind::ClampEngaged { speed_um_s } => {
                format!(
                    "clamps engaged at {:.3} m/s",
                    f64::from(speed_um_s).abs() / 1e6
                )
            }
            EventKind::ModeChanged { mode } => format!("mode {mode:?}"),
            EventKind::Fault { kind } => format!("fault {kind:?}"),
            _ => continue,
        };
        if !v.shows(e.tick) {
            continue;
        }
        let x = v.t(e.tick);
        let purple = RGBColor(0x82, 0x50, 0xdf);
        p.c.draw_series(DashedLineSeries::new(
            [(x, y.lo), (x, y.hi)],
            2,
            3,
            purple.into(),
        ))?;
        let ly = y.hi - (y.hi - y.lo) * (0.06 + 0.07 * f64::from(row % 4));
        row += 1;
        // Left of the line near the right edge, so it stays on the plot.
        let h = if x > v.time.lo + 0.75 * (v.time.hi - v.time.lo) {
            HPos::Right
        } else {
            HPos::Left
        };
        p.c.draw_series(std::iter::once(Text::new(
            label,
            (x, ly),
            ("sans-serif", 13)
                .into_font()
                .color(&purple)
                .pos(Pos::new(h, VPos::Top)),
        )))?;
    }
    tags.clear();
    Ok(())
}

/// The plot for one run; `data` is the data `result` was judged from.
pub fn speed_plot_svg(result: &RunResult, data: &RunData) -> String {
    let fig = Figure::new(
        WIDTH,
        HEIGHT,
        &format!("{} — {}", result.plan.run_name, result.verdict.as_str()),
    );
    if let Err(e) = draw(&fig, result, data) {
        tracing::warn!("{}", chart::drawing_error(e));
    }
    fig.finish()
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
    use crate::report::chart::check;
    use crate::report::fixtures::three_results;

    fn count(svg: &str, class: &str) -> usize {
        svg.matches(&format!("<g class=\"{class}\">")).count()
    }

    /// The points of the polyline(s) in the group of class `class`.
    fn points(svg: &str, class: &str) -> usize {
        let start = svg
            .find(&format!("<g class=\"{class}\">"))
            .unwrap_or_else(|| panic!("no {class}"));
        let rest = &svg[start..];
        let group = &rest[..rest.find("</g>").unwrap()];
        group
            .split("points=\"")
            .skip(1)
            .map(|p| p[..p.find('"').unwrap()].split_whitespace().count())
            .sum()
    }

    #[test]
    fn four_panels_with_numeric_axes_and_units() {
        let (pass, mut data) = three_results().remove(0);
        // Idle time before the judged moves is not plotted.
        let mut idle = data.telemetry[0];
        idle.tick = 0;
        idle.speed_um_s = -2_000_000;
        data.telemetry.insert(0, idle);
        let svg = speed_plot_svg(&pass, &data);
        assert!(svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\""));
        assert!(svg.trim_end().ends_with("</svg>"));
        let axis = check::texts_in(&svg, "axis");
        for unit in [
            "time [s]",
            "position [mm]",
            "speed [m/s]",
            "current [A]",
            "voltage [V]",
        ] {
            assert!(axis.iter().any(|t| t == unit), "{unit}: {axis:?}");
        }
        let numbers: Vec<f64> = axis.iter().filter_map(|t| t.parse().ok()).collect();
        assert!(numbers.len() > 20, "{axis:?}");
        let at = |l: &str| axis.iter().position(|t| t == l).unwrap();
        let speed_ticks: Vec<f64> = axis[at("speed [m/s]") + 1..at("current [A]")]
            .iter()
            .filter_map(|t| t.parse().ok())
            .collect();
        let lowest = speed_ticks.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(
            lowest > -1.5,
            "idle sample widened the axis: {speed_ticks:?}"
        );
        for a in check::axes(&axis) {
            assert!(a.len() >= 3 && check::round_steps(&a), "{a:?}");
        }
        // Time from 0 in round steps.
        assert!(axis.iter().any(|t| t == "0.0" || t == "0"), "{axis:?}");
        for class in ["position", "speed", "reference", "current", "voltage"] {
            assert!(points(&svg, class) > 100, "{class}");
        }
        // One judged band per cruise window (two moves).
        assert_eq!(count(&svg, "band"), 2);
        // Both arrival limits (±) in one group, dashed.
        assert_eq!(count(&svg, "arrival"), 1);
        let group = |class: &str| {
            let start = svg.find(&format!("<g class=\"{class}\">")).unwrap();
            svg[start..start + svg[start..].find("</g>").unwrap()].to_string()
        };
        assert!(group("arrival").matches("<polyline").count() > 20);
        // Both moves' slot crossings, rests and claims.
        assert_eq!(
            group("arrival-point slot-crossing")
                .matches("<circle")
                .count(),
            2
        );
        assert_eq!(group("rest-point").matches("<polygon").count(), 2);
        assert_eq!(group("claimed-arrival").matches("<circle").count(), 2);
        assert!(!svg.contains("class=\"violation"));
        let legend = check::texts_in(&svg, "legend");
        let band = format!("±{} % band", pass.limits.oscillation_max_percent);
        for l in [
            "speed",
            "reference",
            "position",
            "current",
            "voltage",
            &band,
        ] {
            assert!(legend.iter().any(|t| t == l), "{l}: {legend:?}");
        }
    }

    #[test]
    fn band_violations_are_marked_and_in_the_legend() {
        let (fail, data) = three_results().remove(1);
        let svg = speed_plot_svg(&fail, &data);
        assert!(svg.contains("<g class=\"violation band\">"));
        let legend = check::texts_in(&svg, "legend");
        let band = format!("outside ±{} % band (×", fail.limits.oscillation_max_percent);
        assert!(legend.iter().any(|t| t.starts_with(&band)), "{legend:?}");
        // ~3.5 s × 2 moves at 250 Hz, but at most two points per pixel column.
        assert!(data.telemetry.len() > 1500);
        assert!(points(&svg, "speed") <= 2 * COLUMNS as usize + 2);
    }

    #[test]
    fn a_reversal_is_marked_at_its_tick_and_in_the_legend() {
        use sledge_judge::eval::synth::{run_data, SynthConfig};
        use sledge_judge::eval::{evaluate, Limits};
        let c = sledge_judge::plan::controller_preset("pi-anti-windup").unwrap();
        let plan = sledge_judge::sequences::builtin("slow-travel", "pi-anti-windup", c)
            .unwrap()
            .remove(0);
        let data = run_data(
            &plan,
            SynthConfig {
                back_off_m: 0.5e-3,
                ..SynthConfig::default()
            },
        );
        let r = evaluate(&plan, &data, &Limits::default());
        let svg = speed_plot_svg(&r, &data);
        let legend = check::texts_in(&svg, "legend");
        assert!(
            legend
                .iter()
                .any(|t| t.starts_with("reversal before the slot (×")),
            "{legend:?}"
        );
        let start = svg
            .find("<g class=\"violation reversal\">")
            .expect("reversal markers");
        assert!(svg[start..].starts_with("<g class=\"violation reversal\">\n<polygon"));
        assert!(svg.contains("<g class=\"violation-tick\">"));
        assert!(check::texts_in(&svg, "title").iter().any(|t| t == "FAIL"));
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
        let ev = check::texts_in(&svg, "event");
        assert!(ev.iter().any(|t| t == "glass opened"), "{ev:?}");
        assert!(ev.iter().any(|t| t == "mode Slow"), "{ev:?}");
        // Fast and slow cruise windows both get a band.
        assert_eq!(count(&svg, "band"), 2);
    }

    #[test]
    fn empty_data_still_gives_an_svg() {
        let (r, _) = three_results().remove(2);
        let svg = speed_plot_svg(&r, &RunData::default());
        check::texts(&svg);
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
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
            .contains("<g class=\"speed\">"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
