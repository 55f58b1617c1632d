//! Accuracy bars on every sequence the shared data folders hold
//! (`../shared/data/{synth,real}`, however many: a new clip extends the
//! test). A clip measured before ([`MEASURED`]) must stay within 1.3× of
//! its own figures, overall, per region and in failed frames, so a change
//! that breaks one clip's mouth fails here even when the mean holds. A
//! clip not measured yet gets the general bars (synthetic: 1 % NME and
//! ≤ 1 % failed frames; real: 4.5 % and ≤ 70 %) and a printed note. Every
//! clip must beat both the paper's method and standing still. Points a
//! clip's `meta.json` marks `reference_unreliable` are not scored.
//! Skipped with a message when the data is missing, but failing when `CI`
//! is set.

use fap::schema::Region;
use sender::{Method, TrackOptions, track_sequence};
use std::path::{Path, PathBuf};
use train::eval::{Score, load_reference, score};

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

/// Each clip's figures with the default file tracker from `fcp_init.json`:
/// mean NME and mean NME of mouth, eyes, brows, nose (% IOD; NaN where a
/// region is unscored), and failed frames (%). Measured 2026-12-25 on the
/// colour real clips with BT.601 luma and the learned correction
/// (`sender::learned`; its model trained on every clip, so the real rows
/// are in-sample — docs/tracking.md has it held out): `salam track CLIP --out T.json
/// --no-score` then `python3 ../shared/tools/score.py T.json REF.json`.
/// A change that improves a clip should lower its row here.
const MEASURED: [(&str, [f32; 5], f32); 15] = [
    ("lp_d10", [1.98, 1.8, 2.25, f32::NAN, 1.63], 0.67),
    ("lp_d13", [1.34, 1.54, 1.01, 1.49, 1.24], 1.7),
    ("lp_d14", [1.74, 1.28, 2.25, 1.8, 1.24], 3.7),
    ("lp_d18", [1.56, 2.66, 1.0, 1.03, 1.5], 7.4),
    ("lp_d19", [1.83, 2.36, 1.16, 1.48, 3.77], 16.9),
    ("lp_d3", [2.48, 1.63, 2.28, 3.61, 2.11], 6.0),
    ("lp_d9", [1.83, 2.17, 0.889, 2.37, 2.1], 4.7),
    ("st_aoc", [2.28, 2.48, 1.91, 2.68, 1.41], 7.5),
    ("st_katie", [2.49, 2.07, 2.18, 3.33, 2.04], 12.6),
    ("ck_smile_surprise", [0.375, 0.595, 0.322, 0.283, 0.07], 0.0),
    ("degraded_noise_drift_occluder", [0.397, 0.785, 0.19, 0.28, 0.135], 0.0),
    ("expr_anger_disgust_fear_sadness", [0.362, 0.42, 0.196, 0.538, 0.084], 0.0),
    ("head_motion_large", [0.206, 0.38, 0.221, 0.06, 0.034], 0.0),
    ("speech_salam", [0.145, 0.291, 0.101, 0.071, 0.029], 0.0),
    ("wink_asym", [0.382, 0.354, 0.65, 0.218, 0.082], 0.0),
];

/// How far a clip may fall behind its measured figures before the test
/// fails (the bar: tight enough that one region's regression
/// shows, loose enough for a deliberate trade elsewhere).
const SLACK: f32 = 1.3;

/// The figures of `d` that exceed 1.3× their measured values.
fn over_measured(name: &str, d: &Score) -> Option<Vec<String>> {
    let (_, m, fail) = MEASURED.iter().find(|(n, _, _)| *n == name)?;
    let region = |r: Region| d.regions.iter().find(|(x, _)| *x == r).map_or(f32::NAN, |(_, v)| *v);
    let got =
        [d.mean_nme, region(Region::Mouth), region(Region::Eye), region(Region::Brow), region(Region::Nose)];
    let labels = ["all", "mouth", "eyes", "brows", "nose"];
    let mut over: Vec<String> = (0..5)
        .filter(|&i| m[i].is_finite() && got[i] > SLACK * m[i])
        .map(|i| format!("{name}: {} {:.3} % > 1.3 × {:.3}", labels[i], got[i], m[i]))
        .collect();
    if 100.0 * d.failure_frac > SLACK * fail + 1e-3 {
        over.push(format!("{name}: failed frames {:.1} % > 1.3 × {fail:.1}", 100.0 * d.failure_frac));
    }
    Some(over)
}

#[test]
fn the_measured_bounds_catch_a_regression() {
    let d = Score {
        mean_nme: 1.5,
        final_nme: 1.0,
        failure_frac: 0.02,
        frames: 299,
        regions: vec![(Region::Mouth, 1.9), (Region::Eye, 1.0), (Region::Brow, 1.4), (Region::Nose, 1.2)],
        per_frame: vec![],
    };
    assert_eq!(over_measured("lp_d13", &d), Some(vec![]));
    let worse = Score { regions: vec![(Region::Mouth, 2.1)], failure_frac: 0.03, ..d };
    assert_eq!(over_measured("lp_d13", &worse).map(|v| v.len()), Some(2), "mouth 2.1 > 2.002, 3 % > 2.21 %");
    assert_eq!(over_measured("a_clip_never_measured", &worse), None);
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
            assert_eq!(r.unscored, train::eval::load_unreliable(&seq).unwrap(), "{name}");
            let still = score(&init, &r);
            eprintln!(
                "{name:34} default {:5.2} % (final {:5.2}, fail {:4.1} %)  paper {:5.2}  static {:5.2}",
                d.mean_nme,
                d.final_nme,
                100.0 * d.failure_frac,
                paper.mean_nme,
                still.mean_nme
            );
            match over_measured(&name, &d) {
                Some(over) => failures.extend(over),
                None => {
                    eprintln!("{name}: not in MEASURED: the general bars apply (add its row)");
                    let (bar, fail_bar) = if kind == "synth" { (1.0, 0.01) } else { (4.5, 0.7) };
                    if d.mean_nme > bar || d.failure_frac > fail_bar {
                        failures.push(format!(
                            "{name}: {:.2} % NME, {:.1} % failed frames",
                            d.mean_nme,
                            100.0 * d.failure_frac
                        ));
                    }
                }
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
        // "Without costing accuracy": each smoothed track within 0.05 % IOD
        // of the unsmoothed one, a twentieth of the dlib reference's own
        // ~1 % floor. Against the raw track, not the live one: the live
        // smoothing can gain (lp_d14's colour frames, 2026-12-25: raw
        // 1.725, live 1.678, file 1.741 — its long eye closures, which the
        // zero-phase file smoothing blunts), and a gain there is no cost
        // the file must stay under.
        assert!(nl <= nr + 0.05 && nf <= nr + 0.05, "{name}: NME {nr} → {nl} → {nf}");
    }
}
