//! The packet envelope, format 3: what travels in a `.salam` file and in each
//! websocket binary message (layout in `proto/SPEC.md` §4). Format 3 added
//! the voice: audio packets (Opus, on the FAP frames' clock) and the audio
//! format in the stream header; format-2 streams still decode.
//!
//! A frame packet costs two bytes besides its payload: one for kind, intra,
//! face-lost and a 5-bit packet number (loss and reordering show as a jump),
//! one for the frame count and the frames skipped since the previous packet.
//! Times are implied by the header's epoch and fps; only I packets carry the
//! absolute frame number, which is where a decoder (re)starts.
//!
//! The relay only looks at the envelope (header, intra and face-lost bits);
//! the payload bitstream is the codec's business.

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// The envelope format version this crate writes (it also reads
/// [`OLD_FORMAT_VERSION`]).
pub const FORMAT_VERSION: u8 = 3;

/// The previous envelope format, still read: its stream header has no audio
/// field, and its streams carry no audio packets.
pub const OLD_FORMAT_VERSION: u8 = 2;

/// Largest Opus packet (RFC 6716 §3.4: 1275 bytes per frame); bigger audio
/// payloads are garbage.
pub const MAX_AUDIO: u32 = 1275;

/// Most frames one packet can hold (4 bits of count).
pub const MAX_FRAMES: u8 = 16;

/// Packet numbers count modulo this (5 bits).
pub const SEQ_MODULO: u8 = 32;

/// Largest keyframe image accepted (a JPEG crop is a few kB; garbage lengths are not).
pub const MAX_KEYFRAME: u32 = 1 << 20;

const FRAME_BIT: u8 = 0x80;
const INTRA_BIT: u8 = 0x40;
const LOST_BIT: u8 = 0x20;
const TAG_HEADER: u8 = 0x10;
const TAG_KEYFRAME: u8 = 0x11;
/// An appearance patch (§4.8; the first of the tags 0x12–0x1F left for patches).
const TAG_PATCH: u8 = 0x12;
/// Keep-alive and end carry the next frame packet's number in the low 5 bits.
const TAG_KEEPALIVE: u8 = 0x40;
const TAG_END: u8 = 0x60;
/// Audio packets: `0x20 | (index mod 32)`.
const TAG_AUDIO: u8 = 0x20;
/// Skip nibble value meaning "a varint with the rest follows".
const SKIP_ESCAPE: u32 = 15;

/// Why bytes are not a packet.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum PacketError {
    /// Zero bytes.
    #[error("empty packet")]
    Empty,
    /// A format-1 (postcard enum) packet: written by an older salam.
    #[error(
        "envelope format 1 packet (first byte {0:#04x}); this reader needs format {FORMAT_VERSION}: re-encode"
    )]
    Version1(u8),
    /// A stream header of a format this crate does not know.
    #[error(
        "stream header of envelope format {got}, this reader needs format {OLD_FORMAT_VERSION} or {FORMAT_VERSION}"
    )]
    Version {
        /// Version found.
        got: u8,
    },
    /// The first byte names no packet type.
    #[error("unknown packet type {0:#04x}")]
    UnknownType(u8),
    /// The packet ends inside a field.
    #[error("packet ends inside {0}")]
    Truncated(&'static str),
    /// A field holds a value the format does not allow.
    #[error("bad packet: {0}")]
    Invalid(String),
    /// The header body is not valid postcard.
    #[error("bad stream header: {0}")]
    Header(String),
}

/// Stream-level facts a decoder needs before the first frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamHeader {
    /// Frames per second: frame `i` was captured at `epoch_us + i·1e6/fps`.
    pub fps: f32,
    /// Frame width and height in pixels of the source (0 = unknown).
    pub width: u16,
    /// See `width`.
    pub height: u16,
    /// Capture time of frame 0, µs since the Unix epoch (files: 0); with
    /// `fps` it dates every frame, so frame packets carry no time.
    pub epoch_us: u64,
    /// Codec-specific header bytes (FAPU, neutral geometry, parameters).
    pub codec: Vec<u8>,
    /// The voice's format, when the stream carries audio packets (format 3;
    /// a format-2 header reads as `None`).
    pub audio: Option<AudioFormat>,
}

