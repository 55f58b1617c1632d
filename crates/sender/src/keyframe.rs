//! The keyframe a stream sends for texture mode: a JPEG of the whole
//! neutral frame, so the receiver warps head, hair, neck and shoulders
//! and not a face floating in black. The face keeps full detail; the rest
//! is low-passed before coding (a smooth area costs little more than its
//! DC terms), which is how the whole picture fits the face's byte budget.

use fap::FcpSet;
use fap::packet::KeyframeImage;
use image::DynamicImage;
use thiserror::Error;

/// The keyframe budget: the whole frame with the face at full detail.
pub const KEYFRAME_BUDGET: usize = 12 * 1024;

/// The sharp area reaches this far (× the inter-ocular distance) beyond
/// the neutral FCPs' bounding box: the forehead, the fidelity boxes
/// (25 % of the face height above the brows) and the face's motion stay
/// inside it.
pub const MARGIN_IOD: f32 = 0.5;

/// Width of the blend from the sharp face to the low-passed rest (× IOD),
/// so no seam shows where the detail changes.
const FEATHER_IOD: f32 = 0.25;

/// JPEG qualities tried, best first: the face's detail comes first.
const QUALITIES: [u8; 6] = [90, 85, 80, 72, 64, 55];
/// Low-pass strengths of the rest of the frame (downscale factors), the
/// mildest first, tried at each quality before a lower one.
const BLURS: [u32; 4] = [3, 4, 6, 8];
/// Scales of the whole picture tried, largest first, when nothing fits.
const SCALES: [f32; 4] = [0.85, 0.7, 0.55, 0.4];

/// Why no keyframe could be made.
#[derive(Debug, Error)]
pub enum KeyframeError {
    /// The neutral points do not lie in the image.
    #[error("keyframe: the face ({0:?}) is not inside the {1}×{2} image")]
    Outside([u32; 4], u32, u32),
    /// JPEG encoding failed.
    #[error("keyframe: {0}")]
    Jpeg(#[from] image::ImageError),
    /// Not even the smallest picture fits the budget.
    #[error("keyframe: the smallest picture takes {0} bytes, over the {1}-byte budget")]
    TooBig(usize, usize),
}

/// The source-frame rectangle (x, y, w, h) kept at full detail for `neutral`.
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

/// Whether every pixel has R = G = B.
fn is_grey(img: &image::RgbImage) -> bool {
    img.pixels().all(|p| p[0] == p[1] && p[1] == p[2])
}

/// `frame` with everything outside `face` low-passed by `factor`
/// (down and up again), blended over `feather` pixels.
fn soften(frame: &DynamicImage, face: [u32; 4], factor: u32, feather: f32) -> DynamicImage {
    let (w, h) = (frame.width(), frame.height());
    let small =
        frame.resize_exact((w / factor).max(1), (h / factor).max(1), image::imageops::FilterType::Triangle);
    let blurred = small.resize_exact(w, h, image::imageops::FilterType::Triangle);
    let mut out = frame.clone();
    let ch = usize::from(frame.color().channel_count());
    let [fx, fy, fw, fh] = face.map(|v| v as f32);
    let (sharp, soft) = (frame.as_bytes(), blurred.as_bytes());
    let dst = match &mut out {
        DynamicImage::ImageLuma8(g) => g.as_mut(),
        DynamicImage::ImageRgb8(c) => c.as_mut(),
        _ => return out,
    };
    for y in 0..h as usize {
        let dy = (fy - y as f32).max(y as f32 - (fy + fh - 1.0)).max(0.0);
        for x in 0..w as usize {
            let dx = (fx - x as f32).max(x as f32 - (fx + fw - 1.0)).max(0.0);
            let k = (1.0 - dx.hypot(dy) / feather.max(1.0)).clamp(0.0, 1.0);
            let i = (y * w as usize + x) * ch;
            for c in i..i + ch {
                dst[c] = (f32::from(soft[c]) + (f32::from(sharp[c]) - f32::from(soft[c])) * k + 0.5) as u8;
            }
        }
    }
    out
}

/// The keyframe of `frame` (the neutral frame): the whole frame as a JPEG
/// of at most `budget` bytes, the face (see [`face_rect`]) at full detail
/// and the best quality that fits with the mildest low-pass of the rest;
/// when nothing fits, the same at smaller scales (the receiver scales it
/// back to the frame). Grey sources stay grey, colour stays colour (4:2:2).
pub fn keyframe(
    frame: &DynamicImage,
    neutral: &FcpSet,
    budget: usize,
) -> Result<KeyframeImage, KeyframeError> {
    let (w, h) = (frame.width(), frame.height());
    let face = face_rect(neutral, w, h);
    if face[2] == 0 || face[3] == 0 {
        return Err(KeyframeError::Outside(face, w, h));
    }
    // A third of the bytes for the same picture when there is no colour
    // (a grey JPEG read as RGB has none either).
    let frame = if frame.color().has_color() && !is_grey(&frame.to_rgb8()) {
        DynamicImage::ImageRgb8(frame.to_rgb8())
    } else {
        DynamicImage::ImageLuma8(frame.to_luma8())
    };
    let feather = FEATHER_IOD * fap::schema::iod(neutral).max(1.0);
    let softened: Vec<DynamicImage> = BLURS.iter().map(|&f| soften(&frame, face, f, feather)).collect();
    let rect = [0, 0, w, h];
    let mut smallest = usize::MAX;
    let mut fits = |img: &DynamicImage, q: u8| -> Result<Option<Vec<u8>>, KeyframeError> {
        let mut jpeg = Vec::new();
        img.write_with_encoder(image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, q))?;
        smallest = smallest.min(jpeg.len());
        Ok((jpeg.len() <= budget).then_some(jpeg))
    };
    for q in QUALITIES {
        for img in &softened {
            if let Some(jpeg) = fits(img, q)? {
                return Ok(KeyframeImage { rect, jpeg });
            }
        }
    }
    let softest = softened.last().unwrap_or(&frame);
    for s in SCALES {
        let (sw, sh) = (((w as f32) * s).round().max(1.0), ((h as f32) * s).round().max(1.0));
        let img = softest.resize_exact(sw as u32, sh as u32, image::imageops::FilterType::Triangle);
        for q in QUALITIES {
            if let Some(jpeg) = fits(&img, q)? {
                return Ok(KeyframeImage { rect, jpeg });
            }
        }
    }
    Err(KeyframeError::TooBig(smallest, budget))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> (DynamicImage, FcpSet) {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");
        let t =
            fap::Tracks::from_json(&std::fs::read_to_string(format!("{dir}/fcp_gt.json")).unwrap()).unwrap();
        (image::open(format!("{dir}/frames/000001.jpg")).unwrap(), t.frames[0])
    }

