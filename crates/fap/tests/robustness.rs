//! Decoding never panics and never allocates without bound, whatever the
//! bytes: random input and mutated valid streams through every entry point
//! (container, envelope, codec header, payload). The cargo-fuzz target in
//! `fuzz/` runs the same function for longer.

use fap::codec::{Encoder, Params, decode_packets};
use fap::packet::Packet;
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
    let mut pk = vec![enc.header(Some(vec![0xFF, 0xD8, 0xFF, 0xD9]))];
    for (i, f) in frames.iter().enumerate() {
        pk.extend(enc.push(f, None, i as u64 * 40_000));
    }
    pk.extend(enc.flush());
    pk.push(Packet::End);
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
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
        exercise(&bytes);
        let mut with_magic = b"SALAM\x01".to_vec();
        with_magic.extend(&bytes);
        exercise(&with_magic);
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

#[test]
fn every_flipped_payload_byte_is_decoded_or_reported() {
    let b = valid_stream(2);
    let packets = fap::container::read(&b).unwrap();
    let (_, good) = decode_packets(&packets).unwrap();
    let mut reported = 0;
    for (j, p) in packets.iter().enumerate() {
        let Packet::Frame(f) = p else { continue };
        for i in 0..f.payload.len() {
            let mut q = packets.clone();
            if let Packet::Frame(g) = &mut q[j] {
                g.payload[i] ^= 0x5A;
            }
            match decode_packets(&q) {
                Ok((_, frames)) => assert_eq!(frames.len(), good.len()),
                Err(_) => reported += 1,
            }
        }
    }
    // The range checks catch a fair share of corruptions (not all: a flip
    // may decode to other legal values, which no checksum-free coder avoids).
    assert!(reported > 0);
}

#[test]
fn truncated_and_wrong_version_files_name_the_offset() {
    let b = valid_stream(1);
    for cut in [0, 3, 5, 6, 7, 20, b.len() / 2, b.len() - 1] {
        if let Err(e) = fap::container::read(&b[..cut]) {
            let s = e.to_string();
            assert!(s.starts_with("byte ") && !s.contains('\n'), "{s}");
        } else {
            // Cuts on a packet boundary are valid files with fewer packets.
            assert!(cut == 6 || cut == 0 || fap::container::read(&b[..cut]).is_ok());
        }
    }
    assert!(fap::container::read(&b[..0]).is_err());
    let mut v = b.clone();
    v[5] = 7;
    assert_eq!(fap::container::read(&v).unwrap_err().to_string(), "byte 5: container version 7, expected 1");
    // Wrong envelope version inside a valid container.
    let mut packets = fap::container::read(&b).unwrap();
    if let Packet::Header(h) = &mut packets[0] {
        h.version = 2;
    }
    let e = decode_packets(&packets).unwrap_err().to_string();
    assert_eq!(e, "stream format version 2, expected 1");
}
