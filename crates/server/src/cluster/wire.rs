//! The cluster bus on NATS: subjects and the binary payloads relay nodes
//! exchange (normative text: `proto/CONTROL.md`, "Cluster bus"). Packets travel
//! as the publisher's exact bytes; the relay never re-encodes them.
//!
//! All integers are big-endian. Nothing here trusts its input: a payload that
//! does not parse is a [`WireError`], never a panic.

use crate::control::ConnId;
use crate::room::Snapshot;
use bytes::{BufMut, Bytes, BytesMut};
use thiserror::Error;

/// A relay node's identity on the bus: random per process, so a restarted node
/// is a new node and nobody mistakes its fresh counters for the old ones.
pub type NodeId = u64;

/// Every subject starts with this token.
pub const PREFIX: &str = "salam";

/// Room payload kinds.
const KIND_PACKET: u8 = 1;
const KIND_GONE: u8 = 2;

/// Why a bus payload was refused.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum WireError {
    /// Fewer bytes than the layout needs.
    #[error("bus message truncated at byte {0}")]
    Truncated(usize),
    /// An unknown kind byte.
    #[error("bus message of unknown kind {0}")]
    Kind(u8),
    /// A room or name that is not UTF-8.
    #[error("bus message text is not UTF-8")]
    Utf8,
}

/// What a node says on a room's subject.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RoomMsg {
    /// One packet of a stream the sender hosts.
    Packet {
        /// Sending node.
        node: NodeId,
        /// The stream's id on its own node.
        stream: ConnId,
        /// 1, 2, 3… per publisher connection, never reset: a jump is a loss.
        seq: u64,
        /// The publisher's packet bytes, unchanged.
        packet: Bytes,
    },
    /// The publisher left its node: its stream ends and it leaves the room.
    Gone {
        /// Sending node.
        node: NodeId,
        /// The stream's id on its own node.
        stream: ConnId,
    },
}

/// `salam.room.<room>`: every packet and departure of the room's publishers.
/// Room names may hold `.` (a NATS token separator); `~` may not appear in a
/// room name, so mapping `.` to `~` is one-to-one.
pub fn room_subject(room: &str) -> String {
    format!("{PREFIX}.room.{}", room.replace('.', "~"))
}

/// `salam.node.<16 hex digits>.<what>`: requests to one node (`sync`, `key`).
pub fn node_subject(node: NodeId, what: &str) -> String {
    format!("{PREFIX}.node.{node:016x}.{what}")
}

/// `salam.hb`: every node's heartbeat; silence means the node is gone.
pub fn heartbeat_subject() -> String {
    format!("{PREFIX}.hb")
}

/// Reads fixed-size fields off the front of a payload.
struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn new(b: &'a [u8]) -> Self {
        Self { b, at: 0 }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], WireError> {
        let end =
            self.at.checked_add(n).filter(|&e| e <= self.b.len()).ok_or(WireError::Truncated(self.at))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, WireError> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> Result<u16, WireError> {
        Ok(u16::from_be_bytes(self.take(2)?.try_into().map_err(|_| WireError::Truncated(self.at))?))
    }

    fn u32(&mut self) -> Result<u32, WireError> {
        Ok(u32::from_be_bytes(self.take(4)?.try_into().map_err(|_| WireError::Truncated(self.at))?))
    }

    fn u64(&mut self) -> Result<u64, WireError> {
        Ok(u64::from_be_bytes(self.take(8)?.try_into().map_err(|_| WireError::Truncated(self.at))?))
    }

    fn str(&mut self, n: usize) -> Result<&'a str, WireError> {
        std::str::from_utf8(self.take(n)?).map_err(|_| WireError::Utf8)
    }
}

/// `kind 1 | node u64 | stream u32 | seq u64 | packet`.
pub fn encode_packet(node: NodeId, stream: ConnId, seq: u64, packet: &[u8]) -> Bytes {
    let mut b = BytesMut::with_capacity(21 + packet.len());
    b.put_u8(KIND_PACKET);
    b.put_u64(node);
    b.put_u32(stream);
    b.put_u64(seq);
    b.put_slice(packet);
    b.freeze()
}

/// `kind 2 | node u64 | stream u32`.
pub fn encode_gone(node: NodeId, stream: ConnId) -> Bytes {
    let mut b = BytesMut::with_capacity(13);
    b.put_u8(KIND_GONE);
    b.put_u64(node);
    b.put_u32(stream);
    b.freeze()
}

/// Parses a room-subject payload; the packet is a slice of `payload`, not a copy.
pub fn decode_room(payload: &Bytes) -> Result<RoomMsg, WireError> {
    let mut r = Reader::new(payload);
    match r.u8()? {
        KIND_PACKET => {
            let (node, stream, seq) = (r.u64()?, r.u32()?, r.u64()?);
            Ok(RoomMsg::Packet { node, stream, seq, packet: payload.slice(r.at..) })
        }
        KIND_GONE => Ok(RoomMsg::Gone { node: r.u64()?, stream: r.u32()? }),
        k => Err(WireError::Kind(k)),
    }
}

/// Heartbeat: `node u64`.
pub fn encode_heartbeat(node: NodeId) -> Bytes {
    Bytes::copy_from_slice(&node.to_be_bytes())
}

/// Parses a heartbeat.
pub fn decode_heartbeat(payload: &[u8]) -> Result<NodeId, WireError> {
    Reader::new(payload).u64()
}

