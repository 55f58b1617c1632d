//! Decoding never panics and never allocates without bound, whatever the
//! bytes: random input and mutated valid streams through every entry point
//! (container, envelope, codec header, payload). The cargo-fuzz target in
//! `fuzz/` runs the same function for longer.

use fap::codec::{CodecHeader, DecodedFrame, Decoder, Encoder, Params, decode_packets};
use fap::packet::{Packet, Start};
use proptest::prelude::*;

mod common;
use common::sample;

fn valid_stream(k: u8) -> Vec<u8> {
    let frames = sample();
    let mut enc = Encoder::new(
        Params { frames_per_packet: k, keyint: 25, ..Params::default() },
        &frames[0],
        25.0,
        640,
        490,
    );
    let mut pk = vec![enc.header()];
    pk.extend(fap::packet::keyframe_packets(&[0xFF, 0xD8, 0xFF, 0xD9], 1024));
    for (i, f) in frames.iter().enumerate() {
        pk.extend(enc.push(f, None, i as u64 * 40_000));
    }
    pk.extend(enc.finish());
    fap::container::write(&pk)
}

/// Everything a receiver does with untrusted bytes; must return, not panic.
fn exercise(bytes: &[u8]) {
    if let Ok(p) = fap::container::read(bytes) {
        let _ = decode_packets(&p);
    }
    // The same bytes as a single websocket message (envelope only).
    if let Ok(p) = Packet::decode(bytes) {
        let _ = decode_packets(&[p]);
    }
    // As a message of several packets (audio first, §4.7).
    if let Ok(ps) = Packet::decode_message(bytes) {
        assert_eq!(fap::packet::split_message(bytes).map(|v| v.len()), Ok(ps.len()));
        let _ = decode_packets(&ps);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        exercise(&bytes);
        let mut with_magic = b"SALAM\x02".to_vec();
        with_magic.extend(&bytes);
        exercise(&with_magic);
    }

    #[test]
    fn audio_messages_split_where_they_were_joined_and_mutations_never_panic(
        voice in proptest::collection::vec((any::<u32>(), proptest::collection::vec(any::<u8>(), 1..300)), 0..5),
        tail in proptest::collection::vec(any::<u8>(), 0..40),
        edit in (any::<usize>(), any::<u8>()),
    ) {
        let mut parts: Vec<Packet> = voice
            .into_iter()
            .map(|(index, data)| Packet::Audio(fap::packet::AudioPacket { index, data }))
            .collect();
        let mut msg = fap::packet::join_message(&parts).unwrap_or_default();
        let n = parts.len();
        // Any packet may close the message: here a keep-alive, whatever the tail.
        let last = Packet::KeepAlive { seq: 3, next: 77 };
        parts.push(last.clone());
        msg.extend(last.encode());
        let got = Packet::decode_message(&msg).unwrap();
        prop_assert_eq!(&got, &parts);
        prop_assert_eq!(got.len(), n + 1);
        msg.extend(&tail);
        exercise(&msg);
        let i = edit.0 % msg.len();
        msg[i] = edit.1;
        exercise(&msg);
    }

    #[test]
    fn mutated_streams_never_panic(k in 1u8..4, edits in proptest::collection::vec((any::<usize>(), any::<u8>()), 1..8), cut in any::<usize>()) {
        let mut b = valid_stream(k);
        for (pos, val) in edits {
            let i = pos % b.len();
            b[i] = val;
        }
        exercise(&b);
        b.truncate(cut % (b.len() + 1));
        exercise(&b);
    }
}

/// Every decoded value is one an encoder could have written: FAPs within
/// their channel's range (in steps), FCPs finite, frame numbers 0, 1, 2, ….
fn legal(header: &CodecHeader, frames: &[DecodedFrame]) -> bool {
    frames.iter().enumerate().all(|(i, d)| {
        d.index as usize == i
            && d.fcps.iter().flatten().all(|v| v.is_finite())
            && header.channels.iter().all(|c| {
                let ch = fap::faps::channel(c.fap).unwrap();
                d.faps.get(c.fap).unsigned_abs() <= u32::from(ch.irange) * c.step
            })
    })
}

