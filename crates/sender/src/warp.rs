//! The head transform: an affine map from frame-1 ("canonical") coordinates to
//! the current frame, fitted robustly to rigid points.
//!
//! Matching is done in canonical coordinates (the current frame sampled back
//! through this map), so frame-1 templates stay valid when the head turns,
//! tilts or scales.

use crate::input::Frame;

/// `x' = a·x + b·y + tx`, `y' = c·x + d·y + ty`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine {
    /// Row 1, x coefficient.
    pub a: f32,
    /// Row 1, y coefficient.
    pub b: f32,
    /// Row 2, x coefficient.
    pub c: f32,
    /// Row 2, y coefficient.
    pub d: f32,
    /// Translation x.
    pub tx: f32,
    /// Translation y.
    pub ty: f32,
}

impl Default for Affine {
    fn default() -> Self {
        Affine::IDENTITY
    }
}

impl Affine {
    /// No motion.
    pub const IDENTITY: Affine = Affine { a: 1.0, b: 0.0, c: 0.0, d: 1.0, tx: 0.0, ty: 0.0 };

    /// Maps a canonical point into the frame.
    #[inline]
    pub fn apply(&self, p: [f32; 2]) -> [f32; 2] {
        [self.a * p[0] + self.b * p[1] + self.tx, self.c * p[0] + self.d * p[1] + self.ty]
    }

    /// Maps a displacement (no translation).
    #[inline]
    pub fn apply_vec(&self, v: [f32; 2]) -> [f32; 2] {
        [self.a * v[0] + self.b * v[1], self.c * v[0] + self.d * v[1]]
    }

    /// `self ∘ other`: apply `other` first.
    pub fn then_after(&self, other: &Affine) -> Affine {
        Affine {
            a: self.a * other.a + self.b * other.c,
            b: self.a * other.b + self.b * other.d,
            c: self.c * other.a + self.d * other.c,
            d: self.c * other.b + self.d * other.d,
            tx: self.a * other.tx + self.b * other.ty + self.tx,
            ty: self.c * other.tx + self.d * other.ty + self.ty,
        }
    }

    /// Full-resolution pixel coordinates to pyramid level `level` (each level
    /// halves with a 2×2 box, so centres shift by half a pixel per level).
    pub fn to_level(level: u32) -> Affine {
        let s = 1.0 / (1u32 << level) as f32;
        Affine { a: s, b: 0.0, c: 0.0, d: s, tx: 0.5 * s - 0.5, ty: 0.5 * s - 0.5 }
    }

    /// The same head map expressed between level-`level` images.
    pub fn at_level(&self, level: u32) -> Affine {
        let to = Affine::to_level(level);
        let from = to.inverse().unwrap_or(Affine::IDENTITY);
        to.then_after(self).then_after(&from)
    }

    /// The inverse map, `None` when singular.
    pub fn inverse(&self) -> Option<Affine> {
        let det = self.a * self.d - self.b * self.c;
        if det.abs() < 1e-6 || !det.is_finite() {
            return None;
        }
        let (a, b, c, d) = (self.d / det, -self.b / det, -self.c / det, self.a / det);
        Some(Affine { a, b, c, d, tx: -(a * self.tx + b * self.ty), ty: -(c * self.tx + d * self.ty) })
    }

