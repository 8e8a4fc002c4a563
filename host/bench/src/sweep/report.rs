//! A sweep's outputs: the summary table, JSON, the per-run CSV, the pass/
//! fail heat map and the spread plot (SVG). `infeasible` is its own outcome
//! in every one of them.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use comfy_table::{presets, Cell, ContentArrangement, Table};
use serde_json::{json, Value};

use super::{Outcome, SweepResult, SweepRun};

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

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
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

/// Pass/fail over two swept keys, one panel per controller and mode. Each
/// cell: the pass rate over its feasible runs (green = all pass, red = none),
/// grey with a cross where every run is infeasible; the counts inside.
pub fn heatmap_svg(r: &SweepResult, x_key: &str, y_key: &str) -> Option<String> {
    let val = |run: &SweepRun, k: &str| run.swept.iter().find(|(kk, _)| kk == k).map(|(_, v)| *v);
    let xs: Vec<f64> = r.runs.iter().filter_map(|x| val(x, x_key)).collect();
    let ys: Vec<f64> = r.runs.iter().filter_map(|x| val(x, y_key)).collect();
    if xs.is_empty() || ys.is_empty() {
        return None;
    }
    let (bx, by) = (bins(&xs), bins(&ys));
    let groups = groups(r);
    let (cell, left, top, gap) = (36.0, 80.0, 50.0, 40.0);
    let panel_w = bx.len() as f64 * cell;
    let w = left + groups.len() as f64 * (panel_w + gap) + 20.0;
    let h = top + by.len() as f64 * cell + 70.0;
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"11\">\n\
         <title>{} — pass rate over {x_key} × {y_key}</title>\n",
        escape(&r.name)
    );
    for (g, ((controller, mode), runs)) in groups.iter().enumerate() {
        let x0 = left + g as f64 * (panel_w + gap);
        let _ = writeln!(
            s,
            "<text x=\"{x0}\" y=\"20\" font-weight=\"bold\">{} / {mode}</text>",
            escape(controller)
        );
        let mut cells: BTreeMap<(usize, usize), Counts> = BTreeMap::new();
        for run in runs {
            let (Some(vx), Some(vy)) = (val(run, x_key), val(run, y_key)) else {
                continue;
            };
            if let (Some(i), Some(j)) = (bin_of(&bx, vx), bin_of(&by, vy)) {
                cells.entry((i, j)).or_default().add(run.outcome);
            }
        }
        for ((i, j), c) in &cells {
            let (cx, cy) = (
                x0 + *i as f64 * cell,
                top + (by.len() - 1 - j) as f64 * cell,
            );
            let (fill, class) = match c.pass_rate() {
                None => ("#bbbbbb".to_string(), "infeasible"),
                Some(p) => (
                    format!(
                        "rgb({},{},{})",
                        (220.0 * (1.0 - p) + 30.0) as u8,
                        (180.0 * p + 40.0) as u8,
                        60
                    ),
                    if p >= 1.0 {
                        "pass"
                    } else if p <= 0.0 {
                        "fail"
                    } else {
                        "mixed"
                    },
                ),
            };
            let _ = writeln!(
                s,
                "<rect class=\"cell {class}\" x=\"{cx}\" y=\"{cy}\" width=\"{cell}\" height=\"{cell}\" fill=\"{fill}\" stroke=\"white\"><title>pass {} fail {} infeasible {} error {}</title></rect>",
                c.pass, c.fail, c.infeasible, c.error
            );
            if c.infeasible > 0 {
                let _ = writeln!(
                    s,
                    "<path class=\"infeasible-mark\" d=\"M{cx} {cy} l{cell} {cell} M{} {cy} l-{cell} {cell}\" stroke=\"#555\" stroke-width=\"{}\"/>",
                    cx + cell,
                    if c.pass_rate().is_none() { 1.5 } else { 0.5 }
                );
            }
            let _ = writeln!(
                s,
                "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\" fill=\"white\">{}/{}</text>",
                cx + cell / 2.0,
                cy + cell / 2.0 + 4.0,
                c.pass,
                c.total()
            );
        }
        for (i, (lo, hi)) in bx.iter().enumerate() {
            let label = if lo == hi {
                format!("{lo}")
            } else {
                format!("{:.3}", (lo + hi) / 2.0)
            };
            let _ = writeln!(
                s,
                "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{label}</text>",
                x0 + (i as f64 + 0.5) * cell,
                top + by.len() as f64 * cell + 14.0
            );
        }
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>",
            x0 + panel_w / 2.0,
            top + by.len() as f64 * cell + 32.0,
            escape(x_key)
        );
    }
    for (j, (lo, hi)) in by.iter().enumerate() {
        let label = if lo == hi {
            format!("{lo}")
        } else {
            format!("{:.3}", (lo + hi) / 2.0)
        };
        let _ = writeln!(
            s,
            "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{label}</text>",
            left - 6.0,
            top + (by.len() - 1 - j) as f64 * cell + cell / 2.0 + 4.0
        );
    }
    let _ = writeln!(
        s,
        "<text x=\"12\" y=\"{}\" transform=\"rotate(-90 12 {})\" text-anchor=\"middle\">{}</text>",
        top + by.len() as f64 * cell / 2.0,
        top + by.len() as f64 * cell / 2.0,
        escape(y_key)
    );
    let _ = writeln!(
        s,
        "<text x=\"{left}\" y=\"{}\">green: all feasible runs pass · red: none · grey ✕: infeasible (physics) · cell text: pass/runs</text>",
        h - 12.0
    );
    s.push_str("</svg>\n");
    Some(s)
}

