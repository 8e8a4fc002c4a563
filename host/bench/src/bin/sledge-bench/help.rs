//! What `--help` and `--version` say beyond the arguments.

/// `--version`: the crate version and the git revision it was built from.
pub const VERSION: &str = concat!(
    env!("CARGO_PKG_VERSION"),
    " (git ",
    env!("SLEDGE_GIT_REV"),
    ")"
);

/// Environment variables, listed in `--help`.
pub const ENVIRONMENT: &str = "\
Environment:
  SLEDGE_BENCH_SOCKET     daemon socket path (default $XDG_RUNTIME_DIR/sledge-bench.sock,
                          else $TMPDIR/sledge-bench-UID/sledge-bench.sock in a 0700 directory,
                          ~/.cache/sledge-bench/ when another user took that one)
  XDG_RUNTIME_DIR         where the daemon socket lives by default
  SLEDGE_MCAP_ZSTD_LEVEL  zstd level of recordings' chunks (default 3; 1..=22)
  SLEDGE_MEMORY_BUDGET_MB memory a campaign's plans may take (default 512); more is refused
  RUST_LOG                tracing filter for the log on stderr (default warn), e.g. sledge_bench=debug
  NO_COLOR                no colour codes in the log even on a terminal

Exit codes: 0 every run passed, 1 a run failed a requirement, 2 the bench could
not judge (link, handshake, timeout) or the input was bad, 130 interrupted.";