/// How a stream's audio packets are coded and timed. Audio frame `n` starts
/// at `epoch_us + n·frame_us`, the clock of the FAP frames, so a receiver
/// plays face and voice in sync without any other timestamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct AudioFormat {
    /// [`AUDIO_CODEC_OPUS`] (the only codec defined).
    pub codec: u8,
    /// Samples per second per channel of the decoded audio (Opus: 8000,
    /// 12000, 16000, 24000 or 48000).
    pub sample_rate: u32,
    /// Channels (1 = mono).
    pub channels: u8,
    /// Duration of one audio frame (one packet) in µs: 2500–120000.
    pub frame_us: u32,
}

/// [`AudioFormat::codec`] for Opus (RFC 6716), one Opus packet per audio packet.
pub const AUDIO_CODEC_OPUS: u8 = 1;

impl AudioFormat {
    /// Samples per channel in one frame.
    pub fn frame_samples(&self) -> usize {
        (u64::from(self.sample_rate) * u64::from(self.frame_us) / 1_000_000) as usize
    }

    /// Checks what a decoder relies on: a known codec and rate, whole samples per frame.
    pub fn validate(&self) -> Result<(), PacketError> {
        let rates = [8000, 12000, 16000, 24000, 48000];
        let whole = u64::from(self.sample_rate) * u64::from(self.frame_us) % 1_000_000 == 0;
        if self.codec != AUDIO_CODEC_OPUS
            || !rates.contains(&self.sample_rate)
            || !(1..=2).contains(&self.channels)
            || !(2500..=120_000).contains(&self.frame_us)
            || !whole
        {
            return Err(PacketError::Invalid(format!("unsupported audio format {self:?}")));
        }
        Ok(())
    }
}

/// The format-2 header body (no audio field), still read.
#[derive(Deserialize)]
struct StreamHeaderV2 {
    fps: f32,
    width: u16,
    height: u16,
    epoch_us: u64,
    codec: Vec<u8>,
}

impl StreamHeader {
    /// Capture time of frame `index`, µs since the Unix epoch.
    pub fn time_us(&self, index: u32) -> u64 {
        let fps = if self.fps.is_finite() && self.fps > 0.0 { f64::from(self.fps) } else { 25.0 };
        self.epoch_us.saturating_add((f64::from(index) * 1e6 / fps).round() as u64)
    }

    /// Start time of audio frame `index`, µs since the Unix epoch (`None`
    /// when the stream has no audio).
    pub fn audio_time_us(&self, index: u32) -> Option<u64> {
        let a = self.audio?;
        Some(self.epoch_us.saturating_add(u64::from(index) * u64::from(a.frame_us)))
    }
}

/// One coded audio frame: an Opus packet and the frame number that dates it.
/// Every audio packet is self-contained (a late joiner starts at any one);
/// frames that are silence (DTX) are not sent, so numbers may jump.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AudioPacket {
    /// Audio frame number: it starts at `epoch_us + index·frame_us`.
    pub index: u32,
    /// The Opus packet (1..=[`MAX_AUDIO`] bytes).
    pub data: Vec<u8>,
}

/// Where a frame packet's first frame sits in the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// An I packet: its first frame is an I-frame with this frame number
    /// (a decoder may start or resync here).
    Intra(u32),
    /// A P packet: this many frames after the last one the previous packet
    /// covered (its last frame, or a keep-alive's `next`) were not coded
    /// (unchanged, or dropped by the sender as stale): a decoder holds the
    /// face through them.
    After(u32),
}

/// One or more coded frames (consecutive frame numbers).
#[derive(Debug, Clone, PartialEq)]
pub struct FramePacket {
    /// Packet number modulo [`SEQ_MODULO`]: each frame packet is the previous plus one.
    pub seq: u8,
    /// I packet with its frame number, or P packet with its skip.
    pub start: Start,
    /// The face was lost in at least one frame of the packet (the relay
    /// announces changes without decoding the payload).
    pub face_lost: bool,
    /// Frames coded in `payload`, 1..=[`MAX_FRAMES`].
    pub count: u8,
    /// Entropy-coded FAP payload.
    pub payload: Vec<u8>,
}

