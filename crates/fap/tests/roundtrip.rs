//! Codec round trips through the public API.

use fap::codec::{Decoder, Encoder, Params, decode_packets};
use fap::faps::{CHANNELS, FapFrame, Group};
use fap::mapping::NeutralModel;
use fap::packet::Packet;
use fap::schema::FcpSet;
use proptest::prelude::*;

fn neutral() -> FcpSet {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/sample/speech_salam/fcp_gt.json"
    ))
    .unwrap();
    fap::Tracks::from_json(&text).unwrap().frames[0]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// Random FAP sequences (random walks of the expression channels within
    /// a few steps per frame) → FCPs → encoder → decoder: every coded FAP
    /// comes back within half a quantiser step (plain rounding, no smoothing).
    #[test]
    fn random_fap_sequences_decode_within_half_a_step(seed in any::<u64>(), q in 4u16..64, k in 1u8..6) {
        let n0 = neutral();
        let model = NeutralModel::new(&n0);
        let params = Params { qscale: q, frames_per_packet: k, keyint: 17, hold: 0.5, smoothing: 1.0, rate_budget: 0.0, ..Params::default() };
        let mut enc = Encoder::new(params, &n0, 25.0, 640, 490);
        let steps: Vec<(u8, u32)> = enc.codec_header().channels.iter().map(|c| (c.fap, c.step)).collect();
        let mut pk = vec![enc.header(None)];
        let mut rng = seed | 1;
        let mut next = move || { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; rng };
        let mut cur = FapFrame::default();
        let mut truth = vec![];
        for i in 0..60u64 {
            for c in CHANNELS.iter().filter(|c| c.group != Group::Head) {
                let step = steps.iter().find(|s| s.0 == c.fap).unwrap().1 as i64;
                let d = (next() % 7) as i64 - 3; // up to 3 steps a frame
                let lim = step * 30;
                let v = (i64::from(cur.get(c.fap)) + d * step / 2).clamp(-lim, lim);
                cur.set(c.fap, v as i32);
            }
            truth.push(cur);
            let fcps = model.faps_to_fcps(&cur);
            pk.extend(enc.push(&fcps, None, i * 40_000));
        }
        pk.extend(enc.flush());
        let (_, dec) = decode_packets(&pk).unwrap();
        prop_assert_eq!(dec.len(), truth.len());
        for (d, t) in dec.iter().zip(&truth) {
            for &(fap, step) in &steps {
                if fap::faps::channel(fap).unwrap().group == Group::Head {
                    prop_assert_eq!(d.faps.get(fap), 0);
                    continue;
                }
                let e = (i64::from(d.faps.get(fap)) - i64::from(t.get(fap))).abs() as f64;
                // + 1 unit: the FCP round trip goes through f32 pixels.
                prop_assert!(e <= step as f64 / 2.0 + 1.0, "FAP {} frame {}: {} vs {} (step {})", fap, d.index, d.faps.get(fap), t.get(fap), step);
            }
        }
    }
}

#[test]
fn decoding_from_any_intra_packet_equals_the_full_decode() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/sample/speech_salam/fcp_gt.json"
    ))
    .unwrap();
    let frames = fap::Tracks::from_json(&text).unwrap().frames;
    for k in [1u8, 4] {
        let mut enc = Encoder::new(
            Params { keyint: 13, frames_per_packet: k, ..Params::default() },
            &frames[0],
            25.0,
            0,
            0,
        );
        let mut pk = vec![];
        for (i, f) in frames.iter().enumerate() {
            if i == 40 {
                enc.request_intra();
            }
            pk.extend(enc.push(f, None, i as u64));
        }
        pk.extend(enc.flush());
        let Packet::Header(h) = enc.header(None) else { unreachable!() };
        let mut full = Decoder::new(&h).unwrap();
        let all: Vec<_> = pk
            .iter()
            .flat_map(|p| match p {
                Packet::Frame(f) => full.decode(f).unwrap(),
                _ => vec![],
            })
            .collect();
        assert_eq!(all.len(), frames.len());
        let mut starts = 0;
        for (j, p) in pk.iter().enumerate() {
            let Packet::Frame(f) = p else { continue };
            let mut d = Decoder::new(&h).unwrap();
            if !f.intra {
                assert!(d.decode(f).is_err(), "P packet {} decoded without a reference", f.seq);
                continue;
            }
            starts += 1;
            let got: Vec<_> = pk[j..]
                .iter()
                .flat_map(|p| match p {
                    Packet::Frame(f) => d.decode(f).unwrap(),
                    _ => vec![],
                })
                .collect();
            assert_eq!(&got[..], &all[f.seq as usize..]);
        }
        assert!(starts >= 7, "{starts}");
    }
}
