//! Face-size normalisation by octaves: a face larger than
//! [`crate::Params::face_iod`] between the outer eye corners is tracked in
//! frames halved (2×2 box) until it is not.
//!
//! The tracker's 11×11 templates (the seed paper's), its search radii and
//! its robust cutoffs are in pixels. On a face 100–190 px between the outer
//! eye corners (the synthetic clips, most real ones) an 11×11 window holds
//! a lip corner with its surroundings; on a 250–300 px face (a phone held
//! close, HD video) it holds a patch of skin with a bit of edge, which
//! matches almost as well anywhere along that edge: the shared clips' 1.4×
//! copies (`bench/perturb.py --scale 1.4`, faces 190–300 px) lost up to a
//! third of their frames to points over 10 % IOD (lp_d13's 304 px copy
//! 33 %, st_aoc's 237 px 31 %; 5 % and 8.5 % halved).
//!
//! Why halving and not an exact scale to one face size (tried first, with
//! an area resampler): an exact target shrinks the faces that already
//! track well — lp_d3's 185 px to 140, its failed frames 6.7 → 19.4 % —
//! and the resampling pass cost more than the tracker itself (lp_d13 2.5×
//! slower). Halving keeps every face that tracks well at its own
//! resolution, lands a large one between `face_iod / 2` and `face_iod`,
//! and is a 2×2 mean over the face's rectangle only, which also leaves the
//! tracker a quarter of the pixels to fetch.

use crate::input::Frame;

/// The halved frames a large face is tracked in, and the mapping of
/// points between them and the camera's frame.
#[derive(Debug, Clone)]
pub struct Octaves {
    /// Level 1 (half) … level k; the tracker reads the last.
    levels: Vec<Frame>,
    /// The rectangle of the last level to compute for the next frame,
    /// `[x0, x1, y0, y1]`.
    roi: [usize; 4],
}

/// How many halvings bring a face of `iod` px to at most `limit` (0 when
/// `limit` is 0 or the face is already that small; at most 4).
pub fn halvings(iod: f32, limit: f32) -> u32 {
    let (mut d, mut k) = (iod, 0);
    while limit > 0.0 && d > limit && k < 4 {
        d /= 2.0;
        k += 1;
    }
    k
}

impl Octaves {
    /// `first` halved `k` ≥ 1 times, whole (the tracker learns its
    /// templates and anchors there).
    pub fn new(first: &Frame, k: u32) -> Octaves {
        let mut levels: Vec<Frame> = Vec::new();
        for _ in 0..k.max(1) {
            let mut out = Frame { width: 0, height: 0, data: Vec::new() };
            levels.last().unwrap_or(first).half_into(&mut out);
            levels.push(out);
        }
        let last = &levels[levels.len() - 1];
        let roi = [0, last.width, 0, last.height];
        Octaves { levels, roi }
    }

    /// The frame the tracker reads: the last level.
    pub fn small(&self) -> &Frame {
        &self.levels[self.levels.len() - 1]
    }

    /// Halves `frame` into the levels, computing only the rectangle set by
    /// [`Octaves::set_roi`] (the face: the tracker reads nothing else);
    /// returns the last level.
    pub fn shrink(&mut self, frame: &Frame) -> &Frame {
        let n = self.levels.len();
        for j in 0..n {
            // The last level's rectangle at level j (one pixel more at the
            // far edges, so odd sizes lose nothing).
            let up = 1usize << (n - 1 - j);
            let [x0, x1, y0, y1] = self.roi;
            let r = [x0 * up, x1 * up + up, y0 * up, y1 * up + up];
            let (done, rest) = self.levels.split_at_mut(j);
            let src = done.last().unwrap_or(frame);
            src.half_roi_into(&mut rest[0], r[0], r[1], r[2], r[3]);
        }
        self.small()
    }

    /// Where the next frame's pixels are needed, in the last level's
    /// coordinates `[x0, x1, y0, y1]` (clamped when used).
    pub fn set_roi(&mut self, roi: [usize; 4]) {
        self.roi = roi;
    }

