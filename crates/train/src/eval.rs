//! Tracking accuracy against ground truth (`fcp_gt.json`) or reference
//! landmarks (`landmarks_ref.json`, iBUG-68 → FCPs through the schema).
//!
//! NME = distance between tracked and reference FCP ÷ that frame's reference
//! inter-ocular distance (points 9–27), in %, averaged over the 13 *tracked*
//! points and frames 2..N (frame 1 is the init). The same definition is used
//! by `bench/compare_trackers.py` for every method, so rows compare.
//!
//! A clip's `meta.json` may mark reference points as wrong
//! (`"reference_unreliable": {"points": [ids], "why": …}`, e.g. dlib's brows
//! on raised brows): those points are left out of every figure, as
//! `../shared/tools/score.py` does, and [`Reference::unscored`] names them.

use fap::schema::{FcpSet, Region, Schema, iod};
use std::path::{Path, PathBuf};

/// A reference that could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {msg}")]
pub struct EvalError {
    /// The reference file.
    pub path: PathBuf,
    /// What is wrong.
    pub msg: String,
}

/// A clip's reference: per-frame FCPs and the points it cannot be trusted on.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Entry k belongs to frame k+1; `None` where the reference detector found no face.
    pub frames: Vec<Option<FcpSet>>,
    /// 1-based FCP ids the clip's `meta.json` marks `reference_unreliable`:
    /// never scored.
    pub unscored: Vec<usize>,
}

impl Reference {
    /// A reference every point of which is trusted (e.g. exact ground truth).
    pub fn exact(frames: Vec<Option<FcpSet>>) -> Reference {
        Reference { frames, unscored: Vec::new() }
    }
}

impl std::ops::Deref for Reference {
    type Target = [Option<FcpSet>];
    fn deref(&self) -> &Self::Target {
        &self.frames
    }
}

/// Reads `SEQ/meta.json`'s `reference_unreliable.points` (empty when absent).
pub fn load_unreliable(seq: &Path) -> Result<Vec<usize>, EvalError> {
    let path = seq.join("meta.json");
    if !path.is_file() {
        return Ok(Vec::new());
    }
    let err = |msg: String| EvalError { path: path.clone(), msg };
    let text = std::fs::read_to_string(&path).map_err(|e| err(e.to_string()))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
    let Some(pts) = v.get("reference_unreliable").and_then(|r| r.get("points")) else {
        return Ok(Vec::new());
    };
    let list = pts.as_array().ok_or_else(|| err("reference_unreliable.points: not a list".into()))?;
    list.iter()
        .map(|p| match p.as_u64() {
            Some(id @ 1..=29) => Ok(id as usize),
            _ => Err(err(format!("reference_unreliable.points: {p} is not an FCP id 1..29"))),
        })
        .collect()
}

/// Loads `SEQ/fcp_gt.json`, else `SEQ/landmarks_ref.json`, with the points
/// `SEQ/meta.json` marks unreliable; `Ok(None)` when the sequence has neither.
pub fn load_reference(seq: &Path) -> Result<Option<Reference>, EvalError> {
    let Some(frames) = load_frames(seq)? else { return Ok(None) };
    Ok(Some(Reference { frames, unscored: load_unreliable(seq)? }))
}

fn load_frames(seq: &Path) -> Result<Option<Vec<Option<FcpSet>>>, EvalError> {
    let gt = seq.join("fcp_gt.json");
    if gt.is_file() {
        let err = |msg: String| EvalError { path: gt.clone(), msg };
        let text = std::fs::read_to_string(&gt).map_err(|e| err(e.to_string()))?;
        let t = fap::Tracks::from_json(&text).map_err(|e| err(e.to_string()))?;
        return Ok(Some(t.frames.into_iter().map(Some).collect()));
    }
    let lm = seq.join("landmarks_ref.json");
    if !lm.is_file() {
        return Ok(None);
    }
    let err = |msg: String| EvalError { path: lm.clone(), msg };
    let text = std::fs::read_to_string(&lm).map_err(|e| err(e.to_string()))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
    let frames =
        v.get("frames").and_then(|f| f.as_array()).ok_or_else(|| err("no \"frames\" list".into()))?;
    let schema = Schema::get();
    let mut out = Vec::with_capacity(frames.len());
    for (k, f) in frames.iter().enumerate() {
        if f.is_null() {
            out.push(None);
            continue;
        }
        let pts: Option<Vec<[f32; 2]>> = f.as_array().map(|a| {
            a.iter()
                .filter_map(|p| {
                    let p = p.as_array()?;
                    Some([p.first()?.as_f64()? as f32, p.get(1)?.as_f64()? as f32])
                })
                .collect()
        });
        let lm68 = pts
            .and_then(|v| <[[f32; 2]; 68]>::try_from(v.as_slice()).ok())
            .ok_or_else(|| err(format!("frame {}: not 68 [x, y] pairs", k + 1)))?;
        out.push(Some(schema.from_ibug68(&lm68)));
    }
    Ok(Some(out))
}

