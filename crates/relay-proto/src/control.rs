//! The control vocabulary (JSON text messages) and the binary framing of
//! relayed packets, shared by the relay and its native clients. The normative
//! description is `proto/CONTROL.md`; keep the two in step.

use crate::role::Role;
use serde::{Deserialize, Serialize};

/// Identifies a participant and, for publishers, its one stream.
pub type ConnId = u32;

/// Bytes of the stream id in front of each relayed packet.
pub const STREAM_PREFIX: usize = 4;

/// A stream as listed to viewers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamInfo {
    /// Stream id: the publisher's participant id, and the prefix of its binary messages.
    pub id: ConnId,
    /// Publisher's display name.
    pub name: String,
    /// Frames per second from the stream header.
    pub fps: f32,
    /// Source frame width in pixels.
    pub width: u16,
    /// Source frame height in pixels.
    pub height: u16,
}

/// A participant as listed to others.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParticipantInfo {
    /// Participant id.
    pub id: ConnId,
    /// Display name (from `?name=`).
    pub name: String,
    /// What it may do.
    pub role: Role,
}

/// Text messages the relay sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ServerMsg {
    /// First message on every connection: who you are and what is there.
    Welcome {
        /// Your participant id (and stream id if you publish).
        id: ConnId,
        /// Room name.
        room: String,
        /// Your role.
        role: Role,
        /// Streams you will receive (each replayed from its last I-frame).
        streams: Vec<StreamInfo>,
        /// Others in the room: everyone for a publisher, only the publishers for a viewer.
        participants: Vec<ParticipantInfo>,
        /// Pure viewers already in the room.
        viewers: usize,
    },
    /// Someone joined the room (viewers are told only about publishers).
    Joined(ParticipantInfo),
    /// Someone left the room (same rule as `joined`).
    Left {
        /// Their id.
        id: ConnId,
    },
    /// A stream began (its header follows as a binary message).
    StreamStarted(StreamInfo),
    /// A stream ended (End packet or publisher gone).
    StreamEnded {
        /// Stream id.
        stream: ConnId,
    },
    /// Answer to `list`.
    Streams {
        /// Every live stream except your own.
        streams: Vec<StreamInfo>,
    },
    /// To a publisher: send an I-frame soon (a viewer joined late or fell behind).
    KeyframeRequest {
        /// Your stream id.
        stream: ConnId,
    },
    /// The face-lost flag of a stream changed.
    FaceLost {
        /// Stream id.
        stream: ConnId,
        /// Lost (true) or found again (false).
        lost: bool,
    },
    /// Something went wrong; fatal ones are followed by a close frame with the same reason.
    Error {
        /// Machine-readable code, e.g. `rate_limit`, `malformed_packet`.
        code: String,
        /// Human-readable reason.
        message: String,
    },
}

/// Text messages a client may send.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ClientMsg {
    /// Ask a stream's publisher for an I-frame (e.g. after a decode error).
    KeyframeRequest {
        /// Stream id.
        stream: ConnId,
    },
    /// Ask for a fresh `streams` list.
    List,
}

impl ServerMsg {
    /// JSON text of the message.
    pub fn to_json(&self) -> String {
        // Plain enums of strings and numbers always serialise.
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// Prepends the stream id (big-endian u32) to a packet, as the relay sends it.
pub fn frame_packet(stream: ConnId, packet: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(STREAM_PREFIX + packet.len());
    out.extend_from_slice(&stream.to_be_bytes());
    out.extend_from_slice(packet);
    out
}

/// Splits a relayed binary message into stream id and the publisher's exact packet bytes.
pub fn split_packet(msg: &[u8]) -> Option<(ConnId, &[u8])> {
    let (id, rest) = msg.split_first_chunk::<STREAM_PREFIX>()?;
    Some((u32::from_be_bytes(*id), rest))
}

/// Close codes the relay uses (RFC 6455 §7.4.1 plus 1013 from the IANA registry).
pub mod close {
    /// Normal end.
    pub const NORMAL: u16 = 1000;
    /// Server shutting down, or idle timeout.
    pub const GOING_AWAY: u16 = 1001;
    /// Broken websocket framing.
    pub const PROTOCOL: u16 = 1002;
    /// A message that does not parse (bad packet envelope or control JSON).
    pub const INVALID_DATA: u16 = 1007;
    /// Against the rules: rate limit, viewer publishing, frame before header.
    pub const POLICY: u16 = 1008;
    /// A message larger than the limit.
    pub const TOO_BIG: u16 = 1009;
    /// Room or server full: try again later.
    pub const TRY_AGAIN_LATER: u16 = 1013;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefix_round_trip() {
        let m = frame_packet(0x01020304, b"abc");
        assert_eq!(&m[..4], &[1, 2, 3, 4]);
        assert_eq!(split_packet(&m), Some((0x01020304, &b"abc"[..])));
        assert_eq!(split_packet(&[1, 2]), None);
    }

    #[test]
    fn json_shape() {
        let j = ServerMsg::KeyframeRequest { stream: 7 }.to_json();
        assert_eq!(j, r#"{"type":"keyframe_request","stream":7}"#);
        let c: ClientMsg = serde_json::from_str(r#"{"type":"list"}"#).unwrap();
        assert_eq!(c, ClientMsg::List);
        let s = ServerMsg::Joined(ParticipantInfo { id: 3, name: "a".into(), role: Role::View }).to_json();
        assert_eq!(s, r#"{"type":"joined","id":3,"name":"a","role":"view"}"#);
    }
}
