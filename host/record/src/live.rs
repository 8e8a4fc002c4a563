//! Live view: the recorder's decoded channels served over the Foxglove
//! WebSocket protocol (the official `foxglove` crate), so Foxglove's *Open
//! connection* shows a run as it happens. The recorder thread feeds it the
//! very bytes it writes to the file, with the same device-time `log_time`;
//! the server advertises the protocol's time capability and broadcasts that
//! device time, so panels follow the device clock whatever `--speed` is.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;

use foxglove::websocket::Capability;
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};

use crate::ChannelSpec;

/// Default address of `--live`: Foxglove's default connection string.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// How often the server's time is broadcast, in device time.
const TIME_EVERY_NS: u64 = 20_000_000;

#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("live view on {addr}: {why}")]
    Start { addr: SocketAddr, why: String },
}

/// A running live-view server with one channel per decoded topic.
pub struct LiveView {
    server: foxglove::WebSocketServerHandle,
    channels: HashMap<String, Arc<RawChannel>>,
    addr: SocketAddr,
    /// Keeps the channels' context alive.
    _ctx: Arc<Context>,
    /// The front on `addr` (`live_front`), ended with the view.
    front: tokio::task::AbortHandle,
}

impl Drop for LiveView {
    fn drop(&mut self) {
        self.front.abort();
    }
}

impl std::fmt::Debug for LiveView {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveView")
            .field("addr", &self.addr)
            .finish()
    }
}

impl LiveView {
    /// Binds `addr` and advertises the recorder's JSON channels.
    pub async fn start(addr: SocketAddr) -> Result<Arc<LiveView>, LiveError> {
        let err = |why: String| LiveError::Start { addr, why };
        let ctx = Context::new();
        let mut channels = HashMap::new();
        for spec in crate::json_channel_specs().map_err(|e| err(e.to_string()))? {
            let ch = ChannelBuilder::new(spec.topic.clone())
                .context(&ctx)
                .message_encoding("json")
                .schema(Schema::new(
                    spec.schema_name.clone(),
                    "jsonschema",
                    spec.schema,
                ))
                .build_raw()
                .map_err(|e| err(e.to_string()))?;
            channels.insert(spec.topic, ch);
        }
        // The user's address is the front's (it also takes clients that
        // offer only `foxglove.websocket.v1`); the server is behind it on
        // loopback.
        let front = tokio::net::TcpListener::bind(addr)
            .await
            .map_err(|e| err(e.to_string()))?;
        let public = front.local_addr().map_err(|e| err(e.to_string()))?;
        let loopback = if addr.is_ipv6() {
            std::net::Ipv6Addr::LOCALHOST.to_string()
        } else {
            std::net::Ipv4Addr::LOCALHOST.to_string()
        };
        let server = WebSocketServer::new()
            .name(format!("sledge-bench {}", env!("CARGO_PKG_VERSION")))
            .bind(loopback, 0)
            .capabilities([Capability::Time])
            .context(&ctx)
            .start()
            .await
            .map_err(|e| err(e.to_string()))?;
        let behind = SocketAddr::new(
            if addr.is_ipv6() {
                std::net::Ipv6Addr::LOCALHOST.into()
            } else {
                std::net::Ipv4Addr::LOCALHOST.into()
            },
            server.port(),
        );
        let front = tokio::spawn(crate::live_front::serve(front, behind)).abort_handle();
        Ok(Arc::new(LiveView {
            server,
            channels,
            addr: public,
            _ctx: ctx,
            front,
        }))
    }

    /// Where it listens (the real port when 0 was asked for).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// A feed for one recording: the channels by the recording's ids.
    pub fn feed(self: &Arc<Self>, specs: &[ChannelSpec]) -> LiveFeed {
        let mut by_id = Vec::new();
        for s in specs {
            let i = usize::from(s.id);
            if by_id.len() <= i {
                by_id.resize(i + 1, None);
            }
            by_id[i] = self.channels.get(&s.topic).cloned();
        }
        LiveFeed {
            view: self.clone(),
            by_id,
            next_time_ns: 0,
        }
    }

    /// Connected clients.
    pub fn clients(&self) -> usize {
        self.server.client_count()
    }
}

/// The recorder thread's handle on the live view.
pub struct LiveFeed {
    view: Arc<LiveView>,
    by_id: Vec<Option<Arc<RawChannel>>>,
    next_time_ns: u64,
}

impl LiveFeed {
    /// One message as written to the file (channel id of the file).
    pub fn log(&mut self, channel_id: u16, log_time: u64, data: &[u8]) {
        if let Some(Some(ch)) = self.by_id.get(usize::from(channel_id)) {
            ch.log_with_meta(data, PartialMetadata::with_log_time(log_time));
        }
        if log_time >= self.next_time_ns {
            self.view.server.broadcast_time(log_time);
            self.next_time_ns = log_time.saturating_add(TIME_EVERY_NS);
        }
    }
}
