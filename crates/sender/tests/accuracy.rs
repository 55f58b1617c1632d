//! Accuracy bars on every sequence the shared data folders hold
//! (`../shared/data/{synth,real}`, however many: a new clip extends the
//! test): the default tracker must stay under 1 % mean NME with ≤ 1 % failed
//! frames on the synthetic clips, under 4.5 % with ≤ 70 % failed frames on
//! the real clips, and beat both the paper's method and standing still on
//! every one. Points a clip's `meta.json` marks `reference_unreliable` are
//! not scored. Skipped with a message when the data is missing, but
//! failing when `CI` is set.

use sender::eval::{Score, load_reference, score};
use sender::{Method, TrackOptions, track_sequence};
use std::path::{Path, PathBuf};

#[path = "../../../tests/common/shared.rs"]
mod shared;

fn shared() -> Option<PathBuf> {
    shared::shared_root(&["data"]).map(|r| r.join("data"))
}

/// Every sequence folder of one kind (`synth` or `real`), sorted.
fn clips(data: &Path, kind: &str) -> Vec<PathBuf> {
    let mut names: Vec<_> = std::fs::read_dir(data.join(kind))
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.join("frames").is_dir()).collect())
        .unwrap_or_default();
    names.sort();
    names
}

fn run(seq: &Path, method: Method) -> Score {
    let opts = TrackOptions { method, ..Default::default() };
    let t = track_sequence(seq, &opts, &mut |_, _| {}).unwrap();
    let r = load_reference(seq).unwrap().unwrap();
    assert_eq!(t.frames.len(), r.len(), "{}", seq.display());
    score(&t.frames, &r)
}

#[test]
fn every_shared_sequence_stays_under_the_bars() {
    let Some(data) = shared() else { return };
    let mut failures = Vec::new();
    for kind in ["synth", "real"] {
        let names = clips(&data, kind);
        assert!(!names.is_empty(), "no {kind} sequences in {}", data.display());
        for seq in names {
            let name = seq.file_name().unwrap().to_string_lossy().to_string();
            let d = run(&seq, Method::Default);
            let paper = run(&seq, Method::Paper);
            let r = load_reference(&seq).unwrap().unwrap();
            let init: Vec<_> = r.iter().map(|_| r[0].unwrap()).collect();
            assert_eq!(r.unscored, sender::eval::load_unreliable(&seq).unwrap(), "{name}");
            let still = score(&init, &r);
            eprintln!(
                "{name:34} default {:5.2} % (final {:5.2}, fail {:4.1} %)  paper {:5.2}  static {:5.2}",
                d.mean_nme,
                d.final_nme,
                100.0 * d.failure_frac,
                paper.mean_nme,
                still.mean_nme
            );
            let (bar, fail_bar) = if kind == "synth" { (1.0, 0.01) } else { (4.5, 0.7) };
            if d.mean_nme > bar || d.failure_frac > fail_bar {
                failures.push(format!(
                    "{name}: {:.2} % NME, {:.1} % failed frames",
                    d.mean_nme,
                    100.0 * d.failure_frac
                ));
            }
            if d.mean_nme >= paper.mean_nme.min(still.mean_nme) {
                failures.push(format!("{name}: default {:.2} % not below paper/static", d.mean_nme));
            }
            // No drift: the last frame is not far worse than the average.
            if d.final_nme > 2.0 * d.mean_nme + 1.0 {
                failures.push(format!("{name}: final {:.2} % vs mean {:.2} %", d.final_nme, d.mean_nme));
            }
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// Head-relative frame-to-frame x motion (rms, % IOD) of the edge points.
fn edge_x_jitter(frames: &[fap::FcpSet]) -> f64 {
    let model = fap::mapping::NeutralModel::new(&frames[0]);
    let iod = f64::from(fap::schema::iod(&frames[0]));
    let local = |f: &fap::FcpSet| model.head_relative(f, &model.head(f));
    let (mut sum, mut n) = (0.0, 0.0);
    for w in frames.windows(2) {
        let (a, b) = (local(&w[0]), local(&w[1]));
        for id in sender::tracker::EDGE_POINTS {
            let i = fap::schema::fcp(id);
            sum += (b[i][0] - a[i][0]).powi(2);
            n += 1.0;
        }
    }
    100.0 * (sum / n).sqrt() / iod
}

/// What the two steadying steps buy on the real clips: the live tracker's
/// edge-x smoothing cuts the sideways jitter of lips, lids and brows, and a
/// file's zero-phase smoothing cuts it further without costing accuracy
/// (measured: 1.77 → 0.56 → 0.44 % IOD on lp_d10; ratios 0.32–0.34 and 0.79–0.81).
#[test]
fn edge_smoothing_and_file_smoothing_steady_the_real_clips() {
    let Some(data) = shared() else { return };
    for seq in clips(&data, "real") {
        let name = seq.file_name().unwrap().to_string_lossy().to_string();
        let r = load_reference(&seq).unwrap().unwrap();
        let tracks = |live: bool, params: Option<sender::Params>| {
            let opts = TrackOptions { live, params, ..Default::default() };
            track_sequence(&seq, &opts, &mut |_, _| {}).unwrap().frames
        };
        let raw = tracks(true, Some(sender::Params { edge_x_smooth: 1.0, ..Default::default() }));
        let live = tracks(true, None);
        let file = tracks(false, None);
        let (jr, jl, jf) = (edge_x_jitter(&raw), edge_x_jitter(&live), edge_x_jitter(&file));
        let (nr, nl, nf) = (score(&raw, &r).mean_nme, score(&live, &r).mean_nme, score(&file, &r).mean_nme);
        eprintln!(
            "{name}: edge x jitter {jr:.2} → live {jl:.2} → file {jf:.2} % IOD; NME {nr:.2} → {nl:.2} → {nf:.2}"
        );
        // Measured 0.37–0.41 on calm heads (lp_d13, lp_d14, lp_d18) and
        // 0.48–0.61 on moving ones since the head pose is 3-D: its turns
        // move the edge points in a way this planar measure counts as
        // jitter, smoothed or not. lp_d3 went 0.60 → 0.61 when the outer
        // brows' sideways spread went 0.12 → 0.03 because the unsmoothed
        // jitter itself fell (1.57 → 1.49 % IOD; live 0.94 → 0.91).
        assert!(jl <= 0.65 * jr, "{name}: live edge jitter {jl} vs {jr} unsmoothed");
        assert!(jf <= 0.9 * jl, "{name}: file edge jitter {jf} vs {jl} live");
        // "Without costing accuracy": within 0.05 % IOD, a twentieth of the
        // dlib reference's own ~1 % floor (worst measured: lp_d14, file
        // 2.094 vs live 2.069, a clip that came after this was tuned).
        assert!(nl <= nr + 0.05 && nf <= nl + 0.05, "{name}: NME {nr} → {nl} → {nf}");
    }
}