    /// Weighted least-squares similarity (rotation, uniform scale, shift)
    /// taking `src` onto `dst`; `None` with fewer than two weighted points.
    pub fn fit_similarity(src: &[[f32; 2]], dst: &[[f32; 2]], w: &[f32]) -> Option<Affine> {
        let sw: f64 = w.iter().map(|&v| f64::from(v)).sum();
        if sw <= 1e-9 || w.iter().filter(|&&v| v > 0.0).count() < 2 {
            return None;
        }
        let mut ms = [0f64; 2];
        let mut md = [0f64; 2];
        for ((s, t), &k) in src.iter().zip(dst).zip(w) {
            let k = f64::from(k);
            ms[0] += k * f64::from(s[0]);
            ms[1] += k * f64::from(s[1]);
            md[0] += k * f64::from(t[0]);
            md[1] += k * f64::from(t[1]);
        }
        ms = [ms[0] / sw, ms[1] / sw];
        md = [md[0] / sw, md[1] / sw];
        let (mut saa, mut sab, mut sss) = (0f64, 0f64, 0f64);
        for ((s, t), &k) in src.iter().zip(dst).zip(w) {
            let k = f64::from(k);
            let (x, y) = (f64::from(s[0]) - ms[0], f64::from(s[1]) - ms[1]);
            let (u, v) = (f64::from(t[0]) - md[0], f64::from(t[1]) - md[1]);
            saa += k * (x * u + y * v);
            sab += k * (x * v - y * u);
            sss += k * (x * x + y * y);
        }
        if sss <= 1e-9 {
            return None;
        }
        let (a, b) = (saa / sss, sab / sss);
        let tx = md[0] - (a * ms[0] - b * ms[1]);
        let ty = md[1] - (b * ms[0] + a * ms[1]);
        let r = Affine { a: a as f32, b: -b as f32, c: b as f32, d: a as f32, tx: tx as f32, ty: ty as f32 };
        r.is_sane().then_some(r)
    }

    /// Rejects maps no face can produce between two video frames.
    fn is_sane(&self) -> bool {
        let s = (self.a * self.d - self.b * self.c).abs().sqrt();
        [self.a, self.b, self.c, self.d, self.tx, self.ty].iter().all(|v| v.is_finite())
            && (0.5..2.0).contains(&s)
    }

    /// Similarity fit with iteratively reweighted least squares (Tukey
    /// biweight, cutoff `cut` px), so an anchor dragged by an expression or an
    /// occluder loses its vote. Returns the map and the final weights.
    pub fn fit_robust(
        src: &[[f32; 2]],
        dst: &[[f32; 2]],
        w0: &[f32],
        cut: f32,
        weights: &mut Vec<f32>,
    ) -> Option<Affine> {
        weights.clear();
        weights.extend_from_slice(w0);
        let mut m = Affine::fit_similarity(src, dst, weights)?;
        for _ in 0..6 {
            for (k, (s, t)) in src.iter().zip(dst).enumerate() {
                let p = m.apply(*s);
                let r2 = (p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2);
                let q = 1.0 - r2 / (cut * cut);
                weights[k] = if q > 0.0 { w0[k] * q * q } else { 0.0 };
            }
            match Affine::fit_similarity(src, dst, weights) {
                Some(n) => m = n,
                None => break,
            }
        }
        Some(m)
    }
}

/// Samples a `side`×`side` patch of `frame` through `map`, centred on the
/// canonical point `centre` with canonical unit steps: `out[j*side+i]` is the
/// frame at `map(centre + (i - side/2, j - side/2))`. With the identity map
/// and an integer centre this copies pixels exactly.
pub fn sample_patch(frame: &Frame, map: &Affine, centre: [f32; 2], side: usize, out: &mut [f32]) {
    sample_rect(frame, map, centre, side, side, out);
}

/// Steps of the tabulated interpolation kernel per pixel (1/1024 px: far
/// below the precision the tracker reports).
const KSTEPS: usize = 1024;

/// Lanczos-2 weights (taps −1, 0, 1, 2) for a fractional offset `t` in 0..1,
/// from a table built once: evaluating the kernel's sines per sample would
/// cost more than the sampling.
fn kernel_table() -> &'static [[f32; 4]] {
    static TABLE: std::sync::OnceLock<Vec<[f32; 4]>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        let l = |x: f64| {
            if x.abs() < 1e-9 {
                1.0
            } else {
                let px = std::f64::consts::PI * x;
                2.0 * px.sin() * (px / 2.0).sin() / (px * px)
            }
        };
        (0..=KSTEPS)
            .map(|k| {
                let t = k as f64 / KSTEPS as f64;
                let w = [l(1.0 + t), l(t), l(1.0 - t), l(2.0 - t)];
                let s: f64 = w.iter().sum();
                w.map(|v| (v / s) as f32)
            })
            .collect()
    })
}

