//! Terminal tables (comfy-table).

use comfy_table::{presets, Cell, Color, ContentArrangement, Table};

use super::{problems, ReportRun};
use sledge_judge::eval::{Measurement, RunResult, Verdict};
use sledge_judge::plan::mode_name;

fn verdict_cell(v: Verdict, color: bool) -> Cell {
    let cell = Cell::new(v.as_str().to_uppercase());
    if !color {
        return cell;
    }
    cell.fg(match v {
        Verdict::Pass => Color::Green,
        Verdict::Fail => Color::Red,
        Verdict::Error => Color::Yellow,
    })
}

/// The worst (largest) value among measurements whose name starts with `prefix`.
fn worst(r: &RunResult, prefix: &str) -> Option<f64> {
    r.measurements
        .iter()
        .filter(|m| m.name.starts_with(prefix) && m.value.is_finite())
        .map(|m| m.value)
        .reduce(f64::max)
}

fn figure(v: Option<f64>, decimals: usize) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.decimals$}"))
}

fn new_table() -> Table {
    let mut table = Table::new();
    table
        .load_style(presets::UTF8_FULL_CONDENSED)
        .set_content_arrangement(ContentArrangement::Dynamic);
    table
}

/// The console's width, words unbroken, colour as asked.
fn fit(table: &mut Table, color: bool) {
    crate::console::fit_table_to(table, crate::console::width(), color);
}

/// `P passed, F failed, E errors`.
pub fn counts_line(results: &[RunResult]) -> String {
    let pass = results
        .iter()
        .filter(|r| r.verdict == Verdict::Pass)
        .count();
    let fail = results
        .iter()
        .filter(|r| r.verdict == Verdict::Fail)
        .count();
    let error = results.len() - pass - fail;
    format!("{pass} passed, {fail} failed, {error} errors")
}

/// One row per run with its worst figures; `color` for a terminal.
pub fn summary_table(results: &[RunResult], color: bool) -> String {
    let mut table = new_table();
    table.set_header(vec![
        "run",
        "controller",
        "mode",
        "verdict",
        "travel max [s]",
        "oscillation max [%]",
        "overshoot max [%]",
        "arrival max [m/s]",
        "problems",
    ]);
    for r in results {
        table.add_row(vec![
            Cell::new(&r.plan.run_name),
            Cell::new(&r.plan.controller_name),
            Cell::new(mode_name(r.plan.mode)),
            verdict_cell(r.verdict, color),
            Cell::new(figure(worst(r, "travel_time"), 3)),
            Cell::new(figure(worst(r, "oscillation"), 1)),
            Cell::new(figure(worst(r, "overshoot"), 1)),
            Cell::new(figure(worst(r, "arrival_speed"), 3)),
            Cell::new(problems(r)),
        ]);
    }
    fit(&mut table, color);
    format!("{table}\n{}\n", counts_line(results))
}

/// What was tested, above the tables: `device: ...` once when every run
/// had the same device, else one line per run.
pub fn device_header(runs: &[ReportRun]) -> String {
    let lines: Vec<(String, String)> = runs
        .iter()
        .map(|r| {
            let d = r.ctx.device.as_ref().map_or_else(
                || "unknown (no Hello)".to_string(),
                super::DeviceIdentity::summary,
            );
            (r.result.plan.run_name.clone(), d)
        })
        .collect();
    let mut distinct: Vec<&str> = Vec::new();
    for (_, d) in &lines {
        if !distinct.contains(&d.as_str()) {
            distinct.push(d);
        }
    }
    // One line however many runs: the device, and how many others (a
    // campaign's runs differ in their seed and plant; --json lists each).
    let text = match distinct.as_slice() {
        [] => return String::new(),
        [one] => format!("device: {one}"),
        [first, rest @ ..] => format!(
            "device: {first} (and {} other setting(s) over {} runs; --json names each run's)",
            rest.len(),
            lines.len()
        ),
    };
    format!(
        "{}\n",
        crate::console::wrap(&text, crate::console::width(), 2).trim_end()
    )
}

