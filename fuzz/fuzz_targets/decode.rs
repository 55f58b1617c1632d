//! Any bytes, as a `.salam` file, as one websocket message (envelope 3: one
//! packet, or audio packets then one more) and as a keyframe blob, through
//! the whole decoder: must return (Ok or Err), never panic, never allocate
//! without bound. The stable-toolchain twin is `crates/fap/tests/robustness.rs`.
#![no_main]

use fap::codec::decode_packets;
use fap::packet::Packet;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(p) = fap::container::read(data) {
        let _ = decode_packets(&p);
    }
    if let Ok(p) = Packet::decode(data) {
        if let Packet::Keyframe(k) = &p {
            let _ = fap::packet::KeyframeAssembler::default().add(k);
        }
        let _ = decode_packets(&[p]);
    }
    if let Ok(ps) = Packet::decode_message(data) {
        assert_eq!(fap::packet::split_message(data).map(|v| v.len()), Ok(ps.len()));
        let _ = decode_packets(&ps);
    }
    let _ = fap::packet::KeyframeImage::decode(data);
    for version in [2u8, 3] {
        let mut file = b"SALAM".to_vec();
        file.push(version);
        file.extend_from_slice(data);
        if let Ok(p) = fap::container::read(&file) {
            let _ = decode_packets(&p);
        }
    }
});
