//! Publishing one stream through a relay that may drop the connection: on a
//! reconnect the stream header is sent again and P-frames are skipped until
//! the next I-frame, so viewers never get a P-frame they cannot decode.

use crate::{ClientError, Event, Target, WsStream, classify, join};
use fap::packet::Packet;
use futures_util::{SinkExt, StreamExt};
use relay_proto::control::{ServerMsg, close};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use thiserror::Error;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::protocol::CloseFrame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::CloseCode;
use tokio_tungstenite::tungstenite::{self, Message};

/// What a publishing run did.
#[derive(Debug, Default, Clone)]
pub struct PublishStats {
    /// Packets sent (all connections).
    pub packets: u64,
    /// Websocket messages they went in (audio shares messages, §4.7).
    pub messages: u64,
    /// Bytes sent.
    pub bytes: u64,
    /// Reconnections after a lost connection.
    pub reconnects: u32,
    /// P-frames not sent while waiting for an I-frame after a reconnect.
    pub skipped: u64,
    /// Wall time.
    pub elapsed: Duration,
}

/// Why publishing stopped before the stream's end.
#[derive(Debug, Error)]
pub enum PublishError {
    /// Connecting (or reconnecting) failed, or the relay closed the
    /// connection for a reason a retry would not fix (policy, bad data, too big).
    #[error(transparent)]
    Client(#[from] ClientError),
    /// The stream header could not be sent again after a reconnect.
    #[error("re-sending the stream header: {0}")]
    Header(tungstenite::Error),
}

/// Sends a producer's packets to a relay room, surviving lost connections.
/// The producer watches [`Publisher::keyframe`] and encodes an I-frame soon
/// after it turns true (a relay request, or a reconnect).
pub struct Publisher {
    target: Target,
    attempts: u32,
    keyframe: Arc<AtomicBool>,
    max_delay: Duration,
}

/// Close codes after which reconnecting would only be refused again.
fn is_fatal(code: Option<u16>) -> bool {
    matches!(code, Some(close::POLICY | close::INVALID_DATA | close::TOO_BIG))
}

impl Publisher {
    /// A publisher to `target`, with `attempts` connection attempts (backoff
    /// between them) each time it reconnects. The first connection is tried
    /// once: a relay that is not there is a mistake to report at once (the
    /// address, the port), not a blip to wait out.
    pub fn new(target: Target, attempts: u32) -> Self {
        Publisher { target, attempts, keyframe: Arc::new(AtomicBool::new(false)), max_delay: Duration::ZERO }
    }

    /// Lets an audio packet wait up to `d` for the packet behind it, so the
    /// two share one message (`--max-delay`; default 0: only packets already
    /// queued together share one).
    pub fn with_max_delay(mut self, d: Duration) -> Self {
        self.max_delay = d;
        self
    }

    /// Set when the producer should encode an I-frame; the producer clears it.
    pub fn keyframe(&self) -> Arc<AtomicBool> {
        self.keyframe.clone()
    }

