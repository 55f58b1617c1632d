//! The triangle rasteriser: edge functions in 24.8 fixed point (exact, so
//! triangles that share an edge partition its pixels with the top-left rule
//! and never leave seams), four rotated-grid samples per pixel for
//! anti-aliasing, a per-row span so big triangles do not walk their whole
//! bounding box, and a fast path for pixels wholly inside.
//!
//! Colour is accumulated as `sum(colour * samples)` in `u16` per channel and
//! resolved by dividing by 4, so no per-pixel allocation or float blending.

use fap::Point;
use image::RgbImage;

/// Fixed-point sub-pixel units per pixel.
const ONE: i64 = 256;
/// Rotated-grid sample offsets from the pixel centre, in 1/256 px.
const SAMPLES: [(i64, i64); 4] = [(-32, -96), (96, -32), (32, 96), (-96, 32)];
/// Coordinates beyond this many pixels are clamped (keeps i64 products safe).
const LIMIT: f32 = 60_000.0;

/// A colour accumulation buffer of `width` x `height` pixels.
#[derive(Debug, Clone)]
pub struct Accum {
    width: usize,
    height: usize,
    data: Vec<[u16; 3]>,
}

impl Accum {
    /// A cleared buffer.
    pub fn new(width: u32, height: u32) -> Self {
        let (w, h) = (width as usize, height as usize);
        Accum { width: w, height: h, data: vec![[0; 3]; w * h] }
    }

    /// Resolves the samples into an image (4 samples make a full pixel).
    pub fn to_image(&self) -> RgbImage {
        let mut img = RgbImage::new(self.width as u32, self.height as u32);
        for (px, acc) in img.as_mut().chunks_exact_mut(3).zip(&self.data) {
            for c in 0..3 {
                px[c] = ((u32::from(acc[c]) + 2) / 4).min(255) as u8;
            }
        }
        img
    }

    /// Fills triangle `v` (either orientation), calling `shade(x, y)` once
    /// per touched pixel with the pixel centre; the colour is weighted by the
    /// number of the pixel's samples inside.
    pub fn fill<F: FnMut(f32, f32) -> [u8; 3]>(&mut self, v: [Point; 3], mut shade: F) {
        if v.iter().flatten().any(|c| !c.is_finite()) {
            return;
        }
        let fx = |p: Point| {
            [
                (p[0].clamp(-LIMIT, LIMIT) * ONE as f32).round() as i64,
                (p[1].clamp(-LIMIT, LIMIT) * ONE as f32).round() as i64,
            ]
        };
        let mut p = v.map(fx);
        let area = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
        if area == 0 {
            return;
        }
        if area < 0 {
            p.swap(1, 2);
        }
        // Edge k runs from p[k] to p[k+1]; inside is E > 0 (E >= 0 on top-left edges).
        let mut dx = [0i64; 3];
        let mut dy = [0i64; 3];
        let mut bias = [0i64; 3];
        let mut lo = [0i64; 3];
        let mut hi = [0i64; 3];
        for k in 0..3 {
            let (a, b) = (p[k], p[(k + 1) % 3]);
            dx[k] = -(b[1] - a[1]);
            dy[k] = b[0] - a[0];
            bias[k] = i64::from(dx[k] > 0 || (dx[k] == 0 && dy[k] > 0));
            let offs = SAMPLES.map(|(ox, oy)| dx[k] * ox + dy[k] * oy);
            lo[k] = offs.iter().copied().min().unwrap_or(0);
            hi[k] = offs.iter().copied().max().unwrap_or(0);
        }
        let minx = p.iter().map(|q| q[0]).min().unwrap_or(0);
        let maxx = p.iter().map(|q| q[0]).max().unwrap_or(0);
        let miny = p.iter().map(|q| q[1]).min().unwrap_or(0);
        let maxy = p.iter().map(|q| q[1]).max().unwrap_or(0);
        let (w, h) = (self.width as i64, self.height as i64);
        let x0 = ((minx - ONE / 2).div_euclid(ONE)).max(0);
        let x1 = ((maxx + ONE / 2).div_euclid(ONE) + 1).min(w);
        let y0 = ((miny - ONE / 2).div_euclid(ONE)).max(0);
        let y1 = ((maxy + ONE / 2).div_euclid(ONE) + 1).min(h);
        if x0 >= x1 || y0 >= y1 {
            return;
        }
        for y in y0..y1 {
            let py = y * ONE;
            // E_k at (x = 0, y) for the pixel centre.
            let mut e_row = [0i64; 3];
            let (mut sx0, mut sx1) = (x0, x1);
            for k in 0..3 {
                let a = p[k];
                e_row[k] = dx[k] * (0 - a[0]) + dy[k] * (py - a[1]);
                // Pixels that can hold a covered sample satisfy E(x) + hi + bias > 0.
                let step = dx[k] * ONE;
                let need = -(e_row[k] + hi[k] + bias[k]); // step * x > need
                if step > 0 {
                    sx0 = sx0.max(need.div_euclid(step) + 1);
                } else if step < 0 {
                    // x < need / step (dividing by a negative flips the inequality)
                    let lim = (-need).div_euclid(-step);
                    let lim = if (-need).rem_euclid(-step) == 0 { lim - 1 } else { lim };
                    sx1 = sx1.min(lim + 1);
                } else if need >= 0 {
                    sx1 = sx0;
                }
            }
            if sx0 >= sx1 {
                continue;
            }
            let row = (y as usize) * self.width;
            let mut e = [0i64; 3];
            for k in 0..3 {
                e[k] = e_row[k] + dx[k] * ONE * sx0;
            }
            for x in sx0..sx1 {
                let full = (0..3).all(|k| e[k] + lo[k] + bias[k] > 0);
                let n = if full {
                    4
                } else {
                    SAMPLES
                        .iter()
                        .filter(|(ox, oy)| (0..3).all(|k| e[k] + dx[k] * ox + dy[k] * oy + bias[k] > 0))
                        .count() as u16
                };
                if n > 0 {
                    let c = shade(x as f32, y as f32);
                    let acc = &mut self.data[row + x as usize];
                    for ch in 0..3 {
                        acc[ch] = acc[ch].saturating_add(u16::from(c[ch]) * n);
                    }
                }
                for k in 0..3 {
                    e[k] += dx[k] * ONE;
                }
            }
        }
    }
}

