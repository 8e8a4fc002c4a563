//! Standard output and error that a reader may close: `| head`, `| true`
//! or a closed stderr never panics a command (`println!` and `eprintln!`
//! do), later runs go on and files are still written. And the console's
//! settings, set once by the binary: `--color` (with `NO_COLOR`), `-q` /
//! `--verbose`, and the width tables are fitted to.

use std::io::{IsTerminal, Write};
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};

/// A line on stderr, or nothing when stderr is gone.
#[macro_export]
macro_rules! note {
    ($($t:tt)*) => {
        $crate::console::note_line(&format!($($t)*))
    };
}

/// A line on stdout through [`out`], the error ignored (a reader that went
/// away is not the command's failure).
#[macro_export]
macro_rules! say {
    ($($t:tt)*) => {
        let _ = $crate::console::out(&format!("{}\n", format!($($t)*)));
    };
}

/// `--color`: colour codes on a terminal (`auto`, unless `NO_COLOR` is set
/// and not empty), always, or never.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum ColorChoice {
    #[default]
    Auto,
    Always,
    Never,
}

/// How much a command says: `-q` the summary alone, `--verbose` every
/// run's measurement table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default)]
pub enum Verbosity {
    Quiet,
    #[default]
    Normal,
    Verbose,
}

static COLOR: AtomicU8 = AtomicU8::new(0);
static VERBOSITY: AtomicU8 = AtomicU8::new(1);
/// Something reached stdout (a report, a table): an error after it must
/// not print a second document.
static WROTE_STDOUT: AtomicBool = AtomicBool::new(false);

/// Sets the console's settings (the binary, once, before any output).
pub fn configure(color: ColorChoice, verbosity: Verbosity) {
    COLOR.store(color as u8, Ordering::Relaxed);
    VERBOSITY.store(verbosity as u8, Ordering::Relaxed);
}

pub fn color_choice() -> ColorChoice {
    match COLOR.load(Ordering::Relaxed) {
        1 => ColorChoice::Always,
        2 => ColorChoice::Never,
        _ => ColorChoice::Auto,
    }
}

pub fn verbosity() -> Verbosity {
    match VERBOSITY.load(Ordering::Relaxed) {
        0 => Verbosity::Quiet,
        2 => Verbosity::Verbose,
        _ => Verbosity::Normal,
    }
}

pub fn quiet() -> bool {
    verbosity() == Verbosity::Quiet
}

pub fn verbose() -> bool {
    verbosity() == Verbosity::Verbose
}

/// `NO_COLOR` set to anything but the empty string (no-color.org).
fn no_color_env() -> bool {
    std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty())
}

/// Whether colour codes go to a stream that is (or is not) a terminal.
pub fn color_for(choice: ColorChoice, terminal: bool, no_color: bool) -> bool {
    match choice {
        ColorChoice::Always => true,
        ColorChoice::Never => false,
        ColorChoice::Auto => terminal && !no_color,
    }
}

/// Colour on stdout (tables).
pub fn color_stdout() -> bool {
    color_for(
        color_choice(),
        std::io::stdout().is_terminal(),
        no_color_env(),
    )
}

/// Colour on stderr (the log, progress).
pub fn color_stderr() -> bool {
    color_for(
        color_choice(),
        std::io::stderr().is_terminal(),
        no_color_env(),
    )
}

/// Tables are fitted to this many columns when the terminal's width is
/// unknown (a pipe, a file, CI).
pub const DEFAULT_WIDTH: u16 = 100;

/// The width tables are fitted to: stdout's terminal, else `COLUMNS`,
/// else [`DEFAULT_WIDTH`].
pub fn width() -> u16 {
    let terminal = comfy_table::Table::new().width();
    let columns = std::env::var("COLUMNS").ok().and_then(|c| c.parse().ok());
    pick_width(terminal, columns)
}

