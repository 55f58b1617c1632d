//! Face detection, so a user with a camera and no points file can start.
//!
//! The detector is SeetaFace's funnel-structured cascade (the `rustface`
//! crate) with its frontal model, `models/seeta_fd_frontal_v1.0.bin`
//! (1.2 MB, BSD-2-Clause, `models/LICENSE.seetaface`), compiled into the
//! binary so no file has to be found at run time. Frames are halved before
//! detection (faces here are 200+ px wide; half size keeps one 640×480 frame
//! well inside the 50 ms budget together with the fit).

use crate::input::Frame;
use std::sync::OnceLock;

/// The SeetaFace frontal model, shipped by the `rustface` crate.
const MODEL: &[u8] = include_bytes!("../models/seeta_fd_frontal_v1.0.bin");

/// Smallest face looked for, in full-frame pixels: 40 px on the half frame,
/// SeetaFace's window, so the pyramid never upsamples (asking for 64 px made
/// it start at 1.25× and cost a third more time). A face this small has an
/// inter-ocular distance of ~35 px, below which the tracker's templates
/// carry little detail anyway.
const MIN_FACE: u32 = 80;

/// One detected face: a square box in frame pixels and the cascade's score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaceBox {
    /// Left edge.
    pub x: f32,
    /// Top edge.
    pub y: f32,
    /// Side (SeetaFace boxes are square).
    pub size: f32,
    /// Classifier score; higher is more face-like.
    pub score: f32,
}

/// Why no single face could be chosen.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DetectError {
    /// Nothing face-like in the frame.
    #[error("no face found in the frame (a frontal face at least {MIN_FACE} px wide is needed)")]
    NoFace,
    /// Several faces and no `--face N` to pick one.
    #[error("{0} faces found; pick one with --face N (1 = leftmost)")]
    Several(usize),
    /// `--face N` beyond the faces found.
    #[error("--face {want}: only {found} face(s) found")]
    NoSuchFace {
        /// The 1-based index asked for.
        want: usize,
        /// Faces found.
        found: usize,
    },
}

fn model() -> &'static rustface::Model {
    static M: OnceLock<rustface::Model> = OnceLock::new();
    // The model is a compile-time constant; a read failure is a build defect.
    M.get_or_init(|| rustface::read_model(MODEL).expect("embedded SeetaFace model is valid"))
}

/// Every face in `frame`, left to right.
pub fn detect(frame: &Frame) -> Vec<FaceBox> {
    let (w, h) = ((frame.width / 2).max(1), (frame.height / 2).max(1));
    let mut half = Frame { width: w, height: h, data: Vec::new() };
    frame.half_into(&mut half);
    let bytes: Vec<u8> = half.data.iter().map(|v| v.clamp(0.0, 255.0) as u8).collect();
    let mut det = rustface::create_detector_with_model(model().clone());
    det.set_min_face_size(MIN_FACE / 2);
    det.set_score_thresh(2.0);
    det.set_pyramid_scale_factor(0.8);
    det.set_slide_window_step(4, 4);
    let img = rustface::ImageData::new(&bytes, w as u32, h as u32);
    let mut faces: Vec<FaceBox> = det
        .detect(&img)
        .into_iter()
        .map(|f| {
            let b = f.bbox();
            // Half-frame pixel i covers full pixels 2i, 2i+1.
            FaceBox {
                x: 2.0 * b.x() as f32,
                y: 2.0 * b.y() as f32,
                size: 2.0 * b.width() as f32,
                score: f.score() as f32,
            }
        })
        .collect();
    faces.sort_by(|a, b| a.x.total_cmp(&b.x));
    faces
}

/// The one face to initialise from: the only one, or the `pick`-th (1-based,
/// left to right) when given.
pub fn choose(faces: &[FaceBox], pick: Option<usize>) -> Result<FaceBox, DetectError> {
    match (faces.len(), pick) {
        (0, _) => Err(DetectError::NoFace),
        (n, Some(k)) => {
            faces.get(k.wrapping_sub(1)).copied().ok_or(DetectError::NoSuchFace { want: k, found: n })
        }
        (1, None) => Ok(faces[0]),
        (n, None) => Err(DetectError::Several(n)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_frame_has_no_face() {
        let f = Frame::new(160, 120, vec![128.0; 160 * 120]).unwrap();
        assert!(detect(&f).is_empty());
        assert_eq!(choose(&detect(&f), None), Err(DetectError::NoFace));
    }

    #[test]
    fn choose_needs_a_pick_among_several() {
        let b = |x| FaceBox { x, y: 0.0, size: 10.0, score: 3.0 };
        let two = [b(0.0), b(50.0)];
        assert_eq!(choose(&two, None), Err(DetectError::Several(2)));
        assert_eq!(choose(&two, Some(2)), Ok(two[1]));
        assert_eq!(choose(&two, Some(3)), Err(DetectError::NoSuchFace { want: 3, found: 2 }));
        assert_eq!(choose(&two, Some(0)), Err(DetectError::NoSuchFace { want: 0, found: 2 }));
    }
}