#[test]
fn every_flipped_payload_byte_decodes_to_legal_frames_or_is_reported() {
    let b = valid_stream(2);
    let packets = fap::container::read(&b).unwrap();
    let (h, good) = decode_packets(&packets).unwrap();
    let header = CodecHeader::from_stream(&h).unwrap();
    let (mut reported, mut total) = (0, 0);
    for (j, p) in packets.iter().enumerate() {
        let Packet::Frame(f) = p else { continue };
        for i in 0..f.payload.len() {
            let mut q = packets.clone();
            if let Packet::Frame(g) = &mut q[j] {
                g.payload[i] ^= 0x5A;
            }
            total += 1;
            match decode_packets(&q) {
                Ok((_, frames)) => {
                    assert_eq!(frames.len(), good.len(), "packet {j} byte {i}");
                    assert!(legal(&header, &frames), "packet {j} byte {i}: decoded to illegal values");
                }
                Err(e) => {
                    assert!(e.to_string().contains("corrupt payload"), "packet {j} byte {i}: {e}");
                    reported += 1;
                }
            }
        }
    }
    // Without a checksum a flip may decode to other legal values; the range
    // and length checks still catch most (measured: 96 of 118).
    eprintln!("{reported} of {total} flips reported");
    assert!(total > 100 && reported * 2 >= total, "{reported} of {total}");
}

#[test]
fn every_lost_packet_is_reported_and_the_decoder_resyncs_at_the_next_intra() {
    let packets = fap::container::read(&valid_stream(1)).unwrap();
    let (h, good) = decode_packets(&packets).unwrap();
    let mut checked = 0;
    for (j, p) in packets.iter().enumerate() {
        if !matches!(p, Packet::Frame(_) | Packet::KeepAlive { .. }) {
            continue;
        }
        let mut q = packets.clone();
        q.remove(j);
        assert!(decode_packets(&q).is_err(), "packet {j} ({p:?}) went missing unnoticed");
        // A receiver skips what it cannot decode; from the next I packet on
        // it shows exactly the full decode.
        let mut d = Decoder::new(&h).unwrap();
        let mut shown: Vec<DecodedFrame> = vec![];
        let mut errors = 0;
        for p in &q {
            let r = match p {
                Packet::Frame(f) => d.decode(f),
                Packet::KeepAlive { seq, next } | Packet::End { seq, frames: next } => {
                    d.hold_until(*seq, *next)
                }
                _ => Ok(vec![]),
            };
            match r {
                Ok(frames) => shown.extend(frames),
                Err(_) => errors += 1,
            }
        }
        assert!(errors > 0 || d.resyncs() > 0, "packet {j} lost: the receiver did not notice");
        let resync = q[j..].iter().find_map(|p| match p {
            Packet::Frame(f) => match f.start {
                Start::Intra(i) => Some(i as usize),
                Start::After(_) => None,
            },
            _ => None,
        });
        if let Some(r) = resync {
            let after: Vec<&DecodedFrame> = shown.iter().filter(|f| f.index as usize >= r).collect();
            assert_eq!(after.len(), good.len() - r, "packet {j} lost");
            for f in after {
                assert_eq!(f, &good[f.index as usize]);
            }
        }
        // Nothing shown is wrong: every frame a receiver showed is the full decode's.
        for f in &shown {
            assert_eq!(f, &good[f.index as usize], "packet {j} lost: frame {} shown wrong", f.index);
        }
        checked += 1;
    }
    assert!(checked > 20);
}

#[test]
fn every_cut_of_a_file_is_an_error_naming_its_offset_unless_on_a_packet_boundary() {
    let b = valid_stream(1);
    let mut boundaries = vec![6];
    let mut r = fap::container::Reader::new(&b).unwrap();
    while r.next().is_some() {
        boundaries.push(r.offset());
    }
    for cut in 0..b.len() {
        match fap::container::read(&b[..cut]) {
            Ok(p) => assert!(boundaries.contains(&cut), "cut {cut}: read {} packets", p.len()),
            Err(e) => {
                assert!(!boundaries.contains(&cut), "cut {cut} on a boundary: {e}");
                let s = e.to_string();
                assert!(s.starts_with("byte ") && !s.contains('\n') && e.offset <= cut, "cut {cut}: {s}");
            }
        }
    }
}

#[test]
fn wrong_versions_are_named() {
    let b = valid_stream(1);
    let mut v = b.clone();
    v[5] = 7;
    assert_eq!(
        fap::container::read(&v).unwrap_err().to_string(),
        "byte 5: container version 7, expected 2 or 3"
    );
    v[5] = 1;
    assert!(fap::container::read(&v).unwrap_err().to_string().contains("envelope format 1"));
    // A format-4 header inside a valid container: the header packet is at byte 6 + its length prefix.
    let mut v = b.clone();
    let at = 6 + 2;
    assert_eq!(v[at], 0x10);
    v[at + 1] = 4;
    let e = fap::container::read(&v).unwrap_err().to_string();
    assert!(e.contains("envelope format 4, this reader needs format 2 or 3"), "{e}");
}
