//! `salam serve`: the websocket relay (see `proto/CONTROL.md`).

use anyhow::Context;
use std::io::Write;
use std::net::SocketAddr;
use std::time::Duration;

/// Arguments of `salam serve`.
#[derive(clap::Args)]
pub struct Args {
    /// Address to listen on, IP:PORT or HOST:PORT (e.g. localhost:8080).
    /// Without SALAM_SECRET only loopback addresses are allowed.
    #[arg(long, default_value = "127.0.0.1:8080", value_parser = resolve_addr)]
    addr: SocketAddr,
    /// Also serve `/metrics`, `/rooms` and `/healthz` on this address (loopback
    /// unless SALAM_ADMIN_TOKEN is set). With SALAM_SECRET set the public address
    /// answers them only with `Authorization: Bearer $SALAM_ADMIN_TOKEN`.
    #[arg(long, value_name = "ADDR", value_parser = resolve_addr)]
    admin_addr: Option<SocketAddr>,
    /// PEM certificate chain: serve TLS (wss://, https://) with it and --tls-key.
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    tls_cert: Option<std::path::PathBuf>,
    /// PEM private key of --tls-cert.
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    tls_key: Option<std::path::PathBuf>,
    /// Largest websocket message accepted, bytes (larger: close 1009).
    #[arg(long, default_value_t = 64 * 1024)]
    max_message_bytes: usize,
    /// Packets per second one publisher may send (more: close 1008).
    #[arg(long, default_value_t = 200)]
    max_packets_per_sec: u32,
    /// Control (text) messages per second one connection may send (more: close 1008).
    #[arg(long, default_value_t = 20)]
    max_text_per_sec: u32,
    /// Bytes per second one publisher may send, sustained (more: close 1008).
    #[arg(long, default_value_t = 64 * 1024)]
    max_publish_bytes_per_sec: u32,
    /// Bytes a publisher may send at once above that rate (a texture keyframe).
    #[arg(long, default_value_t = 2 * 1024 * 1024)]
    publish_burst_bytes: u32,
    /// Open connections in total (the next upgrade: HTTP 503).
    #[arg(long, default_value_t = 16_384)]
    max_connections: usize,
    /// Open connections per client IP address (the next: HTTP 429).
    #[arg(long, default_value_t = 128)]
    max_connections_per_addr: usize,
    /// Open connections per token (the next: HTTP 429).
    #[arg(long, default_value_t = 64)]
    max_connections_per_token: usize,
    /// Participants per room (the next one: close 1013).
    #[arg(long, default_value_t = 4096)]
    max_participants: usize,
    /// Rooms per relay (the next one: close 1013).
    #[arg(long, default_value_t = 4096)]
    max_rooms: usize,
    /// Seconds without any message (pongs count) before a connection is closed (1001).
    #[arg(long, default_value_t = 30.0)]
    idle_timeout: f64,
    /// Packets queued per viewer before it starts losing P-frames.
    #[arg(long, default_value_t = 256)]
    queue: usize,
    /// A web origin (e.g. https://app.example) whose pages may also open
    /// websockets here; repeatable. The relay's own pages always may.
    #[arg(long = "allow-origin", value_name = "ORIGIN")]
    allow_origin: Vec<String>,
    /// Worker threads of the relay (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Join a cluster of relay nodes through this NATS server (nats://HOST:4222):
    /// rooms then span every node on it. Without it the relay runs alone.
    #[arg(long, value_name = "URL")]
    nats: Option<String>,
}

/// `HOST:PORT` to the address to bind: an IP as it is, a host name
/// resolved (its first address, IPv4 first, as `localhost` users expect).
pub fn resolve_addr(s: &str) -> Result<SocketAddr, String> {
    if let Ok(a) = s.parse() {
        return Ok(a);
    }
    if !s.contains(':') {
        return Err(format!("{s:?}: expected HOST:PORT, e.g. 127.0.0.1:8080"));
    }
    let all: Vec<SocketAddr> = std::net::ToSocketAddrs::to_socket_addrs(s)
        .map_err(|e| format!("{s:?}: cannot resolve: {e}"))?
        .collect();
    all.iter().find(|a| a.is_ipv4()).or(all.first()).copied().ok_or_else(|| format!("{s:?}: no address"))
}