    /// Sends everything `rx` yields until an End packet or the channel closes;
    /// `progress` sees the totals after every packet. On a lost connection it
    /// reconnects, re-sends the header, asks for an I-frame and skips P-frames
    /// (and keep-alives) until one comes.
    pub async fn run(
        &self,
        mut rx: mpsc::Receiver<Packet>,
        mut progress: impl FnMut(&PublishStats),
    ) -> Result<PublishStats, PublishError> {
        let t0 = Instant::now();
        let mut st = PublishStats::default();
        let mut ws = join(&self.target, 1).await?.0;
        // The header and the keyframe pieces since it: a new connection is a
        // new stream to the relay, which needs both again.
        let mut header: Vec<Vec<u8>> = Vec::new();
        let mut need_intra = false;
        loop {
            let item = tokio::select! {
                p = rx.recv() => Some(p),
                msg = ws.next() => {
                    match msg.map(|m| m.map(classify)) {
                        Some(Ok(Ok(Some(Event::Control(ServerMsg::KeyframeRequest { .. }))))) => {
                            self.keyframe.store(true, Ordering::Relaxed);
                            None
                        }
                        Some(Ok(Ok(Some(Event::Closed { code, reason })))) => {
                            if is_fatal(code) {
                                return Err(ClientError::Closed { code, reason }.into());
                            }
                            tracing::warn!("relay closed ({code:?}: {reason}); reconnecting");
                            ws = self.reconnect(&header, &mut st, &mut need_intra).await?;
                            None
                        }
                        Some(Ok(_)) => None,
                        Some(Err(_)) | None => {
                            ws = self.reconnect(&header, &mut st, &mut need_intra).await?;
                            None
                        }
                    }
                }
            };
            let Some(p) = item else { continue };
            let Some(p) = p else { break };
            // Audio packets say their own length, so they share a message with
            // whatever the producer queued right behind them (§4.7 of the spec):
            // the voice and face of one batching window pay the headers once.
            let mut parts = vec![p];
            let since = Instant::now();
            while matches!(parts.last(), Some(Packet::Audio(_))) {
                match rx.try_recv() {
                    Ok(q) => {
                        parts.push(q);
                        continue;
                    }
                    Err(mpsc::error::TryRecvError::Disconnected) => break,
                    Err(mpsc::error::TryRecvError::Empty) => {}
                }
                let left = self.max_delay.saturating_sub(since.elapsed());
                if left.is_zero() {
                    break;
                }
                match tokio::time::timeout(left, rx.recv()).await {
                    Ok(Some(q)) => parts.push(q),
                    _ => break,
                }
            }
            let mut kept = Vec::with_capacity(parts.len());
            for p in parts {
                match &p {
                    Packet::Header(_) => {
                        header = vec![p.encode()];
                        need_intra = false;
                    }
                    Packet::Keyframe(_) if !header.is_empty() => header.push(p.encode()),
                    Packet::Frame(f) => {
                        if need_intra && !f.is_intra() {
                            st.skipped += 1;
                            continue;
                        }
                        need_intra = false;
                    }
                    // Useless to a receiver until the I-frame.
                    Packet::KeepAlive { .. } if need_intra => continue,
                    _ => {}
                }
                kept.push(p);
            }
            // Every part but the last is audio (collected so), so joining cannot fail.
            let Some(bytes) = fap::packet::join_message(&kept) else { continue };
            let is_end = kept.iter().any(|p| matches!(p, Packet::End { .. }));
            let is_p = kept.iter().any(|p| matches!(p, Packet::Frame(f) if !f.is_intra()));
            while let Err(e) = ws.send(Message::binary(bytes.clone())).await {
                tracing::warn!("send failed: {e}; reconnecting");
                ws = self.reconnect(&header, &mut st, &mut need_intra).await?;
                if is_p {
                    st.skipped += 1;
                    break;
                }
            }
            st.packets += kept.len() as u64;
            st.messages += 1;
            st.bytes += bytes.len() as u64;
            progress(&st);
            if is_end {
                break;
            }
        }
        let _ = ws.close(Some(CloseFrame { code: CloseCode::Normal, reason: "stream ended".into() })).await;
        // Read until the relay acknowledges the close so the last packets are not reset away.
        let _ = tokio::time::timeout(Duration::from_secs(2), async {
            while let Some(Ok(_)) = ws.next().await {}
        })
        .await;
        st.elapsed = t0.elapsed();
        Ok(st)
    }

    async fn reconnect(
        &self,
        header: &[Vec<u8>],
        st: &mut PublishStats,
        need_intra: &mut bool,
    ) -> Result<WsStream, PublishError> {
        let mut ws = join(&self.target, self.attempts).await?.0;
        st.reconnects += 1;
        for h in header {
            ws.send(Message::binary(h.clone())).await.map_err(PublishError::Header)?;
        }
        self.keyframe.store(true, Ordering::Relaxed);
        *need_intra = true;
        Ok(ws)
    }
}