    /// A point of the camera's frame in the last level (pixel centres at
    /// integers: level pixel `i` covers `2i, 2i + 1`, centre `2i + 0.5`).
    pub fn to_small(&self, p: [f32; 2]) -> [f32; 2] {
        let s = (1u32 << self.levels.len()) as f32;
        [(p[0] + 0.5) / s - 0.5, (p[1] + 0.5) / s - 0.5]
    }

    /// A point of the last level back in the camera's frame.
    pub fn to_full(&self, p: [f32; 2]) -> [f32; 2] {
        let s = (1u32 << self.levels.len()) as f32;
        [(p[0] + 0.5) * s - 0.5, (p[1] + 0.5) * s - 0.5]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: usize, h: usize, f: impl Fn(usize, usize) -> f32) -> Frame {
        Frame { width: w, height: h, data: (0..w * h).map(|i| f(i % w, i / w)).collect() }
    }

    #[test]
    fn halvings_bring_the_face_under_the_limit_and_never_enlarge() {
        assert_eq!(halvings(217.0, 200.0), 1);
        assert_eq!(halvings(185.0, 200.0), 0);
        assert_eq!(halvings(900.0, 200.0), 3);
        assert_eq!(halvings(217.0, 0.0), 0);
        for d in [50.0f32, 150.0, 201.0, 399.0, 401.0, 1000.0] {
            let k = halvings(d, 200.0);
            assert!(d / (1u32 << k) as f32 <= 200.0 || k == 4);
            assert!(k == 0 || d / (1u32 << k) as f32 > 100.0, "{d}: halved once too often");
        }
    }

    #[test]
    fn the_face_rectangle_is_the_whole_frames_pyramid_there() {
        // Odd sizes, two levels: inside the rectangle every value is the
        // whole-frame pyramid's, bit for bit.
        let src = frame(203, 157, |x, y| ((x * 7 + y * 13) % 255) as f32 + 0.25 * (x % 3) as f32);
        let whole = Octaves::new(&src, 2);
        let mut o = Octaves::new(&frame(203, 157, |_, _| 0.0), 2);
        o.set_roi([10, 30, 5, 25]);
        let small = o.shrink(&src).clone();
        let full = whole.small();
        assert_eq!((small.width, small.height), (full.width, full.height));
        for y in 5..25 {
            for x in 10..30 {
                assert_eq!(small.data[y * small.width + x], full.data[y * full.width + x], "({x}, {y})");
            }
        }
        // Outside it, the stale (here zero) values stay.
        assert_eq!(small.data[0], 0.0);
    }

    #[test]
    fn the_vector_row_is_the_scalar_formula() {
        // 23 outputs: two AVX2 blocks of eight (where the CPU has AVX2),
        // one SSE block of four, three scalar.
        let r0: Vec<f32> = (0..46).map(|i| (i as f32 * 1.37).sin() * 100.0).collect();
        let r1: Vec<f32> = (0..46).map(|i| (i as f32 * 0.71).cos() * 80.0 + 3.0).collect();
        let mut out = vec![0f32; 23];
        crate::simd::half_row(&r0, &r1, &mut out);
        for (j, &o) in out.iter().enumerate() {
            let want = 0.25 * ((r0[2 * j] + r0[2 * j + 1]) + (r1[2 * j] + r1[2 * j + 1]));
            assert_eq!(o.to_bits(), want.to_bits(), "lane {j}");
        }
    }

    #[test]
    fn points_map_there_and_back_and_a_dot_lands_where_to_small_says() {
        let src =
            frame(
                512,
                512,
                |x, y| if (200..204).contains(&x) && (100..104).contains(&y) { 255.0 } else { 0.0 },
            );
        let o = Octaves::new(&src, 2);
        let p = [123.25, 301.5];
        let q = o.to_full(o.to_small(p));
        assert!((p[0] - q[0]).abs() < 1e-3 && (p[1] - q[1]).abs() < 1e-3);
        let out = o.small();
        let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
        for (i, &v) in out.data.iter().enumerate() {
            sx += v * (i % out.width) as f32;
            sy += v * (i / out.width) as f32;
            sw += v;
        }
        let c = o.to_small([201.5, 101.5]);
        assert!(
            (sx / sw - c[0]).abs() < 1e-3 && (sy / sw - c[1]).abs() < 1e-3,
            "{:?} vs {c:?}",
            (sx / sw, sy / sw)
        );
    }
}
