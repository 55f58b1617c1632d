//! The tracker's own output on every shared clip (real and synth) poses
//! without a single folded or zero-area triangle in both modes: mis-tracked
//! corners and crossed lids are what a real stream carries.

use receiver::{FaceModel, Mode, VertexRule};
use std::path::{Path, PathBuf};

#[path = "../../../tests/common/shared.rs"]
mod shared;

fn shared() -> Option<PathBuf> {
    shared::shared_root(&["data/real", "data/synth"])
}

fn frame_size(dir: &Path) -> (u32, u32) {
    let text = std::fs::read_to_string(dir.join("meta.json")).unwrap();
    let meta: serde_json::Value = serde_json::from_str(&text).unwrap();
    let dim = |k: &str| meta[k].as_u64().unwrap_or_else(|| panic!("{}: no {k}", dir.display())) as u32;
    (dim("width"), dim("height"))
}

#[test]
fn tracker_output_never_folds() {
    let Some(root) = shared() else { return };
    let mut clips: Vec<PathBuf> = ["real", "synth"]
        .iter()
        .flat_map(|k| std::fs::read_dir(root.join("data").join(k)).unwrap())
        .map(|e| e.unwrap().path())
        .filter(|d| d.join("frames").is_dir() && d.join("fcp_init.json").is_file())
        .collect();
    clips.sort();
    assert!(clips.len() >= 10, "expected 4 real and 6 synth clips, found {}", clips.len());
    let mut report = Vec::new();
    for dir in &clips {
        let tracks = sender::track_sequence(dir, &sender::TrackOptions::default(), &mut |_, _| {})
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
        let (w, h) = frame_size(dir);
        for mode in [Mode::Independent, Mode::Mirrored] {
            let model = FaceModel::from_neutral(&tracks.frames[0], w, h, mode).unwrap();
            let mut corrected = 0;
            let (mut moved, mut worst_move) = (0, 0.0f32);
            let iod = fap::schema::iod(&tracks.frames[0]);
            let left = [22, 23, 24, 27, 28];
            for (k, q) in tracks.frames.iter().enumerate() {
                let mesh = model.pose(q);
                let (i, a) = mesh
                    .signed_areas()
                    .into_iter()
                    .enumerate()
                    .fold((0, f32::INFINITY), |b, x| if x.1 < b.1 { x } else { b });
                assert!(
                    a > 0.0,
                    "{} {mode:?} frame {}: triangle {i} folded, 2*area {a}",
                    dir.display(),
                    k + 1
                );
                corrected += usize::from(!model.is_sane(q));
                // How far a driving tied vertex left its FCP (0 when only skin was untangled).
                let mut far = 0.0f32;
                for (v, r) in mesh.vertices.iter().zip(&model.topology().rules) {
                    if let VertexRule::Tied(j) = *r
                        && (mode == Mode::Independent || !left.contains(&j))
                    {
                        far = far.max(((v[0] - q[j][0]).powi(2) + (v[1] - q[j][1]).powi(2)).sqrt() / iod);
                    }
                }
                moved += usize::from(far > 0.0);
                worst_move = worst_move.max(far);
            }
            report.push(format!(
                "{} {mode:?}: {} frames, {corrected} corrected, {moved} with tracked points moved \
                 (at most {worst_move:.3} IOD)",
                dir.file_name().unwrap().to_string_lossy(),
                tracks.frames.len()
            ));
        }
    }
    // Shown with --nocapture: how often the tracker needs the fallback.
    println!("{}", report.join("\n"));
}