    #[test]
    fn the_whole_sample_frame_fits_the_budget() {
        let (img, neutral) = sample();
        let k = keyframe(&img, &neutral, KEYFRAME_BUDGET).unwrap();
        assert!(k.jpeg.len() <= KEYFRAME_BUDGET, "{} bytes", k.jpeg.len());
        assert_eq!(k.rect, [0, 0, img.width(), img.height()], "the whole frame");
        assert!(matches!(keyframe(&img, &neutral, 100), Err(KeyframeError::TooBig(..))));
    }

    #[test]
    fn the_face_keeps_its_detail_and_the_rest_is_softened() {
        // A colour checkerboard: detail everywhere, so the low-pass shows.
        let (_, neutral) = sample();
        let board = image::RgbImage::from_fn(640, 490, |x, y| {
            if (x / 3 + y / 3) % 2 == 0 { image::Rgb([200, 60, 40]) } else { image::Rgb([30, 90, 210]) }
        });
        let face = face_rect(&neutral, 640, 490);
        let out = soften(&DynamicImage::ImageRgb8(board.clone()), face, 4, 10.0).to_rgb8();
        let inside = (face[0] + face[2] / 2, face[1] + face[3] / 2);
        assert_eq!(out.get_pixel(inside.0, inside.1), board.get_pixel(inside.0, inside.1));
        let far = (5, 485);
        let diff: i32 = (0..3)
            .map(|c| {
                (i32::from(out.get_pixel(far.0, far.1)[c]) - i32::from(board.get_pixel(far.0, far.1)[c]))
                    .abs()
            })
            .sum();
        assert!(diff > 40, "the corner is low-passed (diff {diff})");
    }
}
