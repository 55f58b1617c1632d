//! Image fidelity over a face region: PSNR and SSIM (Gaussian 11x11,
//! sigma 1.5, the usual constants) on grey levels, restricted to a mask such
//! as the dilated convex hull of the FCPs. Used by `salam bench fidelity`
//! to compare texture-mode renders and H.264 against the real frames.

use fap::Point;

/// A grey image as plain bytes, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Gray<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height` grey levels.
    pub data: &'a [u8],
}

/// A pixel mask with its bounding box (so metrics only touch the region).
#[derive(Debug, Clone, PartialEq)]
pub struct Mask {
    /// Width of the frame.
    pub width: usize,
    /// Height of the frame.
    pub height: usize,
    /// One flag per pixel.
    pub on: Vec<bool>,
    /// Inclusive-exclusive box `[x0, y0, x1, y1]` around the set pixels.
    pub bbox: [usize; 4],
}

/// Convex hull (monotone chain), counter-clockwise on screen.
pub fn convex_hull(points: &[Point]) -> Vec<Point> {
    let mut p: Vec<Point> = points.iter().copied().filter(|q| q.iter().all(|v| v.is_finite())).collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: Point, a: Point, b: Point| (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
    let mut hull: Vec<Point> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Point>> =
            if pass == 0 { Box::new(p.iter()) } else { Box::new(p.iter().rev()) };
        for &q in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
                hull.pop();
            }
            hull.push(q);
        }
        hull.pop();
    }
    hull
}

impl Mask {
    /// Pixels within `dilate` px of the convex hull of `points`.
    pub fn hull(points: &[Point], dilate: f32, width: usize, height: usize) -> Mask {
        let hull = convex_hull(points);
        let mut on = vec![false; width * height];
        let (mut x0, mut y0, mut x1, mut y1) = (width, height, 0, 0);
        if hull.len() >= 3 {
            let lo = hull.iter().fold([f32::MAX; 2], |m, p| [m[0].min(p[0]), m[1].min(p[1])]);
            let hi = hull.iter().fold([f32::MIN; 2], |m, p| [m[0].max(p[0]), m[1].max(p[1])]);
            let bx0 = (lo[0] - dilate).floor().max(0.0) as usize;
            let by0 = (lo[1] - dilate).floor().max(0.0) as usize;
            let bx1 = ((hi[0] + dilate).ceil().max(0.0) as usize + 1).min(width);
            let by1 = ((hi[1] + dilate).ceil().max(0.0) as usize + 1).min(height);
            for y in by0..by1 {
                for x in bx0..bx1 {
                    let q = [x as f32, y as f32];
                    // Inside a convex CCW polygon dilated by d: every edge's signed distance <= d.
                    let inside = (0..hull.len()).all(|k| {
                        let a = hull[k];
                        let b = hull[(k + 1) % hull.len()];
                        let e = [b[0] - a[0], b[1] - a[1]];
                        let l = (e[0] * e[0] + e[1] * e[1]).sqrt().max(1e-6);
                        let s = (e[0] * (q[1] - a[1]) - e[1] * (q[0] - a[0])) / l;
                        s >= -dilate
                    });
                    if inside {
                        on[y * width + x] = true;
                        x0 = x0.min(x);
                        y0 = y0.min(y);
                        x1 = x1.max(x + 1);
                        y1 = y1.max(y + 1);
                    }
                }
            }
        }
        if x0 >= x1 {
            (x0, y0, x1, y1) = (0, 0, 0, 0);
        }
        Mask { width, height, on, bbox: [x0, y0, x1, y1] }
    }

    /// Number of pixels in the mask.
    pub fn count(&self) -> usize {
        self.on.iter().filter(|&&b| b).count()
    }
}

/// PSNR in dB over the mask (infinite for identical images).
pub fn psnr(a: &Gray, b: &Gray, mask: &Mask) -> f64 {
    let (mut se, mut n) = (0.0f64, 0usize);
    for (i, &m) in mask.on.iter().enumerate() {
        if m {
            let d = f64::from(a.data[i]) - f64::from(b.data[i]);
            se += d * d;
            n += 1;
        }
    }
    if n == 0 || se == 0.0 {
        return f64::INFINITY;
    }
    10.0 * (255.0f64 * 255.0 / (se / n as f64)).log10()
}

