//! `sledge-bench daemon`, `status` and `stop`: the daemon and its client.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use sledge_bench::daemon::{self, DaemonConfig, DaemonError};
use sledge_link::ports::PortSpec;
use sledge_link::DEFAULT_BAUD;

use crate::stdout::out;

/// `sledge-bench daemon`: stay attached to boards, record, take runs.
#[derive(clap::Args, Debug)]
pub struct DaemonArgs {
    /// Serial device path; repeat for several boards.
    #[arg(long = "port")]
    pub ports: Vec<String>,
    /// USB identity VID:PID[:SERIAL]; repeat for several boards.
    #[arg(long = "device")]
    pub devices: Vec<String>,
    /// UART baud rate of every board.
    #[arg(long, default_value_t = DEFAULT_BAUD)]
    pub baud: u32,
    /// Recordings folder.
    #[arg(long, env = "SLEDGE_OUT", default_value = "sledge-recordings")]
    pub out: PathBuf,
    /// Start a new continuous recording file after this many seconds.
    #[arg(long, default_value_t = 600)]
    pub rotate_s: u64,
    /// Unix socket for requests. Default: `$SLEDGE_BENCH_SOCKET`, else
    /// `$XDG_RUNTIME_DIR/sledge-bench.sock`, else
    /// `$TMPDIR/sledge-bench-UID/sledge-bench.sock` in a directory of mode
    /// 0700; only the daemon's own user may connect. A request is one JSON
    /// line of at most 64 MiB, sent within 10 s of connecting; at most 64
    /// clients are served at once.
    #[arg(long)]
    pub socket: Option<PathBuf>,
    /// Serve the recorded channels live over the Foxglove WebSocket
    /// protocol (Foxglove: Open connection), on ADDR (default 127.0.0.1:8765).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = sledge_record::live::DEFAULT_ADDR)]
    pub live: Option<std::net::SocketAddr>,
}

impl DaemonArgs {
    /// Runs until a client asks it to stop, or Ctrl-C / SIGTERM.
    pub async fn run(self) -> Result<i32> {
        let mut boards: Vec<PortSpec> = self
            .ports
            .iter()
            .map(|p| PortSpec::parse(p))
            .collect::<Result<_, _>>()?;
        for d in &self.devices {
            boards.push(PortSpec::Usb(d.parse()?));
        }
        if boards.is_empty() {
            return Err(DaemonError::NoBoard.into());
        }
        let live = match self.live {
            Some(addr) => {
                let view = sledge_record::live::LiveView::start(addr).await?;
                sledge_bench::note!("live: ws://{} (Foxglove: Open connection)", view.addr());
                Some(view)
            }
            None => None,
        };
        let config = DaemonConfig {
            boards,
            baud: self.baud,
            out: self.out,
            rotate: Duration::from_secs(self.rotate_s),
            live,
        };
        let socket = self.socket.unwrap_or_else(daemon::default_socket);
        let listener = daemon::bind(&socket).await?;
        sledge_bench::note!("daemon listening on {}", socket.display());
        daemon::serve(listener, socket, config, crate::signals::terminated()).await?;
        Ok(0)
    }
}

/// Asks a running daemon `req` and prints its answer as JSON.
pub async fn ask(req: daemon::Request) -> Result<i32> {
    let socket = daemon::default_socket();
    let answer = daemon::client::request(&socket, req).await?;
    out(&format!("{}\n", serde_json::to_string_pretty(&answer)?))?;
    Ok(match answer {
        daemon::Answer::Error { .. } => 2,
        _ => 0,
    })
}
