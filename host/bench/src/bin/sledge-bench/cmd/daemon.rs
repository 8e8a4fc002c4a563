//! `sledge-bench daemon`, `status` and `stop`: the daemon and its client.

use anyhow::Result;
use sledge_bench::daemon;

use crate::stdout::out;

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
