//! A sweep's outputs: the summary table, JSON, the per-run CSV, the pass/
//! fail heat map and the spread plot (SVG). `infeasible` is its own outcome
//! in every one of them.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use comfy_table::{presets, Cell, ContentArrangement, Table};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde_json::{json, Value};

use super::{Outcome, SweepResult, SweepRun};
use crate::report::chart::{self, Figure, Svg, Ticked};

/// Counts per outcome.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    pub pass: usize,
    pub fail: usize,
    pub infeasible: usize,
    pub error: usize,
}

impl Counts {
    fn add(&mut self, o: Outcome) {
        match o {
            Outcome::Pass => self.pass += 1,
            Outcome::Fail => self.fail += 1,
            Outcome::Infeasible => self.infeasible += 1,
            Outcome::Error => self.error += 1,
        }
    }
    pub fn total(&self) -> usize {
        self.pass + self.fail + self.infeasible + self.error
    }
    /// Pass rate over the feasible runs (errors count against it), or None.
    pub fn pass_rate(&self) -> Option<f64> {
        let feasible = self.pass + self.fail + self.error;
        (feasible > 0).then(|| self.pass as f64 / feasible as f64)
    }
}

/// Runs grouped by (controller, mode), in first-seen order.
pub fn groups(r: &SweepResult) -> Vec<((String, &'static str), Vec<&SweepRun>)> {
    let mut out: Vec<((String, &'static str), Vec<&SweepRun>)> = Vec::new();
    for run in &r.runs {
        let key = (run.controller.clone(), run.mode);
        match out.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(run),
            None => out.push((key, vec![run])),
        }
    }
    out
}

pub fn counts<'a>(runs: impl IntoIterator<Item = &'a SweepRun>) -> Counts {
    let mut c = Counts::default();
    for r in runs {
        c.add(r.outcome);
    }
    c
}

/// How close a measurement came to its limit (1 = on it, > 1 beyond).
fn severity(m: &sledge_judge::eval::Measurement) -> f64 {
    match (m.low, m.high) {
        (_, Some(h)) if h > 0.0 => m.value / h,
        (Some(l), _) if m.value > 0.0 => l / m.value,
        (Some(_), _) => f64::INFINITY,
        _ => 0.0,
    }
}

/// The worst measurement per limit kind (`travel_time`, `oscillation`, …):
/// `(kind, value, unit, limit, run)`.
pub fn worst_per_limit<'a>(
    runs: &[&'a SweepRun],
) -> Vec<(String, f64, String, Option<f64>, &'a SweepRun)> {
    let mut best: BTreeMap<String, (f64, f64, String, Option<f64>, &SweepRun)> = BTreeMap::new();
    for run in runs {
        for m in &run.measurements {
            if m.low.is_none() && m.high.is_none() {
                continue;
            }
            let kind = m.id().kind.to_string();
            let s = severity(m);
            if !s.is_finite() && !m.value.is_finite() {
                continue;
            }
            let e = best.entry(kind).or_insert((
                f64::NEG_INFINITY,
                m.value,
                m.unit.clone(),
                m.high.or(m.low),
                run,
            ));
            if s > e.0 {
                *e = (s, m.value, m.unit.clone(), m.high.or(m.low), run);
            }
        }
    }
    best.into_iter()
        .map(|(k, (_, v, u, l, r))| (k, v, u, l, r))
        .collect()
}

/// `(lowest, highest)` of some values, if any.
pub type Span = Option<(f64, f64)>;

/// Per swept key: the range of values that passed and that failed (over
/// the feasible runs), as the boundary of the passing region.
pub fn boundaries(r: &SweepResult, runs: &[&SweepRun]) -> Vec<(String, Span, Span)> {
    let span = |it: &mut dyn Iterator<Item = f64>| {
        it.fold(None, |acc: Option<(f64, f64)>, v| {
            Some(acc.map_or((v, v), |(lo, hi)| (lo.min(v), hi.max(v))))
        })
    };
    r.axes
        .iter()
        .map(|key| {
            let value = |run: &&SweepRun| run.swept.iter().find(|(k, _)| k == key).map(|(_, v)| *v);
            let pass = span(
                &mut runs
                    .iter()
                    .filter(|x| x.outcome == Outcome::Pass)
                    .filter_map(value),
            );
            let fail = span(
                &mut runs
                    .iter()
                    .filter(|x| x.outcome == Outcome::Fail)
                    .filter_map(value),
            );
            (key.clone(), pass, fail)
        })
        .collect()
}

fn range(r: Span) -> String {
    r.map_or_else(|| "-".into(), |(lo, hi)| format!("{lo:.4}..{hi:.4}"))
}

fn new_table() -> Table {
    let mut t = Table::new();
    t.load_style(presets::UTF8_FULL_CONDENSED)
        .set_content_arrangement(ContentArrangement::Dynamic)
        .force_no_tty();
    t
}

/// The console's width (100 columns off a terminal), words unbroken.
fn fitted(mut t: Table) -> Table {
    crate::console::fit_table(&mut t);
    t
}

/// The summary printed at the end of a sweep.
pub fn table(r: &SweepResult) -> String {
    let mut out = String::new();
    let mut t = new_table();
    t.set_header([
        "controller",
        "mode",
        "runs",
        "pass",
        "fail",
        "infeasible",
        "error",
        "pass rate (feasible)",
    ]);
    let groups = groups(r);
    for ((controller, mode), runs) in &groups {
        let c = counts(runs.iter().copied());
        t.add_row([
            Cell::new(controller),
            Cell::new(mode),
            Cell::new(c.total()),
            Cell::new(c.pass),
            Cell::new(c.fail),
            Cell::new(c.infeasible),
            Cell::new(c.error),
            Cell::new(
                c.pass_rate()
                    .map_or_else(|| "-".into(), |p| format!("{:.1} %", p * 100.0)),
            ),
        ]);
    }
    let t = fitted(t);
    let _ = writeln!(out, "sweep `{}`\n{t}", r.name);
    if let Some(elf) = &r.board {
        let _ = writeln!(out, "on the emulated board, image {}", elf.display());
    }
    if let Some((agree, of)) = super::compare::agreement(r) {
        let _ = writeln!(
            out,
            "image vs host core: {agree} of {of} runs agree ({:.1} %)",
            100.0 * agree as f64 / of.max(1) as f64
        );
        for d in super::compare::differences(r) {
            let _ = writeln!(
                out,
                "  {} `{}`: image {}, core {}: {}",
                d.index,
                d.run_name,
                d.board.as_str(),
                d.core.as_str(),
                d.reason
            );
        }
    }
    for ((controller, mode), runs) in &groups {
        let mut w = new_table();
        w.set_header([
            "limit",
            "worst",
            "unit",
            "limit value",
            "run outcome",
            "run",
            "plant",
        ]);
        for (kind, v, unit, limit, run) in worst_per_limit(runs) {
            w.add_row([
                kind,
                format!("{v:.4}"),
                unit,
                limit.map_or("-".into(), |l| format!("{l}")),
                run.outcome.as_str().into(),
                run.run_name.clone(),
                // Breaks between parameters, not inside one.
                run.plant.to_text().replace(',', ", "),
            ]);
        }
        let mut b = new_table();
        b.set_header(["swept", "passing values", "failing values (controller)"]);
        for (key, pass, fail) in boundaries(r, runs) {
            b.add_row([key, range(pass), range(fail)]);
        }
        let (w, b) = (fitted(w), fitted(b));
        let _ = writeln!(out, "{controller} / {mode}: worst per limit\n{w}\n{b}");
    }
    let infeasible: Vec<&SweepRun> = r
        .runs
        .iter()
        .filter(|x| x.outcome == Outcome::Infeasible)
        .collect();
    if let Some(first) = infeasible.first() {
        let why = first.bounds.first().map_or("", |b| b.why.as_str());
        let line = format!(
            "{} infeasible run(s): the physics rules out a demand (e.g. {}: {why})",
            infeasible.len(),
            first.run_name
        );
        out += &crate::console::wrap(&line, crate::console::width(), 2);
    }
    // One line (a merge's shards' throughput is not the whole sweep's).
    let _ = writeln!(out, "{}", r.throughput.summary());
    out
}

fn number(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// The whole sweep as JSON: summary per controller and mode, every run.
pub fn to_json(r: &SweepResult) -> Value {
    let groups: Vec<Value> = groups(r)
        .iter()
        .map(|((controller, mode), runs)| {
            let c = counts(runs.iter().copied());
            json!({
                "controller": controller,
                "mode": mode,
                "runs": c.total(),
                "pass": c.pass,
                "fail": c.fail,
                "infeasible": c.infeasible,
                "error": c.error,
                "pass_rate_feasible": c.pass_rate(),
                "worst": worst_per_limit(runs).iter().map(|(k, v, u, l, run)| json!({
                    "limit": k, "value": number(*v), "unit": u, "limit_value": l,
                    "run": run.run_name, "outcome": run.outcome, "plant": run.plant,
                })).collect::<Vec<_>>(),
                "boundaries": boundaries(r, runs).iter().map(|(k, p, f)| json!({
                    "swept": k,
                    "pass": p.map(|(a, b)| [a, b]),
                    "fail": f.map(|(a, b)| [a, b]),
                })).collect::<Vec<_>>(),
            })
        })
        .collect();
    json!({
        "sweep": r.name,
        // What `sweep --merge` checks shards against (the run list's hash).
        "campaign": { "plans_sha256": r.plans_sha256, "runs": r.runs_total },
        "shard": r.shard.map(|(i, n)| json!({ "index": i, "of": n })),
        "merged_shards": r.merged_shards,
        "throughput": {
            "runs": r.throughput.runs,
            "threads": r.throughput.threads,
            "simulated_s": r.throughput.simulated_s,
            "wall_s": r.throughput.wall_s,
            "cpu_s": r.throughput.cpu_s,
            "real_time_factor_wall": r.throughput.per_wall_s(),
            "real_time_factor_cpu": r.throughput.per_cpu_s(),
        },
        "swept": r.axes,
        "groups": groups,
        "runs": r.runs.iter().map(|x| json!({
            "index": x.index,
            "run_name": x.run_name,
            "controller": x.controller,
            "sequence": x.sequence,
            "mode": x.mode,
            "repetition": x.repetition,
            "seed": x.seed,
            "plant": x.plant,
            "outcome": x.outcome,
            "verdict": x.verdict.as_str(),
            "bounds": x.bounds,
            "errors": x.errors,
            "measurements": x.measurements.iter().map(|m| json!({
                "name": m.name, "value": number(m.value), "unit": m.unit,
                "low": m.low, "high": m.high, "verdict": m.verdict.as_str(),
                "note": m.note,
            })).collect::<Vec<_>>(),
            "simulated_s": x.sim_s,
            "reproduce": x.reproduce,
            "core": x.core.as_ref().map(|c| json!({
                "outcome": c.outcome,
                "verdict": c.verdict.as_str(),
                "errors": c.errors,
                "measurements": c.measurements.iter().map(|m| json!({
                    "name": m.name, "value": number(m.value), "unit": m.unit,
                    "low": m.low, "high": m.high, "verdict": m.verdict.as_str(),
                    "note": m.note,
                })).collect::<Vec<_>>(),
            })),
        })).collect::<Vec<_>>(),
        // `sweep --board`: the image the runs ran on; with `--compare`,
        // how many agree with the host core and every run that does not.
        "board": r.board,
        "compare": super::compare::agreement(r).map(|(agree, of)| json!({
            "agree": agree,
            "runs": of,
            "differences": super::compare::differences(r),
        })),
    })
}

/// Summary figures of one run, the CSV's fixed measurement columns.
const FIGURES: [&str; 4] = ["travel_time", "oscillation", "overshoot", "arrival_speed"];

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// One row per run: index, names, seed, swept values, the worst of each
/// figure, outcome, verdict, the bound, the reproduce command. RFC 4180,
/// one header; the rows of shards concatenate (sort by `index`).
pub fn to_csv(r: &SweepResult) -> String {
    let mut out = String::new();
    let mut header: Vec<String> = [
        "index",
        "run_name",
        "controller",
        "sequence",
        "mode",
        "repetition",
        "seed",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    header.extend(r.axes.iter().cloned());
    header.extend(FIGURES.iter().map(|f| format!("{f}_max")));
    header.extend(
        ["outcome", "verdict", "bound", "plant", "reproduce"]
            .iter()
            .map(|s| s.to_string()),
    );
    let _ = writeln!(out, "{}", header.join(","));
    for x in &r.runs {
        let mut row: Vec<String> = vec![
            x.index.to_string(),
            csv_field(&x.run_name),
            csv_field(&x.controller),
            x.sequence.clone(),
            x.mode.to_string(),
            x.repetition.to_string(),
            x.seed.to_string(),
        ];
        for key in &r.axes {
            row.push(
                x.swept
                    .iter()
                    .find(|(k, _)| k == key)
                    .map_or(String::new(), |(_, v)| v.to_string()),
            );
        }
        for f in FIGURES {
            row.push(x.worst(f).map_or(String::new(), |v| v.to_string()));
        }
        row.push(x.outcome.as_str().to_string());
        row.push(x.verdict.as_str().to_string());
        row.push(csv_field(
            &x.bounds
                .iter()
                .map(|b| format!("{}: {}", b.measurement, b.why))
                .collect::<Vec<_>>()
                .join("; "),
        ));
        row.push(csv_field(&x.plant.to_text()));
        row.push(csv_field(&x.reproduce));
        let _ = writeln!(out, "{}", row.join(","));
    }
    out
}

/// Bin edges for the values of one axis: the distinct values if there are
/// few (a grid), else 10 equal bins.
fn bins(values: &[f64]) -> Vec<(f64, f64)> {
    let mut distinct: Vec<f64> = values.to_vec();
    distinct.sort_by(f64::total_cmp);
    distinct.dedup();
    if distinct.len() <= 12 {
        return distinct.iter().map(|&v| (v, v)).collect();
    }
    let (lo, hi) = (distinct[0], distinct[distinct.len() - 1]);
    let n = 10;
    (0..n)
        .map(|i| {
            (
                lo + (hi - lo) * i as f64 / n as f64,
                lo + (hi - lo) * (i + 1) as f64 / n as f64,
            )
        })
        .collect()
}

fn bin_of(b: &[(f64, f64)], v: f64) -> Option<usize> {
    if b.iter().all(|(lo, hi)| lo == hi) {
        return b.iter().position(|(lo, _)| *lo == v);
    }
    let last = b.len() - 1;
    b.iter()
        .position(|(lo, hi)| v >= *lo && v < *hi)
        .or_else(|| (v == b[last].1).then_some(last))
}

/// Okabe–Ito colours per outcome (colour-blind safe).
fn outcome_colour(o: Outcome) -> RGBColor {
    match o {
        Outcome::Pass => chart::BLUE,
        Outcome::Fail => chart::VERMILLION,
        Outcome::Infeasible => chart::GREY,
        Outcome::Error => chart::PURPLE,
    }
}

/// A swept key with its unit: `supply_v [V]`, `m_total [× nominal]`.
pub fn key_label(key: &str) -> String {
    match sledge_plant::Param::from_key(key) {
        Some((_, false)) => format!("{key} [× nominal]"),
        Some((p, true)) => {
            let unit = p.absolute_key();
            let unit = unit.rsplit('_').next().unwrap_or("");
            let unit = match unit {
                "v" => "V",
                "deg" => "°",
                "n" => "N",
                "ohm" => "Ω",
                "h" => "H",
                "m" => "m",
                other => other,
            };
            format!("{key} [{unit}]")
        }
        None => key.to_string(),
    }
}

/// The layout angle of a run's plant, degrees (0 = horizontal).
fn layout_angle(run: &SweepRun) -> f64 {
    use sledge_plant::{Param, PlantParams, Setting};
    let base = PlantParams::default().layout_angle_deg;
    match run.plant.get(Param::LayoutAngle) {
        Some(Setting::Absolute(v)) => v,
        Some(Setting::Scale(k)) => base * k,
        None => base,
    }
}

/// The orientation a layout angle means, for a facet's title.
pub fn orientation(angle_deg: f64) -> String {
    if angle_deg.abs() < 1.0 {
        "horizontal".into()
    } else if angle_deg >= 89.0 {
        "vertical, slot 6 up".into()
    } else if angle_deg <= -89.0 {
        "vertical, slot 1 up".into()
    } else {
        format!("tilted {angle_deg}°")
    }
}

type Panel<'a> = ChartContext<'a, Svg, Cartesian2d<Ticked, Ticked>>;
type Drawn = Result<(), DrawingAreaErrorKind<std::io::Error>>;

fn bin_label(b: (f64, f64)) -> String {
    let (lo, hi) = b;
    if lo == hi {
        format!("{lo}")
    } else {
        let step = chart::nice_step(hi - lo, 10.0);
        chart::tick_label((lo + hi) / 2.0, step / 10.0)
    }
}

/// One heat-map facet: cells coloured by pass rate (viridis), the counts
/// inside, infeasible cells grey and crossed.
fn heat_facet(
    area: &DrawingArea<Svg, plotters::coord::Shift>,
    tags: &chart::Tags,
    title: &str,
    runs: &[&SweepRun],
    keys: (&str, &str),
    bx: &[(f64, f64)],
    by: &[(f64, f64)],
) -> Drawn {
    let val = |run: &SweepRun, k: &str| run.swept.iter().find(|(kk, _)| kk == k).map(|(_, v)| *v);
    let centres = |n: usize| (0..n).map(|i| i as f64 + 0.5).collect::<Vec<_>>();
    let mut c: Panel = ChartBuilder::on(area)
        .margin(10)
        .caption(title, ("sans-serif", 16))
        .x_label_area_size(48)
        .y_label_area_size(72)
        .build_cartesian_2d(
            Ticked::new(0.0, bx.len() as f64, centres(bx.len())),
            Ticked::new(0.0, by.len() as f64, centres(by.len())),
        )?;
    tags.set("axis");
    let fx = |v: &f64| bx.get(*v as usize).map_or(String::new(), |b| bin_label(*b));
    let fy = |v: &f64| by.get(*v as usize).map_or(String::new(), |b| bin_label(*b));
    c.configure_mesh()
        .disable_mesh()
        .x_label_formatter(&fx)
        .y_label_formatter(&fy)
        .x_desc(key_label(keys.0))
        .y_desc(key_label(keys.1))
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 14))
        .draw()?;
    let mut cells: BTreeMap<(usize, usize), Counts> = BTreeMap::new();
    for run in runs {
        let (Some(vx), Some(vy)) = (val(run, keys.0), val(run, keys.1)) else {
            continue;
        };
        if let (Some(i), Some(j)) = (bin_of(bx, vx), bin_of(by, vy)) {
            cells.entry((i, j)).or_default().add(run.outcome);
        }
    }
    for ((i, j), n) in &cells {
        let (x, y) = (*i as f64, *j as f64);
        let rect = [(x + 0.02, y + 0.02), (x + 0.98, y + 0.98)];
        let p = n.pass_rate();
        let class = match p {
            None => "cell infeasible",
            Some(p) if p >= 1.0 => "cell pass",
            Some(p) if p <= 0.0 => "cell fail",
            Some(_) => "cell mixed",
        };
        tags.set(class);
        let fill = p.map_or(RGBColor(0xdd, 0xdd, 0xdd), ViridisRGB::get_color);
        c.draw_series(std::iter::once(Rectangle::new(rect, fill.filled())))?;
        if n.infeasible > 0 {
            tags.set("infeasible-mark");
            let w = if p.is_none() { 2 } else { 1 };
            for (a, b) in [
                ((x + 0.02, y + 0.02), (x + 0.98, y + 0.98)),
                ((x + 0.02, y + 0.98), (x + 0.98, y + 0.02)),
            ] {
                c.draw_series(std::iter::once(PathElement::new(
                    vec![a, b],
                    chart::DARK.stroke_width(w),
                )))?;
            }
        }
        tags.set("cell-count");
        // Light text on viridis' dark end, dark on its light end.
        let ink = if p.is_some_and(|p| p < 0.6) {
            WHITE
        } else {
            BLACK
        };
        c.draw_series(std::iter::once(Text::new(
            format!("{}/{}", n.pass, n.total()),
            (x + 0.5, y + 0.5),
            ("sans-serif", 13)
                .into_font()
                .color(&ink)
                .pos(Pos::new(HPos::Center, VPos::Center)),
        )))?;
    }
    tags.clear();
    Ok(())
}

/// The colour scale: pass rate 0-100 % in viridis, numeric ticks.
fn colour_scale(area: &DrawingArea<Svg, plotters::coord::Shift>, tags: &chart::Tags) -> Drawn {
    let axis = chart::Axis::nice(0.0, 100.0, 5.0);
    let mut c: Panel = ChartBuilder::on(area)
        .margin_top(40)
        .margin_bottom(60)
        .margin_right(10)
        .y_label_area_size(40)
        .build_cartesian_2d(Ticked::new(0.0, 1.0, vec![]), axis.coord())?;
    tags.set("colour-scale");
    let steps = 50;
    c.draw_series((0..steps).map(|k| {
        let (a, b) = (
            100.0 * k as f64 / steps as f64,
            100.0 * (k + 1) as f64 / steps as f64,
        );
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            ViridisRGB::get_color(a / 100.0).filled(),
        )
    }))?;
    let f = |v: &f64| axis.label(*v);
    c.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_label_formatter(&f)
        .y_desc("pass rate of feasible runs [%]")
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 13))
        .draw()?;
    tags.clear();
    Ok(())
}

