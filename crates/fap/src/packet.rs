//! The packet envelope: what travels in a `.salam` file and in each websocket
//! binary message. Encoded with `postcard` (see `proto/SPEC.md`).
//!
//! The relay only looks at the envelope (stream header or frame packet, intra
//! flag, sequence number); the payload bitstream is the codec's business.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The envelope format version this crate writes and reads.
pub const FORMAT_VERSION: u16 = 1;

/// Why bytes are not a packet.
#[derive(Debug, Error)]
pub enum PacketError {
    /// postcard could not decode the envelope.
    #[error("bad packet envelope: {0}")]
    Envelope(#[from] postcard::Error),
}

/// Stream-level facts a decoder needs before the first frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamHeader {
    /// Envelope/bitstream format version.
    pub version: u16,
    /// Frames per second of the source.
    pub fps: f32,
    /// Frame width and height in pixels of the source.
    pub width: u16,
    /// See `width`.
    pub height: u16,
    /// Codec-specific header bytes (FAPU, neutral geometry, parameters).
    pub codec: Vec<u8>,
    /// Optional JPEG keyframe image for texture rendering.
    pub keyframe_jpeg: Option<Vec<u8>>,
}

/// One or more coded frames.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FramePacket {
    /// Frame number (0-based) of the first frame in this packet.
    pub seq: u32,
    /// Capture time of the first frame, microseconds since the Unix epoch.
    pub timestamp_us: u64,
    /// The first frame is an I-frame: a decoder can start here.
    pub intra: bool,
    /// Bit 0: the face was lost (receiver should hold/fade).
    pub flags: u8,
    /// Number of frames coded in `payload`.
    pub count: u8,
    /// Entropy-coded FAP payload.
    pub payload: Vec<u8>,
}

/// Everything that travels as a packet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Packet {
    /// Starts (or restarts) a stream.
    Header(StreamHeader),
    /// Coded frames.
    Frame(FramePacket),
    /// The publisher ended the stream.
    End,
}

impl Packet {
    /// Encodes with postcard.
    pub fn encode(&self) -> Vec<u8> {
        // Serialising owned plain data into a Vec cannot fail.
        postcard::to_allocvec(self).unwrap_or_default()
    }

    /// Decodes; never panics, whatever the bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, PacketError> {
        Ok(postcard::from_bytes(bytes)?)
    }
}
