//! Standard output that a reader may close.

use anyhow::Result;

/// Writes to stdout; a reader that went away (`| head`, `| true`) ends
/// the output quietly instead of a panic. Returns whether it was written.
pub fn out(text: &str) -> Result<bool> {
    use std::io::Write;
    static GONE: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
    if GONE.load(std::sync::atomic::Ordering::Relaxed) {
        return Ok(false);
    }
    let mut o = std::io::stdout().lock();
    match o.write_all(text.as_bytes()).and_then(|_| o.flush()) {
        Ok(()) => Ok(true),
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
            GONE.store(true, std::sync::atomic::Ordering::Relaxed);
            Ok(false)
        }
        Err(e) => Err(anyhow::anyhow!("writing to stdout: {e}")),
    }
}
