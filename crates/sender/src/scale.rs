//! Face-size normalisation: the default tracker works on frames scaled so
//! that the face has one inter-ocular distance whatever the camera gives.
//!
//! The tracker's 11×11 templates (the seed paper's), its search radii and
//! its robust cutoffs are in pixels. On a face 100–120 px between the outer
//! eye corners (the synthetic clips, Cohn–Kanade footage) an 11×11 window
//! holds a lip corner with its surroundings; on a phone camera's 200 px face
//! it holds a patch of skin with a bit of edge, which matches almost as well
//! anywhere along that edge. Scaling the frame down to a fixed face size —
//! never up — gives every face the same anatomical templates and reaches,
//! and makes large faces cheaper to track. Measured on the real clips
//! before building this (frames resized outside the tracker): mean NME
//! 2.66 → 2.51 % at 130 px, the nose tip on lp_d3 4.19 → 2.17 %. Inside
//! the tracker, with the clips' resized copies in the tuning split, both
//! halves choose it (140 px), but it is off by default: this pass costs
//! more than the whole tracker on a 217 px face, and a few clips' failed
//! frames rise ([`crate::Params::face_iod`]).

use crate::input::Frame;

/// Area (box-filter) resampling by one fixed factor, with the filter taps
/// computed once: each output pixel is the mean of the input it covers, so
/// downscaling does not alias.
#[derive(Debug, Clone)]
pub struct Resampler {
    /// Output pixels per input pixel (≤ 1).
    pub s: f32,
    cols: Taps,
    rows: Taps,
    tmp: Vec<f32>,
}

#[derive(Debug, Clone)]
struct Taps {
    /// Input size.
    len: usize,
    /// Output size.
    n: usize,
    /// Taps per output pixel.
    k: usize,
    /// First input index per output pixel.
    start: Vec<usize>,
    /// `k` weights per output pixel (summing to 1).
    w: Vec<f32>,
}

impl Taps {
    fn new(len: usize, s: f32) -> Taps {
        let n = ((len as f32 * s).round() as usize).max(1);
        let inv = len as f64 / n as f64; // input pixels per output pixel
        // Taps a footprint of `inv` input pixels can touch; at least four,
        // so the usual factors share one unrolled loop.
        let k = (inv.ceil() as usize + 1).max(4);
        let mut start = Vec::with_capacity(n);
        let mut w = vec![0f32; n * k];
        for j in 0..n {
            let (a, b) = (j as f64 * inv, (j as f64 + 1.0) * inv);
            let i0 = (a.floor() as usize).min(len - 1);
            start.push(i0);
            for t in 0..k {
                let i = i0 + t;
                if i >= len {
                    break;
                }
                let overlap = (b.min(i as f64 + 1.0) - a.max(i as f64)).max(0.0);
                w[j * k + t] = (overlap / inv) as f32;
            }
        }
        Taps { len, n, k, start, w }
    }
}

impl Resampler {
    /// A resampler of `width`×`height` frames by the factor `s` (0 < s ≤ 1).
    pub fn new(width: usize, height: usize, s: f32) -> Resampler {
        let s = s.clamp(1e-3, 1.0);
        Resampler { s, cols: Taps::new(width, s), rows: Taps::new(height, s), tmp: Vec::new() }
    }

    /// Scales `src` into `out` (resized as needed).
    pub fn resize(&mut self, src: &Frame, out: &mut Frame) {
        let (w, h) = (self.cols.n, self.rows.n);
        self.resize_roi(src, out, [0, w, 0, h]);
    }

    /// As [`Resampler::resize`], computing only the output rectangle
    /// `[x0, x1, y0, y1]` (the face: the tracker reads nothing else, and
    /// the pass is memory-bound); `out` keeps stale values elsewhere.
    /// Rows first: each output row is a weighted sum of input row spans,
    /// which vectorises; the gathering horizontal pass then runs on the
    /// fewer output rows.
    pub fn resize_roi(&mut self, src: &Frame, out: &mut Frame, [x0, x1, y0, y1]: [usize; 4]) {
        let (cw, rh) = (&self.cols, &self.rows);
        let (w, h, sw) = (cw.n, rh.n, src.width);
        if out.width != w || out.height != h {
            out.width = w;
            out.height = h;
            out.data.clear();
            out.data.resize(w * h, 0.0);
        }
        let (x1, y1) = (x1.min(w), y1.min(h));
        let (x0, y0) = (x0.min(x1), y0.min(y1));
        if x0 == x1 || y0 == y1 {
            return;
        }
        // Input columns the output columns x0..x1 read.
        let c0 = cw.start[x0];
        let c1 = (cw.start[x1 - 1] + cw.k).min(sw);
        let span = c1 - c0;
        // Padded by the taps that run past the last input column (weight 0).
        self.tmp.clear();
        self.tmp.resize(span + cw.k, 0.0);
        for j in y0..y1 {
            self.tmp.fill(0.0);
            let i0 = rh.start[j];
            for t in 0..rh.k {
                let (i, wt) = (i0 + t, rh.w[j * rh.k + t]);
                if i >= src.height || wt == 0.0 {
                    continue;
                }
                for (o, v) in self.tmp.iter_mut().zip(&src.data[i * sw + c0..i * sw + c1]) {
                    *o += wt * v;
                }
            }
            let orow = &mut out.data[j * w + x0..j * w + x1];
            if cw.k == 4 {
                // The common case (factors 1/3..1/2 and beyond): a fixed
                // four-tap dot product the compiler unrolls; `tmp` is padded.
                let tmp = &self.tmp;
                let starts = &cw.start[x0..x1];
                for ((o, &i0), t) in orow.iter_mut().zip(starts).zip(cw.w[x0 * 4..x1 * 4].chunks_exact(4)) {
                    if let Some(v) = tmp.get(i0 - c0..).and_then(|v| v.first_chunk::<4>()) {
                        *o = (v[0] * t[0] + v[1] * t[1]) + (v[2] * t[2] + v[3] * t[3]);
                    }
                }
                continue;
            }
            for (jj, o) in orow.iter_mut().enumerate() {
                let x = x0 + jj;
                let i0 = cw.start[x] - c0;
                let taps = &cw.w[x * cw.k..(x + 1) * cw.k];
                *o = self.tmp[i0..i0 + cw.k].iter().zip(taps).map(|(v, t)| v * t).sum();
            }
        }
    }

