//! The keyframe a stream sends for texture mode: a JPEG of the face
//! region of the neutral frame, not the whole frame, at the best quality
//! that fits a byte budget — the receiver only ever samples the face.

use fap::FcpSet;
use fap::packet::KeyframeImage;
use image::DynamicImage;
use thiserror::Error;

/// The keyframe budget the README's fidelity numbers were measured at.
pub const KEYFRAME_BUDGET: usize = 8 * 1024;

/// The crop reaches this far (× the inter-ocular distance) beyond the
/// neutral FCPs' bounding box: the fidelity mask's dilation (0.1 IOD), the
/// face's motion and the renderer's filter all stay inside.
pub const MARGIN_IOD: f32 = 0.35;

/// JPEG qualities tried, best first, at each scale.
const QUALITIES: [u8; 6] = [90, 85, 80, 72, 64, 55];
/// Scales of the crop tried, largest first, when no quality fits.
const SCALES: [f32; 5] = [1.0, 0.85, 0.7, 0.55, 0.4];

/// Why no keyframe could be made.
#[derive(Debug, Error)]
pub enum KeyframeError {
    /// The neutral points do not lie in the image.
    #[error("keyframe: the face ({0:?}) is not inside the {1}×{2} image")]
    Outside([u32; 4], u32, u32),
    /// JPEG encoding failed.
    #[error("keyframe: {0}")]
    Jpeg(#[from] image::ImageError),
    /// Not even the smallest crop fits the budget.
    #[error("keyframe: the smallest face crop takes {0} bytes, over the {1}-byte budget")]
    TooBig(usize, usize),
}

/// The source-frame rectangle (x, y, w, h) the keyframe of `neutral` covers.
pub fn face_rect(neutral: &FcpSet, width: u32, height: u32) -> [u32; 4] {
    let margin = MARGIN_IOD * fap::schema::iod(neutral).max(1.0);
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for p in neutral.iter().filter(|p| p[0].is_finite() && p[1].is_finite()) {
        (x0, y0, x1, y1) = (x0.min(p[0]), y0.min(p[1]), x1.max(p[0]), y1.max(p[1]));
    }
    let clamp = |v: f32, hi: u32| v.clamp(0.0, hi as f32) as u32;
    let (l, t) = (clamp((x0 - margin).floor(), width), clamp((y0 - margin).floor(), height));
    let (r, b) = (clamp((x1 + margin).ceil(), width), clamp((y1 + margin).ceil(), height));
    [l, t, r.saturating_sub(l), b.saturating_sub(t)]
}

/// The face crop of `frame` (the neutral frame) as a JPEG of at most
/// `budget` bytes: the best quality at full resolution that fits, else
/// the same at smaller scales (the receiver scales it back to the rect).
pub fn face_keyframe(
    frame: &DynamicImage,
    neutral: &FcpSet,
    budget: usize,
) -> Result<KeyframeImage, KeyframeError> {
    let (w, h) = (frame.width(), frame.height());
    let rect = face_rect(neutral, w, h);
    if rect[2] == 0 || rect[3] == 0 {
        return Err(KeyframeError::Outside(rect, w, h));
    }
    let crop = frame.crop_imm(rect[0], rect[1], rect[2], rect[3]);
    // Grey sources stay grey: a third of the bytes for the same picture.
    let crop = if frame.color().has_color() { crop } else { DynamicImage::ImageLuma8(crop.to_luma8()) };
    let mut smallest = usize::MAX;
    for s in SCALES {
        let img = if s == 1.0 {
            crop.clone()
        } else {
            let (sw, sh) = (((rect[2] as f32) * s).round().max(1.0), ((rect[3] as f32) * s).round().max(1.0));
            crop.resize_exact(sw as u32, sh as u32, image::imageops::FilterType::Triangle)
        };
        for q in QUALITIES {
            let mut jpeg = Vec::new();
            img.write_with_encoder(image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, q))?;
            if jpeg.len() <= budget {
                return Ok(KeyframeImage { rect, jpeg });
            }
            smallest = smallest.min(jpeg.len());
        }
    }
    Err(KeyframeError::TooBig(smallest, budget))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sample_face_fits_the_budget_and_covers_the_points() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");
        let t =
            fap::Tracks::from_json(&std::fs::read_to_string(format!("{dir}/fcp_gt.json")).unwrap()).unwrap();
        let img = image::open(format!("{dir}/frames/000001.jpg")).unwrap();
        let k = face_keyframe(&img, &t.frames[0], KEYFRAME_BUDGET).unwrap();
        assert!(k.jpeg.len() <= KEYFRAME_BUDGET, "{} bytes", k.jpeg.len());
        let [x, y, w, h] = k.rect;
        assert!(w < img.width() || h < img.height(), "a crop, not the frame: {:?}", k.rect);
        for p in &t.frames[0] {
            assert!(p[0] >= x as f32 && p[0] <= (x + w) as f32 && p[1] >= y as f32 && p[1] <= (y + h) as f32);
        }
        assert!(matches!(face_keyframe(&img, &t.frames[0], 100), Err(KeyframeError::TooBig(..))));
    }
}