/// Pass rate over two swept keys: one facet per orientation (rows) and
/// controller and mode (columns); each cell coloured by the pass rate of
/// its feasible runs on a colour-blind-safe scale (viridis, shown beside),
/// its counts inside; grey and crossed where every run is infeasible.
pub fn heatmap_svg(r: &SweepResult, x_key: &str, y_key: &str) -> Option<String> {
    let val = |run: &SweepRun, k: &str| run.swept.iter().find(|(kk, _)| kk == k).map(|(_, v)| *v);
    let xs: Vec<f64> = r.runs.iter().filter_map(|x| val(x, x_key)).collect();
    let ys: Vec<f64> = r.runs.iter().filter_map(|x| val(x, y_key)).collect();
    if xs.is_empty() || ys.is_empty() {
        return None;
    }
    let (bx, by) = (bins(&xs), bins(&ys));
    let groups = groups(r);
    let mut angles: Vec<f64> = r.runs.iter().map(layout_angle).collect();
    angles.sort_by(|a, b| a.abs().total_cmp(&b.abs()).then(b.total_cmp(a)));
    angles.dedup();
    let cell = 44u32;
    let longest = groups
        .iter()
        .flat_map(|((c, m), _)| {
            angles
                .iter()
                .map(move |a| format!("{c} / {m} · {}", orientation(*a)).chars().count())
        })
        .max()
        .unwrap_or(0) as u32;
    let facet_w = (72 + 20 + cell * bx.len() as u32 + 20).max(longest * 8 + 30);
    let facet_h = 30 + 48 + 20 + cell * by.len() as u32 + 10;
    let scale_w = 110;
    let w = facet_w * groups.len() as u32 + scale_w;
    let h = facet_h * angles.len() as u32 + 30;
    let fig = Figure::new(
        w,
        h,
        &format!("{} — pass rate over {x_key} × {y_key}", r.name),
    );
    let drawn = (|| -> Drawn {
        let (facets, foot) = fig.root.split_vertically(h - 30);
        let (facets, scale) = facets.split_horizontally(w - scale_w);
        let cells = facets.split_evenly((angles.len(), groups.len()));
        for (row, angle) in angles.iter().enumerate() {
            for (col, ((controller, mode), runs)) in groups.iter().enumerate() {
                let runs: Vec<&SweepRun> = runs
                    .iter()
                    .copied()
                    .filter(|x| layout_angle(x) == *angle)
                    .collect();
                let title = format!("{controller} / {mode} · {}", orientation(*angle));
                fig.tags.set("facet");
                heat_facet(
                    &cells[row * groups.len() + col],
                    &fig.tags,
                    &title,
                    &runs,
                    (x_key, y_key),
                    &bx,
                    &by,
                )?;
            }
        }
        colour_scale(&scale, &fig.tags)?;
        fig.tags.set("note");
        foot.draw(&Text::new(
            "cell: passing/all runs · grey ✕: infeasible (the physics rules out a demand)",
            (10, 6),
            ("sans-serif", 14),
        ))?;
        fig.tags.clear();
        Ok(())
    })();
    if let Err(e) = drawn {
        tracing::warn!("{}", chart::drawing_error(e));
    }
    Some(fig.finish())
}