impl FramePacket {
    /// The first frame is an I-frame.
    pub fn is_intra(&self) -> bool {
        matches!(self.start, Start::Intra(_))
    }
}

/// One piece of the keyframe image (a JPEG of the face region). It travels
/// apart from the header so the cartoon can start at once; a big image may
/// come in several pieces.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeChunk {
    /// Size of the whole image in bytes.
    pub total: u32,
    /// Where `data` goes in it.
    pub offset: u32,
    /// The bytes.
    pub data: Vec<u8>,
}

/// Everything that travels as a packet.
#[derive(Debug, Clone, PartialEq)]
pub enum Packet {
    /// Starts (or restarts) a stream.
    Header(StreamHeader),
    /// Coded frames.
    Frame(FramePacket),
    /// Part of the texture image of the stream the last header started.
    Keyframe(KeyframeChunk),
    /// Nothing changed up to (not including) frame `next`: the stream is alive.
    KeepAlive {
        /// The number the next frame packet will have (mod 32): a receiver
        /// that missed a packet learns it here, not at the next packet.
        seq: u8,
        /// The next frame number.
        next: u32,
    },
    /// One audio frame (format 3).
    Audio(AudioPacket),
    /// An appearance patch for the receiver's bank (§4.8): how a region
    /// looked at one FAP state, sent once and kept.
    Patch(crate::patch::Patch),
    /// The publisher ended the stream after `frames` frames.
    End {
        /// The number the next frame packet would have had (mod 32).
        seq: u8,
        /// Frame count of the stream (the number after the last frame).
        frames: u32,
    },
}