/// Travel time and oscillation per controller and mode: every run as a dot
/// (colour = outcome) with the limit as a line.
pub fn spread_svg(r: &SweepResult) -> String {
    let groups = groups(r);
    let panels = [
        ("travel_time", "travel time (s)"),
        ("oscillation", "oscillation (%)"),
    ];
    let (pw, ph, left, top) = (120.0, 300.0, 60.0, 40.0);
    let w = left + groups.len() as f64 * pw + 20.0;
    let h = top + panels.len() as f64 * (ph + 60.0);
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-family=\"sans-serif\" font-size=\"11\">\n<title>{} — spread per controller</title>\n",
        escape(&r.name)
    );
    for (p, (kind, label)) in panels.iter().enumerate() {
        let y0 = top + p as f64 * (ph + 60.0);
        let values: Vec<f64> = r.runs.iter().filter_map(|x| x.worst(kind)).collect();
        let limit = r
            .runs
            .iter()
            .flat_map(|x| x.measurements.iter())
            .filter(|m| m.id().kind == *kind)
            .filter_map(|m| m.high)
            .fold(f64::NAN, f64::min);
        let vmax = values
            .iter()
            .copied()
            .chain(std::iter::once(if limit.is_finite() { limit } else { 0.0 }))
            .fold(0.0, f64::max)
            .max(1e-9)
            * 1.1;
        let y = |v: f64| y0 + ph - v / vmax * ph;
        let _ = writeln!(
            s,
            "<text x=\"{left}\" y=\"{}\" font-weight=\"bold\">{label}</text>",
            y0 - 8.0
        );
        let _ = writeln!(
            s,
            "<line x1=\"{left}\" y1=\"{}\" x2=\"{left}\" y2=\"{}\" stroke=\"black\"/>",
            y0,
            y0 + ph
        );
        for k in 0..=4 {
            let v = vmax * k as f64 / 4.0;
            let _ = writeln!(
                s,
                "<text x=\"{}\" y=\"{}\" text-anchor=\"end\">{v:.2}</text>",
                left - 4.0,
                y(v) + 4.0
            );
        }
        if limit.is_finite() {
            let _ = writeln!(
                s,
                "<line class=\"limit\" x1=\"{left}\" y1=\"{0}\" x2=\"{1}\" y2=\"{0}\" stroke=\"red\" stroke-dasharray=\"4 3\"/>",
                y(limit),
                w - 20.0
            );
        }
        for (g, ((controller, mode), runs)) in groups.iter().enumerate() {
            let xc = left + (g as f64 + 0.5) * pw;
            for (n, run) in runs.iter().enumerate() {
                let Some(v) = run.worst(kind) else { continue };
                let jitter = ((n * 37) % 60) as f64 - 30.0;
                let fill = match run.outcome {
                    Outcome::Pass => "#2a8a3a",
                    Outcome::Fail => "#c0392b",
                    Outcome::Infeasible => "#888888",
                    Outcome::Error => "#d4a017",
                };
                let _ = writeln!(
                    s,
                    "<circle class=\"run {}\" cx=\"{}\" cy=\"{}\" r=\"2\" fill=\"{fill}\" fill-opacity=\"0.6\"/>",
                    run.outcome.as_str(),
                    xc + jitter,
                    y(v)
                );
            }
            let _ = writeln!(
                s,
                "<text x=\"{xc}\" y=\"{}\" text-anchor=\"middle\">{} / {mode}</text>",
                y0 + ph + 16.0,
                escape(controller)
            );
        }
    }
    let _ = writeln!(
        s,
        "<text x=\"{left}\" y=\"{}\">green pass · red fail · grey infeasible · yellow error · dashed: limit</text>",
        h - 8.0
    );
    s.push_str("</svg>\n");
    s
}
