//! Ctrl-C and SIGTERM: the same request to stop, everywhere.

use std::sync::atomic::{AtomicBool, Ordering};

use tokio_util::sync::CancellationToken;

/// Set by the first Ctrl-C or SIGTERM: the command stops what it does,
/// writes its reports, and exits 130.
static INTERRUPTED: AtomicBool = AtomicBool::new(false);

/// Whether a Ctrl-C or SIGTERM asked this process to stop.
pub fn interrupted() -> bool {
    INTERRUPTED.load(Ordering::Relaxed)
}

/// Marks the process interrupted (the daemon client's own signal watch).
pub fn set_interrupted() {
    INTERRUPTED.store(true, Ordering::Relaxed);
}

/// A file-size limit (`ulimit -f`) must not kill the process with the
/// motor running and no report (R5): SIGXFSZ is caught (tokio's handler
/// replaces the default action, which is to die), so a write past the limit
/// fails with EFBIG, which the recorder treats as a full disk: the run
/// stops, the motor is stopped, what was judged is reported.
pub fn survive_file_size_limit() {
    let xfsz = tokio::signal::unix::SignalKind::from_raw(nix::sys::signal::Signal::SIGXFSZ as i32);
    if let Err(e) = tokio::signal::unix::signal(xfsz) {
        sledge_bench::note!("warning: cannot catch SIGXFSZ: {e}");
    }
}

/// Resolves at the first Ctrl-C or SIGTERM (the daemon's shutdown).
pub async fn terminated() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    let term_recv = async {
        match term.as_mut() {
            Some(t) => t.recv().await,
            None => std::future::pending().await,
        }
    };
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term_recv => {}
    }
}

/// First Ctrl-C (or SIGTERM): cancel (motor off, recording finished).
/// A second one: leave at once.
pub fn spawn_signal_watch(cancel: CancellationToken) {
    tokio::spawn(async move {
        let mut term =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
        let mut signals = 0;
        loop {
            let term_recv = async {
                match term.as_mut() {
                    Some(t) => t.recv().await,
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                r = tokio::signal::ctrl_c() => {
                    if r.is_err() {
                        return;
                    }
                }
                _ = term_recv => {}
            }
            signals += 1;
            if signals == 1 {
                sledge_bench::note!(
                    "stopping: motor off, finishing the recording (Ctrl-C again to quit now)"
                );
                set_interrupted();
                cancel.cancel();
            } else {
                sledge_bench::note!("stopped: quitting without waiting");
                std::process::exit(130);
            }
        }
    });
}