/// Appends `v` as a LEB128 varint (postcard's).
pub(crate) fn put_varint(out: &mut Vec<u8>, mut v: u32) {
    loop {
        let b = (v & 0x7F) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

/// Reads a u32 LEB128 varint at `*pos` (at most 5 bytes, value within u32).
pub(crate) fn get_varint(bytes: &[u8], pos: &mut usize, what: &'static str) -> Result<u32, PacketError> {
    let mut v: u32 = 0;
    for i in 0..5 {
        let b = *bytes.get(*pos).ok_or(PacketError::Truncated(what))?;
        *pos += 1;
        if i == 4 && b > 0x0F {
            return Err(PacketError::Invalid(format!("{what} varint exceeds 32 bits")));
        }
        v |= u32::from(b & 0x7F) << (7 * i);
        if b & 0x80 == 0 {
            return Ok(v);
        }
    }
    Err(PacketError::Invalid(format!("{what} varint exceeds 32 bits")))
}

fn no_trailing(bytes: &[u8], pos: usize, what: &str) -> Result<(), PacketError> {
    if pos == bytes.len() {
        Ok(())
    } else {
        Err(PacketError::Invalid(format!("{} bytes after the {what}", bytes.len() - pos)))
    }
}

impl Packet {
    /// Encodes (format 3). Out-of-range fields are clamped: a count outside
    /// 1..=16 or a packet number ≥ 32 is the caller's bug, not a wire error.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        match self {
            Packet::Header(h) => {
                out.extend([TAG_HEADER, FORMAT_VERSION]);
                // Serialising owned plain data into a Vec cannot fail.
                out.extend(postcard::to_allocvec(h).unwrap_or_default());
            }
            Packet::Frame(f) => {
                debug_assert!((1..=MAX_FRAMES).contains(&f.count) && f.seq < SEQ_MODULO);
                let mut b0 = FRAME_BIT | (f.seq % SEQ_MODULO);
                if f.is_intra() {
                    b0 |= INTRA_BIT;
                }
                if f.face_lost {
                    b0 |= LOST_BIT;
                }
                let c = (f.count.clamp(1, MAX_FRAMES) - 1) << 4;
                match f.start {
                    Start::Intra(index) => {
                        out.extend([b0, c]);
                        put_varint(&mut out, index);
                    }
                    Start::After(skip) if skip < SKIP_ESCAPE => out.extend([b0, c | skip as u8]),
                    Start::After(skip) => {
                        out.extend([b0, c | SKIP_ESCAPE as u8]);
                        put_varint(&mut out, skip - SKIP_ESCAPE);
                    }
                }
                out.extend_from_slice(&f.payload);
            }
            Packet::Keyframe(k) => {
                out.push(TAG_KEYFRAME);
                put_varint(&mut out, k.total);
                put_varint(&mut out, k.offset);
                out.extend_from_slice(&k.data);
            }
            Packet::Patch(p) => {
                out.push(TAG_PATCH);
                p.encode_body(&mut out);
            }
            Packet::Audio(a) => {
                out.push(TAG_AUDIO | (a.index % 32) as u8);
                put_varint(&mut out, a.index >> 5);
                put_varint(&mut out, u32::try_from(a.data.len()).unwrap_or(u32::MAX));
                out.extend_from_slice(&a.data);
            }
            Packet::KeepAlive { seq, next } => {
                out.push(TAG_KEEPALIVE | (seq % SEQ_MODULO));
                put_varint(&mut out, *next);
            }
            Packet::End { seq, frames } => {
                out.push(TAG_END | (seq % SEQ_MODULO));
                put_varint(&mut out, *frames);
            }
        }
        out
    }

    /// Decodes one packet that fills `bytes`; never panics, whatever the bytes.
    pub fn decode(bytes: &[u8]) -> Result<Self, PacketError> {
        let (p, used) = Self::decode_prefix(bytes)?;
        no_trailing(bytes, used, "audio packet")?;
        Ok(p)
    }

    /// Decodes a websocket message: one or more packets, every one but the
    /// last an audio packet (it says its own length), so a sender can put the
    /// voice and the face of one `--max-delay` window in one message.
    pub fn decode_message(bytes: &[u8]) -> Result<Vec<Self>, PacketError> {
        split_message(bytes)?.into_iter().map(Self::decode).collect()
    }

    /// Decodes the packet at the start of `bytes` and says how many bytes it
    /// took: all of them, except for an audio packet, which ends where its
    /// length says.
    fn decode_prefix(bytes: &[u8]) -> Result<(Self, usize), PacketError> {
        let &b0 = bytes.first().ok_or(PacketError::Empty)?;
        let mut pos = 1;
        if b0 & FRAME_BIT != 0 {
            let &b1 = bytes.get(1).ok_or(PacketError::Truncated("the frame count byte"))?;
            pos = 2;
            let count = (b1 >> 4) + 1;
            let nibble = u32::from(b1 & 0x0F);
            let start = if b0 & INTRA_BIT != 0 {
                if nibble != 0 {
                    return Err(PacketError::Invalid(format!("I packet with skip nibble {nibble}")));
                }
                Start::Intra(get_varint(bytes, &mut pos, "the frame number")?)
            } else if nibble == SKIP_ESCAPE {
                let rest = get_varint(bytes, &mut pos, "the skip")?;
                Start::After(
                    rest.checked_add(SKIP_ESCAPE)
                        .ok_or_else(|| PacketError::Invalid("skip exceeds 32 bits".into()))?,
                )
            } else {
                Start::After(nibble)
            };
            let p = Packet::Frame(FramePacket {
                seq: b0 & (SEQ_MODULO - 1),
                start,
                face_lost: b0 & LOST_BIT != 0,
                count,
                payload: bytes[pos..].to_vec(),
            });
            return Ok((p, bytes.len()));
        }
        match b0 {
            0x00..=0x02 => Err(PacketError::Version1(b0)),
            TAG_HEADER => {
                let &v = bytes.get(1).ok_or(PacketError::Truncated("the header version"))?;
                let bad = |e: postcard::Error| PacketError::Header(e.to_string());
                let (h, rest) = match v {
                    FORMAT_VERSION => postcard::take_from_bytes::<StreamHeader>(&bytes[2..]).map_err(bad)?,
                    OLD_FORMAT_VERSION => {
                        let (h, rest) =
                            postcard::take_from_bytes::<StreamHeaderV2>(&bytes[2..]).map_err(bad)?;
                        let StreamHeaderV2 { fps, width, height, epoch_us, codec } = h;
                        (StreamHeader { fps, width, height, epoch_us, codec, audio: None }, rest)
                    }
                    _ => return Err(PacketError::Version { got: v }),
                };
                no_trailing(rest, 0, "stream header")?;
                if let Some(a) = &h.audio {
                    a.validate()?;
                }
                Ok((Packet::Header(h), bytes.len()))
            }
            0x20..=0x3F => {
                let high = get_varint(bytes, &mut pos, "the audio frame number")?;
                if high >= 1 << 27 {
                    return Err(PacketError::Invalid("audio frame number exceeds 32 bits".into()));
                }
                let index = (high << 5) | u32::from(b0 & 0x1F);
                let len = get_varint(bytes, &mut pos, "the audio length")?;
                if len == 0 || len > MAX_AUDIO {
                    return Err(PacketError::Invalid(format!(
                        "audio packet of {len} bytes (1..={MAX_AUDIO})"
                    )));
                }
                let end = pos + len as usize;
                let data = bytes.get(pos..end).ok_or(PacketError::Truncated("the audio data"))?.to_vec();
                Ok((Packet::Audio(AudioPacket { index, data }), end))
            }
            0x60..=0x7F => {
                let frames = get_varint(bytes, &mut pos, "the frame count")?;
                no_trailing(bytes, pos, "end packet")?;
                Ok((Packet::End { seq: b0 & (SEQ_MODULO - 1), frames }, pos))
            }
            0x40..=0x5F => {
                let next = get_varint(bytes, &mut pos, "the frame number")?;
                no_trailing(bytes, pos, "keep-alive")?;
                Ok((Packet::KeepAlive { seq: b0 & (SEQ_MODULO - 1), next }, pos))
            }
            TAG_KEYFRAME => {
                let total = get_varint(bytes, &mut pos, "the keyframe size")?;
                let offset = get_varint(bytes, &mut pos, "the keyframe offset")?;
                let data = bytes[pos..].to_vec();
                let end = u64::from(offset) + data.len() as u64;
                if total > MAX_KEYFRAME || end > u64::from(total) {
                    return Err(PacketError::Invalid(format!(
                        "keyframe piece {offset}..{end} of a {total}-byte image (limit {MAX_KEYFRAME})"
                    )));
                }
                Ok((Packet::Keyframe(KeyframeChunk { total, offset, data }), bytes.len()))
            }
            TAG_PATCH => Ok((Packet::Patch(crate::patch::Patch::decode_body(bytes, 1)?), bytes.len())),
            _ => Err(PacketError::UnknownType(b0)),
        }
    }
}