/// The limits of `kind` among `runs`' measurements: `(value, unit)`, distinct.
fn limits_of(runs: &[&SweepRun], kind: &str) -> Vec<(f64, String)> {
    let mut out: Vec<(f64, String)> = Vec::new();
    for m in runs.iter().flat_map(|x| x.measurements.iter()) {
        if m.id().kind != kind {
            continue;
        }
        if let Some(h) = m.high {
            if !out.iter().any(|(v, _)| (v - h).abs() < 1e-9) {
                out.push((h, m.unit.clone()));
            }
        }
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// The figures the spread plot shows: (measurement kind, axis title).
pub const SPREAD: [(&str, &str); 2] = [
    ("travel_time", "travel time [s]"),
    ("oscillation", "oscillation [%]"),
];

/// Travel time and oscillation per controller and mode, one panel each
/// with its own axis: every run as a dot (colour = outcome), the group's
/// own limit(s) as a dashed line (the fast and the slow travel time
/// limits differ).
pub fn spread_svg(r: &SweepResult) -> String {
    let groups = groups(r);
    let (col_w, row_h) = (230u32, 330u32);
    let w = (col_w * groups.len().max(1) as u32).max(620);
    let h = row_h * SPREAD.len() as u32 + 40;
    let fig = Figure::new(
        w,
        h,
        &format!("{} — spread per controller and mode", r.name),
    );
    let drawn = (|| -> Drawn {
        let (panels, foot) = fig.root.split_vertically(h - 40);
        let areas = panels.split_evenly((SPREAD.len(), groups.len().max(1)));
        for (row, (kind, desc)) in SPREAD.iter().enumerate() {
            for (col, ((controller, mode), runs)) in groups.iter().enumerate() {
                let limits = limits_of(runs, kind);
                let values: Vec<(usize, &SweepRun, f64)> = runs
                    .iter()
                    .enumerate()
                    .filter_map(|(n, x)| x.worst(kind).map(|v| (n, *x, v)))
                    .collect();
                let hi = values
                    .iter()
                    .map(|v| v.2)
                    .chain(limits.iter().map(|l| l.0))
                    .fold(0.0, f64::max);
                let axis = chart::Axis::nice(0.0, if hi > 0.0 { hi * 1.05 } else { 1.0 }, 6.0);
                let mut c: Panel = ChartBuilder::on(&areas[row * groups.len() + col])
                    .margin(10)
                    .caption(format!("{controller} / {mode}"), ("sans-serif", 15))
                    .x_label_area_size(10)
                    .y_label_area_size(70)
                    .build_cartesian_2d(Ticked::new(-1.0, 1.0, vec![]), axis.coord())?;
                fig.tags.set("axis");
                let f = |v: &f64| axis.label(*v);
                c.configure_mesh()
                    .disable_x_mesh()
                    .y_label_formatter(&f)
                    .y_desc(*desc)
                    .label_style(("sans-serif", 13))
                    .axis_desc_style(("sans-serif", 14))
                    .bold_line_style(RGBColor(0xe4, 0xe4, 0xe4))
                    .draw()?;
                for (n, run, v) in &values {
                    // Deterministic jitter across the column.
                    let jitter = ((n * 37) % 61) as f64 / 30.0 - 1.0;
                    fig.tags.set(&format!("run {}", run.outcome.as_str()));
                    c.draw_series(std::iter::once(Circle::new(
                        (jitter * 0.8, *v),
                        3,
                        outcome_colour(run.outcome).mix(0.7).filled(),
                    )))?;
                }
                fig.tags.set(&format!("limit group-{col}"));
                for (v, unit) in &limits {
                    c.draw_series(DashedLineSeries::new(
                        [(-1.0, *v), (1.0, *v)],
                        6,
                        4,
                        BLACK.stroke_width(2),
                    ))?;
                    c.draw_series(std::iter::once(Text::new(
                        format!("limit {v} {unit}"),
                        (1.0, *v),
                        ("sans-serif", 13)
                            .into_font()
                            .color(&BLACK)
                            .pos(Pos::new(HPos::Right, VPos::Bottom)),
                    )))?;
                }
                fig.tags.clear();
            }
        }
        fig.tags.set("legend");
        let mut x = 10;
        for o in [
            Outcome::Pass,
            Outcome::Fail,
            Outcome::Infeasible,
            Outcome::Error,
        ] {
            foot.draw(&Circle::new((x + 5, 18), 5, outcome_colour(o).filled()))?;
            foot.draw(&Text::new(o.as_str(), (x + 14, 10), ("sans-serif", 14)))?;
            x += 95;
        }
        foot.draw(&Text::new(
            "dashed: the group's limit",
            (x + 10, 10),
            ("sans-serif", 14),
        ))?;
        fig.tags.clear();
        Ok(())
    })();
    if let Err(e) = drawn {
        tracing::warn!("{}", chart::drawing_error(e));
    }
    fig.finish()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::chart::check;
    use std::sync::OnceLock;

    /// Fast and slow travel, horizontal and vertical, two masses and two
    /// supplies; each run judged against its mode's travel-time limit.
    /// Made by hand, as a sweep would report it.
    fn both_ways() -> &'static SweepResult {
        use sledge_judge::eval::{Limits, Measurement, Verdict};
        static R: OnceLock<SweepResult> = OnceLock::new();
        R.get_or_init(|| {
            let limits = Limits::default();
            let mut runs = Vec::new();
            for mode in ["fast", "slow"] {
                for angle in [0.0, 90.0] {
                    for m_total in [0.9, 1.2] {
                        for supply_v in [9.0, 14.0] {
                            let index = runs.len();
                            let limit = if mode == "fast" {
                                limits.fast_travel_max_s
                            } else {
                                limits.slow_travel_max_s
                            };
                            let t = limit * (0.6 + 0.25 * m_total * 14.0 / supply_v);
                            let measurements = vec![
                                Measurement::check(
                                    "travel_time[1->6]".into(),
                                    t,
                                    "s",
                                    None,
                                    Some(limit),
                                ),
                                Measurement::check(
                                    "oscillation[1->6]".into(),
                                    3.0 * m_total,
                                    "%",
                                    None,
                                    Some(limits.oscillation_max_percent),
                                ),
                            ];
                            let fail = measurements.iter().any(|m| m.verdict == Verdict::Fail);
                            let outcome = if angle > 0.0 && mode == "fast" && supply_v < 10.0 {
                                Outcome::Infeasible
                            } else if fail {
                                Outcome::Fail
                            } else {
                                Outcome::Pass
                            };
                            let mut plant = sledge_plant::PlantOverrides::new();
                            plant
                                .set_text(&format!("layout_angle_deg={angle}"))
                                .unwrap();
                            runs.push(SweepRun {
                                index,
                                run_name: format!("run-{index}"),
                                controller: "pi-anti-windup".into(),
                                sequence: format!("{mode}-travel"),
                                mode,
                                repetition: 1,
                                seed: index as u64,
                                plant,
                                swept: vec![
                                    ("layout_angle_deg".into(), angle),
                                    ("m_total".into(), m_total),
                                    ("supply_v".into(), supply_v),
                                ],
                                outcome,
                                verdict: if fail { Verdict::Fail } else { Verdict::Pass },
                                bounds: vec![],
                                measurements,
                                errors: vec![],
                                sim_s: 4.0,
                                reproduce: String::new(),
                                core: None,
                            });
                        }
                    }
                }
            }
            SweepResult {
                name: "plots".into(),
                throughput: super::super::Throughput {
                    runs: runs.len(),
                    threads: 1,
                    simulated_s: 64.0,
                    wall_s: 1.0,
                    cpu_s: 1.0,
                },
                runs_total: runs.len(),
                runs,
                axes: vec![
                    "layout_angle_deg".into(),
                    "m_total".into(),
                    "supply_v".into(),
                ],
                heatmap: Some(("m_total".into(), "supply_v".into())),
                worst: 0,
                shard: None,
                plans_sha256: String::new(),
                merged_shards: 0,
                board: None,
            }
        })
    }

    #[test]
    fn spread_has_numeric_axes_and_each_groups_own_limit() {
        let r = both_ways();
        let svg = spread_svg(r);
        if std::env::var_os("SLEDGE_DUMP_PLOTS").is_some() {
            std::fs::write("/tmp/spread.svg", &svg).unwrap();
        }
        let axis = check::texts_in(&svg, "axis");
        assert!(axis.iter().any(|t| t == "travel time [s]"), "{axis:?}");
        assert!(axis.iter().any(|t| t == "oscillation [%]"), "{axis:?}");
        let ticks: Vec<f64> = axis.iter().filter_map(|t| t.parse().ok()).collect();
        assert!(ticks.len() >= 8, "{axis:?}");
        // Round ticks from 0 (not 7.21 / 5.41 / 3.60).
        assert!(ticks.contains(&0.0));
        let axes = check::axes(&axis);
        assert_eq!(axes.len(), 4, "{axis:?}");
        for a in axes {
            assert!(
                a.len() >= 3 && a[0] == 0.0 && check::round_steps(&a),
                "{a:?}"
            );
        }
        let limits = sledge_judge::eval::Limits::default();
        let groups = groups(r);
        assert_eq!(groups.len(), 2);
        for (i, ((_, mode), _)) in groups.iter().enumerate() {
            let want = match *mode {
                "fast" => limits.fast_travel_max_s,
                _ => limits.slow_travel_max_s,
            };
            let texts = check::texts_in(&svg, &format!("group-{i}"));
            assert!(
                texts.contains(&format!("limit {want} s")),
                "{mode}: {texts:?}"
            );
            let other = if want == limits.fast_travel_max_s {
                limits.slow_travel_max_s
            } else {
                limits.fast_travel_max_s
            };
            assert!(
                !texts.contains(&format!("limit {other} s")),
                "{mode}: {texts:?}"
            );
        }
        assert!(svg.contains("<g class=\"run pass\">"));
        let legend = check::texts_in(&svg, "legend");
        for o in ["pass", "fail", "infeasible", "error"] {
            assert!(legend.iter().any(|t| t == o), "{legend:?}");
        }
    }

    #[test]
    fn heat_map_is_faceted_by_orientation_with_a_colour_scale() {
        let r = both_ways();
        let svg = heatmap_svg(r, "m_total", "supply_v").unwrap();
        if std::env::var_os("SLEDGE_DUMP_PLOTS").is_some() {
            std::fs::write("/tmp/heatmap.svg", &svg).unwrap();
        }
        let facets = check::texts_in(&svg, "facet");
        for o in ["horizontal", "vertical, slot 6 up"] {
            assert!(
                facets
                    .iter()
                    .filter(|t| t.ends_with(&format!("· {o}")))
                    .count()
                    == 2,
                "{o}: {facets:?}"
            );
        }
        // The colour scale: numeric ticks 0..100 with its unit.
        let scale = check::texts_in(&svg, "colour-scale");
        for t in [
            "0",
            "20",
            "40",
            "60",
            "80",
            "100",
            "pass rate of feasible runs [%]",
        ] {
            assert!(scale.iter().any(|s| s == t), "{t}: {scale:?}");
        }
        // Viridis, not red/green: its ends are dark purple and yellow.
        assert!(
            svg.contains("fill=\"#440154\"")
                || svg.contains("fill=\"#FDE725\"")
                || svg.contains("fill=\"#FDE724\""),
            "viridis"
        );
        let axis = check::texts_in(&svg, "axis");
        assert!(axis.iter().any(|t| t == "m_total [× nominal]"), "{axis:?}");
        assert!(axis.iter().any(|t| t == "supply_v [V]"), "{axis:?}");
        for v in ["0.9", "1.2", "9", "14"] {
            assert!(axis.iter().any(|t| t == v), "{v}: {axis:?}");
        }
        assert!(svg.contains("<g class=\"cell "));
    }

    #[test]
    fn orientations_and_keys_are_named() {
        assert_eq!(orientation(0.0), "horizontal");
        assert_eq!(orientation(90.0), "vertical, slot 6 up");
        assert_eq!(orientation(-90.0), "vertical, slot 1 up");
        assert_eq!(key_label("layout_angle_deg"), "layout_angle_deg [°]");
        assert_eq!(key_label("f_coulomb"), "f_coulomb [× nominal]");
    }
}