/// As [`sample_patch`] with a 4×4 Lanczos-2 kernel: used for templates and
/// sub-pixel refinement, where bilinear interpolation's position-dependent
/// blur biases the estimate by up to ~0.1 px (Catmull–Rom still ~0.05).
/// Interpolating: at integer positions it copies pixels exactly.
pub fn sample_patch_fine(frame: &Frame, map: &Affine, centre: [f32; 2], side: usize, out: &mut [f32]) {
    let h = (side / 2) as f32;
    let o = map.apply([centre[0] - h, centre[1] - h]);
    let (ex, ey) = ([map.a, map.c], [map.b, map.d]);
    let (w, hh) = (frame.width as isize, frame.height as isize);
    let d = &frame.data;
    let table = kernel_table();
    let corners = [
        o,
        map.apply([centre[0] + h, centre[1] + h]),
        map.apply([centre[0] + h, centre[1] - h]),
        map.apply([centre[0] - h, centre[1] + h]),
    ];
    let inside =
        corners.iter().all(|p| p[0] >= 1.0 && p[1] >= 1.0 && p[0] < (w - 3) as f32 && p[1] < (hh - 3) as f32);
    if inside {
        // 16.16 fixed point as in `sample_rect`; the top 10 fraction bits
        // index the kernel table directly.
        const ONE: f32 = 65536.0;
        let wu = frame.width;
        let (ax, ay) = ((ex[0] * ONE) as i64, (ex[1] * ONE) as i64);
        let start =
            |j: usize| (((o[0] + j as f32 * ey[0]) * ONE) as i64, ((o[1] + j as f32 * ey[1]) * ONE) as i64);
        // The whole patch eight samples at a time where the CPU can (the
        // same sums bit for bit).
        let mut starts = [(0i64, 0i64); 16];
        if side <= starts.len() {
            starts.iter_mut().enumerate().take(side).for_each(|(j, s)| *s = start(j));
            let out = &mut out[..side * side];
            if crate::simd::lanczos_rows(d, wu, table, &starts[..side], (ax, ay), out) {
                return;
            }
        }
        for j in 0..side {
            let (mut x, mut y) = start(j);
            for v in &mut out[j * side..(j + 1) * side] {
                let wx = table[((x & 0xffff) >> 6) as usize];
                let wy = table[((y & 0xffff) >> 6) as usize];
                let base = ((y >> 16) as usize - 1) * wu + (x >> 16) as usize - 1;
                // Inside the frame by the corner test above, so the 4×4
                // block is always there.
                *v = d.get(base..).and_then(|b| crate::simd::sample4x4(b, wu, &wx, &wy)).unwrap_or(0.0);
                x += ax;
                y += ay;
            }
        }
        return;
    }
    let weights = |t: f32| table[((t * KSTEPS as f32 + 0.5) as usize).min(KSTEPS)];
    for j in 0..side {
        let (rx, ry) = (o[0] + j as f32 * ey[0], o[1] + j as f32 * ey[1]);
        for i in 0..side {
            let (x, y) = (rx + i as f32 * ex[0], ry + i as f32 * ex[1]);
            let (xi, yi) = (crate::input::ffloor(x) as isize, crate::input::ffloor(y) as isize);
            let (wx, wy) = (weights(x - xi as f32), weights(y - yi as f32));
            let mut acc = 0f32;
            for (r, &wyr) in wy.iter().enumerate() {
                for (c, &wxc) in wx.iter().enumerate() {
                    acc += wyr * wxc * frame.at_clamped(xi - 1 + c as isize, yi - 1 + r as isize);
                }
            }
            out[j * side + i] = acc;
        }
    }
}

