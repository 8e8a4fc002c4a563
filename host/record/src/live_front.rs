//! The live view's front door: the `foxglove` crate's server speaks
//! `foxglove.sdk.v1`, and refuses (HTTP 400, an ERROR in the log) clients
//! that offer only `foxglove.websocket.v1`, the reference protocol
//! library's name for the same v1 messages. The front listens on the
//! address the user gave, renames that offer (and the server's answer) in
//! the WebSocket handshake, and then passes the bytes through unchanged.

use std::net::SocketAddr;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// The subprotocol the server speaks.
pub const SDK_V1: &str = "foxglove.sdk.v1";
/// The reference client's name for it.
pub const WEBSOCKET_V1: &str = "foxglove.websocket.v1";

/// A handshake larger than this is not one (the rest is passed as is).
const MAX_HEAD: usize = 16 * 1024;

/// Serves `listener`, every connection passed to `server`.
pub async fn serve(listener: TcpListener, server: SocketAddr) {
    loop {
        let Ok((client, _)) = listener.accept().await else {
            // Out of descriptors or the like: try again shortly.
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
            continue;
        };
        tokio::spawn(async move {
            if let Err(e) = pass(client, server).await {
                tracing::debug!("live view connection: {e}");
            }
        });
    }
}

/// Reads up to the end of an HTTP head (`\r\n\r\n`): the head and what
/// followed it; `None` if the peer closed first.
async fn head(s: &mut TcpStream) -> std::io::Result<Option<(Vec<u8>, Vec<u8>)>> {
    let mut buf = Vec::new();
    let mut chunk = [0u8; 2048];
    loop {
        if let Some(i) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let rest = buf.split_off(i + 4);
            return Ok(Some((buf, rest)));
        }
        if buf.len() > MAX_HEAD {
            return Ok(Some((buf, Vec::new())));
        }
        let n = s.read(&mut chunk).await?;
        if n == 0 {
            return Ok(None);
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

/// `head` with `from` renamed `to` in its `Sec-WebSocket-Protocol` lines;
/// whether it was renamed. An offer that names the server's own
/// subprotocol is left alone.
pub fn rename(head: &[u8], from: &str, to: &str) -> (Vec<u8>, bool) {
    let Ok(text) = std::str::from_utf8(head) else {
        return (head.to_vec(), false);
    };
    let is_protocol = |l: &str| {
        l.split_once(':')
            .is_some_and(|(k, _)| k.trim().eq_ignore_ascii_case("sec-websocket-protocol"))
    };
    let offers: Vec<&str> = text
        .split("\r\n")
        .filter(|l| is_protocol(l))
        .filter_map(|l| l.split_once(':').map(|(_, v)| v))
        .flat_map(|v| v.split(','))
        .map(str::trim)
        .collect();
    if !offers.contains(&from) || offers.contains(&to) {
        return (head.to_vec(), false);
    }
    let lines: Vec<String> = text
        .split("\r\n")
        .map(|l| match l.split_once(':') {
            Some((k, v)) if is_protocol(l) => {
                let v: Vec<&str> = v
                    .split(',')
                    .map(str::trim)
                    .map(|p| if p == from { to } else { p })
                    .collect();
                format!("{k}: {}", v.join(", "))
            }
            _ => l.to_string(),
        })
        .collect();
    (lines.join("\r\n").into_bytes(), true)
}

async fn pass(mut client: TcpStream, server: SocketAddr) -> std::io::Result<()> {
    let Some((req, rest)) = head(&mut client).await? else {
        return Ok(());
    };
    let (req, renamed) = rename(&req, WEBSOCKET_V1, SDK_V1);
    let mut upstream = TcpStream::connect(server).await?;
    upstream.write_all(&req).await?;
    upstream.write_all(&rest).await?;
    if renamed {
        // The answer names what the client asked for.
        let Some((resp, rest)) = head(&mut upstream).await? else {
            return Ok(());
        };
        let (resp, _) = rename(&resp, SDK_V1, WEBSOCKET_V1);
        client.write_all(&resp).await?;
        client.write_all(&rest).await?;
    }
    tokio::io::copy_bidirectional(&mut client, &mut upstream).await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_websocket_v1_offer_is_renamed() {
        let req =
            b"GET / HTTP/1.1\r\nHost: x\r\nSec-WebSocket-Protocol: foxglove.websocket.v1\r\n\r\n";
        let (out, renamed) = rename(req, WEBSOCKET_V1, SDK_V1);
        assert!(renamed);
        let out = String::from_utf8(out).unwrap();
        assert!(
            out.contains("Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"),
            "{out:?}"
        );
        assert!(out.starts_with("GET / HTTP/1.1\r\nHost: x\r\n"), "{out:?}");
        // A client that speaks the server's own: untouched.
        let both = b"GET / HTTP/1.1\r\nsec-websocket-protocol: foxglove.sdk.v1, foxglove.websocket.v1\r\n\r\n";
        assert_eq!(rename(both, WEBSOCKET_V1, SDK_V1), (both.to_vec(), false));
        let none = b"GET / HTTP/1.1\r\nHost: x\r\n\r\n";
        assert_eq!(rename(none, WEBSOCKET_V1, SDK_V1), (none.to_vec(), false));
        // The answer back.
        let resp =
            b"HTTP/1.1 101 Switching Protocols\r\nsec-websocket-protocol: foxglove.sdk.v1\r\n\r\n";
        let (back, renamed) = rename(resp, SDK_V1, WEBSOCKET_V1);
        assert!(renamed);
        assert!(String::from_utf8(back)
            .unwrap()
            .contains("sec-websocket-protocol: foxglove.websocket.v1"));
    }
}