/// Blends an anti-aliased line of width ~1.2 px into `img` (for wireframes
/// and markers): a splat every half pixel with bilinear weights.
pub fn line(img: &mut RgbImage, a: Point, b: Point, colour: [u8; 3], alpha: f32) {
    let d = [b[0] - a[0], b[1] - a[1]];
    let l = (d[0] * d[0] + d[1] * d[1]).sqrt();
    if !l.is_finite() || l > 1e5 {
        return;
    }
    let steps = (l * 2.0).ceil().max(1.0) as usize;
    for i in 0..=steps {
        let t = i as f32 / steps as f32;
        splat(img, [a[0] + d[0] * t, a[1] + d[1] * t], colour, alpha * 0.6);
    }
}

/// Blends `colour` at a sub-pixel position over the 2x2 nearest pixels.
pub fn splat(img: &mut RgbImage, p: Point, colour: [u8; 3], alpha: f32) {
    let (x0, y0) = (p[0].floor(), p[1].floor());
    let (fx, fy) = (p[0] - x0, p[1] - y0);
    for (ox, oy, w) in
        [(0, 0, (1.0 - fx) * (1.0 - fy)), (1, 0, fx * (1.0 - fy)), (0, 1, (1.0 - fx) * fy), (1, 1, fx * fy)]
    {
        let (x, y) = (x0 as i64 + ox, y0 as i64 + oy);
        if x < 0 || y < 0 || x >= i64::from(img.width()) || y >= i64::from(img.height()) {
            continue;
        }
        let a = (w * alpha).clamp(0.0, 1.0);
        let px = img.get_pixel_mut(x as u32, y as u32);
        for c in 0..3 {
            px[c] = (f32::from(px[c]) * (1.0 - a) + f32::from(colour[c]) * a).round() as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shared_edges_leave_no_seams_or_overlaps() {
        // Two triangles forming a square, split along an odd diagonal.
        let mut acc = Accum::new(20, 20);
        let (a, b, c, d) = ([2.3, 1.7], [17.6, 2.2], [16.9, 18.1], [1.4, 17.3]);
        acc.fill([a, b, c], |_, _| [100, 0, 0]);
        acc.fill([a, c, d], |_, _| [100, 0, 0]);
        let img = acc.to_image();
        // Every pixel strictly inside the square is exactly 100: no seam.
        for y in 4..16 {
            for x in 4..16 {
                assert_eq!(img.get_pixel(x, y)[0], 100, "pixel {x},{y}");
            }
        }
    }

    #[test]
    fn edges_are_antialiased_and_area_is_right() {
        let mut acc = Accum::new(40, 40);
        acc.fill([[5.0, 5.0], [35.0, 5.3], [5.2, 33.0]], |_, _| [200, 200, 200]);
        let img = acc.to_image();
        let partial = img.pixels().filter(|p| p[0] > 0 && p[0] < 200).count();
        assert!(partial > 20, "expected grey edge pixels, got {partial}");
        let sum: f64 = img.pixels().map(|p| f64::from(p[0]) / 200.0).sum();
        let area = 0.5 * 30.0 * 28.0;
        assert!((sum - area).abs() < 0.02 * area, "coverage {sum} vs area {area}");
    }

    #[test]
    fn nonsense_coordinates_do_not_panic() {
        let mut acc = Accum::new(10, 10);
        acc.fill([[f32::NAN, 0.0], [1.0, 1.0], [2.0, 0.0]], |_, _| [1, 1, 1]);
        acc.fill([[-1e30, -1e30], [1e30, 0.0], [0.0, 1e30]], |_, _| [1, 1, 1]);
        acc.fill([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]], |_, _| [1, 1, 1]);
    }
}
