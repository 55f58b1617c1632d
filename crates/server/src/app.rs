//! HTTP surface: `/ws/{room}`, `/healthz`, the pages ([`crate::web`]), the
//! admin routes `/metrics` and `/rooms` (guarded, or on their own listener via
//! [`serve_admin`]), and `serve` with graceful shutdown.

use crate::admission::Refusal;
use crate::conn;
use crate::metrics::Limit;
use crate::relay::Relay;
use crate::token::{Role, unix_now, verify};
use axum::Router;
use axum::extract::ws::WebSocketUpgrade;
use axum::extract::{ConnectInfo, Path, Query, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Json, Response};
use axum::routing::get;
use axum::serve::ListenerExt;
use serde::Deserialize;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;
use thiserror::Error;
use tokio::net::TcpListener;

/// Websocket read buffer per connection. Packets are a few dozen bytes, and
/// thousands of idle viewers must stay cheap (tungstenite allocates it eagerly).
const READ_BUFFER: usize = 4 * 1024;

/// The websocket subprotocol the relay answers to when a client offers it
/// (browsers offer it beside `token.<T>`).
pub const PROTOCOL: &str = "salam";

/// Prefix of the subprotocol that carries a room token (`token.v1.…`).
pub const TOKEN_PROTOCOL_PREFIX: &str = "token.";

/// How long `serve` waits, after the listener stops, for connections to send their close frames.
const DRAIN: Duration = Duration::from_secs(5);

/// Why `serve` refused to start.
#[derive(Debug, Error)]
pub enum ServeError {
    /// Open mode (no secret) on a non-loopback address would let anyone in.
    #[error(
        "no SALAM_SECRET: refusing to serve open on non-loopback address {0} (set SALAM_SECRET or bind 127.0.0.1)"
    )]
    OpenNonLoopback(SocketAddr),
    /// The admin routes on a non-loopback address without an admin token
    /// would show every room and participant to anyone.
    #[error(
        "no SALAM_ADMIN_TOKEN: refusing to serve /rooms and /metrics on non-loopback address {0} (set SALAM_ADMIN_TOKEN or bind 127.0.0.1)"
    )]
    OpenAdminNonLoopback(SocketAddr),
    /// The socket failed.
    #[error("serve: {0}")]
    Io(#[from] std::io::Error),
}

/// Refuses an open relay anywhere but loopback.
pub fn check_bind(addr: SocketAddr, secret: Option<&[u8]>) -> Result<(), ServeError> {
    if secret.is_none() && !addr.ip().is_loopback() {
        return Err(ServeError::OpenNonLoopback(addr));
    }
    Ok(())
}

/// Refuses the admin routes anywhere but loopback unless they want a token.
pub fn check_admin_bind(addr: SocketAddr, admin_token: Option<&str>) -> Result<(), ServeError> {
    if admin_token.is_none() && !addr.ip().is_loopback() {
        return Err(ServeError::OpenAdminNonLoopback(addr));
    }
    Ok(())
}

/// The relay's public routes. `/metrics` and `/rooms` are among them but answer
/// only an open (loopback) relay or the admin token.
pub fn router(relay: Arc<Relay>) -> Router {
    Router::new()
        .route("/ws/{room}", get(ws_handler))
        .route("/healthz", get(health_handler))
        .route("/metrics", get(metrics_handler::<false>))
        .route("/rooms", get(rooms_handler::<false>))
        // `/ws/` with no room (an empty --room) would be a bare 404: say why.
        .route(
            "/ws/",
            get(|| async { refuse(StatusCode::BAD_REQUEST, format!("no room given: {ROOM_RULE}")) }),
        )
        .merge(crate::web::routes())
        .fallback(not_found)
        .with_state(relay)
}

/// The admin listener's routes (`--admin-addr`): `/metrics`, `/rooms`, `/healthz`.
pub fn admin_router(relay: Arc<Relay>) -> Router {
    Router::new()
        .route("/healthz", get(health_handler))
        .route("/metrics", get(metrics_handler::<true>))
        .route("/rooms", get(rooms_handler::<true>))
        .with_state(relay)
}

/// Serves the admin routes until the relay shuts down ([`Relay::begin_shutdown`]).
pub async fn serve_admin(listener: TcpListener, relay: Arc<Relay>) -> Result<(), ServeError> {
    check_admin_bind(listener.local_addr()?, relay.config.admin_token.as_deref())?;
    let mut down = relay.shutdown_signal();
    axum::serve(listener, admin_router(relay))
        .with_graceful_shutdown(async move {
            let _ = down.wait_for(|d| *d).await;
        })
        .await?;
    Ok(())
}

