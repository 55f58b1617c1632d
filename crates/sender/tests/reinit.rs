//! Re-initialisation on the bundled sample with the face taken away: frames
//! 25..=50 are replaced by a flat grey frame (the person left). The face must
//! be declared lost, the points held still meanwhile with confidence 0, the
//! face found again once it is back, and the points after the ease close to
//! the ground truth again.

use fap::schema::{FcpSet, iod};
use sender::input::{Frame, FrameSource};
use sender::reinit::{EASE_FRAMES, Event, LOST_FRAMES, RETRY_EVERY, Reinit};
use std::path::Path;

fn err(p: &FcpSet, r: &FcpSet) -> f32 {
    100.0 * p.iter().zip(r).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).sum::<f32>() / (29.0 * iod(r))
}

#[test]
fn face_leaving_and_coming_back_is_held_then_found_again() {
    let seq = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
    let gt = train::eval::load_reference(seq).unwrap().unwrap();
    let mut frames: Vec<Frame> = FrameSource::open(seq).unwrap().map(|f| f.unwrap()).collect();
    let (gone, back) = (24, 50);
    for f in &mut frames[gone..back] {
        f.data.fill(120.0);
    }
    let init =
        sender::init::load_init(&seq.join("fcp_init.json"), frames[0].width, frames[0].height).unwrap();
    let mut r = Reinit::new(sender::Method::Default, sender::Params::default(), &frames[0], &init, None);
    let mut events = vec![Event::Tracking];
    let mut out = vec![init];
    let mut conf = vec![1.0];
    for f in &frames[1..] {
        let (p, c, e) = r.track(f);
        events.push(e);
        out.push(p);
        conf.push(c[0]);
    }
    let lost = events.iter().position(|&e| e == Event::Lost).expect("the face is declared lost");
    assert!((gone..gone + LOST_FRAMES + 3).contains(&lost), "lost at frame index {lost}");
    let found = events.iter().position(|&e| e == Event::Reinitialised).expect("the face is found again");
    assert!((back..back + RETRY_EVERY + 1).contains(&found), "found at {found}");
    assert_eq!(r.reinits, 1);
    // Held still and flagged (confidence 0) from the loss to the re-initialisation.
    for k in lost..found {
        assert_eq!(out[k], out[lost], "frame {k} moved while lost");
        assert_eq!(conf[k], 0.0);
    }
    // The held points are the last good ones, near where the face was.
    assert!(err(&out[lost], gt[gone - 1].as_ref().unwrap()) < 5.0);
    // Eased, not jumped: each step back is at most a share of the whole change.
    let total = err(&out[found + EASE_FRAMES], &out[lost]);
    for k in found..found + EASE_FRAMES {
        assert!(err(&out[k + 1], &out[k]) <= total / EASE_FRAMES as f32 + 1.5, "jump at {k}");
    }
    // In the stream: the held frames decode face-lost and still, the rest not lost.
    let mut enc = fap::codec::Encoder::new(fap::codec::Params::default(), &init, 25.0, 640, 490);
    let mut packets = vec![enc.header()];
    for (k, p) in out.iter().enumerate() {
        let c = [if (lost..found).contains(&k) { 0.0 } else { 1.0 }; 29];
        packets.extend(enc.push(p, Some(&c), k as u64 * 40_000));
    }
    packets.extend(enc.finish());
    let (_, dec) = fap::codec::decode_packets(&packets).unwrap();
    assert_eq!(dec.len(), out.len());
    for (k, d) in dec.iter().enumerate() {
        assert_eq!(d.face_lost, (lost..found).contains(&k), "frame index {k}");
        if (lost..found).contains(&k) {
            // The coder keeps converging on the held points for a few frames
            // (closed-loop prediction), never away from them.
            let e = err(&d.fcps, &out[lost]);
            assert!(e <= err(&dec[lost].fcps, &out[lost]) + 0.05, "decoded frame {k} moved away while lost");
        }
    }
    // Tracking again, as accurate as an automatic start allows.
    for k in found + EASE_FRAMES..frames.len() {
        let e = err(&out[k], gt[k].as_ref().unwrap());
        assert!(e < 6.0, "frame {}: {e:.1} % IOD after re-initialisation", k + 1);
    }
}
