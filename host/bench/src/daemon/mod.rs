//! `sledge-bench daemon`: stays attached to one or more boards, records
//! their traffic continuously (files rotated by time) and runs sequences on
//! request from `sledge-bench run` over a Unix socket (one JSON request
//! line, one JSON answer line).

pub mod client;
pub mod socket;

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;

use crate::runner::{run_plan, RunOutcome, RunSettings};
use sledge_judge::plan::RunPlan;
use sledge_link::ports::PortSpec;
use sledge_link::{serial_connector, LinkConfig, LinkCounters, LinkHandle};
use sledge_record::Recorder;

pub use socket::{default_socket, SOCKET_ENV};

/// Longest request line the daemon reads, bytes (a 10,000-run campaign's
/// plans are a few MB).
pub const MAX_REQUEST_BYTES: u64 = 64 << 20;

/// A client must send its request line within this time.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(10);

/// Clients served at once; more are answered "busy" and closed.
pub const MAX_CLIENTS: usize = 64;

/// Bytes all request buffers together may hold (R17): 64 clients × 64 MiB
/// took the daemon to 3.35 GB. A request that would grow past what is left
/// is refused "busy" at once, its buffer freed; the limit of one request
/// stays [`MAX_REQUEST_BYTES`].
pub const REQUEST_BUDGET_BYTES: usize = 256 << 20;

/// The daemon's budget for request buffers, shared by its clients.
#[derive(Debug, Clone)]
pub struct RequestBudget(Arc<tokio::sync::Semaphore>);

impl RequestBudget {
    pub fn new(bytes: usize) -> Self {
        RequestBudget(Arc::new(tokio::sync::Semaphore::new(bytes)))
    }

    /// `bytes` more, if the budget has them.
    fn take(&self, bytes: usize) -> Option<tokio::sync::OwnedSemaphorePermit> {
        let n = u32::try_from(bytes).ok()?;
        self.0.clone().try_acquire_many_owned(n).ok()
    }
}

/// What a daemon serves: its boards and where it records.
#[derive(Debug, Clone)]
pub struct DaemonConfig {
    /// One board per port, by path or USB identity.
    pub boards: Vec<PortSpec>,
    /// UART baud rate of every board.
    pub baud: u32,
    /// Recordings folder.
    pub out: PathBuf,
    /// A new continuous recording file after this long.
    pub rotate: Duration,
    /// The live view to feed, if one is running.
    pub live: Option<Arc<sledge_record::live::LiveView>>,
}

/// One request line: the request and an id its answer repeats.
#[derive(Debug, Serialize, Deserialize)]
pub struct RequestLine {
    pub id: u64,
    #[serde(flatten)]
    pub request: Request,
}

/// One answer line, for the request with the same id.
#[derive(Debug, Serialize, Deserialize)]
pub struct AnswerLine {
    pub id: u64,
    #[serde(flatten)]
    pub answer: Answer,
}

/// A request from the CLI.
#[derive(Debug, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Request {
    Status,
    /// Run plans on the board named `port` (or the first one).
    Run {
        plans: Vec<RunPlan>,
        port: Option<String>,
    },
    /// Shut the daemon down.
    Stop,
}

#[derive(Debug, Serialize, Deserialize)]
pub struct BoardStatus {
    pub port: String,
    pub connected: bool,
    pub busy: bool,
    pub recording: Option<PathBuf>,
    pub counters: LinkCounters,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(tag = "answer", rename_all = "snake_case")]
pub enum Answer {
    Status {
        boards: Vec<BoardStatus>,
    },
    Results {
        runs: Vec<RunOutcome>,
        /// Why the runs stopped early (a recording could not be written).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        error: Option<String>,
    },
    Stopping,
    Error {
        message: String,
    },
}