fn limit(m: &Measurement, v: Option<f64>) -> String {
    match v {
        Some(v) if m.unit == "bool" => format!("{v:.0}"),
        Some(v) => format!("{v}"),
        None => "-".to_string(),
    }
}

/// Every measurement of one run with its limits.
pub fn measurements_table(result: &RunResult, color: bool) -> String {
    measurements(result, color, false)
}

/// The measurements of one run that did not pass (the others counted).
pub fn failed_measurements_table(result: &RunResult, color: bool) -> String {
    measurements(result, color, true)
}

fn measurements(result: &RunResult, color: bool, failed_only: bool) -> String {
    let mut table = new_table();
    table.set_header(vec![
        "measurement",
        "value",
        "unit",
        "low",
        "high",
        "verdict",
        "note",
    ]);
    let shown = |m: &&Measurement| !failed_only || m.verdict != Verdict::Pass;
    for m in result.measurements.iter().filter(shown) {
        table.add_row(vec![
            Cell::new(&m.name),
            Cell::new(format!("{:.4}", m.value)),
            Cell::new(&m.unit),
            Cell::new(limit(m, m.low)),
            Cell::new(limit(m, m.high)),
            verdict_cell(m.verdict, color),
            Cell::new(m.note.as_deref().unwrap_or("")),
        ]);
    }
    fit(&mut table, color);
    let hidden = result.measurements.len() - table.row_count();
    let mut out = format!("{}: {}\n", result.plan.run_name, result.verdict.as_str());
    if table.row_count() > 0 {
        out += &format!("{table}\n");
    }
    if hidden > 0 {
        out += &format!("({hidden} passing measurements not shown; --verbose shows them)\n");
    }
    let width = crate::console::width();
    for e in &result.errors {
        out += &crate::console::wrap(&format!("error: {e}"), width, 2);
    }
    for f in &result.findings {
        out += &crate::console::wrap(&format!("finding: {f}"), width, 2);
    }
    for n in &result.notes {
        out += &crate::console::wrap(&format!("note: {n}"), width, 2);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::fixtures::three_results;

    #[test]
    fn summary_lists_every_run_with_its_verdict() {
        let runs: Vec<RunResult> = three_results().into_iter().map(|r| r.0).collect();
        let text = summary_table(&runs, false);
        // The run column read top to bottom (a name too long for the
        // console's width continues on the row's next line).
        let names: String = text
            .lines()
            .filter_map(|l| l.split('┆').next())
            .map(|c| c.trim_start_matches('│').trim())
            .collect();
        for r in &runs {
            assert!(names.contains(&r.plan.run_name), "{text}");
        }
        for line in text.lines() {
            assert!(line.chars().count() <= 100, "{line:?}\n{text}");
        }
        assert!(text.contains("PASS") && text.contains("FAIL") && text.contains("ERROR"));
        assert!(text.contains("1 passed, 1 failed, 1 errors"), "{text}");
        // No ANSI escapes without colour.
        assert!(!text.contains('\u{1b}'));
    }

    #[test]
    fn header_names_the_device_in_one_line_however_many_runs() {
        let mut runs = crate::report::fixtures::three_runs();
        let text = device_header(&runs);
        assert!(
            text.starts_with("device: emulated-board, firmware 0.1.0 build 1a2b3c4d"),
            "{text}"
        );
        // One entry, wrapped to the width: continuation lines indented.
        assert!(text.lines().skip(1).all(|l| l.starts_with("  ")), "{text}");
        runs[1].ctx.device = None;
        let text = device_header(&runs);
        let words = text.split_whitespace().collect::<Vec<_>>().join(" ");
        assert!(
            words.contains("and 1 other setting(s) over 3 runs"),
            "{text}"
        );
        for line in text.lines() {
            assert!(
                line.chars().count() <= usize::from(crate::console::width()),
                "{text}"
            );
        }
    }

    #[test]
    fn measurement_table_shows_limits() {
        let run = three_results().remove(1).0;
        let text = measurements_table(&run, false);
        assert!(text.contains("oscillation[1->6]"), "{text}");
        assert!(text.contains("travel_time[6->1]"), "{text}");
        assert!(text.contains("| 4 ") || text.contains(" 4 "), "{text}");
    }
}