/// Below this many bytes a room secret is guessable offline from one token.
pub const MIN_SECRET_BYTES: usize = 16;

/// Runs `salam serve` until SIGTERM or Ctrl-C.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.idle_timeout.is_finite() && args.idle_timeout > 0.0,
        "--idle-timeout must be a positive number of seconds"
    );
    let secret = std::env::var("SALAM_SECRET").ok().filter(|s| !s.is_empty()).map(String::into_bytes);
    if let Some(s) = &secret
        && s.len() < MIN_SECRET_BYTES
    {
        tracing::warn!(
            "SALAM_SECRET is {} bytes; use at least {MIN_SECRET_BYTES} (e.g. `openssl rand -hex 32`): \
             a short secret can be guessed from one token",
            s.len()
        );
    }
    server::check_bind(args.addr, secret.as_deref())?;
    let admin_token = std::env::var("SALAM_ADMIN_TOKEN").ok().filter(|s| !s.is_empty());
    if let Some(a) = args.admin_addr {
        server::app::check_admin_bind(a, admin_token.as_deref())?;
    }
    let limits = server::Limits {
        max_message_bytes: args.max_message_bytes,
        max_packets_per_sec: args.max_packets_per_sec,
        max_participants_per_room: args.max_participants,
        max_rooms: args.max_rooms,
        idle_timeout: Duration::from_secs_f64(args.idle_timeout),
        viewer_queue: args.queue.max(2),
        max_text_per_sec: args.max_text_per_sec,
        max_publish_bytes_per_sec: args.max_publish_bytes_per_sec,
        publish_burst_bytes: args.publish_burst_bytes,
        max_connections: args.max_connections,
        max_connections_per_addr: args.max_connections_per_addr,
        max_connections_per_token: args.max_connections_per_token,
        max_token_lifetime: Duration::from_secs(crate::cmd::token::max_lifetime()?),
        ..server::Limits::default()
    };
    // Before anything listens: a bad certificate is an error at start.
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(c), Some(k)) => Some(server::tls::server_config(c, k)?),
        _ => None,
    };
    if secret.is_none() {
        tracing::warn!("no SALAM_SECRET: serving open (no tokens), loopback only");
    }
    let relay = std::sync::Arc::new(server::Relay::new(server::Config {
        limits,
        secret,
        allowed_origins: args.allow_origin,
        admin_token,
        fault_hook: None,
    }));
    let mut rt = tokio::runtime::Builder::new_multi_thread();
    if let Some(n) = args.threads {
        rt.worker_threads(n.max(1));
    }
    let rt = rt.enable_all().build().context("starting the async runtime")?;
    rt.block_on(async move {
        // Before listening: a bad URL is an error at start, not after "listening on".
        // An unreachable NATS is not: the node serves local calls and joins when it can.
        if let Some(url) = &args.nats {
            server::cluster::start(relay.clone(), url).await?;
        }
        let listener = tokio::net::TcpListener::bind(args.addr)
            .await
            .with_context(|| format!("binding {}", args.addr))?;
        let local = listener.local_addr()?;
        let admin = match args.admin_addr {
            None => None,
            Some(a) => Some(tokio::net::TcpListener::bind(a).await.with_context(|| format!("binding {a}"))?),
        };
        // One stdout line a script (or `salam bench relay`) can wait for; the admin one after it.
        let scheme = if tls.is_some() { "https" } else { "http" };
        println!("listening on {scheme}://{local}");
        let admin = match admin {
            None => None,
            Some(l) => {
                println!("admin on http://{}", l.local_addr()?);
                Some(tokio::spawn(server::app::serve_admin(l, relay.clone())))
            }
        };
        std::io::stdout().flush()?;
        match tls {
            Some(tls) => server::serve_tls(listener, tls, relay, shutdown_signal()).await?,
            None => server::serve(listener, relay, shutdown_signal()).await?,
        }
        if let Some(a) = admin {
            a.await.context("admin listener")??;
        }
        eprintln!("salam serve: shut down");
        Ok(())
    })
}

/// Resolves on Ctrl-C or SIGTERM (also what stops `salam demo --serve`).
pub(crate) async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}