#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error("no board given (--port or --device)")]
    NoBoard,
    #[error("socket {0}: {1}")]
    Socket(PathBuf, std::io::Error),
    #[error("a daemon already listens on {0}")]
    AlreadyRunning(PathBuf),
    #[error(transparent)]
    Unsafe(#[from] socket::SocketError),
    #[error(transparent)]
    Port(#[from] sledge_link::ports::PortError),
}

/// A run request handed to a board's task.
struct RunJob {
    plans: Vec<RunPlan>,
    /// Cancelled when the client goes away or the daemon stops.
    cancel: CancellationToken,
    reply: oneshot::Sender<Answer>,
}

/// What `status` reads without asking the board's task (it may be busy).
#[derive(Default)]
struct BoardShared {
    busy: AtomicBool,
    recording: Mutex<Option<PathBuf>>,
}

struct Board {
    label: String,
    link: LinkHandle,
    shared: Arc<BoardShared>,
    jobs: mpsc::Sender<RunJob>,
}

impl Board {
    fn status(&self) -> BoardStatus {
        let s = self.link.status();
        BoardStatus {
            port: self.label.clone(),
            connected: s.is_up(),
            busy: self.shared.busy.load(Ordering::Relaxed),
            recording: self.shared.recording.lock().ok().and_then(|r| r.clone()),
            counters: s.counters,
        }
    }
}

/// Pause after a failed `accept` (out of file descriptors): no busy loop.
const ACCEPT_BACKOFF: Duration = Duration::from_millis(100);

/// The daemon's socket, bound and made private (mode 0700 directory, owner
/// checked), or why not (another daemon already listens there).
pub async fn bind(socket: &std::path::Path) -> Result<UnixListener, DaemonError> {
    if socket::prepare_bind(socket).await? {
        return Err(DaemonError::AlreadyRunning(socket.to_path_buf()));
    }
    let listener =
        UnixListener::bind(socket).map_err(|e| DaemonError::Socket(socket.to_path_buf(), e))?;
    socket::restrict(socket)?;
    Ok(listener)
}

/// Serves `config`'s boards to the clients of `listener` until a client
/// asks it to `stop` or `shutdown` resolves (the caller's signals, as in
/// mini-redis); then every run in progress is cancelled (emergency stop)
/// and every recording finished. The socket file at `socket` is removed.
pub async fn serve(
    listener: UnixListener,
    socket: PathBuf,
    config: DaemonConfig,
    shutdown_signal: impl std::future::Future<Output = ()>,
) -> Result<(), DaemonError> {
    if config.boards.is_empty() {
        return Err(DaemonError::NoBoard);
    }
    let me = socket::my_uid();
    let shutdown = CancellationToken::new();
    let cfg = LinkConfig {
        reconnect_deadline: Duration::from_secs(5),
        ..LinkConfig::default()
    };
    let mut boards = Vec::new();
    let mut board_tasks = JoinSet::new();
    for spec in config.boards.clone() {
        let (jobs, rx) = mpsc::channel(4);
        let label = spec.to_string();
        let link = LinkHandle::spawn(serial_connector(spec, config.baud), cfg.clone());
        let shared = Arc::new(BoardShared::default());
        board_tasks.spawn(board_task(
            label.clone(),
            link.clone(),
            config.clone(),
            rx,
            shared.clone(),
            shutdown.clone(),
        ));
        boards.push(Board {
            label,
            link,
            shared,
            jobs,
        });
    }
    let boards = Arc::new(boards);
    let budget = RequestBudget::new(REQUEST_BUDGET_BYTES);
    let mut clients = JoinSet::new();
    tokio::pin!(shutdown_signal);
    loop {
        tokio::select! {
            _ = &mut shutdown_signal => break,
            _ = shutdown.cancelled() => break,
            Some(_) = clients.join_next() => {}
            conn = listener.accept() => match conn {
                Ok((stream, _)) => {
                    match stream.peer_cred() {
                        Ok(c) if socket::same_user(c.uid(), me) => {}
                        other => {
                            tracing::warn!(?other, "daemon: refused a client of another user");
                            continue;
                        }
                    }
                    if clients.len() >= MAX_CLIENTS {
                        tracing::warn!("daemon: {MAX_CLIENTS} clients already; refusing one");
                        tokio::spawn(answer_and_close(stream, Answer::Error {
                            message: format!("daemon busy: {MAX_CLIENTS} clients connected"),
                        }));
                        continue;
                    }
                    let boards = boards.clone();
                    let shutdown = shutdown.clone();
                    let budget = budget.clone();
                    clients.spawn(async move {
                        if let Err(e) = serve_client(stream, &boards, shutdown, &budget).await {
                            tracing::warn!(%e, "daemon client");
                        }
                    });
                }
                Err(e) => {
                    tracing::warn!(%e, "daemon: accept failed; backing off");
                    tokio::time::sleep(ACCEPT_BACKOFF).await;
                }
            },
        }
    }
    // Runs in progress are cancelled (emergency stop) and recordings finished.
    shutdown.cancel();
    while board_tasks.join_next().await.is_some() {}
    clients.abort_all();
    for b in boards.iter() {
        b.link.shutdown();
    }
    let _ = std::fs::remove_file(&socket);
    Ok(())
}

async fn answer_and_close(mut stream: UnixStream, answer: Answer) {
    let line = encode_answer(0, answer);
    tokio::time::timeout(REQUEST_TIMEOUT, stream.write_all(line.as_bytes()))
        .await
        .ok();
}

fn encode_answer(id: u64, answer: Answer) -> String {
    let mut text = serde_json::to_string(&AnswerLine { id, answer }).unwrap_or_else(|e| {
        format!("{{\"id\":{id},\"answer\":\"error\",\"message\":\"cannot encode answer: {e}\"}}")
    });
    text.push('\n');
    text
}

/// Reads one request line: at most [`MAX_REQUEST_BYTES`], within
/// [`REQUEST_TIMEOUT`], its buffer (capacity) taken from `budget` as it
/// grows and given back once the line is parsed.
async fn read_request<R: tokio::io::AsyncBufRead + Unpin>(
    reader: &mut R,
    budget: &RequestBudget,
) -> Result<Option<RequestLine>, String> {
    let limit = MAX_REQUEST_BYTES as usize;
    let mut buf: Vec<u8> = Vec::new();
    let mut held = Vec::new();
    let mut held_bytes = 0usize;
    let read = async {
        loop {
            let chunk = reader
                .fill_buf()
                .await
                .map_err(|e| format!("reading the request: {e}"))?;
            if chunk.is_empty() {
                return Ok(());
            }
            let (take, done) = match chunk.iter().position(|&b| b == b'\n') {
                Some(i) => (i + 1, true),
                None => (chunk.len(), false),
            };
            let need = buf.len() + take;
            if need > limit {
                return Err(format!(
                    "request longer than {MAX_REQUEST_BYTES} bytes; refused"
                ));
            }
            if need > held_bytes {
                // Doubling, as a Vec grows, within the one-request limit.
                let cap = need.max(held_bytes * 2).clamp(64 << 10, limit);
                match budget.take(cap - held_bytes) {
                    Some(p) => held.push(p),
                    None => {
                        return Err(format!(
                            "daemon busy: request buffers are at their budget ({} MiB); try again",
                            REQUEST_BUDGET_BYTES >> 20
                        ))
                    }
                }
                buf.reserve_exact(cap - buf.len());
                held_bytes = cap;
            }
            buf.extend_from_slice(&chunk[..take]);
            reader.consume(take);
            if done {
                return Ok(());
            }
        }
    };
    match tokio::time::timeout(REQUEST_TIMEOUT, read).await {
        Err(_) => return Err(format!("no request within {REQUEST_TIMEOUT:?}")),
        Ok(Err(e)) => return Err(e),
        Ok(Ok(())) if buf.is_empty() => return Ok(None),
        Ok(Ok(())) => {}
    }
    let parsed = parse_request(&buf).map(Some);
    drop(buf);
    drop(held);
    parsed
}

/// The daemon's request parser (also a fuzz target).
pub fn parse_request(line: &[u8]) -> Result<RequestLine, String> {
    serde_json::from_slice::<RequestLine>(line).map_err(|e| format!("malformed request: {e}"))
}

async fn serve_client(
    stream: UnixStream,
    boards: &[Board],
    shutdown: CancellationToken,
    budget: &RequestBudget,
) -> std::io::Result<()> {
    let (r, mut w) = stream.into_split();
    let mut reader = BufReader::new(r);
    let (id, request) = match read_request(&mut reader, budget).await {
        Ok(None) => return Ok(()),
        Ok(Some(RequestLine { id, request })) => (id, Ok(request)),
        Err(message) => (0, Err(message)),
    };
    let answer = match request {
        Err(message) => Answer::Error { message },
        Ok(Request::Stop) => {
            shutdown.cancel();
            Answer::Stopping
        }
        Ok(Request::Status) => Answer::Status {
            boards: boards.iter().map(Board::status).collect(),
        },
        Ok(Request::Run { plans, port }) => {
            let board = match &port {
                None => boards.first(),
                Some(p) => boards.iter().find(|b| &b.label == p),
            };
            match board {
                None => Answer::Error {
                    message: format!("no such board {port:?}"),
                },
                Some(b) => {
                    let cancel = shutdown.child_token();
                    let (reply, rx) = oneshot::channel();
                    let job = RunJob {
                        plans,
                        cancel: cancel.clone(),
                        reply,
                    };
                    match b.jobs.send(job).await {
                        Err(_) => Answer::Error {
                            message: "board task gone".into(),
                        },
                        Ok(()) => {
                            // The client closing its side (Ctrl-C, or gone)
                            // cancels its run: motor off, recording finished;
                            // the answer still goes out if it listens.
                            let gone = async {
                                let mut sink = [0u8; 256];
                                while let Ok(n) = reader.read(&mut sink).await {
                                    if n == 0 {
                                        break;
                                    }
                                }
                            };
                            tokio::pin!(rx);
                            let early = tokio::select! {
                                a = &mut rx => Some(a),
                                _ = gone => None,
                            };
                            let a = match early {
                                Some(a) => a,
                                None => {
                                    tracing::info!("daemon: client closed; cancelling its run");
                                    cancel.cancel();
                                    rx.await
                                }
                            };
                            a.unwrap_or(Answer::Error {
                                message: "board task gone".into(),
                            })
                        }
                    }
                }
            }
        }
    };
    write_answer(&mut w, &encode_answer(id, answer), ANSWER_TIMEOUT).await
}

/// A client must take its answer within this time (R18: one that never
/// reads does not hold its slot forever).
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(10);

/// Writes one answer line within `limit`; a client that does not read it
/// in time is dropped with an error.
async fn write_answer<W: tokio::io::AsyncWrite + Unpin>(
    w: &mut W,
    line: &str,
    limit: Duration,
) -> std::io::Result<()> {
    let write = async {
        w.write_all(line.as_bytes()).await?;
        w.flush().await
    };
    tokio::time::timeout(limit, write).await.map_err(|_| {
        std::io::Error::new(
            std::io::ErrorKind::TimedOut,
            format!("the client did not take its answer within {limit:?}"),
        )
    })?
}

/// One board: record continuously between runs (files rotated by time),
/// run on request. The link task keeps the connection up on its own.
async fn board_task(
    label: String,
    link: LinkHandle,
    args: DaemonConfig,
    mut jobs: mpsc::Receiver<RunJob>,
    shared: Arc<BoardShared>,
    shutdown: CancellationToken,
) {
    let mut recorder: Option<(Recorder, Instant)> = None;
    let settings = RunSettings {
        out_dir: args.out.clone(),
        port: label.clone(),
        baud: args.baud,
        virtual_seed: None,
        campaign: None,
        live: args.live.clone(),
    };
    let rotate = args.rotate.max(Duration::from_secs(1));
    let mut status = link.watch_status();
    loop {
        // Continuous recording while the board is there, rotated by time.
        let up = link.is_connected();
        let due = recorder.as_ref().is_none_or(|(_, t)| t.elapsed() >= rotate);
        if up && due {
            if let Some((r, _)) = recorder.take() {
                link.set_tap(None).await;
                if let Err(e) = r.finish() {
                    tracing::warn!(%e, "daemon: continuous recording");
                }
            }
            let now = sledge_link::HostClock::default().now_ns();
            match Recorder::create_unique(&args.out, "continuous", now) {
                Ok(r) => {
                    if let Some(view) = &args.live {
                        r.set_live(view.clone());
                    }
                    let tap = r.tap();
                    link.set_tap(Some(Box::new(move |t| tap.tap(t)))).await;
                    set_recording(&shared, Some(r.path().to_path_buf()));
                    recorder = Some((r, Instant::now()));
                }
                Err(e) => tracing::warn!(%e, "daemon: cannot record"),
            }
        }
        let next_rotation = recorder
            .as_ref()
            .map(|(_, t)| rotate.saturating_sub(t.elapsed()))
            .unwrap_or(Duration::from_secs(3600));
        tokio::select! {
            _ = shutdown.cancelled() => break,
            // Up or down: start or keep the continuous recording.
            r = async { status.wait_for(|s| s.is_up() != up).await.map(|_| ()) } => {
                if r.is_err() {
                    break; // the link task ended
                }
            }
            _ = tokio::time::sleep(next_rotation) => {}
            job = jobs.recv() => {
                let Some(job) = job else { break };
                shared.busy.store(true, Ordering::Relaxed);
                // The run records into its own file.
                if let Some((r, _)) = recorder.take() {
                    link.set_tap(None).await;
                    r.finish().ok();
                }
                set_recording(&shared, None);
                let answer = run_jobs(&link, &job, &settings).await;
                job.reply.send(answer).ok();
                shared.busy.store(false, Ordering::Relaxed);
            }
        }
    }
    if let Some((r, _)) = recorder.take() {
        link.set_tap(None).await;
        r.finish().ok();
    }
    set_recording(&shared, None);
}

fn set_recording(shared: &BoardShared, path: Option<PathBuf>) {
    if let Ok(mut r) = shared.recording.lock() {
        *r = path;
    }
}

async fn run_jobs(link: &LinkHandle, job: &RunJob, settings: &RunSettings) -> Answer {
    let mut runs = Vec::new();
    let mut error = None;
    for (i, p) in job.plans.iter().enumerate() {
        if job.cancel.is_cancelled() {
            // Never an empty pass: the client learns what did not run.
            error = Some(format!(
                "cancelled (client gone or daemon stopping): {} of {} runs not started",
                job.plans.len() - i,
                job.plans.len()
            ));
            break;
        }
        match run_plan(link, p, settings, &job.cancel).await {
            Ok(o) => {
                let failed = o.record_error.clone();
                runs.push(o);
                if let Some(e) = failed {
                    error = Some(format!("recording failed: {e}; later runs not started"));
                    break;
                }
            }
            Err(e) => {
                error = Some(format!("cannot record: {e}; later runs not started"));
                break;
            }
        }
    }
    Answer::Results { runs, error }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// R17: request buffers share one budget; a request that would grow
    /// past it is refused at once, and a finished one gives its share back.
    #[tokio::test]
    async fn request_buffers_share_one_budget() {
        let budget = RequestBudget::new(1 << 20);
        let (mut a_w, a_r) = tokio::io::duplex(1 << 16);
        let first = {
            let budget = budget.clone();
            tokio::spawn(async move { read_request(&mut BufReader::new(a_r), &budget).await })
        };
        // 700 KiB of an unfinished line: the first client holds most of it.
        a_w.write_all(&vec![b' '; 700 << 10]).await.unwrap();
        let (mut b_w, b_r) = tokio::io::duplex(1 << 16);
        let second = tokio::spawn(async move {
            b_w.write_all(&vec![b' '; 700 << 10]).await.ok();
            b_w
        });
        let err = read_request(&mut BufReader::new(b_r), &budget)
            .await
            .unwrap_err();
        assert!(err.contains("busy"), "{err}");
        drop(second);
        drop(a_w);
        let r = first.await.unwrap();
        assert!(r.unwrap_err().contains("malformed"));
        assert_eq!(budget.0.available_permits(), 1 << 20, "all given back");
    }

    #[tokio::test]
    async fn an_answer_nobody_reads_times_out_instead_of_holding_the_slot() {
        // A 64-byte pipe whose reader never reads: the write blocks.
        let (_reader, mut writer) = tokio::io::duplex(64);
        let line = "x".repeat(4096);
        let started = std::time::Instant::now();
        let r = write_answer(&mut writer, &line, Duration::from_millis(200)).await;
        let e = r.expect_err("a write nobody reads must not succeed");
        assert_eq!(e.kind(), std::io::ErrorKind::TimedOut);
        assert!(started.elapsed() < Duration::from_secs(5));
        // A reader that reads gets the whole line.
        let (mut reader, mut writer) = tokio::io::duplex(64);
        let read = tokio::spawn(async move {
            let mut got = Vec::new();
            reader.read_to_end(&mut got).await.map(|_| got)
        });
        write_answer(&mut writer, &line, Duration::from_secs(5))
            .await
            .unwrap();
        drop(writer);
        assert_eq!(read.await.unwrap().unwrap().len(), line.len());
    }

    type Served = tokio::task::JoinHandle<Result<(), std::io::Error>>;

    /// A client end served by `serve_client` with no boards, the server's
    /// task and its shutdown token.
    fn served_client() -> (UnixStream, Served, CancellationToken) {
        let (client, server) = UnixStream::pair().unwrap();
        let shutdown = CancellationToken::new();
        let boards: Vec<Board> = Vec::new();
        let token = shutdown.clone();
        let serve = tokio::spawn(async move {
            serve_client(
                server,
                &boards,
                token,
                &RequestBudget::new(REQUEST_BUDGET_BYTES),
            )
            .await
        });
        (client, serve, shutdown)
    }

    async fn ask(line: &str) -> (Answer, bool) {
        let (client, serve, shutdown) = served_client();
        let (r, mut w) = client.into_split();
        w.write_all(line.as_bytes()).await.unwrap();
        w.write_all(b"\n").await.unwrap();
        let answer = BufReader::new(r)
            .lines()
            .next_line()
            .await
            .unwrap()
            .unwrap();
        serve.await.unwrap().unwrap();
        let stopped = shutdown.is_cancelled();
        let line: AnswerLine = serde_json::from_str(&answer).unwrap();
        (line.answer, stopped)
    }

    #[tokio::test]
    async fn malformed_requests_get_an_error_answer() {
        match ask("{\"op\": \"launch-missiles\"}").await {
            (Answer::Error { message }, false) => {
                assert!(message.contains("malformed"), "{message}")
            }
            other => panic!("{other:?}"),
        }
        match ask("not json").await {
            (Answer::Error { .. }, false) => {}
            other => panic!("{other:?}"),
        }
    }

    #[tokio::test]
    async fn an_oversize_request_is_refused_without_reading_it_all() {
        // Longer than the limit, no newline: refused once the limit is hit.
        let (client, serve, _) = served_client();
        let (r, mut w) = client.into_split();
        let writer = tokio::spawn(async move {
            let chunk = vec![b'x'; 1 << 20];
            let mut sent = 0u64;
            while sent <= MAX_REQUEST_BYTES + (8 << 20) {
                if w.write_all(&chunk).await.is_err() {
                    break;
                }
                sent += chunk.len() as u64;
            }
            sent
        });
        let answer = BufReader::new(r)
            .lines()
            .next_line()
            .await
            .unwrap()
            .unwrap();
        let line: AnswerLine = serde_json::from_str(&answer).unwrap();
        match line.answer {
            Answer::Error { message } => assert!(message.contains("longer than"), "{message}"),
            other => panic!("{other:?}"),
        }
        serve.await.unwrap().unwrap();
        writer.abort();
    }

    #[tokio::test(start_paused = true)]
    async fn an_idle_client_is_dropped() {
        let (client, serve, _) = served_client();
        let (r, _w) = client.into_split();
        let answer = BufReader::new(r)
            .lines()
            .next_line()
            .await
            .unwrap()
            .unwrap();
        assert!(answer.contains("no request within"), "{answer}");
        serve.await.unwrap().unwrap();
    }

    #[test]
    fn answers_carry_the_request_id() {
        let line = parse_request(br#"{"id":42,"op":"status"}"#).unwrap();
        assert_eq!(line.id, 42);
        assert!(matches!(line.request, Request::Status));
        let text = encode_answer(42, Answer::Stopping);
        let back: AnswerLine = serde_json::from_str(&text).unwrap();
        assert_eq!(back.id, 42);
        assert!(
            parse_request(br#"{"op":"status"}"#).is_err(),
            "an id is required"
        );
    }

    #[tokio::test]
    async fn run_on_an_unknown_board_is_refused_and_stop_stops() {
        let req = serde_json::to_string(&RequestLine {
            id: 7,
            request: Request::Run {
                plans: vec![],
                port: Some("/dev/nope".into()),
            },
        })
        .unwrap();
        match ask(&req).await {
            (Answer::Error { message }, false) => assert!(message.contains("no such board")),
            other => panic!("{other:?}"),
        }
        match ask("{\"id\":1,\"op\":\"stop\"}").await {
            (Answer::Stopping, true) => {}
            other => panic!("{other:?}"),
        }
        match ask("{\"id\":2,\"op\":\"status\"}").await {
            (Answer::Status { boards }, false) => assert!(boards.is_empty()),
            other => panic!("{other:?}"),
        }
    }
}
