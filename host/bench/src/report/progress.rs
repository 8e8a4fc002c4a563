//! Progress while a campaign runs: an indicatif bar on a terminal, plain
//! lines otherwise (CI logs, pipes).

use std::io::{IsTerminal, Write};

use indicatif::{ProgressBar, ProgressStyle};

use sledge_judge::eval::RunResult;
use sledge_judge::plan::RunPlan;

enum Sink {
    Bar(ProgressBar),
    Lines(Box<dyn Write + Send>),
}

pub struct Progress {
    sink: Sink,
    total: usize,
    done: usize,
}

impl Progress {
    /// A bar (drawn on stderr) if stdout is a terminal, plain lines on
    /// stdout otherwise.
    pub fn stdout(total: usize) -> Progress {
        if std::io::stdout().is_terminal() {
            Progress::bar(total)
        } else {
            Progress::lines(total, Box::new(std::io::stdout()))
        }
    }

    /// A bar if stderr is a terminal, plain lines on stderr otherwise.
    pub fn stderr(total: usize) -> Progress {
        if std::io::stderr().is_terminal() {
            Progress::bar(total)
        } else {
            Progress::lines(total, Box::new(std::io::stderr()))
        }
    }

    fn bar(total: usize) -> Progress {
        let bar = ProgressBar::new(total as u64);
        if let Ok(style) =
            ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} {msg}")
        {
            bar.set_style(style);
        }
        Progress {
            sink: Sink::Bar(bar),
            total,
            done: 0,
        }
    }

    /// Whether this is a bar (a run's start is its message) or lines (a
    /// start line is one line more per run).
    pub fn is_bar(&self) -> bool {
        matches!(self.sink, Sink::Bar(_))
    }

    /// Plain lines into `out`.
    pub fn lines(total: usize, out: Box<dyn Write + Send>) -> Progress {
        Progress {
            sink: Sink::Lines(out),
            total,
            done: 0,
        }
    }

    /// Counts from `done` of `total`: one part of a larger job (each of
    /// `identify`'s phases is its own run, `[2/5]` of the whole).
    pub fn part_of(mut self, done: usize, total: usize) -> Progress {
        self.done = done;
        self.total = total.max(done);
        if let Sink::Bar(bar) = &self.sink {
            bar.set_length(self.total as u64);
            bar.set_position(done as u64);
        }
        self
    }

    pub fn start_run(&mut self, plan: &RunPlan) {
        let n = self.done + 1;
        match &mut self.sink {
            Sink::Bar(bar) => bar.set_message(plan.run_name.clone()),
            Sink::Lines(out) => {
                let _ = writeln!(out, "[{n}/{}] {} ...", self.total, plan.run_name);
            }
        }
    }

    pub fn finish_run(&mut self, result: &RunResult) {
        self.done += 1;
        let line = format!(
            "[{}/{}] {}: {}{}",
            self.done,
            self.total,
            result.plan.run_name,
            result.verdict.as_str(),
            match super::problems(result) {
                p if p.is_empty() => String::new(),
                p => format!(" ({p})"),
            }
        );
        match &mut self.sink {
            Sink::Bar(bar) => {
                bar.println(line);
                bar.inc(1);
            }
            Sink::Lines(out) => {
                let _ = writeln!(out, "{line}");
                let _ = out.flush();
            }
        }
    }

    /// Clears the bar so the summary table prints cleanly.
    pub fn finish(self) {
        if let Sink::Bar(bar) = self.sink {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::fixtures::three_results;
    use std::sync::{Arc, Mutex};

    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_part_of_a_larger_job_counts_from_its_place() {
        let runs = three_results();
        let out = Shared::default();
        let mut p = Progress::lines(1, Box::new(out.clone())).part_of(2, 5);
        p.start_run(&runs[0].0.plan);
        p.finish_run(&runs[0].0);
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        assert!(text.starts_with("[3/5] fast-travel"), "{text}");
        assert!(text.lines().nth(1).unwrap().ends_with(": pass"), "{text}");
    }

    #[test]
    fn plain_lines_count_runs_and_give_verdicts() {
        let runs = three_results();
        let out = Shared::default();
        let mut p = Progress::lines(runs.len(), Box::new(out.clone()));
        for (r, _) in &runs {
            p.start_run(&r.plan);
            p.finish_run(r);
        }
        p.finish();
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 6, "{text}");
        assert!(lines[0].starts_with("[1/3] fast-travel"), "{text}");
        assert!(lines[1].ends_with(": pass"), "{text}");
        assert!(lines[3].starts_with("[2/3] oscillating: fail ("), "{text}");
        assert!(lines[3].contains("oscillation[1->6] = 24.9"), "{text}");
        assert!(lines[5].contains("error (bench: link lost"), "{text}");
    }
}
