//! Model contract tests on real data: the bundled sample always, the shared
//! synth sequences when `../shared` is there (required under `CI`).

use fap::Tracks;
use proptest::prelude::*;
use receiver::{FaceModel, Mode, VertexRule};
use std::path::PathBuf;

fn sample() -> Tracks {
    let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam/fcp_gt.json");
    Tracks::from_json(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[path = "../../../tests/common/shared.rs"]
mod shared;

fn shared() -> Option<PathBuf> {
    shared::shared_root(&["data/synth"])
}

/// Indices of the frames where some FCP is farthest from its neutral place
/// (per point), plus the frame of largest total displacement.
fn extreme_frames(t: &Tracks) -> Vec<usize> {
    let n = &t.frames[0];
    let d = |f: &fap::FcpSet, j: usize| ((f[j][0] - n[j][0]).powi(2) + (f[j][1] - n[j][1]).powi(2)).sqrt();
    let mut out = Vec::new();
    for j in 0..fap::NUM_FCP {
        let (k, _) = t
            .frames
            .iter()
            .enumerate()
            .map(|(k, f)| (k, d(f, j)))
            .fold((0, -1.0), |a, b| if b.1 > a.1 { b } else { a });
        out.push(k);
    }
    let (k, _) = t
        .frames
        .iter()
        .enumerate()
        .map(|(k, f)| (k, (0..fap::NUM_FCP).map(|j| d(f, j)).sum::<f32>()))
        .fold((0, -1.0), |a, b| if b.1 > a.1 { b } else { a });
    out.push(k);
    out.sort_unstable();
    out.dedup();
    out
}

fn check_no_flips(t: &Tracks, name: &str, w: u32, h: u32, modes: &[Mode]) {
    for &mode in modes {
        let model =
            FaceModel::from_neutral(&t.frames[0], w, h, mode).unwrap_or_else(|e| panic!("{name}: {e}"));
        let neutral = model.neutral_mesh().signed_areas();
        let regions = &model.topology().regions;
        assert!(
            neutral.iter().zip(regions).all(|(a, r)| *a > 0.0 || *r == receiver::Region::MouthInside),
            "{name}: a neutral triangle is not positively oriented"
        );
        // The extreme frames first (clear messages), then every frame.
        for k in extreme_frames(t).into_iter().chain(0..t.frames.len()) {
            let areas = model.pose(&t.frames[k]).signed_areas();
            for (i, a) in areas.iter().enumerate() {
                // Neither turned over nor squashed to zero area.
                let labels =
                    model.topology().triangles[i].map(|v| model.topology().labels[usize::from(v)].clone());
                assert!(
                    *a > 0.0,
                    "{name} {mode:?} frame {}: triangle {i} ({:?} {labels:?}) folded, 2*area {a}",
                    k + 1,
                    regions[i]
                );
            }
        }
    }
}

#[test]
fn sample_extreme_frames_do_not_flip() {
    check_no_flips(&sample(), "sample", 640, 490, &[Mode::Independent, Mode::Mirrored]);
}

#[test]
fn synth_extreme_frames_do_not_flip() {
    let Some(root) = shared() else { return };
    let mut n = 0;
    for e in std::fs::read_dir(root.join("data/synth")).unwrap() {
        let dir = e.unwrap().path();
        let gt = dir.join("fcp_gt.json");
        if !gt.is_file() {
            continue;
        }
        let t = Tracks::from_json(&std::fs::read_to_string(&gt).unwrap()).unwrap();
        check_no_flips(&t, &dir.display().to_string(), 640, 490, &[Mode::Independent, Mode::Mirrored]);
        n += 1;
    }
    assert!(n >= 6, "expected the six synth sequences, found {n}");
}

#[test]
fn mesh_tiles_the_frame_and_has_every_region() {
    let t = sample();
    let model = FaceModel::from_neutral(&t.frames[0], 640, 490, Mode::Independent).unwrap();
    let topo = model.topology();
    assert_eq!(topo.triangles.len(), topo.regions.len());
    for r in [
        receiver::Region::Background,
        receiver::Region::Skin,
        receiver::Region::Nose,
        receiver::Region::UpperLip,
        receiver::Region::LowerLip,
        receiver::Region::MouthInside,
        receiver::Region::EyeWhite,
        receiver::Region::Brow,
    ] {
        assert!(topo.regions.contains(&r), "no {r:?} triangle");
    }
    let tied: Vec<usize> = topo
        .rules
        .iter()
        .filter_map(|r| if let VertexRule::Tied(j) = r { Some(*j + 1) } else { None })
        .collect();
    let mut want = vec![1, 2, 3, 6, 7, 10, 11, 22, 23, 24, 25, 28, 29];
    let mut got = tied.clone();
    got.sort_unstable();
    want.sort_unstable();
    assert_eq!(got, want, "every tracked FCP drives exactly one vertex");
}

#[test]
fn degenerate_first_frame_is_an_error_not_a_panic() {
    assert!(FaceModel::from_neutral(&[[10.0, 10.0]; 29], 640, 490, Mode::Independent).is_err());
    assert!(FaceModel::from_neutral(&sample().frames[0], 0, 490, Mode::Independent).is_err());
    let mut bad = sample().frames[0];
    bad[4][0] = f32::NAN;
    assert!(FaceModel::from_neutral(&bad, 640, 490, Mode::Independent).is_err());
}

#[test]
fn a_wink_stays_a_wink_unless_mirrored() {
    let t = sample();
    let mut wink = t.frames[0];
    // Close the subject's right eye only: upper lid 6 down onto lower lid 7.
    wink[5][1] = wink[6][1] - 0.5;
    let ind = FaceModel::from_neutral(&t.frames[0], 640, 490, Mode::Independent).unwrap();
    let mir = FaceModel::from_neutral(&t.frames[0], 640, 490, Mode::Mirrored).unwrap();
    let lid = |m: &receiver::Mesh, j: usize| {
        let i = m.topology.rules.iter().position(|r| *r == VertexRule::Tied(j)).unwrap();
        m.vertices[i]
    };
    let (a, b) = (ind.pose(&wink), mir.pose(&wink));
    // Independent: the left upper lid (24) stays where it was.
    assert_eq!(lid(&a, 23), wink[23]);
    // Mirrored: the left upper lid comes down by about as much as the right one.
    let drop = lid(&b, 23)[1] - t.frames[0][23][1];
    let want = wink[5][1] - t.frames[0][5][1];
    assert!((drop - want).abs() < 0.5, "mirrored lid dropped {drop}, right lid {want}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn tied_vertices_equal_their_fcps(offsets in proptest::collection::vec((-6.0f32..6.0, -6.0f32..6.0), 29), k in 0usize..90) {
        let t = sample();
        let model = FaceModel::from_neutral(&t.frames[0], 640, 490, Mode::Independent).unwrap();
        let mut q = t.frames[k];
        for (p, (dx, dy)) in q.iter_mut().zip(&offsets) {
            p[0] += dx;
            p[1] += dy;
        }
        // The contract holds for sane input (nearly every case here: the
        // sample blinks, so some offsets cross a lid).
        prop_assume!(model.is_sane(&q));
        let mesh = model.pose(&q);
        for (v, rule) in mesh.vertices.iter().zip(&mesh.topology.rules) {
            if let VertexRule::Tied(j) = rule {
                prop_assert_eq!(*v, q[*j]);
            }
        }
    }

    #[test]
    fn random_perturbations_of_neutral_never_fold(
        offsets in proptest::collection::vec((-0.5f32..0.5, -0.5f32..0.5), 29),
        mirrored in any::<bool>(),
    ) {
        let n = sample().frames[0];
        let iod = fap::schema::iod(&n);
        let mode = if mirrored { Mode::Mirrored } else { Mode::Independent };
        let model = FaceModel::from_neutral(&n, 640, 490, mode).unwrap();
        let mut q = n;
        for (p, (dx, dy)) in q.iter_mut().zip(&offsets) {
            p[0] += dx * iod;
            p[1] += dy * iod;
        }
        let areas = model.pose(&q).signed_areas();
        let worst = areas.iter().copied().fold(f32::INFINITY, f32::min);
        prop_assert!(worst > 0.0, "{mode:?}: a triangle folds, least 2*area {worst}");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    #[test]
    fn any_fcp_set_a_peer_sends_never_folds(
        pts in proptest::collection::vec((-2000.0f32..2600.0, -2000.0f32..2500.0), 29),
        mirrored in any::<bool>(),
    ) {
        let mode = if mirrored { Mode::Mirrored } else { Mode::Independent };
        let model = FaceModel::from_neutral(&sample().frames[0], 640, 490, mode).unwrap();
        let mut q = [[0.0f32; 2]; 29];
        for (p, (x, y)) in q.iter_mut().zip(&pts) {
            *p = [*x, *y];
        }
        let worst = model.pose(&q).signed_areas().into_iter().fold(f32::INFINITY, f32::min);
        prop_assert!(worst > 0.0, "{mode:?}: a triangle folds, least 2*area {worst}");
    }
}

/// Peer-controlled nonsense: every case must pose without a fold.
#[test]
fn wild_input_never_folds() {
    let t = sample();
    let n = t.frames[0];
    let iod = fap::schema::iod(&n);
    let mut cases: Vec<(&str, fap::FcpSet)> = Vec::new();
    let mut q = n;
    (q[5], q[6]) = (q[6], q[5]);
    (q[23], q[24]) = (q[24], q[23]);
    cases.push(("crossed lids", q));
    let mut q = n;
    q[6] = q[5];
    q[24] = q[23];
    cases.push(("lids on each other", q));
    let mut q = n;
    (q[0], q[1]) = (q[1], q[0]);
    cases.push(("lower lip above upper lip", q));
    let mut q = n;
    q[1] = q[0];
    cases.push(("lips on one point", q));
    let mut q = n;
    (q[2], q[22]) = (q[22], q[2]);
    cases.push(("mouth corners swapped", q));
    let mut q = n;
    q[2] = q[0];
    q[22] = q[1];
    cases.push(("corners on the lip mid-points", q));
    let mut q = n;
    (q[9], q[10]) = (q[10], q[9]);
    q[27][1] = q[24][1] + 0.3 * iod;
    cases.push(("brows swapped and below the eye", q));
    let mut q = n;
    q[0][1] -= 3.0 * iod;
    q[21][0] += 5.0 * iod;
    q[1] = [1e6, -1e6];
    cases.push(("points far outside the face", q));
    cases.push(("everything on one point", [[300.0, 200.0]; 29]));
    cases.push(("huge values", [[3e30, -3e30]; 29]));
    let mut q = n;
    for (k, p) in q.iter_mut().enumerate() {
        *p = [p[0] + ((k * 37) % 11) as f32 * 9.0 - 45.0, p[1] - ((k * 53) % 7) as f32 * 13.0 + 39.0];
    }
    cases.push(("scrambled", q));
    let mut q = n;
    for p in q.iter_mut() {
        p[0] += 400.0;
    }
    cases.push(("head off the frame", q));
    for mode in [Mode::Independent, Mode::Mirrored] {
        let model = FaceModel::from_neutral(&n, 640, 490, mode).unwrap();
        for (name, q) in &cases {
            let mesh = model.pose(q);
            let worst = mesh.signed_areas().into_iter().fold(f32::INFINITY, f32::min);
            assert!(worst > 0.0, "{name} ({mode:?}): a triangle folds, least 2*area {worst}");
            assert!(mesh.vertices.iter().flatten().all(|v| v.is_finite()), "{name}: non-finite vertex");
            assert!(!model.is_sane(q) || *name == "head off the frame", "{name} counted as sane");
        }
    }
}

#[test]
fn real_clip_reference_landmarks_do_not_flip() {
    // dlib references of real footage, every frame: noisy, with real blinks,
    // wide mouth openings and head turns (which a 2-D model cannot show).
    let Some(root) = shared() else { return };
    let schema = fap::schema::Schema::get();
    for name in ["st_aoc", "lp_d10", "lp_d13", "lp_d18"] {
        let p = root.join("data/real").join(name).join("landmarks_ref.json");
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        let frames: Vec<fap::FcpSet> = v["frames"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|f| !f.is_null())
            .map(|f| {
                let mut lm = [[0.0f32; 2]; 68];
                for (i, q) in f.as_array().unwrap().iter().enumerate() {
                    lm[i] = [q[0].as_f64().unwrap() as f32, q[1].as_f64().unwrap() as f32];
                }
                schema.from_ibug68(&lm)
            })
            .collect();
        let meta: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(root.join("data/real").join(name).join("meta.json")).unwrap(),
        )
        .unwrap();
        let (w, h) = (meta["width"].as_u64().unwrap() as u32, meta["height"].as_u64().unwrap() as u32);
        let t = Tracks { fps: 25.0, frames, confidence: None, size: Some((w, h)) };
        check_no_flips(&t, name, w, h, &[Mode::Independent, Mode::Mirrored]);
    }
}

#[test]
fn a_first_frame_with_closed_eyes_or_pressed_lips_still_builds() {
    let mut n = sample().frames[0];
    n[6] = n[5];
    n[24] = n[23];
    n[1] = n[0];
    for mode in [Mode::Independent, Mode::Mirrored] {
        let model = FaceModel::from_neutral(&n, 640, 490, mode).unwrap();
        let worst = model.neutral_mesh().signed_areas().into_iter().fold(f32::INFINITY, f32::min);
        assert!(worst > 0.0, "{mode:?}: the neutral mesh folds, least 2*area {worst}");
        let worst = model.pose(&sample().frames[0]).signed_areas().into_iter().fold(f32::INFINITY, f32::min);
        assert!(worst > 0.0, "{mode:?}: an open face on a closed-eye model folds, least 2*area {worst}");
    }
}
