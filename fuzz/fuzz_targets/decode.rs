//! Any bytes, as a `.salam` file, as one websocket message (envelope 2) and
//! as a keyframe blob, through the whole decoder: must return (Ok or Err), never panic, never allocate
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
    let _ = fap::packet::KeyframeImage::decode(data);
    let mut file = b"SALAM\x02".to_vec();
    file.extend_from_slice(data);
    if let Ok(p) = fap::container::read(&file) {
        let _ = decode_packets(&p);
    }
});