/// Mean SSIM over the mask (Wang et al. 2004 constants, Gaussian window).
pub fn ssim(a: &Gray, b: &Gray, mask: &Mask) -> f64 {
    let [bx0, by0, bx1, by1] = mask.bbox;
    if bx1 <= bx0 || by1 <= by0 {
        return f64::NAN;
    }
    const R: usize = 5;
    let g: Vec<f32> = (0..=2 * R)
        .map(|i| {
            let d = i as f32 - R as f32;
            (-(d * d) / (2.0 * 1.5 * 1.5)).exp()
        })
        .collect();
    let gs: f32 = g.iter().sum();
    let g: Vec<f32> = g.iter().map(|v| v / gs).collect();
    // Work on the box grown by the window radius (clamped to the frame).
    let x0 = bx0.saturating_sub(R);
    let y0 = by0.saturating_sub(R);
    let x1 = (bx1 + R).min(mask.width);
    let y1 = (by1 + R).min(mask.height);
    let (w, h) = (x1 - x0, y1 - y0);
    let mut maps = vec![vec![0f32; w * h]; 5];
    for y in 0..h {
        for x in 0..w {
            let i = (y + y0) * mask.width + x + x0;
            let (p, q) = (f32::from(a.data[i]), f32::from(b.data[i]));
            let j = y * w + x;
            maps[0][j] = p;
            maps[1][j] = q;
            maps[2][j] = p * p;
            maps[3][j] = q * q;
            maps[4][j] = p * q;
        }
    }
    let mut tmp = vec![0f32; w * h];
    for m in maps.iter_mut() {
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (k, gk) in g.iter().enumerate() {
                    let xx = (x + k).saturating_sub(R).min(w - 1);
                    s += gk * m[y * w + xx];
                }
                tmp[y * w + x] = s;
            }
        }
        for y in 0..h {
            for x in 0..w {
                let mut s = 0.0;
                for (k, gk) in g.iter().enumerate() {
                    let yy = (y + k).saturating_sub(R).min(h - 1);
                    s += gk * tmp[yy * w + x];
                }
                m[y * w + x] = s;
            }
        }
    }
    let (c1, c2) = ((0.01f32 * 255.0).powi(2), (0.03f32 * 255.0).powi(2));
    let (mut sum, mut n) = (0.0f64, 0usize);
    for y in by0..by1 {
        for x in bx0..bx1 {
            if !mask.on[y * mask.width + x] {
                continue;
            }
            let j = (y - y0) * w + (x - x0);
            let (mx, my) = (maps[0][j], maps[1][j]);
            let vx = maps[2][j] - mx * mx;
            let vy = maps[3][j] - my * my;
            let cxy = maps[4][j] - mx * my;
            let s = ((2.0 * mx * my + c1) * (2.0 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2));
            sum += f64::from(s);
            n += 1;
        }
    }
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_images_score_perfectly_and_noise_lowers_ssim() {
        let (w, h) = (64, 48);
        let a: Vec<u8> = (0..w * h).map(|i| (2 * (i % w) + i / w) as u8).collect();
        let mut b = a.clone();
        for (i, v) in b.iter_mut().enumerate() {
            if i % 3 == 0 {
                *v = v.saturating_add(40);
            }
        }
        let m = Mask::hull(&[[10.0, 10.0], [50.0, 12.0], [30.0, 40.0]], 2.0, w, h);
        assert!(m.count() > 500);
        let ga = Gray { width: w, height: h, data: &a };
        let gb = Gray { width: w, height: h, data: &b };
        assert!(psnr(&ga, &ga, &m).is_infinite());
        assert!((ssim(&ga, &ga, &m) - 1.0).abs() < 1e-4);
        let s = ssim(&ga, &gb, &m);
        assert!(s < 0.8, "ssim {s}");
        let p = psnr(&ga, &gb, &m);
        assert!(p > 10.0 && p < 30.0, "psnr {p}");
    }
}