/// Splits a websocket message into its packets (see [`Packet::decode_message`])
/// without copying: every part but the last is an audio packet. The parts
/// are checked only as far as finding their ends needs.
pub fn split_message(bytes: &[u8]) -> Result<Vec<&[u8]>, PacketError> {
    let mut parts = Vec::new();
    let mut rest = bytes;
    loop {
        match rest.first() {
            None if parts.is_empty() => return Err(PacketError::Empty),
            None => return Ok(parts),
            Some(0x20..=0x3F) => {
                let (_, used) = Packet::decode_prefix(rest)?;
                parts.push(&rest[..used]);
                rest = &rest[used..];
            }
            Some(_) => {
                parts.push(rest);
                return Ok(parts);
            }
        }
    }
}

/// Joins packets into one websocket message (the inverse of
/// [`split_message`]): all but the last must be audio packets, which say
/// their own length; `None` otherwise.
pub fn join_message(packets: &[Packet]) -> Option<Vec<u8>> {
    let (_, init) = packets.split_last()?;
    if !init.iter().all(|p| matches!(p, Packet::Audio(_))) {
        return None;
    }
    Some(packets.iter().flat_map(Packet::encode).collect())
}

/// The keyframe image a stream's pieces add up to: a JPEG of a rectangle
/// of the source frame (the face region), scaled to it by the receiver.
/// Bytes: varint x, y, width, height (source px), then the JPEG.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct KeyframeImage {
    /// Left, top, width and height of the source-frame rectangle the JPEG covers.
    pub rect: [u32; 4],
    /// The JPEG (any size: the receiver scales it to `rect`).
    pub jpeg: Vec<u8>,
}