fn pick_width(terminal: Option<u16>, columns: Option<u16>) -> u16 {
    terminal
        .or(columns)
        .filter(|w| *w >= 20)
        .unwrap_or(DEFAULT_WIDTH)
}

/// A column never narrower than this word's length (padding included),
/// so words do not break; longer words than this may.
const MAX_WORD: usize = 40;

/// A column too wide for the table gives way down to this many characters.
const MIN_SHRUNK: usize = 6;

/// Fits `table` to [`width`] without breaking words: every column at least
/// as wide as its longest word (up to 40 characters), unless the words
/// cannot stand side by side in the width, when the widest columns give
/// way first; colour only when [`color_stdout`]. Call after the rows are in.
pub fn fit_table(table: &mut comfy_table::Table) {
    fit_table_to(table, width(), color_stdout());
}

/// [`fit_table`] for a given width and colour.
pub fn fit_table_to(table: &mut comfy_table::Table, width: u16, color: bool) {
    use comfy_table::{ColumnConstraint, ContentArrangement, Width};
    table
        .set_content_arrangement(ContentArrangement::Dynamic)
        .set_width(width);
    // Styling follows the choice, not comfy-table's own look at stdout.
    table.force_no_tty();
    if color {
        table.enforce_styling();
    }
    let mut longest: Vec<usize> = Vec::new();
    let mut grow = |i: usize, text: &str| {
        let w = text
            .split_whitespace()
            .map(|w| w.chars().count())
            .max()
            .unwrap_or(0)
            .min(MAX_WORD);
        if longest.len() <= i {
            longest.resize(i + 1, 0);
        }
        longest[i] = longest[i].max(w);
    };
    if let Some(h) = table.header() {
        for (i, c) in h.cell_iter().enumerate() {
            grow(i, &c.content());
        }
    }
    for row in table.row_iter() {
        for (i, c) in row.cell_iter().enumerate() {
            grow(i, &c.content());
        }
    }
    // Padding (1 + 1) and a border per column, and the last border: when
    // the words do not fit side by side, the widest columns give first.
    let available = usize::from(width).saturating_sub(3 * longest.len() + 1);
    while longest.iter().sum::<usize>() > available {
        let Some(widest) = longest.iter_mut().max() else {
            break;
        };
        if *widest <= MIN_SHRUNK {
            break;
        }
        *widest -= 1;
    }
    for (col, w) in table.column_iter_mut().zip(longest) {
        let w = u16::try_from(w + 2).unwrap_or(u16::MAX);
        col.set_constraint(ColumnConstraint::LowerBoundary(Width::Fixed(w)));
    }
}

/// `text` broken at spaces into lines of at most `width` characters (a
/// word longer than that stands alone), continuation lines indented by
/// `indent` spaces; each line ends in a newline.
pub fn wrap(text: &str, width: u16, indent: usize) -> String {
    let width = usize::from(width).max(indent + 10);
    let mut out = String::new();
    let mut line = String::new();
    let (mut len, mut words) = (0, 0);
    for word in text.split_whitespace() {
        let n = word.chars().count();
        if words > 0 && len + 1 + n > width {
            out += &line;
            out.push('\n');
            line = " ".repeat(indent);
            (len, words) = (indent, 0);
        }
        if words > 0 {
            line.push(' ');
            len += 1;
        }
        line += word;
        len += n;
        words += 1;
    }
    if words > 0 {
        out += &line;
        out.push('\n');
    }
    out
}

/// Writes `line` and a newline to stderr; a closed or full stderr is
/// ignored.
pub fn note_line(line: &str) {
    let mut e = std::io::stderr().lock();
    let _ = e
        .write_all(line.as_bytes())
        .and_then(|_| e.write_all(b"\n"));
}

