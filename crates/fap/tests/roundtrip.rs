//! Codec round trips through the public API.

use fap::codec::{Decoder, Encoder, Params, decode_packets};
use fap::faps::{CHANNELS, FapFrame, Group};
use fap::mapping::NeutralModel;
use fap::packet::{Packet, Start};
use fap::schema::FcpSet;
use proptest::prelude::*;

mod common;

fn neutral() -> FcpSet {
    common::sample()[0]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// Random FAP sequences (random walks of the expression channels within
    /// a few steps per frame) → FCPs → encoder → decoder: every coded FAP
    /// comes back within half a quantiser step (plain rounding, no smoothing).
    #[test]
    fn random_fap_sequences_decode_within_half_a_step(seed in any::<u64>(), q in 4u16..64, k in 1u8..6) {
        let n0 = neutral();
        let model = NeutralModel::for_stream(&n0); // the model the header carries
        let params = Params { qscale: q, frames_per_packet: k, keyint: 17, hold: 0.5, smoothing: 1.0, rate_budget: 0.0, ..Params::default() };
        let mut enc = Encoder::new(params, &n0, 25.0, 640, 490);
        let steps: Vec<(u8, u32)> = enc.codec_header().channels.iter().map(|c| (c.fap, c.step)).collect();
        let mut pk = vec![enc.header()];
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
        pk.extend(enc.finish());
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
proptest! {
    #![proptest_config(ProptestConfig { cases: 16, ..ProptestConfig::default() })]

    /// The file encoder on random clips (the neutral face, every point
    /// jittering and drifting by up to `amp` px a frame, any qscale,
    /// keyint and packet size): its stream decodes to exactly the planner's
    /// reconstruction, every frame comes back, and the mean error stays in
    /// the budget whenever the budget is reachable at all (it always is
    /// above the per-frame caps' floor; the check is against the budget or
    /// the live encoder's own error, whichever is larger).
    #[test]
    fn look_ahead_streams_decode_to_the_plan(seed in any::<u64>(), q in 8u16..64, keyint in 5u32..80, k in 1u8..6, amp in 0.1f32..4.0) {
        let n0 = neutral();
        let mut rng = seed | 1;
        let mut next = move || { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; (rng >> 40) as f32 / (1u64 << 24) as f32 - 0.5 };
        let mut cur = n0;
        let frames: Vec<FcpSet> = (0..70).map(|_| {
            for p in cur.iter_mut() { p[0] += amp * next(); p[1] += amp * next(); }
            cur
        }).collect();
        let params = Params { qscale: q, keyint, frames_per_packet: k, ..Params::default() };
        let (pk, _) = fap::clip::encode_clip(&params, &frames, None, 25.0, (640, 490), None, fap::clip::Planner::File);
        let (h, dec) = decode_packets(&pk).unwrap();
        prop_assert_eq!(dec.len(), frames.len());
        let header = fap::codec::CodecHeader::from_stream(&h).unwrap();
        let target = fap::lookahead::target_error(q);
        let (plan, _) = fap::lookahead::plan_for_error(&header, &frames, keyint, target, &fap::lookahead::LookaheadParams::default());
        let dec: Vec<FcpSet> = dec.iter().map(|d| d.fcps).collect();
        prop_assert_eq!(&fap::lookahead::reconstruct(&header, &plan), &dec);
        let (live, _) = fap::clip::encode_clip(&params, &frames, None, 25.0, (640, 490), None, fap::clip::Planner::Hold);
        let live: Vec<FcpSet> = decode_packets(&live).unwrap().1.iter().map(|d| d.fcps).collect();
        let err = fap::codec::coding_error(&frames, &dec)[0];
        let live_err = fap::codec::coding_error(&frames, &live)[0];
        prop_assert!(err <= target.max(live_err) + 1e-9, "error {} vs budget {} (live {})", err, target, live_err);
    }
}

/// Decodes `pk` from its start with `d`, holding through keep-alives and the end.
fn decode_from(d: &mut Decoder, pk: &[Packet]) -> Vec<fap::codec::DecodedFrame> {
    pk.iter().flat_map(|p| d.feed(p).unwrap()).collect()
}

#[test]
fn decoding_from_any_intra_packet_equals_the_full_decode() {
    let frames = common::sample();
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
            pk.extend(enc.push(f, None, i as u64 * 40_000));
        }
        pk.extend(enc.finish());
        let Packet::Header(h) = enc.header() else { unreachable!() };
        let all = decode_from(&mut Decoder::new(&h).unwrap(), &pk);
        assert_eq!(all.len(), frames.len());
        let mut starts = 0;
        for (j, p) in pk.iter().enumerate() {
            let Packet::Frame(f) = p else { continue };
            let mut d = Decoder::new(&h).unwrap();
            let Start::Intra(index) = f.start else {
                assert!(d.decode(f).is_err(), "P packet #{} decoded without a reference", f.seq);
                continue;
            };
            starts += 1;
            assert_eq!(&decode_from(&mut d, &pk[j..])[..], &all[index as usize..]);
        }
        assert!(starts >= 7, "{starts}");
    }
}
