//! Salam relay server: websocket rooms that fan a publisher's packets out to
//! viewers, with late-join resync, backpressure, tokens and metrics.