/// Accuracy of one track against one reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Score {
    /// Mean NME, % IOD, over tracked points and frames 2..N.
    pub mean_nme: f32,
    /// NME of the last scored frame (drift shows here).
    pub final_nme: f32,
    /// Fraction of scored frames with any tracked point over 10 % IOD.
    pub failure_frac: f32,
    /// Frames scored.
    pub frames: usize,
    /// Mean NME per region (mouth, eye, brow, nose), for finding what broke.
    pub regions: Vec<(Region, f32)>,
    /// NME of each frame (entry k = frame k+1; `None` for frame 1 and
    /// frames without a reference): the curve over time `salam eval` plots.
    pub per_frame: Vec<Option<f32>>,
}

/// Scores `tracks` (entry k = frame k+1) against `reference`, leaving out
/// the points it marks unscored.
pub fn score(tracks: &[FcpSet], reference: &Reference) -> Score {
    let schema = Schema::get();
    let idx: Vec<usize> =
        schema.tracked_indices().into_iter().filter(|&i| !reference.unscored.contains(&(i + 1))).collect();
    let regions = [Region::Mouth, Region::Eye, Region::Brow, Region::Nose];
    let mut reg_sum = [0f64; 4];
    let mut reg_n = [0usize; 4];
    let (mut sum, mut n, mut fails, mut last) = (0f64, 0usize, 0usize, 0f32);
    let mut per_frame = vec![None; tracks.len().min(reference.len())];
    for (ix, (t, r)) in tracks.iter().zip(reference.iter()).enumerate().skip(1) {
        let Some(r) = r else { continue };
        let d = iod(r).max(1e-3);
        let mut fsum = 0f64;
        let mut fail = false;
        for &i in &idx {
            let e = 100.0 * ((t[i][0] - r[i][0]).hypot(t[i][1] - r[i][1])) / d;
            fsum += f64::from(e);
            fail |= e > 10.0;
            if let Some(g) = regions.iter().position(|&g| g == schema.points[i].region) {
                reg_sum[g] += f64::from(e);
                reg_n[g] += 1;
            }
        }
        let k = idx.len().max(1) as f64;
        last = (fsum / k) as f32;
        per_frame[ix] = Some(last);
        sum += fsum / k;
        n += 1;
        fails += usize::from(fail);
    }
    let nf = n.max(1) as f64;
    Score {
        mean_nme: (sum / nf) as f32,
        final_nme: last,
        failure_frac: (fails as f64 / nf) as f32,
        frames: n,
        regions: regions
            .iter()
            .zip(reg_sum.iter().zip(&reg_n))
            .map(|(&g, (&s, &k))| (g, (s / k.max(1) as f64) as f32))
            .collect(),
        per_frame,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn static_offset_gives_known_nme() {
        let seq = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
        let r = load_reference(seq).unwrap().unwrap();
        let mut t: Vec<FcpSet> = r.iter().map(|f| f.unwrap()).collect();
        let s = score(&t, &r);
        assert_eq!(s.mean_nme, 0.0);
        // Shift one tracked point by 20 % IOD in every frame: 20/13 % mean, all frames fail.
        for (f, g) in t.iter_mut().zip(r.iter()) {
            let d = iod(&g.unwrap());
            f[0][0] += 0.2 * d;
        }
        let s = score(&t, &r);
        assert!((s.mean_nme - 20.0 / 13.0).abs() < 1e-3, "{s:?}");
        assert_eq!(s.failure_frac, 1.0);
        assert_eq!(s.frames, r.len() - 1);
    }

    #[test]
    fn unscored_points_are_left_out() {
        let seq = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
        let mut r = load_reference(seq).unwrap().unwrap();
        assert!(r.unscored.is_empty());
        // A brow far off in every frame: counted, then not once the reference disowns it.
        let mut t: Vec<FcpSet> = r.iter().map(|f| f.unwrap()).collect();
        for (f, g) in t.iter_mut().zip(r.iter()) {
            f[fap::schema::fcp(10)][1] -= 0.3 * iod(&g.unwrap());
        }
        let s = score(&t, &r);
        assert!((s.mean_nme - 30.0 / 13.0).abs() < 1e-3 && s.failure_frac == 1.0, "{s:?}");
        r.unscored = vec![10, 11, 28, 29];
        let s = score(&t, &r);
        assert_eq!((s.mean_nme, s.failure_frac), (0.0, 0.0));
        let brow = s.regions.iter().find(|(g, _)| *g == Region::Brow).unwrap().1;
        assert_eq!(brow, 0.0);
    }

    #[test]
    fn meta_json_marks_unreliable_points() {
        let dir = std::env::temp_dir().join(format!("salam-eval-meta-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("meta.json"), r#"{"reference_unreliable":{"points":[10,28],"why":"x"}}"#)
            .unwrap();
        assert_eq!(load_unreliable(&dir).unwrap(), vec![10, 28]);
        std::fs::write(dir.join("meta.json"), r#"{"reference_unreliable":{"points":[0]}}"#).unwrap();
        let e = load_unreliable(&dir).unwrap_err().to_string();
        assert!(e.contains("not an FCP id"), "{e}");
        std::fs::write(dir.join("meta.json"), r#"{"name":"x"}"#).unwrap();
        assert!(load_unreliable(&dir).unwrap().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