impl KeyframeImage {
    /// The bytes that travel in the pieces.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.jpeg.len() + 12);
        for v in self.rect {
            put_varint(&mut out, v);
        }
        out.extend_from_slice(&self.jpeg);
        out
    }

    /// Reads what [`KeyframeImage::encode`] wrote; the rectangle must not be empty.
    pub fn decode(bytes: &[u8]) -> Result<Self, PacketError> {
        let mut pos = 0;
        let mut rect = [0u32; 4];
        for v in rect.iter_mut() {
            *v = get_varint(bytes, &mut pos, "the keyframe rectangle")?;
        }
        if rect[2] == 0 || rect[3] == 0 {
            return Err(PacketError::Invalid(format!("keyframe rectangle {rect:?} is empty")));
        }
        Ok(KeyframeImage { rect, jpeg: bytes[pos..].to_vec() })
    }
}

/// Splits a keyframe image into packets of at most `piece` data bytes
/// (one packet when it fits).
pub fn keyframe_packets(image: &[u8], piece: usize) -> Vec<Packet> {
    let total = u32::try_from(image.len()).unwrap_or(u32::MAX);
    image
        .chunks(piece.max(1))
        .enumerate()
        .map(|(i, c)| {
            Packet::Keyframe(KeyframeChunk {
                total,
                offset: u32::try_from(i * piece.max(1)).unwrap_or(u32::MAX),
                data: c.to_vec(),
            })
        })
        .collect()
}

/// Reassembles a keyframe image from its pieces, in any order; a new
/// image (another size) or a new header starts over.
#[derive(Debug, Clone, Default)]
pub struct KeyframeAssembler {
    buf: Vec<u8>,
    have: Vec<bool>,
    missing: usize,
}

impl KeyframeAssembler {
    /// Forgets any partial image (a new stream header arrived).
    pub fn reset(&mut self) {
        *self = KeyframeAssembler::default();
    }

    /// Adds a piece; returns the whole image once its last byte has arrived.
    pub fn add(&mut self, k: &KeyframeChunk) -> Option<Vec<u8>> {
        let total = k.total as usize;
        if self.buf.len() != total || (self.missing == 0 && !self.have.is_empty()) {
            self.buf = vec![0; total];
            self.have = vec![false; total];
            self.missing = total;
        }
        let off = k.offset as usize;
        // Packet::decode guarantees the piece lies inside the image.
        let end = (off + k.data.len()).min(total);
        for i in off..end {
            if !std::mem::replace(&mut self.have[i], true) {
                self.missing -= 1;
            }
        }
        self.buf[off..end].copy_from_slice(&k.data[..end - off]);
        (self.missing == 0 && total > 0).then(|| self.buf.clone())
    }
}

