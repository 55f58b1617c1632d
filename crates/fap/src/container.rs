//! The `.salam` file: `"SALAM"`, one version byte, then packets, each as a
//! LEB128 length (postcard's varint, at most 5 bytes) followed by that many
//! bytes of one [`Packet`] (envelope format 3; version-2 files, envelope
//! format 2, still read). Errors name the byte offset and
//! what was expected there.

use crate::packet::Packet;
use thiserror::Error;

/// First five bytes of every `.salam` file.
pub const MAGIC: &[u8; 5] = b"SALAM";
/// The container version this crate writes (3: envelope format 3, with audio).
pub const VERSION: u8 = 3;
/// The previous container version, still read (envelope format 2, no audio).
pub const OLD_VERSION: u8 = 2;
/// Largest packet accepted (a keyframe JPEG fits; garbage lengths do not).
pub const MAX_PACKET: usize = 16 << 20;

/// Why bytes are not a `.salam` file.
#[derive(Debug, Error, PartialEq, Eq)]
#[error("byte {offset}: {what}")]
pub struct ContainerError {
    /// Offset of the offending byte from the start of the file.
    pub offset: usize,
    /// What was wrong / expected.
    pub what: String,
}

fn err(offset: usize, what: impl Into<String>) -> ContainerError {
    ContainerError { offset, what: what.into() }
}

/// Writes a whole file.
pub fn write(packets: &[Packet]) -> Vec<u8> {
    let mut out = Vec::with_capacity(16 + packets.len() * 16);
    out.extend_from_slice(MAGIC);
    out.push(VERSION);
    for p in packets {
        append(&mut out, p);
    }
    out
}

/// Appends one length-prefixed packet (for streaming writers).
pub fn append(out: &mut Vec<u8>, p: &Packet) {
    let bytes = p.encode();
    // Packets are far below 4 GiB (the encoder's keyframe limit is 1 MiB).
    crate::packet::put_varint(out, u32::try_from(bytes.len()).unwrap_or(u32::MAX));
    out.extend_from_slice(&bytes);
}

/// Reads a whole file.
pub fn read(bytes: &[u8]) -> Result<Vec<Packet>, ContainerError> {
    Reader::new(bytes)?.collect()
}

/// Incremental reader: checks the preamble, then yields packets one by one
/// (stops after the first error).
pub struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
    failed: bool,
}

impl<'a> Reader<'a> {
    /// Checks magic and version.
    pub fn new(bytes: &'a [u8]) -> Result<Self, ContainerError> {
        for (i, &m) in MAGIC.iter().enumerate() {
            match bytes.get(i) {
                None => return Err(err(i, "file ends inside the magic: expected \"SALAM\"")),
                Some(&b) if b != m => return Err(err(i, "not a .salam file: expected magic \"SALAM\"")),
                _ => {}
            }
        }
        match bytes.get(MAGIC.len()) {
            None => Err(err(MAGIC.len(), "file ends before the version byte")),
            Some(&1) => Err(err(
                MAGIC.len(),
                format!(
                    "container version 1 (envelope format 1, an older salam), expected {VERSION}: re-encode"
                ),
            )),
            Some(&v) if v != VERSION && v != OLD_VERSION => {
                Err(err(MAGIC.len(), format!("container version {v}, expected {OLD_VERSION} or {VERSION}")))
            }
            _ => Ok(Reader { bytes, pos: MAGIC.len() + 1, failed: false }),
        }
    }

    /// Offset of the next packet's length prefix.
    pub fn offset(&self) -> usize {
        self.pos
    }

    fn next_packet(&mut self) -> Result<Packet, ContainerError> {
        let start = self.pos;
        let mut len: u64 = 0;
        let mut i = 0;
        loop {
            let at = start + i;
            let Some(&b) = self.bytes.get(at) else {
                return Err(err(at, "file ends inside a packet length"));
            };
            if i == 4 && b > 0x0F {
                return Err(err(at, "packet length varint longer than 32 bits"));
            }
            len |= u64::from(b & 0x7F) << (7 * i);
            i += 1;
            if b & 0x80 == 0 {
                break;
            }
        }
        let body = start + i;
        let len = usize::try_from(len).unwrap_or(usize::MAX);
        if len > MAX_PACKET {
            return Err(err(start, format!("packet length {len} exceeds the {MAX_PACKET}-byte limit")));
        }
        let left = self.bytes.len() - body;
        if len > left {
            return Err(err(body, format!("truncated packet: length {len} but only {left} bytes left")));
        }
        let p = Packet::decode(&self.bytes[body..body + len])
            .map_err(|e| err(body, format!("packet of {len} bytes: {e}")))?;
        self.pos = body + len;
        Ok(p)
    }
}

impl Iterator for Reader<'_> {
    type Item = Result<Packet, ContainerError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.pos >= self.bytes.len() {
            return None;
        }
        let r = self.next_packet();
        self.failed = r.is_err();
        Some(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::packet::{FramePacket, Start, StreamHeader};

    fn packets() -> Vec<Packet> {
        vec![
            Packet::Header(StreamHeader {
                fps: 25.0,
                width: 640,
                height: 490,
                epoch_us: 5,
                codec: vec![1, 2, 3],
                audio: None,
            }),
            Packet::Keyframe(crate::packet::KeyframeChunk { total: 300, offset: 0, data: vec![7; 300] }),
            Packet::Frame(FramePacket {
                seq: 0,
                start: Start::Intra(0),
                face_lost: false,
                count: 1,
                payload: vec![9; 20],
            }),
            Packet::End { seq: 1, frames: 1 },
        ]
    }

    #[test]
    fn round_trips() {
        let p = packets();
        assert_eq!(read(&write(&p)).unwrap(), p);
        assert_eq!(read(&write(&[])).unwrap(), vec![]);
    }

    #[test]
    fn every_truncation_is_an_error_with_offset() {
        let bytes = write(&packets());
        let mut boundaries = vec![6];
        let mut r = Reader::new(&bytes).unwrap();
        while r.next().is_some() {
            boundaries.push(r.offset());
        }
        for cut in 0..bytes.len() {
            let res = read(&bytes[..cut]);
            if boundaries.contains(&cut) {
                assert!(res.is_ok(), "cut {cut}");
            } else {
                let e = res.unwrap_err();
                assert!(e.offset <= cut, "cut {cut}: {e}");
                assert!(!e.to_string().contains('\n'));
            }
        }
    }

    #[test]
    fn wrong_magic_and_version() {
        let mut b = write(&packets());
        b[5] = 4;
        assert_eq!(read(&b).unwrap_err().to_string(), "byte 5: container version 4, expected 2 or 3");
        b[5] = 1;
        assert!(read(&b).unwrap_err().to_string().contains("re-encode"));
        b[0] = b'X';
        assert_eq!(read(&b).unwrap_err().offset, 0);
        let mut huge = write(&[]);
        huge.extend([0xFF, 0xFF, 0xFF, 0xFF, 0x0F]);
        assert!(read(&huge).unwrap_err().what.contains("limit"));
        let mut long = write(&[]);
        long.extend([0xFF; 6]);
        assert!(read(&long).unwrap_err().what.contains("32 bits"));
    }
}