/// The body of `sync` and `key` requests: `stream u32 | room (UTF-8, rest)`.
pub fn encode_target(stream: ConnId, room: &str) -> Bytes {
    let mut b = BytesMut::with_capacity(4 + room.len());
    b.put_u32(stream);
    b.put_slice(room.as_bytes());
    b.freeze()
}

/// Parses a `sync` or `key` request body.
pub fn decode_target(payload: &[u8]) -> Result<(ConnId, &str), WireError> {
    let mut r = Reader::new(payload);
    let stream = r.u32()?;
    let room = r.str(payload.len() - r.at)?;
    Ok((stream, room))
}

/// Reply to `sync`: `0` (no such stream), or `1 | seq u64 | gop_valid u8 |
/// name_len u8 | name | count u16 | count × (len u32 | packet)`, the header
/// first, then the packets since the last I-frame. `seq` is that of the last
/// packet the snapshot includes.
pub fn encode_snapshot(snap: Option<(u64, &Snapshot)>) -> Bytes {
    let Some((seq, s)) = snap else { return Bytes::from_static(&[0]) };
    let mut name = s.name.as_str();
    while name.len() > usize::from(u8::MAX) {
        name = &name[..name.char_indices().last().map_or(0, |(i, _)| i)];
    }
    let packets: Vec<&Bytes> = std::iter::once(&s.header).chain(&s.gop).take(usize::from(u16::MAX)).collect();
    let mut b = BytesMut::with_capacity(16 + name.len() + packets.iter().map(|p| 4 + p.len()).sum::<usize>());
    b.put_u8(1);
    b.put_u64(seq);
    b.put_u8(u8::from(s.gop_valid));
    b.put_u8(name.len() as u8);
    b.put_slice(name.as_bytes());
    b.put_u16(packets.len() as u16);
    for p in packets {
        b.put_u32(p.len() as u32);
        b.put_slice(p);
    }
    b.freeze()
}

/// Parses a `sync` reply: `None` when the owner has no such stream.
pub fn decode_snapshot(payload: &Bytes) -> Result<Option<(u64, Snapshot)>, WireError> {
    let mut r = Reader::new(payload);
    if r.u8()? == 0 {
        return Ok(None);
    }
    let seq = r.u64()?;
    let gop_valid = r.u8()? != 0;
    let n = usize::from(r.u8()?);
    let name = r.str(n)?.to_string();
    let count = r.u16()?;
    let mut packets = Vec::with_capacity(usize::from(count));
    for _ in 0..count {
        let len = r.u32()? as usize;
        let start = r.at;
        r.take(len)?;
        packets.push(payload.slice(start..start + len));
    }
    let mut it = packets.into_iter();
    let header = it.next().ok_or(WireError::Truncated(r.at))?;
    Ok(Some((seq, Snapshot { name, header, gop: it.collect(), gop_valid })))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The golden bytes `proto/CONTROL.md` shows for a packet message.
    #[test]
    fn packet_layout_is_the_documented_one() {
        let b = encode_packet(0x0102030405060708, 7, 9, &[0xaa, 0xbb]);
        assert_eq!(b.as_ref(), &[1, 1, 2, 3, 4, 5, 6, 7, 8, 0, 0, 0, 7, 0, 0, 0, 0, 0, 0, 0, 9, 0xaa, 0xbb],);
        assert_eq!(
            decode_room(&b),
            Ok(RoomMsg::Packet {
                node: 0x0102030405060708,
                stream: 7,
                seq: 9,
                packet: Bytes::from_static(&[0xaa, 0xbb])
            })
        );
        assert_eq!(decode_room(&encode_gone(5, 6)), Ok(RoomMsg::Gone { node: 5, stream: 6 }));
    }

    #[test]
    fn snapshot_round_trip() {
        let s = Snapshot {
            name: "alice".into(),
            header: Bytes::from_static(b"hdr"),
            gop: vec![Bytes::from_static(b"i"), Bytes::from_static(b"pp")],
            gop_valid: true,
        };
        let b = encode_snapshot(Some((42, &s)));
        let (seq, d) = decode_snapshot(&b).unwrap().unwrap();
        assert_eq!(seq, 42);
        assert_eq!((d.name.as_str(), d.header.as_ref(), d.gop_valid), ("alice", &b"hdr"[..], true));
        assert_eq!(d.gop, s.gop);
        assert!(matches!(decode_snapshot(&encode_snapshot(None)), Ok(None)));
    }

    #[test]
    fn garbage_is_an_error_not_a_panic() {
        for n in 0..40 {
            let junk = Bytes::from((0..n).map(|i| (i * 37 + 1) as u8).collect::<Vec<u8>>());
            let _ = decode_room(&junk);
            let _ = decode_snapshot(&junk);
            let _ = decode_target(&junk);
            let _ = decode_heartbeat(&junk);
        }
        assert_eq!(decode_room(&Bytes::from_static(&[9])), Err(WireError::Kind(9)));
        assert_eq!(decode_room(&Bytes::from_static(&[1, 0, 0])), Err(WireError::Truncated(1)));
        let cut = encode_snapshot(Some((
            1,
            &Snapshot { name: "x".into(), header: Bytes::from_static(b"hh"), gop: vec![], gop_valid: false },
        )));
        assert!(decode_snapshot(&cut.slice(..cut.len() - 1)).is_err());
    }

    #[test]
    fn subjects_keep_rooms_one_token() {
        assert_eq!(room_subject("call-1.a_b"), "salam.room.call-1~a_b");
        assert_eq!(node_subject(0xab, "sync"), "salam.node.00000000000000ab.sync");
        assert_eq!(decode_target(&encode_target(3, "r.1")), Ok((3, "r.1")));
    }
}
