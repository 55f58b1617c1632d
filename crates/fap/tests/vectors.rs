//! Golden streams in `proto/vectors/`: every `NAME.salam` there must decode
//! to exactly the FAP values in `NAME.json` (FCPs within 1e-3 px, the JSON's
//! rounding). The JS decoder is checked against the same files.
//!
//! Regenerate (after a deliberate bitstream change, with a version bump):
//! `SALAM_REGEN_VECTORS=1 cargo test -p fap --test vectors`.

use fap::codec::{DecodedFrame, Encoder, Params, decode_packets};
use fap::faps::FAP_SLOTS;
use fap::packet::Packet;
use serde_json::{Value, json};
use std::path::PathBuf;

const NAMES: [&str; 3] = ["sample_default", "sample_q16_k5_intra", "short_lost_keyframe"];

fn dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../proto/vectors"))
}

mod common;
use common::sample;

fn make(name: &str) -> Vec<Packet> {
    let frames = sample();
    let (params, n, key, lost, intra_at) = match name {
        "sample_default" => (Params::default(), frames.len(), None, None, None),
        "sample_q16_k5_intra" => (
            Params { qscale: 16, frames_per_packet: 5, keyint: 30, ..Params::default() },
            frames.len(),
            None,
            None,
            Some(47),
        ),
        _ => (
            Params { frames_per_packet: 3, ..Params::default() },
            20,
            Some(vec![0xFF, 0xD8, 0xFF, 0xD9]),
            Some(9usize),
            None,
        ),
    };
    let mut enc = Encoder::new(params, &frames[0], 25.0, 640, 490);
    let mut pk = vec![enc.header(key)];
    for (i, f) in frames.iter().take(n).enumerate() {
        if intra_at == Some(i) {
            enc.request_intra();
        }
        let conf = if lost == Some(i) { [0.0; 29] } else { [1.0; 29] };
        pk.extend(enc.push(f, Some(&conf), 1_700_000_000_000_000 + i as u64 * 40_000));
    }
    pk.extend(enc.flush());
    pk.push(Packet::End);
    pk
}

fn to_json(frames: &[DecodedFrame]) -> Value {
    let r = |v: f32| (f64::from(v) * 1000.0).round() / 1000.0;
    let fr: Vec<Value> = frames
        .iter()
        .map(|d| {
            let faps: serde_json::Map<String, Value> = (1..FAP_SLOTS)
                .filter(|&k| d.faps.values[k] != 0)
                .map(|k| (k.to_string(), json!(d.faps.values[k])))
                .collect();
            let fcps: Vec<Value> = d.fcps.iter().map(|p| json!([r(p[0]), r(p[1])])).collect();
            json!({"index": d.index, "face_lost": d.face_lost, "faps": faps, "fcps": fcps})
        })
        .collect();
    json!({"note": "decoded values of the .salam file of the same name; FAPs not listed are 0", "frames": fr})
}

#[test]
fn golden_vectors_decode_to_the_stored_values() {
    let d = dir();
    if std::env::var_os("SALAM_REGEN_VECTORS").is_some() {
        std::fs::create_dir_all(&d).unwrap();
        for name in NAMES {
            let pk = make(name);
            let (_, frames) = decode_packets(&pk).unwrap();
            std::fs::write(d.join(format!("{name}.salam")), fap::container::write(&pk)).unwrap();
            // One frame per line: small, and diffs show which frame changed.
            let v = to_json(&frames);
            let lines: Vec<String> = v["frames"].as_array().unwrap().iter().map(|f| f.to_string()).collect();
            let text = format!("{{\"note\":{},\"frames\":[\n{}\n]}}\n", v["note"], lines.join(",\n"));
            std::fs::write(d.join(format!("{name}.json")), text).unwrap();
        }
    }
    for name in NAMES {
        let bytes = std::fs::read(d.join(format!("{name}.salam"))).unwrap();
        let want: Value =
            serde_json::from_str(&std::fs::read_to_string(d.join(format!("{name}.json"))).unwrap()).unwrap();
        let (_, frames) = decode_packets(&fap::container::read(&bytes).unwrap()).unwrap();
        let got = to_json(&frames);
        let (g, w) = (got["frames"].as_array().unwrap(), want["frames"].as_array().unwrap());
        assert_eq!(g.len(), w.len(), "{name}: frame count");
        for (a, b) in g.iter().zip(w) {
            assert_eq!(a["index"], b["index"], "{name}");
            assert_eq!(a["face_lost"], b["face_lost"], "{name} frame {}", a["index"]);
            assert_eq!(a["faps"], b["faps"], "{name} frame {}", a["index"]);
            for (p, q) in a["fcps"].as_array().unwrap().iter().zip(b["fcps"].as_array().unwrap()) {
                for k in 0..2 {
                    let (x, y) = (p[k].as_f64().unwrap(), q[k].as_f64().unwrap());
                    assert!((x - y).abs() <= 1.5e-3, "{name} frame {}: {x} vs {y}", a["index"]);
                }
            }
        }
    }
}

#[test]
fn vectors_cover_what_they_claim() {
    let pk = fap::container::read(&std::fs::read(dir().join("short_lost_keyframe.salam")).unwrap()).unwrap();
    let Packet::Header(h) = &pk[0] else { panic!("first packet is the header") };
    assert!(h.keyframe_jpeg.is_some());
    let (_, frames) = decode_packets(&pk).unwrap();
    assert!(frames[9].face_lost && !frames[8].face_lost);
    let pk = fap::container::read(&std::fs::read(dir().join("sample_q16_k5_intra.salam")).unwrap()).unwrap();
    let intra: Vec<u32> = pk
        .iter()
        .filter_map(|p| match p {
            Packet::Frame(f) if f.intra => Some(f.seq),
            _ => None,
        })
        .collect();
    assert_eq!(intra, vec![0, 30, 47, 77]);
}
