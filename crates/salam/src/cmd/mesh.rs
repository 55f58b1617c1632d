//! `salam mesh`: the face model's posed meshes as JSON — what the browser
//! receiver's conformance test (`web/test/model.test.js`) compares its own
//! model with, vertex by vertex: sampled decoded frames of a stream plus
//! adversarial FCP sets that drive every branch of the fold guard, and the
//! cartoon's palette from the stream's keyframe.

use anyhow::Context;
use fap::FcpSet;
use fap::schema::fcp;
use receiver::{FaceModel, Mode};
use serde_json::{Value, json};
use std::path::PathBuf;

/// Write the face model's posed meshes (sampled frames + adversarial FCP sets) as JSON.
#[derive(clap::Args)]
pub struct Args {
    /// Input .salam file.
    input: PathBuf,
    /// Output JSON.
    #[arg(long)]
    out: PathBuf,
    /// Pose every Nth decoded frame.
    #[arg(long, default_value_t = 10)]
    every: usize,
    /// Adversarial FCP sets to add (seeded, reproducible).
    #[arg(long, default_value_t = 40)]
    adversarial: usize,
    /// Drive the left half by the mirrored right half (the paper's model).
    #[arg(long)]
    mirrored: bool,
}

/// FCP sets no tracker should send but a peer can: crossed lids, the lower
/// lip above the upper, swapped corners, far-away points, random jumps.
fn adversarial(n: &FcpSet, count: usize) -> Vec<(String, FcpSet)> {
    let iod = fap::schema::iod(n);
    let mut seed = 0x5eed_u64;
    let mut rnd = move || {
        seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        ((seed >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    };
    let mut out = Vec::new();
    let with = |moves: &[(usize, [f32; 2])]| {
        let mut q = *n;
        for &(id, d) in moves {
            q[fcp(id)] = [q[fcp(id)][0] + d[0] * iod, q[fcp(id)][1] + d[1] * iod];
        }
        q
    };
    out.push(("lids crossed".into(), with(&[(6, [0.0, 0.2]), (7, [0.0, -0.2]), (24, [0.0, 0.15])])));
    out.push(("lower lip above upper".into(), with(&[(2, [0.0, -0.5]), (1, [0.0, 0.1])])));
    out.push(("corners swapped".into(), with(&[(3, [0.9, 0.0]), (23, [-0.9, 0.0])])));
    out.push(("mouth wide open".into(), with(&[(2, [0.0, 0.6])])));
    out.push(("brow through eye".into(), with(&[(10, [0.0, 0.4]), (11, [0.0, 0.5]), (29, [0.3, 0.5])])));
    out.push(("nose far away".into(), with(&[(22, [3.0, -2.0])])));
    out.push(("head shifted".into(), n.map(|p| [p[0] + 0.8 * iod, p[1] - 0.3 * iod])));
    for k in 0..count {
        let amp = [0.05, 0.15, 0.4, 1.0][k % 4];
        let q = n.map(|p| [p[0] + rnd() * amp * iod, p[1] + rnd() * amp * iod]);
        out.push((format!("random {k} (±{amp} IOD)"), q));
    }
    out
}

fn pt(p: [f32; 2]) -> Value {
    json!([p[0], p[1]])
}

/// Runs `salam mesh`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.every >= 1, "--every must be at least 1");
    let (h, frames) = super::decode::load(&args.input)?;
    let dec = fap::codec::Decoder::new(&h).with_context(|| format!("{}", args.input.display()))?;
    let neutral = dec.codec_header().model.fcps;
    let mode = if args.mirrored { Mode::Mirrored } else { Mode::Independent };
    let (w, hh) = (u32::from(h.width), u32::from(h.height));
    let model = FaceModel::from_neutral(&neutral, w, hh, mode)
        .with_context(|| format!("{}: building the face model", args.input.display()))?;
    let mut cases: Vec<(String, FcpSet)> =
        frames.iter().step_by(args.every).map(|f| (format!("frame {}", f.index), f.fcps)).collect();
    cases.extend(adversarial(&neutral, args.adversarial));
    let topo = model.topology();
    let posed: Vec<Value> = cases
        .iter()
        .map(|(name, q)| {
            let m = model.pose(q);
            json!({
                "name": name,
                "sane": model.is_sane(q),
                "fcps": q.iter().map(|&p| pt(p)).collect::<Vec<_>>(),
                "vertices": m.vertices.iter().map(|&p| pt(p)).collect::<Vec<_>>(),
                "irises": m.irises.iter().map(|i| json!({"centre": pt(i.centre), "radius": i.radius})).collect::<Vec<_>>(),
            })
        })
        .collect();
    // The cartoon's tones from the stream's keyframe (null without one).
    let palette = match std::fs::read(&args.input).ok().and_then(|b| fap::container::read(&b).ok()) {
        Some(packets) => match fap::packet::keyframe(&packets) {
            Some(blob) => {
                let tex = receiver::player::keyframe_texture(&blob, w, hh)
                    .with_context(|| format!("{}: the stream's keyframe", args.input.display()))?;
                json!(receiver::palette::Palette::from_keyframe(model.neutral_mesh(), &tex).colours)
            }
            None => Value::Null,
        },
        None => Value::Null,
    };
    let doc = json!({
        "width": w, "height": hh, "mirrored": args.mirrored, "palette": palette,
        "neutral_fcps": neutral.iter().map(|&p| pt(p)).collect::<Vec<_>>(),
        "neutral_vertices": model.neutral_mesh().vertices.iter().map(|&p| pt(p)).collect::<Vec<_>>(),
        "triangles": topo.triangles,
        "rules": topo.rules.iter().map(|r| format!("{r:?}")).collect::<Vec<_>>(),
        "cases": posed,
    });
    std::fs::write(&args.out, doc.to_string())
        .with_context(|| format!("{}: cannot write", args.out.display()))?;
    eprintln!("posed {} meshes -> {}", cases.len(), args.out.display());
    Ok(())
}