/// The keyframe image of the last stream in `packets` (a `.salam` file), if whole.
pub fn keyframe(packets: &[Packet]) -> Option<Vec<u8>> {
    let mut asm = KeyframeAssembler::default();
    let mut image = None;
    for p in packets {
        match p {
            Packet::Header(_) => {
                asm.reset();
                image = None;
            }
            Packet::Keyframe(k) => image = asm.add(k).or(image),
            _ => {}
        }
    }
    image
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(seq: u8, start: Start, count: u8) -> Packet {
        Packet::Frame(FramePacket { seq, start, face_lost: seq % 2 == 1, count, payload: vec![0xA5; 3] })
    }

    #[test]
    fn round_trips_and_frame_overhead_is_two_bytes() {
        let header = Packet::Header(StreamHeader {
            fps: 25.0,
            width: 640,
            height: 490,
            epoch_us: 1_700_000_000_000_000,
            codec: vec![1, 2, 3],
            audio: Some(AudioFormat {
                codec: AUDIO_CODEC_OPUS,
                sample_rate: 16000,
                channels: 1,
                frame_us: 60_000,
            }),
        });
        let all = [
            header,
            frame(0, Start::Intra(0), 1),
            frame(1, Start::After(0), 16),
            frame(2, Start::After(14), 3),
            frame(3, Start::After(15), 1),
            frame(31, Start::After(u32::MAX), 2),
            frame(5, Start::Intra(u32::MAX), 5),
            Packet::KeepAlive { seq: 7, next: 300 },
            Packet::End { seq: 31, frames: 301 },
            Packet::Keyframe(KeyframeChunk { total: 10, offset: 4, data: vec![1; 6] }),
            Packet::Audio(AudioPacket { index: 0, data: vec![0x0B; 1] }),
            Packet::Audio(AudioPacket { index: 31, data: vec![7; 200] }),
            Packet::Audio(AudioPacket { index: u32::MAX, data: vec![7; MAX_AUDIO as usize] }),
        ];
        for p in &all {
            assert_eq!(&Packet::decode(&p.encode()).unwrap(), p, "{p:?}");
        }
        assert_eq!(frame(1, Start::After(3), 2).encode().len(), 2 + 3);
        assert_eq!(frame(1, Start::After(15), 2).encode().len(), 3 + 3);
    }

    #[test]
    fn bad_packets_name_the_problem() {
        let e = |b: &[u8]| Packet::decode(b).unwrap_err();
        assert_eq!(e(&[]), PacketError::Empty);
        assert_eq!(e(&[0x01, 0, 0]), PacketError::Version1(1));
        assert_eq!(e(&[0x10, 4]), PacketError::Version { got: 4 });
        assert_eq!(e(&[0x13]), PacketError::UnknownType(0x13));
        assert_eq!(e(&[0x12]), PacketError::Truncated("the patch slot"));
        assert_eq!(e(&[0x3F]), PacketError::Truncated("the audio frame number"));
        assert_eq!(e(&[0x21, 0]), PacketError::Truncated("the audio length"));
        assert_eq!(e(&[0x21, 0, 3, 1, 2]), PacketError::Truncated("the audio data"));
        assert!(matches!(e(&[0x21, 0, 0]), PacketError::Invalid(_)), "empty audio");
        assert!(matches!(e(&[0x21, 0, 0x80, 0x0A]), PacketError::Invalid(_)), "1280-byte audio");
        assert!(matches!(e(&[0x21, 0, 1, 9, 9]), PacketError::Invalid(_)), "trailing byte");
        assert!(matches!(e(&[0x21, 0xFF, 0xFF, 0xFF, 0x7F, 1, 9]), PacketError::Invalid(_)), "index > u32");
        assert_eq!(e(&[0x80]), PacketError::Truncated("the frame count byte"));
        assert!(matches!(e(&[0xC0, 0x01, 0]), PacketError::Invalid(_)), "I packet with a skip");
        assert!(matches!(e(&[0xC0, 0x00, 0xFF, 0xFF, 0xFF, 0xFF, 0x1F]), PacketError::Invalid(_)));
        assert!(matches!(e(&[0x61, 0x05, 0x00]), PacketError::Invalid(_)), "trailing bytes");
        assert!(matches!(e(&[0x11, 4, 2, 1, 1, 1]), PacketError::Invalid(_)), "piece past the end");
        assert!(e(&[0x01]).to_string().contains("re-encode"));
    }

    #[test]
    fn audio_packets_cost_three_bytes_and_are_dated_by_the_header() {
        let a = Packet::Audio(AudioPacket { index: 100, data: vec![1; 40] });
        assert_eq!(a.encode().len(), 3 + 40, "tag, frame number / 32, length");
        let fmt = AudioFormat { codec: AUDIO_CODEC_OPUS, sample_rate: 16000, channels: 1, frame_us: 60_000 };
        assert_eq!(fmt.frame_samples(), 960);
        let h =
            StreamHeader { fps: 25.0, width: 0, height: 0, epoch_us: 1000, codec: vec![], audio: Some(fmt) };
        // Audio frame 5 and FAP frame 3 (25 fps → 120 ms) start at the same time.
        assert_eq!(h.audio_time_us(2), Some(h.time_us(3)));
        for bad in [
            AudioFormat { codec: 2, ..fmt },
            AudioFormat { sample_rate: 44100, ..fmt },
            AudioFormat { channels: 0, ..fmt },
            AudioFormat { frame_us: 200_000, ..fmt },
            AudioFormat { sample_rate: 8000, frame_us: 2_600, ..fmt },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
            let b = Packet::Header(StreamHeader { audio: Some(bad), ..h.clone() }).encode();
            assert!(Packet::decode(&b).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn format_2_headers_still_decode() {
        // A format-2 header: tag, version 2, postcard {fps, width, height, epoch_us, codec}.
        let mut b = vec![0x10, 2];
        b.extend(25f32.to_le_bytes());
        b.extend([0x80, 0x05, 0xEA, 0x03, 0x07, 2, 9, 8]);
        let want =
            StreamHeader { fps: 25.0, width: 640, height: 490, epoch_us: 7, codec: vec![9, 8], audio: None };
        assert_eq!(Packet::decode(&b), Ok(Packet::Header(want.clone())));
        // Format 3 writes the same fields, then the audio option (0 = none).
        let mut v3 = b.clone();
        v3[1] = 3;
        v3.push(0);
        assert_eq!(Packet::Header(want).encode(), v3);
        b.push(0);
        assert!(Packet::decode(&b).is_err(), "a format-2 header has no audio byte");
    }

    #[test]
    fn a_message_carries_voice_then_face() {
        let voice = |i| Packet::Audio(AudioPacket { index: i, data: vec![i as u8; 30] });
        let parts = [voice(7), voice(8), frame(3, Start::After(0), 3)];
        let msg = join_message(&parts).unwrap();
        assert_eq!(msg.len(), parts.iter().map(|p| p.encode().len()).sum::<usize>());
        assert_eq!(Packet::decode_message(&msg).unwrap(), parts);
        assert_eq!(split_message(&msg).unwrap().len(), 3);
        // Voice alone, face alone, and what may not be joined.
        assert_eq!(Packet::decode_message(&join_message(&parts[..2]).unwrap()).unwrap(), parts[..2]);
        assert_eq!(Packet::decode_message(&parts[2].encode()).unwrap(), parts[2..]);
        assert_eq!(join_message(&[parts[2].clone(), voice(9)]), None);
        assert_eq!(join_message(&[]), None);
        assert_eq!(Packet::decode_message(&[]), Err(PacketError::Empty));
        // A cut anywhere inside an audio part is an error, not a shorter message.
        let two = join_message(&parts[..2]).unwrap();
        for cut in 1..two.len() {
            if cut != 33 {
                assert!(Packet::decode_message(&two[..cut]).is_err(), "cut {cut}");
            }
        }
        // Packet::decode takes one packet only.
        assert!(Packet::decode(&msg).is_err());
    }

    #[test]
    fn keyframe_reassembles_in_any_order() {
        let image: Vec<u8> = (0..1000u32).map(|i| (i * 7) as u8).collect();
        let mut pieces = keyframe_packets(&image, 300);
        assert_eq!(pieces.len(), 4);
        pieces.reverse();
        let mut asm = KeyframeAssembler::default();
        let got: Vec<Option<Vec<u8>>> = pieces
            .iter()
            .map(|p| match p {
                Packet::Keyframe(k) => asm.add(k),
                _ => None,
            })
            .collect();
        assert_eq!(got[..3], [None, None, None]);
        assert_eq!(got[3].as_deref(), Some(&image[..]));
        assert_eq!(keyframe(&pieces).as_deref(), Some(&image[..]));
    }

    #[test]
    fn keyframe_image_round_trips_and_rejects_an_empty_rectangle() {
        let k = KeyframeImage { rect: [100, 80, 300, 360], jpeg: vec![0xFF, 0xD8, 0xFF, 0xD9] };
        assert_eq!(KeyframeImage::decode(&k.encode()).unwrap(), k);
        let empty = KeyframeImage { rect: [1, 1, 0, 5], ..k };
        assert!(KeyframeImage::decode(&empty.encode()).is_err());
        assert!(KeyframeImage::decode(&[0x80]).is_err());
    }
}