/// Serves until `shutdown` resolves, then closes every websocket with 1001 and returns.
pub async fn serve(
    listener: TcpListener,
    relay: Arc<Relay>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    check_bind(listener.local_addr()?, relay.config.secret.as_deref())?;
    // Packets are tiny and latency-bound: Nagle would hold them back waiting for ACKs.
    let nodelay: fn(&mut tokio::net::TcpStream) = |tcp| {
        if let Err(e) = tcp.set_nodelay(true) {
            tracing::debug!("TCP_NODELAY: {e}");
        }
    };
    serve_on(listener.tap_io(nodelay), relay, shutdown).await
}

/// [`serve`] over TLS (`wss://`, `https://`) with `tls` (see [`crate::tls::server_config`]).
pub async fn serve_tls(
    listener: TcpListener,
    tls: Arc<rustls::ServerConfig>,
    relay: Arc<Relay>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError> {
    check_bind(listener.local_addr()?, relay.config.secret.as_deref())?;
    // The TLS listener sets TCP_NODELAY itself; the tap only supplies the peer address.
    let none: fn(&mut tokio_rustls::server::TlsStream<tokio::net::TcpStream>) = |_| {};
    serve_on(crate::tls::TlsListener::new(listener, tls)?.tap_io(none), relay, shutdown).await
}

async fn serve_on<L>(
    listener: axum::serve::TapIo<L, fn(&mut L::Io)>,
    relay: Arc<Relay>,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<(), ServeError>
where
    L: axum::serve::Listener<Addr = SocketAddr>,
{
    let r = relay.clone();
    axum::serve(listener, router(relay.clone()).into_make_service_with_connect_info::<SocketAddr>())
        .with_graceful_shutdown(async move {
            shutdown.await;
            r.begin_shutdown();
        })
        .await?;
    // Upgraded websockets outlive the HTTP server; give them time to say goodbye.
    let t0 = tokio::time::Instant::now();
    while relay.metrics.connections.load(Relaxed) > 0 && t0.elapsed() < DRAIN {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    Ok(())
}

/// Room names travel in URLs and logs: keep them short and plain. `.` and
/// `..` are path segments a browser resolves away, so no page could open them.
pub fn valid_room(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name != "."
        && name != ".."
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b"-_.".contains(&b))
}

/// [`valid_room`]'s rule in words, for the refusals and the command line.
pub const ROOM_RULE: &str = "room names are 1-64 of [A-Za-z0-9._-], not . or ..";

#[derive(Deserialize)]
struct WsQuery {
    token: Option<String>,
    role: Option<String>,
    name: Option<String>,
}

/// Any other path: a 404 that names what is served, not an empty body.
async fn not_found(uri: axum::http::Uri) -> Response {
    refuse(
        StatusCode::NOT_FOUND,
        format!("{}: not found (pages: / and /room/ROOM; websockets: /ws/ROOM)", uri.path()),
    )
}

fn refuse(status: StatusCode, why: String) -> Response {
    (status, format!("{why}\n")).into_response()
}

async fn ws_handler(
    State(relay): State<Arc<Relay>>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    Path(room): Path<String>,
    Query(q): Query<WsQuery>,
    headers: HeaderMap,
    ws: WebSocketUpgrade,
) -> Response {
    if !valid_room(&room) {
        return refuse(StatusCode::BAD_REQUEST, ROOM_RULE.into());
    }
    // A foreign web page must not reach a relay on the user's machine
    // through the user's browser (browsers always send Origin).
    let origin = headers.get(header::ORIGIN).map(|v| v.to_str().unwrap_or("?"));
    let host = headers.get(header::HOST).and_then(|v| v.to_str().ok());
    if !crate::web::origin_allowed(origin, host, &relay.config.allowed_origins) {
        return refuse(
            StatusCode::FORBIDDEN,
            format!("origin {} not allowed (salam serve --allow-origin)", origin.unwrap_or("")),
        );
    }
    let asked = match q.role.as_deref().map(str::parse::<Role>).transpose() {
        Ok(r) => r,
        Err(e) => return refuse(StatusCode::BAD_REQUEST, e.to_string()),
    };
    let limits = &relay.config.limits;
    let (role, token) = match relay.config.secret.as_deref() {
        None => (asked.unwrap_or(Role::Publish), None),
        Some(secret) => {
            let bearer = bearer(&headers).map(str::to_string);
            // Browsers cannot set headers on a websocket and must not put a
            // token in a URL (logs, history): they offer it as a subprotocol.
            let offered = headers
                .get(header::SEC_WEBSOCKET_PROTOCOL)
                .and_then(|v| v.to_str().ok())
                .and_then(|v| v.split(',').find_map(|p| p.trim().strip_prefix(TOKEN_PROTOCOL_PREFIX)))
                .map(str::to_string);
            let Some(token) = q.token.or(bearer).or(offered) else {
                return refuse(
                    StatusCode::UNAUTHORIZED,
                    "token required (Authorization: Bearer, subprotocol token.T, or ?token=)".into(),
                );
            };
            let now = unix_now();
            let checked = verify(secret, &token, &room, now)
                .and_then(|c| c.check_lifetime(now, limits.max_token_lifetime.as_secs()).map(|()| c));
            let claims = match checked {
                Ok(c) => c,
                Err(e) => {
                    if matches!(e, crate::token::TokenError::TooLong(_)) {
                        relay.metrics.hit(Limit::TokenLifetime);
                    }
                    return refuse(StatusCode::UNAUTHORIZED, format!("invalid token: {e}"));
                }
            };
            let role = match (asked, claims.role) {
                (Some(Role::Publish), Role::View) => {
                    return refuse(StatusCode::FORBIDDEN, "token only allows viewing".into());
                }
                (Some(r), _) => r,
                (None, r) => r,
            };
            (role, Some(token))
        }
    };
    let permit = match relay.admission.admit(limits.caps(), peer.ip(), token.as_deref()) {
        Ok(p) => p,
        Err(e) => {
            let (status, limit) = match e {
                Refusal::Total(_) => (StatusCode::SERVICE_UNAVAILABLE, Limit::Connections),
                Refusal::Addr(_) => (StatusCode::TOO_MANY_REQUESTS, Limit::ConnectionsPerAddr),
                Refusal::Token(_) => (StatusCode::TOO_MANY_REQUESTS, Limit::ConnectionsPerToken),
            };
            relay.metrics.hit(limit);
            return refuse(status, e.to_string());
        }
    };
    let name: String = q.name.unwrap_or_default().chars().filter(|c| !c.is_control()).take(32).collect();
    let limit = limits.max_message_bytes;
    ws.protocols([PROTOCOL])
        .max_message_size(limit)
        .max_frame_size(limit)
        .read_buffer_size(READ_BUFFER)
        .write_buffer_size(0)
        .on_upgrade(move |socket| conn::run(socket, relay, room, role, name, permit))
}

async fn health_handler(State(relay): State<Arc<Relay>>) -> String {
    relay.health()
}

/// Whether a request may see the admin routes. With an admin token set, only
/// that token. Without one: the admin listener (loopback, [`check_admin_bind`])
/// and an open relay (loopback only, [`check_bind`]) answer anyone; a public
/// listener with a room secret answers no one.
fn admin_allowed(relay: &Relay, headers: &HeaderMap, admin_listener: bool) -> bool {
    match &relay.config.admin_token {
        Some(want) => bearer(headers).is_some_and(|got| crate::token::same(got.as_bytes(), want.as_bytes())),
        None => admin_listener || relay.config.secret.is_none(),
    }
}

fn bearer(headers: &HeaderMap) -> Option<&str> {
    headers.get(header::AUTHORIZATION)?.to_str().ok()?.strip_prefix("Bearer ")
}

fn admin_refusal() -> Response {
    refuse(
        StatusCode::UNAUTHORIZED,
        "admin route: needs Authorization: Bearer <SALAM_ADMIN_TOKEN> (or use salam serve --admin-addr)"
            .into(),
    )
}

async fn metrics_handler<const ADMIN_LISTENER: bool>(
    State(relay): State<Arc<Relay>>,
    headers: HeaderMap,
) -> Response {
    if !admin_allowed(&relay, &headers, ADMIN_LISTENER) {
        return admin_refusal();
    }
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], relay.render_metrics()).into_response()
}

async fn rooms_handler<const ADMIN_LISTENER: bool>(
    State(relay): State<Arc<Relay>>,
    headers: HeaderMap,
) -> Response {
    if !admin_allowed(&relay, &headers, ADMIN_LISTENER) {
        return admin_refusal();
    }
    Json(serde_json::json!({ "rooms": relay.stats() })).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn room_names() {
        assert!(valid_room("call-1.a_b"));
        assert!(!valid_room(""));
        assert!(!valid_room(".") && !valid_room(".."));
        assert!(valid_room("..a") && valid_room("a.b"));
        assert!(!valid_room("a/b"));
        assert!(!valid_room(&"x".repeat(65)));
    }

    #[test]
    fn open_mode_is_loopback_only() {
        assert!(check_bind("127.0.0.1:0".parse().unwrap(), None).is_ok());
        assert!(check_bind("0.0.0.0:0".parse().unwrap(), None).is_err());
        assert!(check_bind("0.0.0.0:0".parse().unwrap(), Some(b"k")).is_ok());
    }
}
