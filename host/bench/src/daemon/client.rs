//! The CLI side: use a running daemon when there is one, and only one
//! that belongs to this user (see `socket.rs`).

use std::hash::{BuildHasher, Hasher};
use std::path::{Path, PathBuf};

use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;
use tokio_util::sync::CancellationToken;

use super::socket::{self, SocketError};
use super::{default_socket, Answer, AnswerLine, Request, RequestLine};
use crate::runner::RunOutcome;
use sledge_judge::plan::RunPlan;
use sledge_link::ports::PortSpec;

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    #[error("daemon socket {0}: {1}")]
    Io(PathBuf, std::io::Error),
    #[error("daemon answered nonsense: {0}")]
    Protocol(String),
    #[error("daemon: {0}")]
    Daemon(String),
    #[error(transparent)]
    Unsafe(#[from] SocketError),
}

/// Each run's result, data and recording, and why the runs stopped early.
/// The daemon's runs, and why later ones did not start (if so).
pub type Ran = (Vec<RunOutcome>, Option<String>);

/// A request id no other client is likely to use.
fn request_id() -> u64 {
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    h.finish()
}

/// Connects to the daemon at `socket` if one is there and it is ours.
/// `Ok(None)`: no daemon (no socket file, or nobody listening).
async fn connect(socket: &Path) -> Result<Option<UnixStream>, ClientError> {
    if !socket::check_socket_file(socket)? {
        return Ok(None);
    }
    let stream = match UnixStream::connect(socket).await {
        Ok(s) => s,
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => return Ok(None),
        Err(e) => return Err(ClientError::Io(socket.to_path_buf(), e)),
    };
    socket::check_peer(&stream, socket)?;
    Ok(Some(stream))
}

/// Sends one request and reads its answer. `cancel` (the caller's Ctrl-C
/// or SIGTERM) closes our side, which cancels the request in the daemon (a
/// run stops its motor); the answer still comes.
async fn exchange(
    stream: UnixStream,
    socket: &Path,
    request: Request,
    cancel: &CancellationToken,
) -> Result<Answer, ClientError> {
    let io = |e| ClientError::Io(socket.to_path_buf(), e);
    let (r, mut w) = stream.into_split();
    let id = request_id();
    let mut line = serde_json::to_string(&RequestLine { id, request })
        .map_err(|e| ClientError::Protocol(e.to_string()))?;
    line.push('\n');
    w.write_all(line.as_bytes()).await.map_err(io)?;
    w.flush().await.map_err(io)?;
    let mut lines = BufReader::new(r).lines();
    let read = lines.next_line();
    tokio::pin!(read);
    let mut told = false;
    let answer = loop {
        tokio::select! {
            a = &mut read => break a.map_err(io)?,
            _ = cancel.cancelled(), if !told => {
                told = true;
                crate::note!("stopping: the daemon stops the motor and finishes the recording");
                w.shutdown().await.ok();
            }
        }
    }
    .ok_or_else(|| ClientError::Protocol("connection closed without an answer".into()))?;
    let answer: AnswerLine =
        serde_json::from_str(&answer).map_err(|e| ClientError::Protocol(e.to_string()))?;
    if answer.id != id {
        return Err(ClientError::Protocol(format!(
            "answer for request {} (ours is {id}); refusing it",
            answer.id
        )));
    }
    Ok(answer.answer)
}

/// Sends one request to the daemon at `socket` and reads one answer.
pub async fn request(socket: &Path, req: Request) -> Result<Answer, ClientError> {
    let stream = connect(socket).await?.ok_or_else(|| {
        ClientError::Io(
            socket.to_path_buf(),
            std::io::Error::new(std::io::ErrorKind::NotFound, "no daemon listens here"),
        )
    })?;
    exchange(stream, socket, req, &CancellationToken::new()).await
}

/// Whether a daemon listens on the default socket and serves `port`.
pub async fn serves(port: &PortSpec) -> Result<bool, ClientError> {
    let socket = default_socket();
    let Some(stream) = connect(&socket).await? else {
        return Ok(false);
    };
    let label = port.to_string();
    match exchange(stream, &socket, Request::Status, &CancellationToken::new()).await? {
        Answer::Status { boards } => Ok(boards.iter().any(|b| b.port == label)),
        _ => Ok(false),
    }
}

/// Runs `plans` through a running daemon; `Ok(None)` when none listens.
/// `cancel` (Ctrl-C, SIGTERM) cancels them there.
pub async fn try_run(
    plans: &[RunPlan],
    port: Option<&PortSpec>,
    cancel: &CancellationToken,
) -> Result<Option<Ran>, ClientError> {
    let socket = default_socket();
    let Some(stream) = connect(&socket).await? else {
        return Ok(None);
    };
    let req = Request::Run {
        plans: plans.to_vec(),
        port: port.map(|p| p.to_string()),
    };
    match exchange(stream, &socket, req, cancel).await? {
        Answer::Results { runs, error } => Ok(Some((runs, error))),
        Answer::Error { message } => Err(ClientError::Daemon(message)),
        other => Err(ClientError::Protocol(format!("{other:?}"))),
    }
}
