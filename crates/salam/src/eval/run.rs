//! Runs the evaluation over a data folder: finds the sequences, measures
//! them in parallel on every core (a sequence that fails — or panics — is
//! recorded with its error and the rest go on), shows progress, and sums
//! up the results per kind.

use super::report::*;
use super::sequence;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

/// A sequence folder: it has `frames/` (whatever else is missing is that
/// sequence's error, reported, not a reason to skip it).
fn is_seq(p: &Path) -> bool {
    p.join("frames").is_dir()
}

/// Sequences under `root` (itself, or up to two levels down as in
/// `data/synth/NAME`), sorted by path.
pub fn find_sequences(root: &Path) -> Vec<PathBuf> {
    if is_seq(root) {
        return vec![root.to_path_buf()];
    }
    let mut out = Vec::new();
    let mut dirs = vec![(root.to_path_buf(), 0)];
    while let Some((d, depth)) = dirs.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            if is_seq(&p) {
                out.push(p);
            } else if p.is_dir() && depth < 1 {
                dirs.push((p, depth + 1));
            }
        }
    }
    out.sort();
    out
}

fn name_of(p: &Path) -> String {
    p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
}

fn kind_of(seq: &Path, root: &Path) -> String {
    if seq == root {
        return "sequence".into();
    }
    seq.parent().filter(|p| *p != root).map_or_else(|| "sequence".into(), name_of)
}

fn panic_text(e: &(dyn std::any::Any + Send)) -> String {
    e.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| e.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".into())
}

/// Measures every sequence of `data`; strips go under `out`.
pub fn run(data: &Path, settings: Settings, out: &Path) -> Report {
    let t0 = Instant::now();
    let seqs = find_sequences(data);
    let steps = sequence::steps(&settings);
    let bar = indicatif::ProgressBar::new((seqs.len() * steps) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("eval {bar:40} {pos}/{len} steps, {elapsed} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let done_seqs = AtomicUsize::new(0);
    let measure_one = |seq: &PathBuf| -> SequenceEntry {
        let name = name_of(seq);
        let ticks = AtomicUsize::new(0);
        let tick = || {
            ticks.fetch_add(1, Ordering::Relaxed);
            bar.inc(1);
        };
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            sequence::measure(seq, &name, &settings, out, &tick)
        }));
        // A sequence that stopped early still fills its share of the bar.
        bar.inc(steps.saturating_sub(ticks.load(Ordering::Relaxed)) as u64);
        let d = done_seqs.fetch_add(1, Ordering::Relaxed) + 1;
        bar.set_message(format!("{d}/{} sequences, last {name}", seqs.len()));
        let (result, error) = match result {
            Ok(Ok(r)) => (Some(r), None),
            Ok(Err(e)) => (None, Some(crate::one_line(&e))),
            Err(p) => (None, Some(format!("panicked: {}", panic_text(p.as_ref())))),
        };
        if let Some(e) = &error {
            // Said as it happens (the report and the exit status say it again).
            if bar.is_hidden() {
                eprintln!("{name}: FAILED: {e}");
            } else {
                bar.println(format!("{name}: FAILED: {e}"));
            }
        }
        SequenceEntry { name, path: seq.display().to_string(), kind: kind_of(seq, data), error, result }
    };
    let sequences: Vec<SequenceEntry> = {
        use rayon::prelude::*;
        seqs.par_iter().map(measure_one).collect()
    };
    bar.finish_and_clear();
    let failed = sequences.iter().filter(|s| s.error.is_some()).map(|s| s.name.clone()).collect();
    let overall = overall(&sequences);
    Report {
        format: REPORT_FORMAT,
        salam_version: env!("CARGO_PKG_VERSION").into(),
        data_dir: data.display().to_string(),
        elapsed_s: t0.elapsed().as_secs_f64(),
        threads: rayon::current_num_threads(),
        settings,
        sequences,
        failed,
        overall,
    }
}

fn mean(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let v: Vec<f64> = v.flatten().filter(|x| x.is_finite()).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn median(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let mut v: Vec<f64> = v.flatten().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    Some(if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) })
}

/// The headline means of `results`.
pub fn summary(results: &[&SequenceResult]) -> Summary {
    let f = |g: &dyn Fn(&SequenceResult) -> Option<f64>| mean(results.iter().map(|r| g(r)));
    let acc = |a: &Option<Accuracy>, pick: fn(&Accuracy) -> f32| a.as_ref().map(|a| f64::from(pick(a)));
    Summary {
        sequences: results.len(),
        nme_default: f(&|r| acc(&r.tracking.default, |a| a.nme)),
        nme_paper: f(&|r| acc(&r.tracking.paper, |a| a.nme)),
        failure_pct_default: f(&|r| acc(&r.tracking.default, |a| a.failure_pct)),
        failure_pct_paper: f(&|r| acc(&r.tracking.paper, |a| a.failure_pct)),
        file_payload_kbps: f(&|r| Some(r.coding.file.payload_kbps)),
        live_payload_kbps: f(&|r| Some(r.coding.live.payload_kbps)),
        live_wire_kbps: f(&|r| Some(r.coding.live.wire_kbps)),
        file_error_mean_pct_iod: f(&|r| Some(r.coding.file.error_mean_pct_iod)),
        live_error_mean_pct_iod: f(&|r| Some(r.coding.live.error_mean_pct_iod)),
        ssim: f(&|r| Some(r.rendering.ssim)),
        psnr_db: f(&|r| Some(r.rendering.psnr_db)),
        h264_ratio_vs_payload_median: median(
            results.iter().map(|r| r.h264.as_ref().and_then(|h| h.vs_payload.as_ref()).map(|m| m.ratio)),
        ),
        h264_ratio_vs_stream_median: median(
            results.iter().map(|r| r.h264.as_ref().and_then(|h| h.vs_stream.as_ref()).map(|m| m.ratio)),
        ),
    }
}

fn overall(seqs: &[SequenceEntry]) -> Overall {
    let ok: Vec<&SequenceEntry> = seqs.iter().filter(|s| s.result.is_some()).collect();
    let results = |kind: Option<&str>| -> Vec<&SequenceResult> {
        ok.iter().filter(|s| kind.is_none_or(|k| s.kind == k)).filter_map(|s| s.result.as_ref()).collect()
    };
    let mut kinds: Vec<String> = ok.iter().map(|s| s.kind.clone()).collect();
    kinds.sort();
    kinds.dedup();
    Overall {
        measured: ok.len(),
        failed: seqs.len() - ok.len(),
        all: summary(&results(None)),
        by_kind: kinds
            .into_iter()
            .map(|k| KindSummary { summary: summary(&results(Some(&k))), kind: k })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_even_and_odd_lists() {
        assert_eq!(median([Some(3.0), None, Some(1.0), Some(2.0)].into_iter()), Some(2.0));
        assert_eq!(median([Some(4.0), Some(1.0)].into_iter()), Some(2.5));
        assert_eq!(median([None].into_iter()), None);
    }
}
