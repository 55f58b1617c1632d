//! The picture strip of a sequence: a few frames across, the original
//! above the cartoon and the texture-mode render of the decoded stream —
//! what a viewer would see, at a glance.

use image::imageops::{self, FilterType};
use image::{DynamicImage, GrayImage, Rgb, RgbImage};
use receiver::Player;

/// Frames across the strip.
pub const COLUMNS: usize = 5;
/// Height of each thumbnail, px.
pub const THUMB_HEIGHT: u32 = 120;
const GAP: u32 = 4;

/// Evenly spaced frame indices (first and last included).
pub fn picks(frames: usize, columns: usize) -> Vec<usize> {
    if frames == 0 {
        return vec![];
    }
    let c = columns.clamp(1, frames);
    if c == 1 {
        return vec![0];
    }
    (0..c).map(|i| i * (frames - 1) / (c - 1)).collect()
}

fn thumb(img: &RgbImage, crop: [u32; 4]) -> RgbImage {
    let [x, y, w, h] = crop;
    let c = imageops::crop_imm(img, x, y, w.max(1), h.max(1)).to_image();
    let tw = (f64::from(c.width()) * f64::from(THUMB_HEIGHT) / f64::from(c.height().max(1))).round() as u32;
    imageops::resize(&c, tw.max(1), THUMB_HEIGHT, FilterType::Triangle)
}

/// Rows: `originals`, `cartoon` and `texture` renders of `decoded`, at the
/// frames `picks` gives, each cropped to the face box `crop` ([x, y, w, h]).
pub fn strip(
    originals: &[GrayImage],
    decoded: &[fap::FcpSet],
    cartoon: &Player,
    texture: &Player,
    crop: [u32; 4],
) -> RgbImage {
    let ks = picks(originals.len().min(decoded.len()), COLUMNS);
    let rows: Vec<Vec<RgbImage>> = vec![
        ks.iter().map(|&k| thumb(&DynamicImage::ImageLuma8(originals[k].clone()).to_rgb8(), crop)).collect(),
        ks.iter().map(|&k| thumb(&cartoon.render(&decoded[k], None), crop)).collect(),
        ks.iter().map(|&k| thumb(&texture.render(&decoded[k], None), crop)).collect(),
    ];
    let tw = rows[0].first().map_or(1, |t| t.width());
    let n = ks.len() as u32;
    let (w, h) = (n * tw + (n + 1) * GAP, 3 * THUMB_HEIGHT + 4 * GAP);
    let mut out = RgbImage::from_pixel(w.max(1), h, Rgb([255, 255, 255]));
    for (r, row) in rows.iter().enumerate() {
        for (c, t) in row.iter().enumerate() {
            let x = GAP + c as u32 * (tw + GAP);
            let y = GAP + r as u32 * (THUMB_HEIGHT + GAP);
            imageops::overlay(&mut out, t, i64::from(x), i64::from(y));
        }
    }
    out
}

/// The face box of `points` with a margin of a quarter of the box, clamped to the frame.
pub fn face_crop(points: &fap::FcpSet, (w, h): (u32, u32)) -> [u32; 4] {
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for p in points.iter().filter(|p| p[0].is_finite() && p[1].is_finite()) {
        (x0, y0, x1, y1) = (x0.min(p[0]), y0.min(p[1]), x1.max(p[0]), y1.max(p[1]));
    }
    if x0 > x1 {
        return [0, 0, w, h];
    }
    let m = 0.25 * (x1 - x0).max(y1 - y0);
    let clamp = |v: f32, hi: u32| v.clamp(0.0, hi as f32) as u32;
    let (l, t) = (clamp(x0 - m, w), clamp(y0 - m, h));
    let (r, b) = (clamp(x1 + m, w), clamp(y1 + m, h));
    [l, t, r.saturating_sub(l).max(1), b.saturating_sub(t).max(1)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn picks_span_the_clip() {
        assert_eq!(picks(101, 5), vec![0, 25, 50, 75, 100]);
        assert_eq!(picks(3, 5), vec![0, 1, 2]);
        assert_eq!(picks(1, 5), vec![0]);
        assert!(picks(0, 5).is_empty());
    }
}