    /// A point of the input frame in the output frame (pixel centres at integers).
    pub fn to_small(&self, p: [f32; 2]) -> [f32; 2] {
        let (sx, sy) = self.factors();
        [(p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5]
    }

    /// A point of the output frame back in the input frame.
    pub fn to_full(&self, p: [f32; 2]) -> [f32; 2] {
        let (sx, sy) = self.factors();
        [(p[0] + 0.5) / sx - 0.5, (p[1] + 0.5) / sy - 0.5]
    }

    /// The exact factors per axis (the output sizes are rounded).
    fn factors(&self) -> (f32, f32) {
        let f = |t: &Taps| t.n as f32 / t.len as f32;
        (f(&self.cols), f(&self.rows))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: usize, h: usize, f: impl Fn(usize, usize) -> f32) -> Frame {
        Frame { width: w, height: h, data: (0..w * h).map(|i| f(i % w, i / w)).collect() }
    }

    #[test]
    fn a_flat_frame_stays_flat_and_means_are_kept() {
        let mut r = Resampler::new(640, 490, 130.0 / 217.0);
        let mut out = Frame { width: 0, height: 0, data: Vec::new() };
        r.resize(&frame(640, 490, |_, _| 77.0), &mut out);
        assert_eq!((out.width, out.height), (383, 294));
        assert!(out.data.iter().all(|v| (v - 77.0).abs() < 1e-3));
        // Area filtering keeps the mean of any pattern.
        let src = frame(640, 490, |x, y| ((x * 7 + y * 13) % 255) as f32);
        r.resize(&src, &mut out);
        let mean = |f: &Frame| f.data.iter().map(|&v| f64::from(v)).sum::<f64>() / f.data.len() as f64;
        assert!((mean(&src) - mean(&out)).abs() < 0.5, "{} vs {}", mean(&src), mean(&out));
    }

    #[test]
    fn a_factor_of_one_half_is_the_two_by_two_box() {
        let src = frame(64, 48, |x, y| (x * 3 + y * 5) as f32);
        let mut half = Frame { width: 0, height: 0, data: Vec::new() };
        src.half_into(&mut half);
        let mut out = half.clone();
        Resampler::new(64, 48, 0.5).resize(&src, &mut out);
        assert_eq!((out.width, out.height), (half.width, half.height));
        for (a, b) in out.data.iter().zip(&half.data) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
    }

    #[test]
    fn points_map_there_and_back() {
        let r = Resampler::new(512, 512, 0.7);
        let p = [123.25, 301.5];
        let q = r.to_full(r.to_small(p));
        assert!((p[0] - q[0]).abs() < 1e-3 && (p[1] - q[1]).abs() < 1e-3);
        // A bright dot lands where to_small says.
        let src =
            frame(
                512,
                512,
                |x, y| if (200..202).contains(&x) && (100..102).contains(&y) { 255.0 } else { 0.0 },
            );
        let mut out = Frame { width: 0, height: 0, data: Vec::new() };
        let mut rr = r.clone();
        rr.resize(&src, &mut out);
        let (mut sx, mut sy, mut sw) = (0.0, 0.0, 0.0);
        for (i, &v) in out.data.iter().enumerate() {
            sx += v * (i % out.width) as f32;
            sy += v * (i / out.width) as f32;
            sw += v;
        }
        let c = r.to_small([200.5, 100.5]);
        assert!(
            (sx / sw - c[0]).abs() < 0.3 && (sy / sw - c[1]).abs() < 0.3,
            "{:?} vs {c:?}",
            (sx / sw, sy / sw)
        );
    }
}
