//! The native websocket client of the relay: URL building, connecting
//! (`ws://`, or `wss://` with rustls), and classifying what the relay sends;
//! following a stream ([`follow`]) and publishing one through reconnects
//! ([`publish`]); and the load generator behind `salam bench relay`
//! ([`loadgen`]). Used by `salam send`/`view`, the demo, the relay's integration tests and the bench,
//! so they all speak the same dialect — and the relay library holds no client code.
//! The wire vocabulary comes from `relay-proto`, so this crate does not link the relay.

pub mod follow;
pub mod loadgen;
pub mod publish;
pub mod tls;

pub use follow::{Follower, Step};

use fap::packet::Packet;
use relay_proto::Role;
use relay_proto::control::{ConnId, ServerMsg, split_packet};
use thiserror::Error;
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::protocol::WebSocketConfig;
use tokio_tungstenite::tungstenite::{self, Message};
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

/// A connected client socket.
pub type WsStream = WebSocketStream<MaybeTlsStream<TcpStream>>;

/// Why the client could not connect or understand the relay.
#[derive(Debug, Error)]
pub enum ClientError {
    /// The server URL is not `ws://HOST:PORT` or `wss://HOST:PORT` (or `http(s)://`).
    #[error("server URL {0:?}: expected ws://HOST:PORT or wss://HOST:PORT")]
    Url(String),
    /// The TLS roots for `wss://` could not be loaded.
    #[error("{0}")]
    Tls(#[from] tls::TlsError),
    /// The relay answered the upgrade with an HTTP error (bad token, bad room…).
    #[error("relay refused the connection: HTTP {status}: {body}")]
    Refused {
        /// HTTP status code.
        status: u16,
        /// The relay's one-line reason.
        body: String,
    },
    /// Network or websocket failure.
    #[error("websocket: {0}")]
    Ws(#[from] tungstenite::Error),
    /// A binary message without a stream id, or whose packet does not decode.
    #[error("relay sent a malformed packet: {0}")]
    BadPacket(String),
    /// The relay closed the connection before its welcome (room full, shutdown…).
    #[error("relay closed the connection ({code:?}): {reason}")]
    Closed {
        /// Close code, if any.
        code: Option<u16>,
        /// Close reason.
        reason: String,
    },
    /// Every attempt of [`join`] failed.
    #[error("could not connect to {server} after {attempts} attempt{}: {last}", if *.attempts == 1 { "" } else { "s" })]
    GaveUp {
        /// The relay.
        server: String,
        /// Attempts made.
        attempts: u32,
        /// The last attempt's error.
        last: Box<ClientError>,
    },
    /// A text message outside the control vocabulary.
    #[error("relay sent an unknown control message: {0}")]
    BadControl(String),
}

/// Where and as whom to connect.
#[derive(Debug, Clone)]
pub struct Target {
    /// `ws://HOST:PORT` of the relay.
    pub server: String,
    /// Room name.
    pub room: String,
    /// Signed token, if the relay has a secret.
    pub token: Option<String>,
    /// Role to ask for (open relays default to publish).
    pub role: Option<Role>,
    /// Display name.
    pub name: Option<String>,
    /// PEM file of the CA (or the self-signed certificate) a `wss://` relay's
    /// certificate must chain to; without it, the system's root store.
    pub ca: Option<std::path::PathBuf>,
}

fn query_escape(s: &str) -> String {
    let mut out = String::new();
    for b in s.bytes() {
        if b.is_ascii_alphanumeric() || b"-_.~".contains(&b) {
            out.push(b as char);
        } else {
            out.push_str(&format!("%{b:02X}"));
        }
    }
    out
}

impl Target {
    /// The websocket URL: `ws://HOST:PORT/ws/ROOM?role=…&name=…`. The token
    /// is not in it (proxies log URLs): [`connect`] sends it as `Authorization: Bearer`.
    pub fn url(&self) -> Result<String, ClientError> {
        let base = self.server.trim_end_matches('/');
        let base = if let Some(rest) = base.strip_prefix("http://") {
            format!("ws://{rest}")
        } else if let Some(rest) = base.strip_prefix("https://") {
            format!("wss://{rest}")
        } else if base.starts_with("ws://") || base.starts_with("wss://") {
            base.to_string()
        } else {
            return Err(ClientError::Url(self.server.clone()));
        };
        let mut q = Vec::new();
        if let Some(r) = self.role {
            q.push(format!("role={}", r.as_str()));
        }
        if let Some(n) = &self.name {
            q.push(format!("name={}", query_escape(n)));
        }
        let q = if q.is_empty() { String::new() } else { format!("?{}", q.join("&")) };
        Ok(format!("{base}/ws/{}{q}", query_escape(&self.room)))
    }
}

/// Client socket settings: small buffers, since packets are tiny and a bench runs thousands.
pub fn client_config() -> WebSocketConfig {
    WebSocketConfig::default().read_buffer_size(8 * 1024).write_buffer_size(0)
}

/// Connects to the relay: the token in an `Authorization: Bearer` header,
/// TLS for `wss://` (roots from [`Target::ca`] or the system store).
pub async fn connect(t: &Target) -> Result<WsStream, ClientError> {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let url = t.url()?;
    let mut req = url.as_str().into_client_request()?;
    if let Some(tok) = &t.token {
        let value = format!("Bearer {tok}")
            .parse()
            .map_err(|_| ClientError::Url("token is not header-safe".into()))?;
        req.headers_mut().insert(tungstenite::http::header::AUTHORIZATION, value);
    }
    let tls = if url.starts_with("wss://") {
        Some(tokio_tungstenite::Connector::Rustls(tls::client_config(t.ca.as_deref())?))
    } else {
        None
    };
    refusal(tokio_tungstenite::connect_async_tls_with_config(req, Some(client_config()), true, tls).await)
}

/// Turns HTTP refusals of the upgrade into [`ClientError::Refused`].
fn refusal<R>(r: Result<(WsStream, R), tungstenite::Error>) -> Result<WsStream, ClientError> {
    match r {
        Ok((ws, _)) => Ok(ws),
        Err(tungstenite::Error::Http(resp)) => Err(ClientError::Refused {
            status: resp.status().as_u16(),
            body: resp
                .body()
                .as_ref()
                .map(|b| String::from_utf8_lossy(b).trim().to_string())
                .unwrap_or_default(),
        }),
        Err(e) => Err(ClientError::Ws(e)),
    }
}

/// What one message from the relay means.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A relayed packet of stream `stream`; `raw` is exactly what its publisher sent.
    Packet {
        /// Stream id.
        stream: ConnId,
        /// Decoded envelope.
        packet: Packet,
        /// The publisher's bytes.
        raw: Vec<u8>,
    },
    /// A control message.
    Control(ServerMsg),
    /// The relay closed the connection.
    Closed {
        /// Close code, if any.
        code: Option<u16>,
        /// Close reason.
        reason: String,
    },
}

/// Classifies one websocket message; `None` for pings and pongs.
pub fn classify(msg: Message) -> Result<Option<Event>, ClientError> {
    Ok(Some(match msg {
        Message::Binary(b) => {
            let (stream, raw) =
                split_packet(&b).ok_or_else(|| ClientError::BadPacket("no stream id".into()))?;
            let packet = Packet::decode(raw).map_err(|e| ClientError::BadPacket(e.to_string()))?;
            Event::Packet { stream, packet, raw: raw.to_vec() }
        }
        Message::Text(t) => Event::Control(
            serde_json::from_str(t.as_str()).map_err(|_| ClientError::BadControl(t.as_str().to_string()))?,
        ),
        Message::Close(f) => Event::Closed {
            code: f.as_ref().map(|f| u16::from(f.code)),
            reason: f.map(|f| f.reason.as_str().to_string()).unwrap_or_default(),
        },
        Message::Ping(_) | Message::Pong(_) | Message::Frame(_) => return Ok(None),
    }))
}

/// The next meaningful event within `limit` (pings skipped); `Ok(None)` when
/// nothing came. A read error or the end of the socket is `Closed`. For
/// callers that wait on the relay with a deadline (tests, tools).
pub async fn next_event(ws: &mut WsStream, limit: std::time::Duration) -> Result<Option<Event>, ClientError> {
    use futures_util::StreamExt;
    let deadline = tokio::time::Instant::now() + limit;
    loop {
        match tokio::time::timeout_at(deadline, ws.next()).await {
            Err(_) => return Ok(None),
            Ok(Some(Ok(m))) => {
                if let Some(e) = classify(m)? {
                    return Ok(Some(e));
                }
            }
            Ok(Some(Err(e))) => return Ok(Some(Event::Closed { code: None, reason: e.to_string() })),
            Ok(None) => return Ok(Some(Event::Closed { code: None, reason: "eof".into() })),
        }
    }
}

/// A control message as a websocket text message.
pub fn control_message(c: &relay_proto::control::ClientMsg) -> Message {
    Message::text(serde_json::to_string(c).unwrap_or_default())
}

/// First wait between attempts of [`join`]; it doubles up to [`MAX_BACKOFF`].
pub const FIRST_BACKOFF: std::time::Duration = std::time::Duration::from_millis(200);

/// Longest wait between attempts of [`join`].
pub const MAX_BACKOFF: std::time::Duration = std::time::Duration::from_secs(5);

/// Connects and waits for the relay's `welcome`, retrying with exponential
/// backoff (network errors, a relay that is restarting) up to `attempts`
/// times. An HTTP refusal (bad token, full relay) or a close before the
/// welcome is final at once: retrying would not change the answer.
pub async fn join(t: &Target, attempts: u32) -> Result<(WsStream, ServerMsg), ClientError> {
    use futures_util::StreamExt;
    let mut delay = FIRST_BACKOFF;
    let mut attempt = 0;
    loop {
        attempt += 1;
        let last = match connect(t).await {
            Ok(mut ws) => loop {
                match ws.next().await {
                    Some(Ok(m)) => match classify(m)? {
                        Some(Event::Control(w @ ServerMsg::Welcome { .. })) => return Ok((ws, w)),
                        Some(Event::Closed { code, reason }) => {
                            return Err(ClientError::Closed { code, reason });
                        }
                        _ => {}
                    },
                    Some(Err(e)) => break ClientError::Ws(e),
                    None => {
                        break ClientError::Closed { code: None, reason: "eof before the welcome".into() };
                    }
                }
            },
            Err(e @ (ClientError::Refused { .. } | ClientError::Url(_) | ClientError::Tls(_))) => {
                return Err(e);
            }
            Err(e) => e,
        };
        if attempt >= attempts.max(1) {
            return Err(ClientError::GaveUp {
                server: t.server.clone(),
                attempts: attempt,
                last: Box::new(last),
            });
        }
        tracing::warn!("connecting to {}: {last}; retrying in {delay:?}", t.server);
        tokio::time::sleep(delay).await;
        delay = (delay * 2).min(MAX_BACKOFF);
    }
}