/// As [`sample_patch`] for a `sx`×`sy` rectangle (`out[j*sx+i]`).
pub fn sample_rect(frame: &Frame, map: &Affine, centre: [f32; 2], sx: usize, sy: usize, out: &mut [f32]) {
    let (hx, hy) = ((sx / 2) as f32, (sy / 2) as f32);
    let o = map.apply([centre[0] - hx, centre[1] - hy]);
    let (ex, ey) = ([map.a, map.c], [map.b, map.d]);
    let axis_aligned = map.b == 0.0 && map.c == 0.0 && map.a == 1.0 && map.d == 1.0;
    let inside = |x: f32, y: f32| {
        x >= 0.0 && y >= 0.0 && x < (frame.width - 1) as f32 && y < (frame.height - 1) as f32
    };
    let far = map.apply([centre[0] + hx, centre[1] + hy]);
    let c1 = map.apply([centre[0] + hx, centre[1] - hy]);
    let c2 = map.apply([centre[0] - hx, centre[1] + hy]);
    if axis_aligned && inside(o[0], o[1]) && inside(far[0], far[1]) {
        // Pure shift: one set of bilinear weights for the whole patch.
        // Inside the frame, so truncation is floor.
        let (x0, y0) = (o[0] as usize, o[1] as usize);
        let (fx, fy) = (o[0] - x0 as f32, o[1] - y0 as f32);
        let w = frame.width;
        let (w00, w01, w10, w11) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
        for j in 0..sy {
            let r0 = &frame.data[(y0 + j) * w + x0..(y0 + j) * w + x0 + sx + 1];
            let r1 = &frame.data[(y0 + j + 1) * w + x0..(y0 + j + 1) * w + x0 + sx + 1];
            let dst = &mut out[j * sx..(j + 1) * sx];
            for i in 0..sx {
                dst[i] = w00 * r0[i] + w01 * r0[i + 1] + w10 * r1[i] + w11 * r1[i + 1];
            }
        }
        return;
    }
    let all_inside = [o, far, c1, c2].iter().all(|p| inside(p[0], p[1]));
    if all_inside {
        // 16.16 fixed point: integer steps along the row, no float→int
        // conversion per pixel (every sampled point is ≥ 0 here).
        const ONE: f32 = 65536.0;
        let w = frame.width;
        let d = &frame.data;
        let (ax, ay) = ((ex[0] * ONE) as i64, (ex[1] * ONE) as i64);
        for j in 0..sy {
            let mut x = ((o[0] + j as f32 * ey[0]) * ONE) as i64;
            let mut y = ((o[1] + j as f32 * ey[1]) * ONE) as i64;
            let row = &mut out[j * sx..(j + 1) * sx];
            let done = crate::simd::bilinear_row(d, w, (x, y), (ax, ay), row);
            x += done as i64 * ax;
            y += done as i64 * ay;
            for v in &mut row[done..] {
                let (xi, yi) = ((x >> 16) as usize, (y >> 16) as usize);
                let fx = (x & 0xffff) as f32 * (1.0 / ONE);
                let fy = (y & 0xffff) as f32 * (1.0 / ONE);
                let k = yi * w + xi;
                let (p00, p01, p10, p11) = (d[k], d[k + 1], d[k + w], d[k + w + 1]);
                let top = p00 + fx * (p01 - p00);
                let bot = p10 + fx * (p11 - p10);
                *v = top + fy * (bot - top);
                x += ax;
                y += ay;
            }
        }
        return;
    }
    for j in 0..sy {
        let rx = o[0] + j as f32 * ey[0];
        let ry = o[1] + j as f32 * ey[1];
        for (i, v) in out[j * sx..(j + 1) * sx].iter_mut().enumerate() {
            *v = frame.bilinear(rx + i as f32 * ex[0], ry + i as f32 * ex[1]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn similarity_fit_recovers_map_and_rejects_outlier() {
        let truth = Affine { a: 0.98, b: -0.05, c: 0.05, d: 0.98, tx: 3.0, ty: -2.0 };
        let src: Vec<[f32; 2]> =
            (0..10).map(|i| [100.0 + 13.0 * i as f32, 200.0 + 7.0 * (i * i % 5) as f32]).collect();
        let mut dst: Vec<[f32; 2]> = src.iter().map(|p| truth.apply(*p)).collect();
        dst[3][1] += 25.0;
        let mut w = Vec::new();
        let m = Affine::fit_robust(&src, &dst, &[1.0; 10], 3.0, &mut w).unwrap();
        for (s, t) in src.iter().zip(&dst).skip(4) {
            let p = m.apply(*s);
            assert!((p[0] - t[0]).abs() < 1e-2 && (p[1] - t[1]).abs() < 1e-2);
        }
        assert_eq!(w[3], 0.0);
        let inv = m.inverse().unwrap();
        let back = inv.apply(m.apply([5.0, 7.0]));
        assert!((back[0] - 5.0).abs() < 1e-3 && (back[1] - 7.0).abs() < 1e-3);
    }
}
