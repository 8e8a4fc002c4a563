//! Standard output and error that a reader may close: `| head`, `| true`
//! or a closed stderr never panics a command (`println!` and `eprintln!`
//! do), later runs go on and files are still written.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};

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
