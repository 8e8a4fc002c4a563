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
  SLEDGE_PORT             the board's serial device, as --port (run, identify)
  SLEDGE_DEVICE           the board's USB identity, as --device (run, identify)
  SLEDGE_OUT              recordings folder, as --out (run, identify, daemon)
  SLEDGE_FIRMWARE         the MSP430 image --board runs when given no path
  SLEDGE_BENCH_SOCKET     daemon socket path (default $XDG_RUNTIME_DIR/sledge-bench.sock,
                          else $TMPDIR/sledge-bench-UID/sledge-bench.sock in a 0700 directory,
                          ~/.cache/sledge-bench/ when another user took that one)
  XDG_RUNTIME_DIR         where the daemon socket lives by default
  SLEDGE_MCAP_ZSTD_LEVEL  zstd level of recordings' chunks (default 3; 1..=22)
  SLEDGE_MEMORY_BUDGET_MB memory a campaign's plans may take (default 512); more is refused
  RUST_LOG                log filter on stderr (default warn), e.g. sledge_bench=info
  NO_COLOR                no colour codes anywhere (unless --color always)
  COLUMNS                 table width when stdout is not a terminal (default 100)

The command line wins over the environment. --board without a path looks for the
image in SLEDGE_FIRMWARE, then the workspace's build output (from the current
directory up), then next to this binary. Linux only.

Exit codes: 0 every run passed, 1 a run failed a requirement, 2 the bench could
not judge (link, handshake, timeout) or the input was bad, 130 interrupted.";
