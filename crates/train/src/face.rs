//! Training the automatic start's face model ([`sender::fit::FaceModel`]):
//! the box statistics, the shape model and one mean patch per point and
//! level, from reference shapes on frames; and the mirror images the
//! training can add. Offline only (`salam init-eval`, which writes the
//! shipped `crates/sender/face_model.json`).

use crate::pdm::train_pdm;
use fap::schema::{FcpSet, NUM_FCP};
use sender::detect::FaceBox;
use sender::fit::{FaceModel, Level, Pyramid, normalise};
use sender::input::Frame;
use sender::pdm::Similarity;

/// One training example: a frame, its reference FCPs and the detector's box on it.
#[derive(Debug, Clone)]
pub struct Sample {
    /// The frame.
    pub frame: Frame,
    /// Reference FCPs on it.
    pub points: FcpSet,
    /// The detected face box that holds the reference (none: box statistics skip it).
    pub face: Option<FaceBox>,
}

/// iBUG-68's left-right mirror (0-based): jaw, brows, nose wings, eyes, lips.
fn ibug_mirror(i: usize) -> usize {
    const PAIRS: [(usize, usize); 24] = [
        (17, 26),
        (18, 25),
        (19, 24),
        (20, 23),
        (21, 22),
        (31, 35),
        (32, 34),
        (36, 45),
        (37, 44),
        (38, 43),
        (39, 42),
        (40, 47),
        (41, 46),
        (48, 54),
        (49, 53),
        (50, 52),
        (55, 59),
        (56, 58),
        (60, 64),
        (61, 63),
        (65, 67),
        (0, 16),
        (1, 15),
        (2, 14),
    ];
    match i {
        0..=16 => 16 - i,
        _ => PAIRS.iter().find_map(|&(a, b)| (a == i).then_some(b).or((b == i).then_some(a))).unwrap_or(i),
    }
}

/// For each FCP, the FCP of the mirrored face (its iBUG points mirrored).
fn fcp_mirror() -> [usize; NUM_FCP] {
    let pts = &fap::schema::Schema::get().points;
    let mut out = [0; NUM_FCP];
    for (i, o) in out.iter_mut().enumerate() {
        let mut want: Vec<usize> = pts[i].ibug68.iter().map(|&k| ibug_mirror(k)).collect();
        want.sort_unstable();
        *o = pts
            .iter()
            .position(|p| {
                let mut v = p.ibug68.clone();
                v.sort_unstable();
                v == want
            })
            .unwrap_or(i);
    }
    out
}

impl Sample {
    /// The sample seen in a mirror: frame flipped left-right, points
    /// flipped and renamed (right eye ↔ left eye), box flipped. Faces are
    /// nearly symmetric, so this doubles the appearance the model learns from.
    pub fn mirrored(&self) -> Sample {
        let w = self.frame.width;
        let face = self.face.map(|b| FaceBox { x: w as f32 - b.x - b.size, ..b });
        Sample { frame: mirror_frame(&self.frame), points: mirror_points(&self.points, w), face }
    }
}

/// `f` flipped left-right (training on mirror images; test-time flip experiments).
pub fn mirror_frame(f: &Frame) -> Frame {
    let mut data = Vec::with_capacity(f.data.len());
    for row in f.data.chunks_exact(f.width.max(1)) {
        data.extend(row.iter().rev());
    }
    Frame { width: f.width, height: f.height, data }
}

/// Points on a `width`-wide frame as seen in its mirror image: flipped and
/// renamed (the right eye's points become the left eye's). Its own inverse.
pub fn mirror_points(p: &FcpSet, width: usize) -> FcpSet {
    let m = fcp_mirror();
    let mut out = *p;
    for (i, q) in out.iter_mut().enumerate() {
        *q = [width as f32 - 1.0 - p[m[i]][0], p[m[i]][1]];
    }
    out
}

/// Trains on `samples` with the shape model's ridge constant `lambda`.
/// The shape model also learns from `extra_shapes` (e.g. every
/// reference frame of the training clips, which costs no image work).
pub fn train_face_model(
    samples: &[Sample],
    extra_shapes: &[FcpSet],
    levels: &[Level],
    lambda: f32,
) -> FaceModel {
    let mut shapes: Vec<FcpSet> = samples.iter().map(|s| s.points).collect();
    shapes.extend_from_slice(extra_shapes);
    let pdm = train_pdm(&shapes, 0.98);
    let boxed: Vec<_> = samples.iter().filter_map(|s| s.face.map(|b| (s.points, b))).collect();
    let mut in_box = vec![[0.0f32; 2]; NUM_FCP];
    for (p, b) in &boxed {
        for (o, q) in in_box.iter_mut().zip(p) {
            o[0] += (q[0] - b.x) / b.size / boxed.len() as f32;
            o[1] += (q[1] - b.y) / b.size / boxed.len() as f32;
        }
    }
    let mut templates = Vec::new();
    let (mut buf, mut tmp) = (Vec::new(), Vec::new());
    for &l in levels {
        let side = 2 * l.half + 1;
        let mut acc = vec![vec![0.0f32; side * side]; NUM_FCP];
        for s in samples {
            let pyr = Pyramid::new(&s.frame);
            let t = Similarity::fit(&pdm.mean, &s.points, &[1.0; NUM_FCP]);
            for (i, a) in acc.iter_mut().enumerate() {
                // Sample around the reference point itself, in the face's frame.
                let c = t.inverse().apply(s.points[i]);
                pyr.feature(&t, c, &l, side, &mut buf, &mut tmp);
                normalise(&mut buf);
                a.iter_mut().zip(&buf).for_each(|(x, v)| *x += v);
            }
        }
        acc.iter_mut().for_each(|a| normalise(a));
        templates.push(acc);
    }
    FaceModel {
        in_box,
        pdm,
        levels: levels.to_vec(),
        templates,
        lambda,
        refine: None,
        refine_from_box: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mirror_swaps_sides_and_is_its_own_inverse() {
        let m = fcp_mirror();
        for (i, &j) in m.iter().enumerate() {
            assert_eq!(m[j], i, "point {}", i + 1);
        }
        // Outer eye corners 9 ↔ 27, mouth corners 3 ↔ 23, nose tip 22 stays.
        assert_eq!((m[8], m[2], m[21]), (26, 22, 21));
    }
}