/// Writes to stdout; a reader that went away ends the output quietly.
/// Returns whether it was written; other errors (a full disk behind a
/// redirect) are errors.
pub fn out(text: &str) -> std::io::Result<bool> {
    static GONE: AtomicBool = AtomicBool::new(false);
    if GONE.load(Ordering::Relaxed) {
        return Ok(false);
    }
    WROTE_STDOUT.store(true, Ordering::Relaxed);
    let mut o = std::io::stdout().lock();
    match o.write_all(text.as_bytes()).and_then(|_| o.flush()) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            GONE.store(true, Ordering::Relaxed);
            Ok(false)
        }
        Err(e) => Err(e),
    }
}

/// Whether anything was written to stdout through [`out`].
pub fn wrote_stdout() -> bool {
    WROTE_STDOUT.load(Ordering::Relaxed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use comfy_table::Table;

    #[test]
    fn colour_follows_the_choice_the_terminal_and_no_color() {
        assert!(color_for(ColorChoice::Auto, true, false));
        assert!(!color_for(ColorChoice::Auto, true, true));
        assert!(!color_for(ColorChoice::Auto, false, false));
        assert!(color_for(ColorChoice::Always, false, true));
        assert!(!color_for(ColorChoice::Never, true, false));
    }

    #[test]
    fn wrapped_lines_keep_to_the_width_and_their_words() {
        let text = "finding: move 1->6: telemetry and plant truth differ beyond the \
                    sensors' accuracy: arrival speed 0.153 m/s by telemetry, 0.112 in truth";
        let w = wrap(text, 40, 2);
        for l in w.lines() {
            assert!(l.chars().count() <= 40, "{l:?}\n{w}");
        }
        assert!(w.starts_with("finding: move 1->6:"), "{w}");
        assert!(
            w.lines()
                .skip(1)
                .all(|l| l.starts_with("  ") && !l.starts_with("   ")),
            "{w}"
        );
        let words: Vec<&str> = w.split_whitespace().collect();
        assert_eq!(words, text.split_whitespace().collect::<Vec<_>>());
        assert_eq!(wrap("short", 40, 2), "short\n");
    }

    #[test]
    fn width_is_the_terminal_else_columns_else_100() {
        assert_eq!(pick_width(Some(132), Some(80)), 132);
        assert_eq!(pick_width(None, Some(80)), 80);
        assert_eq!(pick_width(None, None), 100);
        // A nonsense width is not a table of one-letter columns.
        assert_eq!(pick_width(Some(3), None), 100);
    }

    #[test]
    fn a_fitted_table_keeps_to_its_width_and_its_words() {
        let mut t = Table::new();
        t.set_header(["measurement", "value", "note"]);
        let note = "the sledge reversed before slot 6 while the clamps were engaged, \
                    twice in a row, at a speed above the limit of the clamp check";
        t.add_row(["clamp_speed_check[1->6]", "0.3125", note]);
        fit_table_to(&mut t, 60, false);
        let text = t.to_string();
        for line in text.lines() {
            assert!(line.chars().count() <= 60, "{line:?} over 60:\n{text}");
        }
        // No word is broken across lines.
        assert!(text.contains("clamp_speed_check[1->6]"), "{text}");
        for word in note.split_whitespace() {
            assert!(text.contains(word), "`{word}` broken:\n{text}");
        }
        assert!(!text.contains('\u{1b}'), "{text}");
    }

    #[test]
    fn words_too_long_to_stand_side_by_side_give_way_to_the_width() {
        let mut t = Table::new();
        let long = "campaign-with-a-long-name/slot-pair-1-6-fast-state-feedback-r3";
        t.set_header(["run", "controller", "mode", "verdict", "problems"]);
        t.add_row([
            long,
            "state-feedback",
            "fast",
            "PASS",
            "travel_time[1->6] = 0.9 s",
        ]);
        fit_table_to(&mut t, 70, false);
        let text = t.to_string();
        for line in text.lines() {
            assert!(line.chars().count() <= 70, "{line:?} over 70:\n{text}");
        }
        // The short words stay whole.
        assert!(
            text.contains("controller") && text.contains("verdict"),
            "{text}"
        );
    }
}
