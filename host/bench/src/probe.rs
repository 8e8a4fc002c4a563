//! Which port answers as a sledge board: the handshake on each, with short
//! timeouts; a port that does not answer gets the link's diagnosis
//! (silent, text, another baud rate, garbage), and one whose bytes look
//! like another baud rate is tried at the usual rates.

use std::time::Duration;

use sledge_link::diagnose::PortDiagnosis;
use sledge_link::ports::PortSpec;
use sledge_link::{serial_connector, LinkConfig, LinkError, LinkHandle};

use crate::report::DeviceIdentity;

/// Rates tried when the bytes look like another baud rate.
pub const OTHER_BAUDS: &[u32] = &[9_600, 19_200, 38_400, 57_600, 230_400];

/// What one port said.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Probe {
    pub port: String,
    pub baud: u32,
    /// The sledge board (or virtual device) that answered.
    pub device: Option<DeviceIdentity>,
    /// Why it is not one (when `device` is none).
    pub problem: Option<String>,
    /// It answered at this rate, not at `baud`.
    pub answers_at_baud: Option<u32>,
}

fn probe_config() -> LinkConfig {
    LinkConfig {
        ack_timeout: Duration::from_millis(400),
        retries: 2,
        hello_timeout: Duration::from_secs(1),
        ..LinkConfig::default()
    }
}

async fn handshake(spec: &PortSpec, baud: u32) -> Result<sledge_protocol::Hello, LinkError> {
    let connect = LinkHandle::connect(serial_connector(spec.clone(), baud), probe_config());
    let link = tokio::time::timeout(Duration::from_secs(5), connect)
        .await
        .map_err(|_| LinkError::Timeout(Duration::from_secs(5), "the handshake"))??;
    let hello = link.hello().ok_or(LinkError::NoHello);
    link.shutdown();
    link.closed().await;
    hello
}

/// The handshake on `spec` at `baud`, and at [`OTHER_BAUDS`] when the bytes
/// look like another rate.
pub async fn probe(spec: &PortSpec, baud: u32) -> Probe {
    let port = spec.to_string();
    let mut p = Probe {
        port: port.clone(),
        baud,
        device: None,
        problem: None,
        answers_at_baud: None,
    };
    match handshake(spec, baud).await {
        Ok(h) => {
            p.device = DeviceIdentity::on_port(Some(&h), &port, baud);
        }
        Err(e) => {
            let other_rate = matches!(
                &e,
                LinkError::NoHandshake {
                    diagnosis: PortDiagnosis::WrongBaud { .. } | PortDiagnosis::Garbage { .. },
                    ..
                }
            ) && !matches!(spec, PortSpec::Tcp(_));
            p.problem = Some(e.to_string());
            if other_rate {
                for &b in OTHER_BAUDS.iter().filter(|&&b| b != baud) {
                    if let Ok(h) = handshake(spec, b).await {
                        p.device = DeviceIdentity::on_port(Some(&h), &port, b);
                        p.answers_at_baud = Some(b);
                        p.problem = Some(format!(
                            "answers at {b} baud, not {baud} (give --baud {b}, or set the \
                             firmware's UART to {baud})"
                        ));
                        break;
                    }
                }
            }
        }
    }
    p
}

impl Probe {
    /// One line: `PORT: sledge board (...)` or `PORT: not a sledge board: why`.
    pub fn line(&self) -> String {
        match (&self.device, &self.problem) {
            (Some(d), None) => format!("{}: sledge board: {}", self.port, d.summary()),
            (Some(d), Some(why)) => format!("{}: sledge board, {why}: {}", self.port, d.summary()),
            (None, why) => format!(
                "{}: not a sledge board: {}",
                self.port,
                why.as_deref().unwrap_or("no answer")
            ),
        }
    }
}
